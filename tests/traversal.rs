//! Traversals that need far more loop iterations than one llvmpipe dispatch allows (Mesa stops
//! every loop of a SIMD group after 65,535 iterations in all; shaders/accel/bvh.wgsl explains
//! it): the BVH's walk is resumed in later dispatches and renders exactly as the f64 reference;
//! every other structure either does too or reports its unfinished rays. Never a silently
//! wrong picture.

mod common;

use glam::DVec3;
use pinhole::Methods;
use pinhole::accel::{AccelKind, BuildParams};
use pinhole::geom::TriangleMethod;
use pinhole::reference;
use pinhole::render::{Caster, RenderOptions};
use pinhole::scene::{Camera, Scene};
use std::fmt::Write as _;
use std::path::Path;

/// Keenan Crane's spot (scenes/meshes/spot.obj, 5,856 triangles).
fn spot() -> Scene {
    Scene::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/meshes/spot.obj"
    )))
    .unwrap()
}

/// `n` slivers (zero-width in effect) from (x0, y0) to (x1, y1), spread evenly in z over
/// z0..z1 (so that the BVH has something to split on), and a quad at z = −1 over [−3, 3]².
fn slivers_and_quad(
    name: &str,
    n: usize,
    (x0, y0): (f64, f64),
    (x1, y1): (f64, f64),
    (z0, z1): (f64, f64),
) -> Scene {
    let mut obj = String::new();
    for i in 0..n {
        let z = z0 + (z1 - z0) * (i as f64 + 0.5) / n as f64;
        let _ = writeln!(
            obj,
            "v {x0} {y0} {z}\nv {x1} {y1} {z}\nv {} {} {z}",
            x1 + 0.0001,
            y1 - 0.0001
        );
    }
    for i in 0..n {
        let _ = writeln!(obj, "f {} {} {}", 3 * i + 1, 3 * i + 2, 3 * i + 3);
    }
    let b = 3 * n;
    let _ = writeln!(obj, "v -3 -3 -1\nv 3 -3 -1\nv 3 3 -1\nv -3 3 -1");
    let _ = writeln!(
        obj,
        "f {} {} {}\nf {} {} {}",
        b + 1,
        b + 2,
        b + 3,
        b + 1,
        b + 3,
        b + 4
    );
    Scene::from_bytes(Path::new(name), obj.as_bytes()).unwrap_or_else(|e| panic!("{e}"))
}

/// A quad at z = −1 behind 40,000 slivers whose boxes all cover the view: every ray tests every
/// sliver before it reaches the quad.
fn urchin() -> Scene {
    slivers_and_quad("urchin.obj", 40_000, (-2.0, -2.0), (2.0, 2.0), (-0.5, 0.5))
}

/// The view of the urchin: `--eye=0,0,5 --look-at=0,0,0 --fov 20`.
fn urchin_camera() -> Camera {
    Camera::look_at(
        DVec3::new(0.0, 0.0, 5.0),
        DVec3::ZERO,
        DVec3::Y,
        20f64.to_radians(),
    )
    .expect("camera")
}

/// A quad at z = −1, seen from (−3, 0, 4), lit by a point light at (7, 0, 4) beyond a stack of
/// 20,000 slivers (as the urchin's) over x in [0, 6], z in [0, 1]: the camera rays never enter
/// the slivers' boxes and finish at once, but every shadow ray crosses the stack and outruns its
/// budget. With the packet walks, such a shadow ray is left by the cast pass to the resume pass
/// (shaders/shade.wgsl shade_surface).
fn shadow_urchin() -> (Scene, Camera) {
    let mut scene = slivers_and_quad(
        "shadow-urchin.obj",
        20_000,
        (0.0, -2.0),
        (6.0, 2.0),
        (0.0, 1.0),
    );
    scene.lights = vec![pinhole::scene::Light::Point {
        position: DVec3::new(7.0, 0.0, 4.0),
        color: DVec3::splat(0.9),
        attenuation: DVec3::new(1.0, 0.0, 0.0),
    }];
    let camera = Camera::look_at(
        DVec3::new(-3.0, 0.0, 4.0),
        DVec3::new(-1.0, 0.0, -1.0),
        DVec3::Y,
        20f64.to_radians(),
    )
    .expect("camera");
    (scene, camera)
}

/// `n` triangles around one vertex, a unit disk in z = 0. Boxes of thin sectors overlap most
/// of the disk, so rays near the centre meet a large share of them.
fn fan(n: usize) -> Scene {
    let mut obj = String::with_capacity(n * 40);
    obj.push_str("v 0 0 0\n");
    for i in 0..n {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        let _ = writeln!(obj, "v {} {} 0", a.cos(), a.sin());
    }
    for i in 0..n {
        let _ = writeln!(obj, "f 1 {} {}", i + 2, (i + 1) % n + 2);
    }
    Scene::from_bytes(Path::new("fan.obj"), obj.as_bytes()).unwrap_or_else(|e| panic!("{e}"))
}

/// What one render gave against the f64 reference.
struct Outcome {
    agreement: reference::Agreement,
    unfinished: u64,
    resumed: u64,
    /// Per pixel: the GPU's primitive and the reference's (u32::MAX for a miss).
    prims: Vec<(u32, u32)>,
}

/// Render `scene` with `accel` and compare with the f64 reference.
fn cast(scene: &Scene, accel: AccelKind, camera: Camera, size: u32) -> Outcome {
    let g = common::gpu();
    let mut caster = Caster::with_accel(
        &g.device,
        &g.queue,
        scene,
        accel.into(),
        &BuildParams::default(),
    )
    .unwrap_or_else(|e| panic!("{accel}: {e}"));
    let opts = RenderOptions {
        camera: Some(camera),
        aov: true,
        shadows: false,
        ..common::opts(size, size)
    };
    let out = caster
        .render(&g.device, &g.queue, scene, &opts)
        .unwrap_or_else(|e| panic!("{accel}: {e}"));
    g.errors
        .check("test render")
        .unwrap_or_else(|e| panic!("{e}"));
    let frame = camera.frame(size, size);
    let reference = reference::Reference::new(scene, &caster.scene.prepared.accel).render(&frame);
    let rb = &out.readback;
    let a = reference::compare_image(
        scene,
        &frame,
        rb.aov.as_deref().expect("aov"),
        rb.prim_ids.as_deref().expect("aov"),
        &reference,
    );
    eprintln!(
        "{accel}: unfinished {}, resumed {} in {} passes, {a:?}",
        out.timing.unfinished, out.timing.resumed, out.timing.resume_passes
    );
    let prims = rb
        .prim_ids
        .as_deref()
        .expect("aov")
        .iter()
        .zip(&reference)
        .map(|(&g, r)| (g, r.map_or(u32::MAX, |h| h.prim)))
        .collect();
    Outcome {
        agreement: a,
        unfinished: out.timing.unfinished,
        resumed: out.timing.resumed,
        prims,
    }
}

fn exact(a: &reference::Agreement) -> bool {
    a.hit_mismatches == 0 && a.prim_mismatches == 0
}

/// The BVH renders the urchin exactly, resuming its long walks; every other structure is exact
/// or says how many rays it could not finish.
#[test]
fn urchin_renders_as_the_reference() {
    let scene = urchin();
    let camera = urchin_camera();
    let o = cast(&scene, AccelKind::Bvh, camera, 64);
    assert!(
        exact(&o.agreement) && o.unfinished == 0,
        "bvh: {} unfinished, {:?}",
        o.unfinished,
        o.agreement
    );
    assert!(
        o.resumed > 0,
        "the urchin's walks should outrun one dispatch's budget"
    );
    for accel in [AccelKind::Grid, AccelKind::Octree, AccelKind::Kdtree] {
        let o = cast(&scene, accel, camera, 32);
        assert!(
            exact(&o.agreement) || o.unfinished > 0,
            "{accel}: a wrong picture with no unfinished ray reported: {:?}",
            o.agreement
        );
    }
}

/// A million triangles around one vertex: no sector-shaped holes. Every pixel hits as the
/// reference does; where the primitive differs, it is the neighbouring sector across a shared
/// edge (sectors are 6e-6 wide at the rim, and the GPU's vertices are the f64 ones rounded to
/// f32, which moves an edge by up to 6e-8).
#[test]
fn million_triangle_fan_renders_as_the_reference() {
    let scene = fan(1_000_000);
    let camera = Camera::look_at(
        DVec3::new(0.1, 0.2, 3.0),
        DVec3::ZERO,
        DVec3::Y,
        45f64.to_radians(),
    )
    .expect("camera");
    let n = 1_000_000u32;
    let o = cast(&scene, AccelKind::Bvh, camera, 64);
    assert_eq!(o.unfinished, 0);
    assert_eq!(o.agreement.hit_mismatches, 0, "{:?}", o.agreement);
    for (i, &(g, r)) in o.prims.iter().enumerate() {
        let apart = g.abs_diff(r).min(n - g.abs_diff(r));
        assert!(
            apart <= 1,
            "pixel {i}: the GPU hit sector {g}, the reference {r}"
        );
    }
}

/// The urchin as `pinhole render` casts it by default: with its key light and shadows, whose
/// rays from the quad back through the slivers outrun their budget too; their walks are spilled
/// and resumed with the shading, and the colours are the f64 shading's.
#[test]
fn urchin_with_shadows_shades_as_the_reference() {
    use pinhole::accel::{AccelChoice, SceneAccel};
    let scene = urchin();
    let camera = urchin_camera();
    let size = 32;
    let g = common::gpu();
    let accel = SceneAccel::build_at(
        &scene,
        AccelChoice::Bvh,
        &BuildParams::default(),
        DVec3::ZERO,
    )
    .0;
    let frame = camera.frame(size, size);
    let hits = reference::Reference::new(&scene, &accel).render(&frame);
    let mut caster = Caster::new(&g.device, &g.queue, &scene).unwrap_or_else(|e| panic!("{e}"));
    let opts = RenderOptions {
        camera: Some(camera),
        shadows: true,
        ..common::opts(size, size)
    };
    let out = caster
        .render(&g.device, &g.queue, &scene, &opts)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(out.timing.unfinished, 0);
    assert!(out.timing.resumed > 0);
    let a = pinhole::bench::colour_accuracy(&g.device, &g.queue, &mut caster, &scene, &opts, &hits)
        .unwrap_or_else(|e| panic!("{e}"));
    g.errors
        .check("test render")
        .unwrap_or_else(|e| panic!("{e}"));
    eprintln!("urchin with shadows: {a:?}");
    assert_eq!(a.unexplained, 0, "{a:?}");
    assert!(a.within_fraction >= 0.999, "{a:?}");
}

/// The packet walk (a subgroup's 8 rays through the BVH together) gives the per-ray walk's
/// image, AOVs and primitive ids bit for bit: on the urchin, whose walks run out of budget and
/// are resumed from the packet's shared state, on the shadow urchin, whose shadow rays the
/// packets leave to the resume pass, and on a mesh, at an odd size (partial tiles and
/// subgroups), with shadows and without. Both walks are asked for by name, whichever `auto`
/// would pick by the ratio of pixels to primitives (`gpu::packet_pays`).
#[test]
fn the_packet_walk_gives_the_per_ray_image() {
    use pinhole::gpu::Walk;
    let g = common::gpu();
    if !g.device.features().contains(wgpu::Features::SUBGROUP) {
        eprintln!("SKIPPED: the device has no subgroups, so there is no packet walk to compare");
        return;
    }
    let spot = spot();
    let (shadow_urchin, shadow_urchin_camera) = shadow_urchin();
    let mesh = |name: &str| {
        Scene::load(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("scenes/meshes")
                .join(name),
        )
        .unwrap_or_else(|e| panic!("{e}"))
    };
    // The Cornell box has ten materials and the cube vertex normals: the packet walk keeps its
    // hit's material and triangle, and shades from them (bvh.wgsl packet_hit_q0). Spot also
    // with Möller–Trumbore, whose set-up per ray the pair swaps in as it does the watertight
    // test's (triangle_mt.wgsl TriRay).
    let mt = Methods {
        triangle: TriangleMethod::Mt,
        ..Methods::default()
    };
    let cases = [
        (
            "urchin",
            urchin(),
            Some(urchin_camera()),
            48,
            40,
            Methods::default(),
        ),
        (
            "shadow urchin",
            shadow_urchin,
            Some(shadow_urchin_camera),
            48,
            40,
            Methods::default(),
        ),
        ("spot", spot.clone(), None, 127, 93, Methods::default()),
        ("spot, MT", spot, None, 127, 93, mt),
        (
            "cornell",
            mesh("CornellBox-Original.obj"),
            None,
            64,
            48,
            Methods::default(),
        ),
        ("cube", mesh("cube.obj"), None, 40, 30, Methods::default()),
    ];
    // Where the automatic choice would take it (8-lane subgroups), `Walk::Pair` must give the
    // pair's kernel, not fall back to one ray a lane unseen.
    let pairs = pinhole::gpu::packet_words(&g.device);
    for (name, scene, camera, w, h, methods) in cases {
        let mut caster = Caster::new(&g.device, &g.queue, &scene).unwrap_or_else(|e| panic!("{e}"));
        for shadows in [false, true] {
            let render = |caster: &mut Caster, walk| {
                let opts = RenderOptions {
                    camera,
                    methods,
                    aov: true,
                    shadows,
                    walk,
                    ..common::opts(w, h)
                };
                caster
                    .render(&g.device, &g.queue, &scene, &opts)
                    .unwrap_or_else(|e| panic!("{name}: {e}"))
            };
            let per_ray = render(&mut caster, Walk::PerRay);
            // One ray a lane, and two (bvh.wgsl bvh_packet_pair; every case is triangles only,
            // which the pair needs). The urchin's walks run out of budget and are resumed.
            for walk in [Walk::Packet, Walk::Pair] {
                let packet = render(&mut caster, walk);
                g.errors
                    .check("test render")
                    .unwrap_or_else(|e| panic!("{e}"));
                let (a, b) = (&per_ray.readback, &packet.readback);
                assert_eq!(packet.timing.unfinished, 0, "{name}");
                assert_same_pixels(a, b, &format!("{name}, {walk:?}, shadows {shadows}"));
                if walk == Walk::Pair && pairs {
                    assert!(
                        packet.kernel.contains("two rays a lane"),
                        "{name}: the pair's kernel cast it, not {}",
                        packet.kernel
                    );
                }
                if name == "urchin" {
                    assert!(
                        packet.timing.resumed > 0,
                        "the urchin's packet walks were resumed"
                    );
                }
                if name == "shadow urchin" {
                    // Its camera rays never spill; its shadow rays all outrun the packets'
                    // budget, and the resume pass casts them.
                    assert_eq!(
                        packet.timing.resumed > 0,
                        shadows,
                        "{name}, {walk:?}, shadows {shadows}: {} resumed",
                        packet.timing.resumed
                    );
                }
            }
        }
    }
}

/// Two strips in z = 0, x in [-1, 0] and in [1, 2], each of 64 triangles, for rays lying in the
/// plane x = 0: the left strip's leaves have their boxes' faces there, and its triangles edges.
/// (Enough triangles that the BVH's root is not its one leaf.)
fn face_plane() -> Scene {
    let mut obj = String::new();
    let n = 32;
    for x0 in [-1.0, 1.0] {
        for i in 0..=n {
            let y = -1.0 + 2.0 * i as f64 / n as f64;
            let _ = writeln!(obj, "v {x0} {y} 0\nv {} {y} 0", x0 + 1.0);
        }
    }
    for side in 0..2 {
        let base = side * 2 * (n + 1);
        for i in 0..n {
            let (a, b) = (base + 2 * i + 1, base + 2 * i + 2);
            let _ = writeln!(obj, "f {a} {b} {}\nf {a} {} {}", b + 2, b + 2, a + 2);
        }
    }
    Scene::from_bytes(Path::new("face-plane.obj"), obj.as_bytes()).unwrap_or_else(|e| panic!("{e}"))
}

/// The packet walks leave out slab_interval's case for ray components parallel to the slabs
/// (shaders/ray.wgsl `slab_enter_fast`) and send such rays to the per-ray walk. An axis-aligned
/// view of odd width has a column of camera rays with direction x exactly 0; here they lie in the
/// face x = 0 of the left strip's leaves' boxes, which the test without that case misses (an exit
/// of exactly 0). Those rays hit the strip's edge, and the image is the per-ray walk's. Without the
/// fallback the middle column comes out empty at this size (tried); at 33×32 its subgroups' other
/// rays led the walk into the leaves there anyway, and hid the loss.
#[test]
fn rays_parallel_to_a_box_face_walk_on_their_own() {
    use pinhole::gpu::Walk;
    let g = common::gpu();
    if !g.device.features().contains(wgpu::Features::SUBGROUP) {
        eprintln!("SKIPPED: the device has no subgroups, so there is no packet walk to compare");
        return;
    }
    let scene = face_plane();
    let camera = Camera::look_at(
        DVec3::new(0.0, 0.0, 5.0),
        DVec3::ZERO,
        DVec3::Y,
        40f64.to_radians(),
    )
    .expect("camera");
    let (w, h) = (65, 64);
    let mut caster = Caster::new(&g.device, &g.queue, &scene).unwrap_or_else(|e| panic!("{e}"));
    for shadows in [false, true] {
        let mut render = |walk| {
            let opts = RenderOptions {
                camera: Some(camera),
                aov: true,
                shadows,
                walk,
                ..common::opts(w, h)
            };
            caster
                .render(&g.device, &g.queue, &scene, &opts)
                .unwrap_or_else(|e| panic!("{e}"))
        };
        let per_ray = render(Walk::PerRay);
        let ids = per_ray.readback.prim_ids.as_deref().expect("AOVs");
        let column = (0..h)
            .filter(|&y| ids[(y * w + w / 2) as usize] != u32::MAX)
            .count();
        assert!(
            column > h as usize / 2,
            "the middle column hits the left strip's edge: {column} of {h}"
        );
        // One ray a lane (bvh.wgsl bvh_packet) and two (bvh_packet_pair).
        for walk in [Walk::Packet, Walk::Pair] {
            let packet = render(walk);
            g.errors
                .check("test render")
                .unwrap_or_else(|e| panic!("{e}"));
            let what = format!("{walk:?}, shadows {shadows}");
            assert_same_pixels(&per_ray.readback, &packet.readback, &what);
            assert_eq!(packet.timing.unfinished, 0, "{what}");
            assert!(
                packet.timing.resumed > 0,
                "{what}: the middle column's rays were resumed"
            );
            if walk == Walk::Pair && pinhole::gpu::packet_words(&g.device) {
                assert!(
                    packet.kernel.contains("two rays a lane"),
                    "{}",
                    packet.kernel
                );
            }
        }
    }
}

/// Two frames of the same scene and camera agree bit for bit: colours, primitive ids, and the
/// t and normal of every pixel.
fn assert_same_pixels(
    a: &pinhole::gpu::renderer::Readback,
    b: &pinhole::gpu::renderer::Readback,
    what: &str,
) {
    assert!(a.rgba == b.rgba, "{what}: colours differ");
    assert!(a.prim_ids == b.prim_ids, "{what}: primitives differ");
    let bits = |r: &pinhole::gpu::renderer::Readback| {
        bytemuck::cast_slice::<_, u8>(r.aov.as_deref().unwrap()).to_vec()
    };
    assert!(bits(a) == bits(b), "{what}: t or normals differ");
}

/// Without AOVs the culled pixels are not filled by `fill_rays` but cleared to the miss colour
/// before the casts (src/gpu/renderer.rs miss_color), and packet kernels leave out the
/// workgroups whose rays all miss (src/gpu/entry.rs `fill_record`): the colours equal those of
/// casting every pixel and of filling (a target with AOVs, which skips no workgroup), for the
/// shaded view (the background, here one that needs rounding and one beyond 1 that the kernel
/// clamps) and the normal view (black), per ray, a ray a lane and two, with small tiles so that
/// several dispatches write one cleared image. Spot seen from close by leaves gaps between its
/// legs and around its head inside its box's picture: the packet walks skip workgroups there.
#[test]
fn cleared_pixels_match_filled_and_cast_ones() {
    use pinhole::gpu::Walk;
    use pinhole::gpu::kernel::ShadeMode;
    let g = common::gpu();
    let mut spot = spot();
    let b = spot.bounds();
    let c = (b.min + b.max) / 2.0;
    let r = (b.max - b.min).length() / 2.0;
    let camera = Camera::look_at(
        c + DVec3::new(0.9, 0.1, 1.6) * r,
        c,
        DVec3::Y,
        40f64.to_radians(),
    )
    .unwrap();
    let (w, h) = (197, 131);
    let mut skipped = 0;
    for background in [DVec3::new(0.2, 0.45, 0.7), DVec3::new(1.5, -0.25, 0.5)] {
        spot.background = background;
        let mut caster = Caster::new(&g.device, &g.queue, &spot).unwrap_or_else(|e| panic!("{e}"));
        for (shade, walk) in [
            (ShadeMode::Shaded, Walk::PerRay),
            (ShadeMode::Shaded, Walk::Packet),
            (ShadeMode::Shaded, Walk::Pair),
            (ShadeMode::Normal, Walk::Pair),
        ] {
            let render = |caster: &mut Caster, cull, aov| {
                let opts = RenderOptions {
                    camera: Some(camera),
                    shade,
                    aov,
                    cull,
                    walk,
                    tile: 64,
                    ..common::opts(w, h)
                };
                caster
                    .render(&g.device, &g.queue, &spot, &opts)
                    .unwrap_or_else(|e| panic!("{e}"))
            };
            let cast = render(&mut caster, false, false);
            let filled = render(&mut caster, true, true);
            let cleared = render(&mut caster, true, false);
            g.errors
                .check("test render")
                .unwrap_or_else(|e| panic!("{e}"));
            let what = format!("{shade:?}, {walk:?}, background {background}");
            assert!(filled.timing.culled > 0, "{what}: nothing culled");
            assert!(cleared.timing.culled >= filled.timing.culled, "{what}");
            if walk == Walk::PerRay {
                assert_eq!(cleared.timing.culled, filled.timing.culled, "{what}");
            }
            skipped += cleared.timing.culled - filled.timing.culled;
            assert!(
                cleared.readback.rgba == cast.readback.rgba,
                "{what}: cleared differ from cast"
            );
            assert!(
                cleared.readback.rgba == filled.readback.rgba,
                "{what}: cleared differ from filled"
            );
            let corner = &cleared.readback.rgba[..4];
            let expect = match shade {
                ShadeMode::Shaded => [51, 115, 178, 255],
                _ => [0, 0, 0, 255],
            };
            if background.x < 1.0 {
                assert_eq!(corner, expect, "{what}: the corner pixel");
            }
        }
    }
    assert!(skipped > 0, "no workgroup was left out");
}

/// A triangle-only scene's walk fetches its triangles from the BVH's node buffer, where they are
/// copied after the nodes (`Prepared::fetch_triangles_with_nodes`), and on a device whose
/// binding limit leaves no room for the copy, reads them from the triangle array: both give the
/// same image, AOVs and primitive ids bit for bit, with each walk asked for (per ray, a ray a
/// lane, two rays a lane: the pair needs the copy, so the separate reads walk one ray a lane
/// there), with shadows and without.
#[test]
fn triangles_fetched_with_the_nodes_give_the_separate_reads_image() {
    use pinhole::gpu::{Gpu, Walk};
    let g = common::gpu();
    let spot = spot();
    let carried = Caster::new(&g.device, &g.queue, &spot).unwrap_or_else(|e| panic!("{e}"));
    let at = carried
        .scene
        .prepared
        .triangles_at
        .expect("the triangles are carried in the node buffer");
    // A device whose binding limit holds every buffer alone, but not the triangles after the
    // nodes with the 16 bytes the last fetch reads beyond them.
    let (nodes, triangles) = (at as u64 * 16, carried.scene.prepared.bounded as u64 * 48);
    let mut desc = Gpu::device_descriptor(&g.adapter);
    desc.required_limits.max_storage_buffer_binding_size = nodes + triangles;
    let (device, queue) = pollster::block_on(g.adapter.request_device(&desc)).unwrap();
    let separate = Caster::new(&device, &queue, &spot).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(separate.scene.prepared.triangles_at, None);
    let (w, h) = (97, 61);
    let mut casters = [(carried, &g.device, &g.queue), (separate, &device, &queue)];
    for walk in [Walk::PerRay, Walk::Packet, Walk::Pair] {
        if walk != Walk::PerRay && !g.device.features().contains(wgpu::Features::SUBGROUP) {
            eprintln!("SKIPPED (packet walk): the device has no subgroups");
            continue;
        }
        for shadows in [false, true] {
            let opts = RenderOptions {
                aov: true,
                shadows,
                walk,
                ..common::opts(w, h)
            };
            let [a, b] = casters.each_mut().map(|(caster, device, queue)| {
                caster
                    .render(device, queue, &spot, &opts)
                    .unwrap_or_else(|e| panic!("{walk:?}, shadows {shadows}: {e}"))
            });
            g.errors
                .check("test render")
                .unwrap_or_else(|e| panic!("{e}"));
            assert_same_pixels(
                &a.readback,
                &b.readback,
                &format!("{walk:?}, shadows {shadows}"),
            );
            assert!(
                a.readback
                    .prim_ids
                    .as_ref()
                    .unwrap()
                    .iter()
                    .any(|&p| p != u32::MAX),
                "the mesh is in the picture"
            );
        }
    }
}

/// Culling (pixels whose rays cannot reach the scene's bounds are filled as misses without a
/// cast) gives the very image, AOVs and primitive ids of casting every pixel, for cameras that
/// see the mesh from outside (near, far and small, off to the side), from inside its box, with
/// the box behind the eye, and straddling the eye's plane; and it skips pixels exactly where it
/// can (none from inside the box or straddling it, all with the box behind).
#[test]
fn culled_pixels_match_cast_ones() {
    let g = common::gpu();
    let spot = spot();
    let b = spot.bounds();
    let c = (b.min + b.max) / 2.0;
    let r = (b.max - b.min).length() / 2.0;
    let cam =
        |eye: DVec3, at: DVec3| Camera::look_at(eye, at, DVec3::Y, 30f64.to_radians()).unwrap();
    // (name, camera, pixels culled: Some(true) some, Some(false) none, None all).
    let cases = [
        (
            "outside",
            cam(c + DVec3::new(0.3, 0.2, 3.0) * r, c),
            Some(true),
        ),
        (
            "far",
            cam(c + DVec3::new(0.0, 0.0, 40.0) * r, c),
            Some(true),
        ),
        (
            "aside",
            cam(
                c + DVec3::new(0.0, 0.0, 3.0) * r,
                c + DVec3::new(1.2, 0.0, 0.0) * r,
            ),
            Some(true),
        ),
        ("inside", cam(c, c + DVec3::X), Some(false)),
        (
            "behind",
            cam(
                c + DVec3::new(0.0, 0.0, 3.0) * r,
                c + DVec3::new(0.0, 0.0, 6.0) * r,
            ),
            None,
        ),
        // Beside the box, looking along z from its middle: its plane halves the box.
        (
            "straddling",
            cam(
                DVec3::new(b.max.x + (b.max.x - b.min.x), c.y, c.z),
                DVec3::new(b.max.x + (b.max.x - b.min.x), c.y, c.z + 1.0),
            ),
            Some(false),
        ),
    ];
    let mut caster = Caster::new(&g.device, &g.queue, &spot).unwrap_or_else(|e| panic!("{e}"));
    let (w, h) = (97, 61);
    for (name, camera, expect) in cases {
        for shadows in [false, true] {
            let render = |caster: &mut Caster, cull| {
                let opts = RenderOptions {
                    camera: Some(camera),
                    aov: true,
                    shadows,
                    cull,
                    ..common::opts(w, h)
                };
                caster
                    .render(&g.device, &g.queue, &spot, &opts)
                    .unwrap_or_else(|e| panic!("{name}: {e}"))
            };
            let all = render(&mut caster, false);
            let culled = render(&mut caster, true);
            g.errors
                .check("test render")
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(all.timing.culled, 0, "{name}");
            match expect {
                Some(true) => assert!(
                    culled.timing.culled > 0 && culled.timing.culled < (w * h) as u64,
                    "{name}: {} pixels culled",
                    culled.timing.culled
                ),
                Some(false) => assert_eq!(culled.timing.culled, 0, "{name}"),
                None => assert_eq!(culled.timing.culled, (w * h) as u64, "{name}"),
            }
            let (a, b) = (&all.readback, &culled.readback);
            assert_same_pixels(a, b, &format!("{name}, shadows {shadows}"));
            if expect == Some(true) {
                assert!(
                    a.prim_ids.as_ref().unwrap().iter().any(|&p| p != u32::MAX),
                    "{name}: the mesh is in the picture"
                );
            }
        }
    }
}
