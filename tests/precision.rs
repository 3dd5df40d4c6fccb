//! Precision far from the origin and the hard cases, with literal expectations: the far sphere
//! under each precision strategy, the offset sweep (printed as a table), watertightness of
//! closed and shared-edge meshes at 1.5·10⁵ for every structure, extreme spheres, and literal
//! rays that are easy to get wrong.
//!
//! Throughput is not timed here (benchmarks live in `pinhole bench`); what collapses it far
//! from the origin is traversal work per ray, which the counting kernel measures exactly.

mod common;

use common::*;
use glam::DVec3;
use pinhole::Methods;
use pinhole::accel::{AccelChoice, AccelKind, BuildParams, SceneAccel};
use pinhole::bench::{Counters, accuracy, counters};
use pinhole::geom::{Ray, SphereMethod, TriangleMethod};
use pinhole::precision::Precision;
use pinhole::reference::{Agreement, REFERENCE_METHODS, RefHit, Reference};
use pinhole::render::RenderOptions;
use pinhole::scene::{Geometry, Scene, generated};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// Where the far sphere sits.
const FAR: DVec3 = DVec3::new(148376.0, 1234.0, -223423.0);

fn moved(name: &str, by: DVec3) -> Scene {
    let mut s = load(Path::new(name));
    s.translate(by);
    s
}

/// A scene and its f64 reference image, cast through a BVH built in the scene strategy's frame
/// (tight boxes far from the origin; the reference tests primitives in world f64 anyway).
struct Case {
    scene: Scene,
    opts: RenderOptions,
    reference: Vec<Option<RefHit>>,
}

impl Case {
    fn new(scene: Scene, width: u32, height: u32) -> Case {
        let eye = scene.camera.eye;
        let accel = SceneAccel::build_at(
            &scene,
            AccelChoice::Bvh,
            &BuildParams::default(),
            Precision::Scene.origin(&scene, eye),
        )
        .0;
        let reference = Reference::new(&scene, &accel).render(&scene.camera.frame(width, height));
        Case {
            opts: opts(width, height),
            scene,
            reference,
        }
    }

    /// Agreement and traversal work of one strategy and structure.
    fn measure(&self, precision: Precision, accel: AccelKind) -> (Agreement, Counters) {
        let g = gpu();
        let mut caster = upload(&self.scene, accel, precision, self.scene.camera.eye);
        let a = accuracy(
            &g.device,
            &g.queue,
            &mut caster,
            &self.scene,
            &self.opts,
            &self.reference,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let c = counters(&g.device, &g.queue, &mut caster, &self.scene, &self.opts)
            .unwrap_or_else(|e| panic!("{e}"));
        g.errors
            .check("precision")
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            c.stack_overflows, 0,
            "{precision}/{accel}: a traversal stack overflowed"
        );
        (a, c)
    }
}

/// The hard case: 39,600 triangles of a sphere of radius 2 at (148376, 1234, −223423),
/// seen from its centre at 513×513. In world f32 it agreed on 88.5 % of pixels with median
/// relative t error 1e-3; the default strategy must give ≥ 99.999 % and ≤ 1e-7.
#[test]
fn far_sphere_meets_the_bound_with_the_default_strategy() {
    let case = Case::new(moved("gen:sphere", FAR), 513, 513);
    for p in Precision::ALL {
        let (a, c) = case.measure(p, AccelKind::Bvh);
        eprintln!(
            "far sphere, {p:<5}: agree {:.5}%, rel t p50 {:.2e} p99 {:.2e}, {:.1} steps + {:.1} tests per ray",
            a.agree_fraction * 100.0,
            a.rel_t_p50,
            a.rel_t_p99,
            c.steps_mean,
            c.tests_mean
        );
        if p == Precision::default() || p == Precision::Local {
            assert_agrees(&format!("far sphere, {p}"), &a, 0.99999, 1e-7);
        }
    }
}

/// The same scene moved to offsets 10⁰ … 10⁷, at 640×480 (so that the bound allows the odd
/// pixel on a shared edge that f32 gives to the neighbour, as at the origin: at 160×120 one
/// such pixel is 0.005 %): the default strategy keeps ≥ 99.999 % and median
/// relative t error ≤ 1e-7 at every offset, and its work per ray within 2× of the scene at the
/// origin. World coordinates, for contrast, are printed (not cast for the mesh beyond 10⁵,
/// where its boxes collapse and a frame takes minutes).
#[test]
fn offset_sweep_keeps_the_bound() {
    let mesh =
        shared("scenes/meshes/stanford-bunny.obj").unwrap_or_else(|| scene_file("meshes/spot.obj"));
    let scenes = [
        ("sphere", "gen:sphere".to_string()),
        ("mesh", mesh.display().to_string()),
    ];
    let offsets = [0.0, 1.0, 1e3, 1e4, 1e5, 1e6, 1e7];
    let mut table = String::from(
        "offset sweep (offset = (x, x, −x)): agreement % / median relative t error / steps+tests per ray\n",
    );
    for (what, path) in &scenes {
        let mut base_work = None;
        for &x in &offsets {
            let case = Case::new(moved(path, DVec3::new(x, x, -x)), 640, 480);
            let mut line = format!("{what:<6} {x:>6.0e}");
            for p in Precision::ALL {
                if p == Precision::World && *what == "mesh" && x > 1e5 {
                    line += "  world: not cast                  ";
                    continue;
                }
                let (a, c) = case.measure(p, AccelKind::Bvh);
                let work = c.steps_mean + c.tests_mean;
                line += &format!(
                    "  {p}: {:>9.5} {:.1e} {:>6.1}",
                    a.agree_fraction * 100.0,
                    a.rel_t_p50,
                    work
                );
                if p == Precision::default() {
                    assert_agrees(&format!("{what} at {x:e}, {p}"), &a, 0.99999, 1e-7);
                    let base = *base_work.get_or_insert(work);
                    assert!(
                        work <= 2.0 * base,
                        "{what} at {x:e}: {work:.1} steps+tests per ray, over twice the {base:.1} at the origin"
                    );
                }
            }
            table += &line;
            table.push('\n');
        }
    }
    use std::io::Write;
    let _ = write!(std::io::stderr(), "{table}");
}

/// Rays from inside, aimed exactly at shared edges and vertices (Embree's `verify`
/// WatertightTest), far from the origin: none may slip through, for every structure, as
/// closest-hit rays or as shadow rays (any hit).
#[test]
fn watertight_far_from_the_origin_for_every_structure() {
    const RAYS: usize = 1_000_000;
    let g = gpu();
    // The closed sphere: origins inside, targets on its edges and vertices.
    let sphere = moved("gen:sphere", FAR);
    let sphere_tris: Vec<[DVec3; 3]> = generated::sphere_triangles()
        .into_iter()
        .map(|t| t.map(|v| v + FAR))
        .collect();
    // The 12×12 grid of quads: origins above it, targets on edges and vertices inside its
    // border (the border's edges belong to one triangle only).
    let quads = moved("gen:quads", FAR);
    let quad_tris: Vec<[DVec3; 3]> = generated::quad_triangles()
        .into_iter()
        .map(|t| t.map(|v| v + FAR))
        .collect();
    let half = generated::QUADS as f64 / 2.0;
    // The border's edges and vertices belong to the mesh's rim, where a ray may pass.
    let on_border = |p: DVec3| {
        let p = p - FAR;
        p.x.abs() >= half || p.y.abs() >= half
    };
    for (name, scene, tris, inside) in [
        ("sphere", &sphere, &sphere_tris, true),
        ("quads", &quads, &quad_tris, false),
    ] {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut rays = Vec::with_capacity(RAYS);
        while rays.len() < RAYS {
            let t = &tris[rng.random_range(0..tris.len())];
            let k = rng.random_range(0..3);
            let (a, b) = (t[k], t[(k + 1) % 3]);
            // One ray in eight at a vertex exactly, the others along the edge.
            let s = if rng.random_range(0..8) == 0 {
                0.0
            } else {
                rng.random_range(0.0..1.0)
            };
            let target = a + (b - a) * s;
            if !inside && on_border(target) {
                continue;
            }
            let origin = if inside {
                FAR + DVec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                )
            } else {
                FAR + DVec3::new(
                    rng.random_range(-half..half),
                    rng.random_range(-half..half),
                    rng.random_range(0.5..6.0),
                )
            };
            rays.push((origin, target - origin));
        }
        for kind in AccelKind::ALL {
            let mut caster = upload(scene, kind, Precision::default(), scene.camera.eye);
            let gpu_rays: Vec<_> = rays
                .iter()
                .map(|&(o, d)| caster.scene.prepared.gpu_ray(o, d, f64::INFINITY, false))
                .collect();
            let (_, ids) = caster
                .renderer
                .probe(
                    &g.device,
                    &g.queue,
                    &caster.scene,
                    &gpu_rays,
                    Methods::default(),
                )
                .unwrap_or_else(|e| panic!("{e}"));
            g.errors.check("probe").unwrap_or_else(|e| panic!("{e}"));
            let misses = ids.iter().filter(|&&i| i == u32::MAX).count();
            eprintln!("watertight {name} at {FAR}, {kind}: {misses} of {RAYS} rays slip through");
            assert_eq!(misses, 0, "{name}, {kind}: rays slip through shared edges");
            // The same rays as shadow rays (the any-hit `occluded` query): none gets through.
            let shadow_rays: Vec<_> = rays
                .iter()
                .map(|&(o, d)| caster.scene.prepared.gpu_ray(o, d, f64::INFINITY, true))
                .collect();
            let (_, blocked) = caster
                .renderer
                .probe(
                    &g.device,
                    &g.queue,
                    &caster.scene,
                    &shadow_rays,
                    Methods::default(),
                )
                .unwrap_or_else(|e| panic!("{e}"));
            let leaks = blocked.iter().filter(|&&b| b == 0).count();
            eprintln!("  as shadow rays: {leaks} of {RAYS} get through");
            assert_eq!(
                leaks, 0,
                "{name}, {kind}: shadow rays leak through shared edges"
            );
        }
    }
}

/// GPU (t, primitive) per ray (None for a miss), cast with `methods` on `accel`.
fn probe(
    scene: &Scene,
    accel: AccelKind,
    rays: &[Ray],
    methods: Methods,
) -> Vec<Option<(f64, u32)>> {
    let g = gpu();
    let mut caster = upload(scene, accel, Precision::default(), scene.camera.eye);
    let gpu_rays: Vec<_> = rays
        .iter()
        .map(|r| {
            caster
                .scene
                .prepared
                .gpu_ray(r.origin, r.dir, f64::INFINITY, false)
        })
        .collect();
    let (aov, ids) = caster
        .renderer
        .probe(&g.device, &g.queue, &caster.scene, &gpu_rays, methods)
        .unwrap_or_else(|e| panic!("{e}"));
    g.errors.check("probe").unwrap_or_else(|e| panic!("{e}"));
    ids.iter()
        .zip(&aov)
        .map(|(&i, a)| (i != u32::MAX).then_some((a.t as f64, i)))
        .collect()
}

fn sphere_methods(sphere: SphereMethod) -> Methods {
    Methods {
        triangle: TriangleMethod::default(),
        sphere,
    }
}

/// Largest relative t error of the GPU over `rays` against f64, and how many disagree on hit
/// (the scenes sit near the origin, so the GPU sees the rays rounded to f32 as they are).
fn sphere_errors(scene: &Scene, rays: &[Ray], sphere: SphereMethod) -> (usize, f64) {
    let g = &scene.shapes[0].geometry;
    let gpu = probe(scene, AccelKind::Bvh, rays, sphere_methods(sphere));
    let mut disagree = 0;
    let mut worst: f64 = 0.0;
    for (r, got) in rays.iter().zip(gpu) {
        // The f64 answer for the f32 ray the GPU saw, so that only the arithmetic differs (at
        // a grazing angle θ, the direction's own rounding moves t by 6e-8/θ).
        let r32 = Ray::new(r.origin.as_vec3().as_dvec3(), r.dir.as_vec3().as_dvec3());
        match (got, g.intersect(&r32, REFERENCE_METHODS)) {
            (Some((t, _)), Some(want)) => worst = worst.max((t - want).abs() / want),
            (None, None) => {}
            _ => disagree += 1,
        }
    }
    (disagree, worst)
}

/// Extreme spheres: a planet of radius 10⁶ used as a ground plane, seen from 1.5 units above
/// it, and a sphere of radius 10⁻³ at 10⁴. The stable form keeps the relative t error ≤ 1e-6
/// on both (for the planet through the compensated c of shaders/sphere_stable.wgsl) where the
/// textbook quadratic in f32 does not; both are printed.
#[test]
fn extreme_spheres_keep_their_digits_with_the_stable_form() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let planet = scene_of(vec![Geometry::Sphere {
        center: DVec3::new(0.0, -1e6, 0.0),
        radius: 1e6,
    }]);
    let eye = DVec3::new(0.25, 1.5, -0.75);
    let ground: Vec<Ray> = (0..20_000)
        .map(|_| {
            let d = DVec3::new(
                rng.random_range(-1.0..1.0),
                -rng.random_range(0.1..1.0),
                rng.random_range(-1.0..1.0),
            );
            Ray::new(eye, d.normalize())
        })
        .collect();
    let tiny = scene_of(vec![Geometry::Sphere {
        center: DVec3::new(0.0, 0.0, -1e4),
        radius: 1e-3,
    }]);
    let towards_tiny: Vec<Ray> = (0..20_000)
        .map(|_| {
            // Aimed inside the disk it shows, away from the silhouette.
            let (x, y): (f64, f64) = (
                rng.random_range(-0.9e-3..0.9e-3),
                rng.random_range(-0.9e-3..0.9e-3),
            );
            let z = (1e-6 - x * x - y * y).max(0.0).sqrt();
            Ray::new(DVec3::ZERO, DVec3::new(x, y, -1e4 + z).normalize())
        })
        .collect();
    for (name, scene, rays) in [
        ("planet r = 1e6 from 1.5 above", &planet, &ground),
        ("sphere r = 1e-3 at 1e4", &tiny, &towards_tiny),
    ] {
        let (sd, st) = sphere_errors(scene, rays, SphereMethod::Stable);
        let (ad, at) = sphere_errors(scene, rays, SphereMethod::Algebraic);
        eprintln!(
            "{name}: stable {sd} disagree, max rel t {st:.2e}; algebraic {ad} disagree, max rel t {at:.2e}"
        );
        assert_eq!(sd, 0, "{name}: the stable form loses hits");
        assert!(st <= 1e-6, "{name}: stable max relative t error {st:.2e}");
        assert!(
            ad > 0 || at > 1e-6,
            "{name}: the textbook form was expected to lose precision here"
        );
    }
}

/// What a hard case is: a name, the shapes, a ray, and the (t, primitive) it must give.
type HardCase = (&'static str, Vec<Geometry>, Ray, Option<(f64, u32)>);

/// Literal hard cases, on every structure, each with the answer it must give on the GPU and in
/// f64: grazing rays, rays in a triangle's plane, degenerate triangles, coincident primitives,
/// a camera inside a sphere and a box, and rays that start exactly on a surface.
#[test]
fn hard_cases_have_literal_answers_on_every_structure() {
    let unit = Geometry::Sphere {
        center: DVec3::ZERO,
        radius: 1.0,
    };
    let tri = Geometry::Triangle {
        p: [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(0.0, 1.0, 0.0),
        ],
        n: None,
    };
    let degenerate = |p: [DVec3; 3]| Geometry::Triangle { p, n: None };
    let cube = Geometry::aabb(DVec3::splat(-1.0), DVec3::splat(1.0)).unwrap();
    let x = DVec3::X;
    let cases: Vec<HardCase> = vec![
        (
            "grazing a sphere just inside its silhouette",
            vec![unit.clone()],
            Ray::new(DVec3::new(-5.0, 0.999, 0.0), x),
            Some((5.0 - (1.0f64 - 0.999 * 0.999).sqrt(), 0)),
        ),
        (
            "grazing a sphere just outside its silhouette",
            vec![unit.clone()],
            Ray::new(DVec3::new(-5.0, 1.001, 0.0), x),
            None,
        ),
        (
            "a ray in the triangle's plane, through it",
            vec![tri.clone()],
            Ray::new(DVec3::new(-1.0, 0.25, 0.0), x),
            None,
        ),
        (
            "a ray parallel to the triangle's plane, just above",
            vec![tri.clone()],
            Ray::new(DVec3::new(-1.0, 0.25, 1e-6), x),
            None,
        ),
        (
            "a zero-area triangle (two corners equal)",
            vec![degenerate([DVec3::ZERO, DVec3::X, DVec3::X])],
            Ray::new(DVec3::new(0.5, 0.0, 1.0), DVec3::NEG_Z),
            None,
        ),
        (
            "a collinear triangle",
            vec![degenerate([DVec3::ZERO, DVec3::X * 0.5, DVec3::X])],
            Ray::new(DVec3::new(0.25, 0.0, 1.0), DVec3::NEG_Z),
            None,
        ),
        (
            "two coincident triangles: the first in scene order wins",
            vec![tri.clone(), tri.clone()],
            Ray::new(DVec3::new(0.25, 0.25, 1.0), DVec3::NEG_Z),
            Some((1.0, 0)),
        ),
        (
            "from inside a sphere",
            vec![unit.clone()],
            Ray::new(DVec3::new(0.25, 0.0, 0.0), x),
            Some((0.75, 0)),
        ),
        (
            "from inside a box",
            vec![cube.clone()],
            Ray::new(DVec3::new(0.25, 0.5, 0.0), DVec3::NEG_Y),
            Some((1.5, 0)),
        ),
        (
            "starting on a sphere, outwards",
            vec![unit.clone()],
            Ray::new(DVec3::X, x),
            None,
        ),
        (
            "starting on a sphere, inwards: the far side",
            vec![unit.clone()],
            Ray::new(DVec3::X, -x),
            Some((2.0, 0)),
        ),
        (
            "starting on a triangle, away from it",
            vec![tri.clone()],
            Ray::new(DVec3::new(0.25, 0.25, 0.0), DVec3::Z),
            None,
        ),
        (
            "starting on a box face, inwards: the opposite face",
            vec![cube.clone()],
            Ray::new(DVec3::new(0.0, 0.0, 1.0), DVec3::NEG_Z),
            Some((2.0, 0)),
        ),
    ];
    for (what, shapes, ray, want) in cases {
        let scene = scene_of(shapes);
        let accel = SceneAccel::build(&scene, AccelChoice::Bvh, &BuildParams::default());
        let cpu = Reference::new(&scene, &accel)
            .cast(&ray, f64::INFINITY)
            .map(|h| (h.t, h.prim));
        let close = |got: Option<(f64, u32)>| match (got, want) {
            (Some((t, p)), Some((w, q))) => p == q && (t - w).abs() <= 1e-5 * w,
            (None, None) => true,
            _ => false,
        };
        assert!(close(cpu), "{what}: f64 gives {cpu:?}, want {want:?}");
        for kind in AccelKind::ALL {
            let gpu = probe(&scene, kind, &[ray], Methods::default())[0];
            assert!(
                close(gpu),
                "{what}, {kind}: GPU gives {gpu:?}, want {want:?}"
            );
        }
    }
}

/// A small scene of `unit` size: a sphere of radius `unit` and three triangles (one of them
/// behind the sphere), seen from 4 units away, moved by `at`.
fn scaled_scene(unit: f64, at: DVec3) -> (Scene, pinhole::scene::Camera) {
    let p = |x: f64, y: f64, z: f64| at + DVec3::new(x, y, z) * unit;
    let scene = scene_of(vec![
        Geometry::Sphere {
            center: p(0.3, 0.2, 0.0),
            radius: 0.6 * unit,
        },
        Geometry::Triangle {
            p: [p(-1.5, -1.0, -1.0), p(1.5, -1.0, -1.0), p(0.0, 1.5, -1.0)],
            n: None,
        },
        Geometry::Triangle {
            p: [p(-1.2, -0.9, 0.5), p(-0.2, -0.9, 0.5), p(-0.7, 0.1, 0.8)],
            n: None,
        },
        Geometry::Triangle {
            p: [p(0.5, -0.8, 0.9), p(1.2, -0.2, 0.6), p(0.4, 0.0, 0.7)],
            n: None,
        },
    ]);
    let camera = pinhole::scene::Camera::look_at(
        p(0.4, 0.6, 4.0),
        p(0.0, 0.0, 0.0),
        DVec3::Y,
        45f64.to_radians(),
    )
    .expect("camera");
    (scene, camera)
}

/// Any finite scale renders as the f64 reference does: the structure's frame is the scene
/// moved to its centre and scaled by a power of two (exact in f32), so f32 products such as an
/// edge length cubed never overflow or vanish. Triangles of 1e-30 to 1e30 units, spheres of
/// radius 1e-20 to 1e20, coordinates up to 1e38.
#[test]
fn any_finite_scale_renders_as_the_reference() {
    let mut cases = Vec::new();
    for e in [-30, -20, -10, 0, 10, 20, 30] {
        cases.push((format!("unit 1e{e}"), 10f64.powi(e), DVec3::ZERO));
    }
    // A unit-size scene at 1e38 from the origin, and one whose coordinates themselves reach 1e38.
    cases.push((
        "unit 1e33 at 1e38".into(),
        1e33,
        DVec3::new(1e38, -5e37, 2e37),
    ));
    cases.push(("unit 2e37".into(), 2e37, DVec3::ZERO));
    let size = 64;
    let mut reference_fraction = None;
    for (name, unit, at) in cases {
        let (scene, camera) = scaled_scene(unit, at);
        let opts = RenderOptions {
            camera: Some(camera),
            ..opts(size, size)
        };
        let a = gpu_vs_cpu(&scene, &opts);
        eprintln!("{name}: {a:?}");
        assert_agrees(&name, &a, 0.999, 1e-5);
        // Some pixels hit the same primitive as the reference (t errors are measured on those).
        assert!(a.rel_t_p50 > 0.0, "{name}: nothing hit");
        // The same picture at every scale: the frame's scaling is exact.
        let f = a.agree_fraction;
        assert_eq!(*reference_fraction.get_or_insert(f), f, "{name}");
    }
}
