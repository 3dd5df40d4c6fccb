//! The GPU kernel against the f64 CPU reference, pixel by pixel: the same hit or miss and the
//! same primitive on at least 99.99 % of pixels, median relative t error at most 1e-6.

mod common;

use common::*;

const AGREE: f64 = 0.9999;
const T_P50: f64 = 1e-6;

fn check(name: &str, path: &std::path::Path, width: u32, height: u32) {
    let scene = load(path);
    let a = gpu_vs_cpu(&scene, &opts(width, height));
    assert_agrees(name, &a, AGREE, T_P50);
}

#[test]
fn ray_test_scene_with_ellipsoid() {
    let Some(p) = shared("scenes/ray/test.ray") else {
        return;
    };
    check("test.ray", &p, 400, 300);
}

#[test]
fn ray_sphere_and_square() {
    for name in ["sphere.ray", "square.ray"] {
        let Some(p) = shared(&format!("scenes/ray/{name}")) else {
            return;
        };
        check(name, &p, 320, 240);
    }
}

#[test]
fn ray_dog_with_large_coordinates() {
    let Some(p) = shared("scenes/ray/dog.ray") else {
        return;
    };
    check("dog.ray", &p, 400, 300);
}

#[test]
fn stanford_bunny() {
    let Some(p) = shared("scenes/meshes/stanford-bunny.obj") else {
        return;
    };
    check("bunny", &p, 640, 480);
}

#[test]
fn own_ray_scene_with_groups_includes_and_ellipsoid() {
    check("snowman.ray", &scene_file("ray/snowman.ray"), 400, 300);
}

#[test]
fn cornell_box_obj_with_mtl() {
    check(
        "cornell",
        &scene_file("meshes/CornellBox-Original.obj"),
        320,
        320,
    );
}

#[test]
fn spot_obj_from_an_oblique_camera() {
    let scene = load(&scene_file("meshes/spot.obj"));
    let mut o = opts(320, 240);
    o.camera = Some(
        pinhole::scene::Camera::look_at(
            glam::DVec3::new(1.7, 1.1, -1.3),
            glam::DVec3::new(0.0, 0.3, 0.2),
            glam::DVec3::Y,
            35f64.to_radians(),
        )
        .unwrap(),
    );
    assert_agrees("spot", &gpu_vs_cpu(&scene, &o), AGREE, T_P50);
}

/// Tiles change nothing: the same image in one dispatch and in many small ones.
#[test]
fn tiled_and_untiled_renders_are_identical() {
    let scene = load(&scene_file("ray/snowman.ray"));
    let g = gpu();
    let mut caster = pinhole::render::Caster::new(&g.device, &g.queue, &scene).unwrap();
    let mut o = opts(200, 150);
    o.aov = true;
    let one = caster.render(&g.device, &g.queue, &scene, &o).unwrap();
    o.tile = 24;
    let many = caster.render(&g.device, &g.queue, &scene, &o).unwrap();
    assert_eq!(one.timing.tiles, 1);
    assert_eq!(many.timing.tiles, 9 * 7);
    assert_eq!(one.readback.rgba, many.readback.rgba);
    assert_eq!(one.readback.prim_ids, many.readback.prim_ids);
}

/// The debug views run and show what they claim.
#[test]
fn shade_modes() {
    use pinhole::gpu::kernel::ShadeMode;
    let scene = load(&scene_file("ray/snowman.ray"));
    let g = gpu();
    let mut caster = pinhole::render::Caster::new(&g.device, &g.queue, &scene).unwrap();
    let mut images = Vec::new();
    for shade in ShadeMode::ALL {
        let mut o = opts(64, 48);
        o.shade = shade;
        o.aov = true;
        let out = caster.render(&g.device, &g.queue, &scene, &o).unwrap();
        let rb = out.readback;
        let ids = rb.prim_ids.unwrap();
        let aov = rb.aov.unwrap();
        // Every pixel of this scene hits the ground or a snowball, except the sky.
        let px = |i: usize| &rb.rgba[i * 4..i * 4 + 3];
        for (i, id) in ids.iter().enumerate() {
            if *id == u32::MAX {
                assert!(!aov[i].t.is_finite(), "a miss has depth +inf");
                if shade == ShadeMode::Shaded {
                    assert_eq!(px(i), [140, 173, 217], "misses show the background");
                }
            } else if shade == ShadeMode::Normal {
                for (c, n) in aov[i].normal.iter().enumerate() {
                    let want = ((n * 0.5 + 0.5) * 255.0).round();
                    assert!((px(i)[c] as f32 - want).abs() <= 1.0, "normal view at {i}");
                }
            }
        }
        images.push(rb.rgba);
    }
    for i in 0..images.len() {
        for j in i + 1..images.len() {
            assert_ne!(
                images[i],
                images[j],
                "views {:?} and {:?} look the same",
                ShadeMode::ALL[i],
                ShadeMode::ALL[j]
            );
        }
    }
}

/// The one-kind benchmark scenes of `scenes/primitives/` (cylinders, cones, boxes and ellipsoids
/// under rotated groups, planes, convex and concave polygons).
#[test]
fn one_kind_scenes() {
    for name in [
        "spheres.ray",
        "ellipsoids.ray",
        "cylinders.ray",
        "cones.ray",
        "boxes.ray",
        "rotated-boxes.ray",
        "planes.ray",
        "hexagons.nff",
        "stars.nff",
    ] {
        check(name, &scene_file(&format!("primitives/{name}")), 240, 180);
    }
}

/// The full Stanford dragon (871,414 triangles; its gzipped PLY is split in three parts) agrees
/// with the f64 reference like the bunny does.
#[test]
fn full_stanford_dragon() {
    let Some(dir) = shared("scenes/meshes/dragon") else {
        return;
    };
    let mut bytes = Vec::new();
    for part in 0..3 {
        bytes.extend(std::fs::read(dir.join(format!("dragon_vrip.ply.gz.part{part}"))).unwrap());
    }
    let scene = pinhole::scene::Scene::from_bytes(&dir.join("dragon_vrip.ply.gz"), &bytes)
        .unwrap_or_else(|e| panic!("{e}"));
    // 871,414 faces less the 108 degenerate ones the reader drops.
    assert_eq!(scene.shapes.len(), 871_306);
    let a = gpu_vs_cpu(&scene, &opts(640, 480));
    assert_agrees("dragon", &a, AGREE, T_P50);
}

/// The generic kernel (every kind compiled in, placeholder buffers for absent kinds) draws
/// what the scene's own kernel draws. Regression: its placeholder for polygon points once cut
/// a scene's own points to one, and polygon scenes agreed on 44 % of pixels.
#[test]
fn generic_kernel_agrees_on_every_kind() {
    let g = gpu();
    for name in [
        "spheres.ray",
        "cones.ray",
        "rotated-boxes.ray",
        "planes.ray",
        "hexagons.nff",
        "stars.nff",
    ] {
        let scene = load(&scene_file(&format!("primitives/{name}")));
        let o = opts(120, 90);
        let prepared = pinhole::gpu::pack::Prepared::generic(&scene);
        let camera = scene.camera.frame(o.width, o.height);
        let reference = pinhole::reference::Reference::new(&scene, &prepared.accel).render(&camera);
        let mut caster = pinhole::render::Caster::from_prepared(&g.device, &g.queue, prepared)
            .unwrap_or_else(|e| panic!("{e}"));
        let a = pinhole::bench::accuracy(&g.device, &g.queue, &mut caster, &scene, &o, &reference)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_agrees(&format!("{name} (generic kernel)"), &a, AGREE, T_P50);
    }
}
