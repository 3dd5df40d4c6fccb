//! Each primitive on the GPU (through the probe kernel: the same traversal and intersection
//! code as camera rays) against its f64 twin, with seeded random rays from outside, from
//! inside, grazing, axis-aligned with ±0 components, and through edges and corners. Plus
//! literal regressions for the hard cases found.

mod common;

use common::*;
use glam::{DAffine3, DQuat, DVec3};
use pinhole::Methods;
use pinhole::accel::{AccelChoice, BuildParams};
use pinhole::geom::{Ray, SphereMethod, TriangleMethod};
use pinhole::gpu::layout::GpuRay;
use pinhole::gpu::pack::Prepared;
use pinhole::precision::Precision;
use pinhole::reference::REFERENCE_METHODS;
use pinhole::render::Caster;
use pinhole::scene::{Geometry, Kind, Scene};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Per ray: GPU (t, primitive) and f64 reference (t, primitive); misses as None. Where the two
/// hit different primitives that the ray meets at the same f64 distance (coincident surfaces:
/// a plane through a cone), the GPU's answer is replaced by the reference's, as in
/// `pinhole::reference::compare`.
type Pair = (Option<(f64, u32)>, Option<(f64, u32)>);

fn cast_both(scene: &Scene, rays: &[Ray], methods: Methods) -> Vec<Pair> {
    let g = gpu();
    // World coordinates, so that the GPU sees exactly the f32-rounded rays the reference casts
    // below (the precision strategies have their own tests, in tests/precision.rs).
    let prepared = Prepared::with_precision(
        scene,
        AccelChoice::Bvh,
        &BuildParams::default(),
        Precision::World,
        scene.camera.eye,
    );
    let mut caster =
        Caster::from_prepared(&g.device, &g.queue, prepared).unwrap_or_else(|e| panic!("{e}"));
    let gpu_rays: Vec<GpuRay> = rays
        .iter()
        .map(|r| GpuRay {
            origin: r.origin.as_vec3().to_array(),
            t_max: 3.0e38,
            dir: r.dir.as_vec3().to_array(),
            any_hit: 0,
        })
        .collect();
    let (aov, ids) = caster
        .renderer
        .probe(&g.device, &g.queue, &caster.scene, &gpu_rays, methods)
        .unwrap_or_else(|e| panic!("{e}"));
    g.errors.check("probe").unwrap_or_else(|e| panic!("{e}"));
    let reference = pinhole::reference::Reference::new(scene, &caster.scene.prepared.accel);
    rays.iter()
        .enumerate()
        .map(|(i, r)| {
            // The reference casts the f32-rounded ray the GPU saw, so that only the
            // intersection arithmetic differs.
            let r32 = Ray::new(r.origin.as_vec3().as_dvec3(), r.dir.as_vec3().as_dvec3());
            let cpu = reference.cast(&r32, f64::INFINITY).map(|h| (h.t, h.prim));
            let mut gpu = (ids[i] != u32::MAX).then(|| (aov[i].t as f64, ids[i]));
            if let (Some((tg, pg)), Some((tc, pc))) = (gpu, cpu)
                && pg != pc
                && scene.shapes[pg as usize]
                    .geometry
                    .intersect(&r32, REFERENCE_METHODS)
                    .is_some_and(|t| (t - tc).abs() <= pinhole::reference::TIE_TOLERANCE * tc)
            {
                gpu = Some((tg, pc));
            }
            (gpu, cpu)
        })
        .collect()
}

/// Error of a GPU distance: relative to t, but never to less than a thousandth of the shape's
/// size, so that rays starting a hair from a surface (t ≈ 0) do not turn an f32 rounding of
/// the coordinates into a huge ratio.
fn t_error(t_gpu: f64, t_ref: f64, size: f64) -> f64 {
    (t_gpu - t_ref).abs() / t_ref.max(1e-3 * size)
}

#[derive(Debug, Default)]
struct Stats {
    rays: usize,
    hits: usize,
    disagree: usize,
    rel_errs: Vec<f64>,
}

impl Stats {
    fn of(pairs: &[Pair], size: f64) -> Stats {
        let mut s = Stats {
            rays: pairs.len(),
            ..Default::default()
        };
        for (g, c) in pairs {
            match (g, c) {
                (Some((tg, pg)), Some((tc, pc))) if pg == pc => {
                    s.hits += 1;
                    s.rel_errs.push(t_error(*tg, *tc, size));
                }
                (None, None) => {}
                _ => s.disagree += 1,
            }
        }
        s.rel_errs.sort_by(f64::total_cmp);
        s
    }
    fn p50(&self) -> f64 {
        self.rel_errs
            .get(self.rel_errs.len() / 2)
            .copied()
            .unwrap_or(0.0)
    }
    fn max(&self) -> f64 {
        self.rel_errs.last().copied().unwrap_or(0.0)
    }
}

fn random_unit(rng: &mut ChaCha8Rng) -> DVec3 {
    loop {
        let v = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let l = v.length();
        if l > 1e-3 && l <= 1.0 {
            return v / l;
        }
    }
}

/// Random rays at and around `g`: from a sphere around it towards points of its box (hits and
/// near misses), from points inside its box in all directions, and grazing ones along the box.
fn random_rays(g: &Geometry, n: usize, seed: u64) -> Vec<Ray> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let b = match g {
        Geometry::Plane { .. } => pinhole::geom::Aabb::new(DVec3::splat(-2.0), DVec3::splat(2.0)),
        _ => g.bounds(),
    };
    let c = b.center();
    let r = b.diagonal().length().max(1e-9);
    let mut rays = Vec::with_capacity(n);
    let point_in_box = |rng: &mut ChaCha8Rng| {
        b.min + b.diagonal() * DVec3::new(rng.random(), rng.random(), rng.random())
    };
    for i in 0..n {
        let ray = match i % 3 {
            0 => {
                let o = c + random_unit(&mut rng) * r * rng.random_range(1.5..4.0);
                Ray::new(o, (point_in_box(&mut rng) - o).normalize())
            }
            1 => Ray::new(point_in_box(&mut rng), random_unit(&mut rng)),
            _ => {
                // Grazing: nearly parallel to a face of the box, skimming past its middle.
                let o = c + random_unit(&mut rng) * r * 2.0;
                let target = c + random_unit(&mut rng) * r * 0.5;
                Ray::new(o, (target - o).normalize())
            }
        };
        rays.push(ray);
    }
    rays
}

/// Axis-aligned rays with exact ±0 components through points of the shape's box.
fn axis_rays(g: &Geometry, n: usize, seed: u64) -> Vec<Ray> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let b = g.bounds();
    let r = b.diagonal().length();
    let dirs = [
        DVec3::new(1.0, 0.0, -0.0),
        DVec3::new(-1.0, -0.0, 0.0),
        DVec3::new(0.0, 1.0, -0.0),
        DVec3::new(-0.0, -1.0, 0.0),
        DVec3::new(0.0, -0.0, 1.0),
        DVec3::new(-0.0, 0.0, -1.0),
    ];
    (0..n)
        .map(|i| {
            let d = dirs[i % 6];
            let p = b.min + b.diagonal() * DVec3::new(rng.random(), rng.random(), rng.random());
            Ray::new(p - d * r * 2.0, d)
        })
        .collect()
}

/// One shape of each kind, in general position (rotated, scaled, off the origin).
fn shapes() -> Vec<(&'static str, Geometry)> {
    let rot = DAffine3::from_quat(DQuat::from_euler(glam::EulerRot::XYZ, 0.4, -0.7, 1.1));
    let squash = DAffine3::from_translation(DVec3::new(0.3, -0.2, 0.5))
        * rot
        * DAffine3::from_scale(DVec3::new(1.5, 0.6, 0.9));
    let unit_sphere = Geometry::Sphere {
        center: DVec3::ZERO,
        radius: 1.0,
    };
    let star: Vec<DVec3> = (0..14)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 14.0;
            let r = if i % 2 == 0 { 1.0 } else { 0.45 };
            rot.transform_point3(DVec3::new(a.cos() * r, a.sin() * r, 0.0))
        })
        .collect();
    let hexagon: Vec<DVec3> = (0..6)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 6.0;
            rot.transform_point3(DVec3::new(a.cos(), a.sin(), 0.2))
        })
        .collect();
    vec![
        (
            "sphere",
            Geometry::Sphere {
                center: DVec3::new(0.3, -0.2, 0.1),
                radius: 0.8,
            },
        ),
        (
            "triangle",
            Geometry::Triangle {
                p: [
                    DVec3::new(-0.7, -0.5, 0.2),
                    DVec3::new(0.9, -0.2, -0.3),
                    DVec3::new(0.1, 0.8, 0.4),
                ],
                n: None,
            },
        ),
        ("ellipsoid", unit_sphere.transformed(&squash)),
        (
            "cylinder",
            Geometry::cone_between(
                DVec3::new(-0.5, -0.6, 0.2),
                0.4,
                DVec3::new(0.6, 0.7, -0.3),
                0.4,
                true,
            )
            .unwrap(),
        ),
        (
            "open cylinder",
            Geometry::cone_between(
                DVec3::new(-0.5, 0.1, -0.6),
                0.5,
                DVec3::new(0.2, 0.2, 0.9),
                0.5,
                false,
            )
            .unwrap(),
        ),
        (
            "cone",
            Geometry::cone_between(
                DVec3::new(0.1, -0.8, 0.0),
                0.6,
                DVec3::new(-0.2, 0.9, 0.3),
                0.0,
                true,
            )
            .unwrap(),
        ),
        (
            "frustum",
            Geometry::cone_between(
                DVec3::new(0.4, 0.1, -0.7),
                0.7,
                DVec3::new(-0.3, 0.2, 0.8),
                0.25,
                false,
            )
            .unwrap(),
        ),
        (
            "box",
            Geometry::aabb(DVec3::new(-0.6, -0.3, -0.8), DVec3::new(0.5, 0.7, 0.4)).unwrap(),
        ),
        (
            "rotated box",
            Geometry::aabb(DVec3::splat(-0.5), DVec3::splat(0.5))
                .unwrap()
                .transformed(&squash),
        ),
        ("convex polygon", Geometry::polygon(&hexagon, None).unwrap()),
        ("concave polygon", Geometry::polygon(&star, None).unwrap()),
        (
            "plane",
            Geometry::Plane {
                normal: DVec3::new(0.3, 0.9, -0.2).normalize(),
                offset: 0.25,
            },
        ),
    ]
}

#[test]
fn every_primitive_agrees_with_its_f64_twin() {
    for (seed, (name, g)) in shapes().into_iter().enumerate() {
        let kind = g.kind();
        let scene = scene_of(vec![g.clone()]);
        let rays = random_rays(&g, 30_000, seed as u64);
        let size = match g {
            Geometry::Plane { .. } => 4.0,
            _ => g.bounds().diagonal().length(),
        };
        let s = Stats::of(&cast_both(&scene, &rays, Methods::default()), size);
        eprintln!(
            "{name:>16} ({kind:?}): {} rays, {} hits, {} disagree, rel t p50 {:.2e} max {:.2e}",
            s.rays,
            s.hits,
            s.disagree,
            s.p50(),
            s.max()
        );
        assert!(
            s.hits > s.rays / 10,
            "{name}: too few hits to mean anything"
        );
        // Random rays come within f32 rounding of an edge only rarely.
        assert!(
            s.disagree * 1000 <= s.rays,
            "{name}: {} of {} rays disagree on hit or miss",
            s.disagree,
            s.rays
        );
        assert!(
            s.p50() <= 1e-6,
            "{name}: median relative t error {:.2e}",
            s.p50()
        );
        assert!(
            s.max() <= 1e-3,
            "{name}: largest relative t error {:.2e}",
            s.max()
        );
        // Axis-aligned rays with ±0 components: the slab tests' NaN trap. No disagreement at all
        // away from edges, so the targets stay inside the box.
        let axis = axis_rays(&g, 3_000, 100 + seed as u64);
        let a = Stats::of(&cast_both(&scene, &axis, Methods::default()), size);
        assert!(
            a.disagree * 500 <= a.rays,
            "{name}: {} of {} axis-aligned rays disagree",
            a.disagree,
            a.rays
        );
        assert_eq!(kind, scene.shapes[0].geometry.kind());
    }
}

#[test]
fn mixed_scene_dispatches_every_kind() {
    // All kinds in one BVH (the generic multi-kind switch), spread out so they overlap little.
    let shapes: Vec<Geometry> = shapes()
        .into_iter()
        .enumerate()
        .map(|(i, (_, g))| {
            g.transformed(&DAffine3::from_translation(DVec3::new(
                (i % 4) as f64 * 3.0,
                (i / 4) as f64 * 3.0,
                0.0,
            )))
        })
        .collect();
    let scene = scene_of(shapes.clone());
    let kinds: std::collections::BTreeSet<Kind> = shapes.iter().map(|g| g.kind()).collect();
    assert_eq!(kinds.len(), Kind::ALL.len());
    let mut rays = Vec::new();
    for (i, g) in shapes.iter().enumerate() {
        if g.kind().bounded() {
            rays.extend(random_rays(g, 2_000, 1000 + i as u64));
        }
    }
    let pairs = cast_both(&scene, &rays, Methods::default());
    let s = Stats::of(&pairs, 3.0);
    let mut hit_prims: Vec<u32> = pairs
        .iter()
        .filter_map(|(g, _)| g.map(|(_, p)| p))
        .collect();
    hit_prims.sort_unstable();
    hit_prims.dedup();
    assert_eq!(
        hit_prims.len(),
        shapes.len(),
        "every primitive is hit by some ray"
    );
    assert!(
        s.disagree * 1000 <= s.rays,
        "{} of {} disagree",
        s.disagree,
        s.rays
    );
    assert!(s.p50() <= 1e-6);
}

/// A fan of triangles round a shared vertex, and rays exactly through its vertices and along its
/// shared edges: the watertight test never lets one through the mesh.
#[test]
fn watertight_mesh_has_no_cracks_through_edges_and_vertices() {
    let n = 24;
    let center = DVec3::new(0.1, 0.2, 0.0);
    let rim: Vec<DVec3> = (0..n)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / n as f64;
            DVec3::new(a.cos() * 1.3 + 0.1, a.sin() * 0.9 + 0.2, 0.05 * a.sin())
        })
        .collect();
    let tris: Vec<Geometry> = (0..n)
        .map(|i| Geometry::Triangle {
            p: [center, rim[i], rim[(i + 1) % n]],
            n: None,
        })
        .collect();
    let scene = scene_of(tris);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut rays = Vec::new();
    for corner in &rim {
        // Points on the shared edge centre–corner (all interior of the fan), and the centre.
        for _ in 0..200 {
            let s: f64 = rng.random_range(0.0..0.999);
            let p = center + (*corner - center) * s;
            let o = p + random_unit(&mut rng).abs() * 3.0 + DVec3::new(0.0, 0.0, 1.0);
            rays.push(Ray::new(o, (p - o).normalize()));
        }
    }
    for method in [
        TriangleMethod::Watertight,
        TriangleMethod::Mt,
        TriangleMethod::Lecture,
    ] {
        let pairs = cast_both(
            &scene,
            &rays,
            Methods {
                triangle: method,
                sphere: SphereMethod::default(),
            },
        );
        let cracks = pairs.iter().filter(|(g, _)| g.is_none()).count();
        eprintln!(
            "{method:?}: {cracks} of {} rays through shared edges slip through",
            rays.len()
        );
        if method == TriangleMethod::Watertight {
            assert_eq!(cracks, 0, "watertight test leaks");
        }
    }
}

/// Far, small spheres: the textbook discriminant loses all its digits in f32; the stable
/// method keeps the hit and its distance.
#[test]
fn stable_sphere_keeps_small_far_spheres() {
    let scene = scene_of(vec![Geometry::Sphere {
        center: DVec3::new(0.0, 0.0, -4000.0),
        radius: 0.5,
    }]);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let rays: Vec<Ray> = (0..4000)
        .map(|_| {
            let target = DVec3::new(
                rng.random_range(-0.45..0.45),
                rng.random_range(-0.45..0.45),
                -4000.0,
            );
            let target = target
                - DVec3::Z
                    * (0.25 - target.x * target.x - target.y * target.y)
                        .max(0.0)
                        .sqrt();
            Ray::new(DVec3::ZERO, target.normalize())
        })
        .collect();
    let mut results = Vec::new();
    for method in [
        SphereMethod::Algebraic,
        SphereMethod::Geometric,
        SphereMethod::Stable,
    ] {
        let s = Stats::of(
            &cast_both(
                &scene,
                &rays,
                Methods {
                    triangle: TriangleMethod::default(),
                    sphere: method,
                },
            ),
            1.0,
        );
        eprintln!(
            "{method:?}: {} disagree, rel t p50 {:.2e} max {:.2e}",
            s.disagree,
            s.p50(),
            s.max()
        );
        results.push((method, s));
    }
    let stable = &results[2].1;
    assert_eq!(stable.disagree, 0);
    assert!(stable.max() < 1e-5, "{:.2e}", stable.max());
    let algebraic = &results[0].1;
    assert!(
        algebraic.disagree > 0 || algebraic.max() > 10.0 * stable.max(),
        "the textbook form should visibly lose precision here"
    );
}

/// A huge sphere seen from one unit above its surface (a "planet" floor). In f32 the centre
/// 1e5 away costs any method ~1e-3 of relative precision at t ≈ 1 (c = |f|² − r² cancels), but
/// the stable form must not lose hits and must do no worse than the textbook one.
#[test]
fn huge_sphere_seen_from_close_by() {
    let scene = scene_of(vec![Geometry::Sphere {
        center: DVec3::new(0.0, -1e5, 0.0),
        radius: 1e5 - 1.0,
    }]);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let rays: Vec<Ray> = (0..4000)
        .map(|_| {
            let d = DVec3::new(
                rng.random_range(-1.0..1.0),
                -rng.random_range(0.05..1.0),
                rng.random_range(-1.0..1.0),
            );
            Ray::new(DVec3::ZERO, d.normalize())
        })
        .collect();
    let run = |sphere| {
        Stats::of(
            &cast_both(
                &scene,
                &rays,
                Methods {
                    triangle: TriangleMethod::default(),
                    sphere,
                },
            ),
            1.0,
        )
    };
    let stable = run(SphereMethod::Stable);
    let algebraic = run(SphereMethod::Algebraic);
    eprintln!(
        "huge sphere: stable {} disagree, max {:.2e}; algebraic {} disagree, max {:.2e}",
        stable.disagree,
        stable.max(),
        algebraic.disagree,
        algebraic.max()
    );
    assert_eq!(stable.disagree, 0);
    assert!(stable.max() < 5e-3, "{:.2e}", stable.max());
    assert!(stable.max() <= algebraic.max() * 1.01 || algebraic.disagree > 0);
}

/// Literal regressions: rays that once were, or easily could be, wrong.
#[test]
fn bad_cases() {
    let cases: Vec<(&str, Geometry, Ray, Option<f64>)> = vec![
        (
            "box: ray parallel to a face, origin exactly in its plane",
            Geometry::aabb(DVec3::ZERO, DVec3::ONE).unwrap(),
            Ray::new(DVec3::new(-1.0, 1.0, 0.5), DVec3::new(1.0, 0.0, -0.0)),
            Some(1.0),
        ),
        (
            "sphere: from exactly its centre",
            Geometry::Sphere {
                center: DVec3::ONE,
                radius: 2.0,
            },
            Ray::new(DVec3::ONE, DVec3::Y),
            Some(2.0),
        ),
        (
            "cylinder: down the axis of an open tube hits nothing",
            Geometry::cone_between(DVec3::ZERO, 1.0, DVec3::Y, 1.0, false).unwrap(),
            Ray::new(DVec3::new(0.0, 5.0, 0.0), DVec3::NEG_Y),
            None,
        ),
        (
            "cylinder: down the axis of a closed tube hits the cap",
            Geometry::cone_between(DVec3::ZERO, 1.0, DVec3::Y, 1.0, true).unwrap(),
            Ray::new(DVec3::new(0.0, 5.0, 0.0), DVec3::NEG_Y),
            Some(4.0),
        ),
        (
            "cone: a ray parallel to the slant (one root)",
            Geometry::cone_between(DVec3::ZERO, 1.0, DVec3::Z, 0.0, false).unwrap(),
            Ray::new(
                DVec3::new(-2.0, 0.0, -0.5),
                DVec3::new(1.0, 0.0, 1.0).normalize(),
            ),
            None,
        ),
        (
            "concave polygon: the notch between two arms is empty",
            Geometry::polygon(
                &[
                    (0.0, 0.0),
                    (3.0, 0.0),
                    (3.0, 3.0),
                    (2.0, 3.0),
                    (2.0, 1.0),
                    (1.0, 1.0),
                    (1.0, 3.0),
                    (0.0, 3.0),
                ]
                .map(|(x, y)| DVec3::new(x, y, 0.0)),
                None,
            )
            .unwrap(),
            Ray::new(DVec3::new(1.5, 2.0, 1.0), DVec3::NEG_Z),
            None,
        ),
        (
            "plane: parallel ray",
            Geometry::Plane {
                normal: DVec3::Y,
                offset: 0.0,
            },
            Ray::new(DVec3::new(0.0, 1.0, 0.0), DVec3::X),
            None,
        ),
    ];
    for (what, g, ray, want) in cases {
        let cpu = g.intersect(&ray, REFERENCE_METHODS);
        let scene = scene_of(vec![g]);
        let (gpu, _) = cast_both(&scene, &[ray], Methods::default())[0];
        let ok = |t: Option<f64>| match (t, want) {
            (Some(t), Some(w)) => (t - w).abs() <= 1e-6 * w.max(1.0),
            (None, None) => true,
            _ => false,
        };
        assert!(ok(cpu), "{what}: f64 gives {cpu:?}, want {want:?}");
        assert!(
            ok(gpu.map(|(t, _)| t)),
            "{what}: GPU gives {gpu:?}, want {want:?}"
        );
    }
}

/// Regression: the cone solves from a shifted origin, and `(t_max − shift) + shift` once rounded
/// to just below `t_max`, so a cone the ray misses reported a hit exactly at the distance of
/// the nearer plane already found. Rays that hit the plane and miss the cone must report the
/// plane.
#[test]
fn no_phantom_hits_at_t_max() {
    let plane = Geometry::Plane {
        normal: DVec3::Y,
        offset: 0.0,
    };
    let cone = Geometry::cone_between(
        DVec3::new(0.0, 0.5, -3.0),
        0.4,
        DVec3::new(0.5, 1.5, -2.5),
        0.1,
        true,
    )
    .unwrap();
    let scene = scene_of(vec![plane, cone.clone()]);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let rays: Vec<Ray> = (0..20_000)
        .map(|_| {
            let o = DVec3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(0.5..4.0),
                rng.random_range(-1.0..4.0),
            );
            let target = DVec3::new(
                rng.random_range(-3.0..3.0),
                0.0,
                rng.random_range(-6.0..2.0),
            );
            Ray::new(o, (target - o).normalize())
        })
        .filter(|r| cone.intersect(r, REFERENCE_METHODS).is_none())
        .collect();
    assert!(rays.len() > 16_000);
    let pairs = cast_both(&scene, &rays, Methods::default());
    let phantom = pairs
        .iter()
        .filter(|(g, _)| g.is_some_and(|(_, p)| p == 1))
        .count();
    assert_eq!(phantom, 0, "{phantom} rays report a cone they miss");
}
