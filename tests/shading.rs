//! Shading against its f64 twin (`Reference::shade`): colour agreement on the scenes, and the
//! hard cases of shadow rays with literal expectations (no acne at grazing light, no light
//! leaking through closed or touching geometry).

mod common;

use common::*;
use glam::DVec3;
use pinhole::accel::{AccelChoice, AccelKind, BuildParams, SceneAccel};
use pinhole::bench::{colour_accuracy, counters};
use pinhole::gpu::kernel::ShadeMode;
use pinhole::precision::Precision;
use pinhole::reference::{ColourAgreement, Reference};
use pinhole::render::RenderOptions;
use pinhole::scene::{Camera, Geometry, Light, Scene};
use std::path::Path;

/// GPU colours against the f64 shading of the reference hits, on `accel`.
fn colour(scene: &Scene, o: &RenderOptions, accel: AccelKind) -> ColourAgreement {
    let g = gpu();
    let eye = o.camera.unwrap_or(scene.camera).eye;
    let origin = Precision::default().origin(scene, eye);
    let ref_accel =
        SceneAccel::build_at(scene, AccelChoice::Bvh, &BuildParams::default(), origin).0;
    let frame = o.camera.unwrap_or(scene.camera).frame(o.width, o.height);
    let hits = Reference::new(scene, &ref_accel).render(&frame);
    let mut caster = upload(scene, accel, Precision::default(), eye);
    let a = colour_accuracy(&g.device, &g.queue, &mut caster, scene, o, &hits)
        .unwrap_or_else(|e| panic!("{e}"));
    g.errors.check("shading").unwrap_or_else(|e| panic!("{e}"));
    a
}

fn assert_colours(name: &str, a: &ColourAgreement) {
    eprintln!("{name}: {a:?}");
    assert!(
        a.within_fraction >= 0.999,
        "{name}: only {:.4}% of pixels within 1/255 of the f64 shading: {a:?}",
        a.within_fraction * 100.0
    );
    assert_eq!(
        a.unexplained, 0,
        "{name}: pixels off by more than 1/255 with the same surface and the same shadows: {a:?}"
    );
}

/// The scenes with lights, materials and (in `.ray`) spot lights, shaded as their files say:
/// ≥ 99.9 % of pixels within 1/255 per channel of the f64 shading, every other pixel explained
/// (a different surface, or a shadow boundary that the f32 and f64 hit points decide apart).
#[test]
fn colours_agree_with_the_f64_shading() {
    let mut scenes = vec![
        scene_file("ray/snowman.ray"),
        scene_file("nff/balls.nff"),
        scene_file("nff/gears.nff"),
        scene_file("nff/rings.nff"),
        scene_file("nff/tetra.nff"),
        scene_file("primitives/cones.ray"),
    ];
    for rel in [
        "scenes/ray/dog.ray",
        "scenes/ray/test.ray",
        "scenes/meshes/stanford-bunny.obj",
    ] {
        if let Some(p) = shared(rel) {
            scenes.push(p);
        }
    }
    for path in scenes {
        let scene = load(&path);
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let o = opts(256, 192);
        assert_colours(&name, &colour(&scene, &o, AccelKind::Bvh));
        let lambert = RenderOptions {
            shade: ShadeMode::Lambert,
            ..o.clone()
        };
        assert_colours(
            &format!("{name} (lambert)"),
            &colour(&scene, &lambert, AccelKind::Bvh),
        );
    }
}

/// The shading's two ways to each input (src/gpu/kernel.rs LIGHT_TABLE_MAX, LightSet's
/// one_material): more lights than the kernel copies into its table and fewer, one material
/// and two, each against the f64 shading. Two spheres on a floor, lit by coloured point lights
/// around them, so that every light shades and shadows something.
#[test]
fn colours_agree_with_and_without_the_light_table_and_one_material() {
    let table = pinhole::gpu::kernel::LIGHT_TABLE_MAX as usize;
    for (lights, materials) in [(table + 1, 1), (table + 1, 2), (table, 2), (2, 1)] {
        let bulbs = (0..lights)
            .map(|i| {
                let a = i as f64 / lights as f64 * std::f64::consts::TAU;
                Light::Point {
                    position: DVec3::new(4.0 * a.cos(), 3.0 + (i % 3) as f64, 4.0 * a.sin()),
                    color: DVec3::new(0.2, 0.1 + 0.05 * (i % 4) as f64, 0.15) * 12.0
                        / lights as f64,
                    attenuation: DVec3::new(1.0, 0.0, 0.02),
                }
            })
            .collect();
        let mut scene = lit(
            vec![
                Geometry::Sphere {
                    center: DVec3::new(-1.0, 1.0, 0.0),
                    radius: 1.0,
                },
                Geometry::Sphere {
                    center: DVec3::new(1.2, 0.8, 0.5),
                    radius: 0.8,
                },
                Geometry::Plane {
                    normal: DVec3::Y,
                    offset: 0.0,
                },
            ],
            bulbs,
            DVec3::new(0.0, 4.0, 7.0),
            DVec3::new(0.0, 0.8, 0.0),
        );
        if materials == 2 {
            scene.materials.push(pinhole::scene::Material {
                diffuse: DVec3::new(0.2, 0.6, 0.9),
                specular: DVec3::splat(0.5),
                shininess: 20.0,
                ..Default::default()
            });
            scene.shapes[1].material = 1;
        }
        let set = pinhole::gpu::pack::Prepared::new(&scene).light_set;
        assert_eq!(set.one_material, (materials == 1).then_some(0));
        assert_eq!(
            pinhole::gpu::pack::Prepared::generic(&scene)
                .light_set
                .one_material,
            None
        );
        assert_colours(
            &format!("{lights} lights, {materials} materials"),
            &colour(&scene, &opts(160, 120), AccelKind::Bvh),
        );
    }
}

/// Every structure's `occluded` walk gives the same shadows.
#[test]
fn colours_agree_on_every_structure() {
    let scene = load(&scene_file("nff/balls.nff"));
    for kind in AccelKind::ALL {
        assert_colours(
            &format!("balls.nff, {kind}"),
            &colour(&scene, &opts(160, 160), kind),
        );
    }
}

/// A scene of `shapes`, lit by `lights`, seen from `eye` towards `at`.
fn lit(shapes: Vec<Geometry>, lights: Vec<Light>, eye: DVec3, at: DVec3) -> Scene {
    let mut s = scene_of(shapes);
    s.lights = lights;
    s.camera = Camera::look_at(eye, at, DVec3::Y, 50f64.to_radians()).unwrap();
    s.camera_from_file = true;
    s
}

/// Shadow rays cast and blocked over a frame of `scene` on `accel`.
fn shadow_counts(scene: &Scene, accel: AccelKind) -> (u64, u64) {
    let g = gpu();
    let mut caster = upload(scene, accel, Precision::default(), scene.camera.eye);
    let c = counters(&g.device, &g.queue, &mut caster, scene, &opts(200, 150))
        .unwrap_or_else(|e| panic!("{e}"));
    g.errors.check("shadows").unwrap_or_else(|e| panic!("{e}"));
    (c.shadow_rays, c.shadow_blocked)
}

/// No shadow acne: a flat quad and a sphere lit by a light 1° above the tangent plane, at the
/// origin and moved to 1e5. Nothing can block a convex shape's lit side but itself, so every
/// shadow ray must get through: zero blocked, for every structure.
#[test]
fn no_shadow_acne_at_grazing_light() {
    let grazing = 1f64.to_radians();
    // Light travelling down at 1° below the horizontal: 1° above the quad's plane.
    let sun = Light::Directional {
        direction: DVec3::new(grazing.cos(), -grazing.sin(), 0.0),
        color: DVec3::ONE,
    };
    let quad = Geometry::polygon(
        &[
            DVec3::new(-50.0, 0.0, -50.0),
            DVec3::new(-50.0, 0.0, 50.0),
            DVec3::new(50.0, 0.0, 50.0),
            DVec3::new(50.0, 0.0, -50.0),
        ],
        None,
    )
    .unwrap();
    let triangles = vec![
        Geometry::Triangle {
            p: [
                DVec3::new(-50.0, 0.0, -50.0),
                DVec3::new(-50.0, 0.0, 50.0),
                DVec3::new(50.0, 0.0, 50.0),
            ],
            n: None,
        },
        Geometry::Triangle {
            p: [
                DVec3::new(-50.0, 0.0, -50.0),
                DVec3::new(50.0, 0.0, 50.0),
                DVec3::new(50.0, 0.0, -50.0),
            ],
            n: None,
        },
    ];
    let sphere = Geometry::Sphere {
        center: DVec3::ZERO,
        radius: 1.0,
    };
    for offset in [DVec3::ZERO, DVec3::new(1e5, 1e5, -1e5)] {
        let cases = [
            (
                "quad",
                vec![quad.clone()],
                DVec3::new(0.0, 20.0, 30.0),
                DVec3::ZERO,
            ),
            (
                "two triangles",
                triangles.clone(),
                DVec3::new(0.0, 20.0, 30.0),
                DVec3::ZERO,
            ),
            (
                "sphere",
                vec![sphere.clone()],
                DVec3::new(-1.0, 0.5, 3.0),
                DVec3::ZERO,
            ),
        ];
        for (what, shapes, eye, at) in cases {
            let mut scene = lit(shapes, vec![sun], eye, at);
            scene.translate(offset);
            for kind in AccelKind::ALL {
                let (cast, blocked) = shadow_counts(&scene, kind);
                eprintln!("{what} at {offset}, {kind}: {cast} shadow rays, {blocked} blocked");
                assert!(cast > 1000, "{what}: the light should reach the surface");
                assert_eq!(blocked, 0, "{what} at {offset}, {kind}: shadow acne");
            }
        }
    }
}

/// No light leaking: a light enclosed by geometry, over a floor. Every shadow ray cast from the
/// floor must meet the enclosure (from the enclosure's own outside the light is behind the
/// surface, and no ray is cast): inside the closed 39,600-triangle sphere; inside the left of two
/// boxes standing face to face on the floor; inside a sphere resting on the floor.
#[test]
fn no_light_leaks_through_closed_or_touching_geometry() {
    let floor = Geometry::Plane {
        normal: DVec3::Y,
        offset: 0.0,
    };
    let bulb = |p: DVec3| Light::Point {
        position: p,
        color: DVec3::ONE,
        attenuation: DVec3::new(1.0, 0.0, 0.0),
    };
    let mut mesh = load(Path::new("gen:sphere"));
    mesh.translate(DVec3::new(0.0, 2.5, 0.0));
    mesh.shapes.push(pinhole::scene::Shape {
        geometry: floor.clone(),
        material: 0,
        source: None,
    });
    mesh.lights = vec![bulb(DVec3::new(0.1, 2.7, 0.3))];
    mesh.camera = Camera::look_at(
        DVec3::new(0.0, 6.0, 9.0),
        DVec3::new(0.0, 1.0, 0.0),
        DVec3::Y,
        60f64.to_radians(),
    )
    .unwrap();
    let boxes = lit(
        vec![
            Geometry::aabb(DVec3::new(-1.0, 0.0, -1.0), DVec3::new(0.0, 1.0, 1.0)).unwrap(),
            Geometry::aabb(DVec3::new(0.0, 0.0, -1.0), DVec3::new(1.0, 1.0, 1.0)).unwrap(),
            floor.clone(),
        ],
        vec![bulb(DVec3::new(-0.5, 0.5, 0.0))],
        DVec3::new(3.0, 3.5, 4.0),
        DVec3::new(0.0, 0.5, 0.0),
    );
    let resting = lit(
        vec![
            Geometry::Sphere {
                center: DVec3::new(0.0, 1.0, 0.0),
                radius: 1.0,
            },
            floor,
        ],
        vec![bulb(DVec3::new(0.2, 1.1, -0.3))],
        DVec3::new(2.0, 2.5, 5.0),
        DVec3::new(0.0, 0.5, 0.0),
    );
    for (what, scene) in [
        ("light inside the closed mesh", &mesh),
        ("light inside one of two touching boxes", &boxes),
        ("light inside a sphere resting on the floor", &resting),
    ] {
        for kind in AccelKind::ALL {
            let (cast, blocked) = shadow_counts(scene, kind);
            eprintln!("{what}, {kind}: {cast} shadow rays, {blocked} blocked");
            assert!(
                cast > 1000,
                "{what}: shadow rays should be cast from the floor"
            );
            assert_eq!(cast, blocked, "{what}, {kind}: light leaks");
        }
    }
}

/// No shadow acne on a curved mesh: the bunny lit by a sun 1° above its ground plane, at the
/// origin and moved to 1e5 (the default precision). Wherever the f64 shading is lit and the
/// GPU's is not, the pixel must be a shadow boundary or a crevice; no self-shadowed pixel is
/// left unexplained.
#[test]
fn no_shadow_acne_on_the_bunny_at_grazing_light() {
    let Some(path) = shared("scenes/meshes/stanford-bunny.obj") else {
        return;
    };
    let grazing = 1f64.to_radians();
    for offset in [DVec3::ZERO, DVec3::new(1e5, 1e5, -1e5)] {
        let mut scene = load(&path);
        scene.lights = vec![Light::Directional {
            direction: DVec3::new(-grazing.cos(), -grazing.sin(), 0.0),
            color: DVec3::ONE,
        }];
        scene.translate(offset);
        let a = colour(&scene, &opts(256, 192), AccelKind::Bvh);
        assert_colours(&format!("bunny at grazing light, at {offset}"), &a);
    }
}
