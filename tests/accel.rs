//! Every acceleration structure against the f64 reference and against each other, on the GPU:
//! whole images of every scene in `scenes/` and `../shared/scenes`, and seeded random rays
//! (outside, inside, axis-parallel with ±0 components, starting on cell and node boundaries)
//! through both queries, closest hit and any hit.

mod common;

use common::*;
use glam::DVec3;
use pinhole::accel::{AccelKind, BuildParams};
use pinhole::geom::Ray;
use pinhole::gpu::layout::GpuRay;
use pinhole::reference::Reference;
use pinhole::render::{Caster, RenderOptions};
use pinhole::scene::Scene;
use rand::{RngExt, SeedableRng};
use std::path::Path;

/// Pixels on which every structure must give the f64 reference's hit/miss and primitive (ties,
/// where the two primitives are met at the same distance, count as agreeing).
const AGREE: f64 = 0.99999;
const T_P50: f64 = 1e-6;

fn check_image(name: &str, scene: &Scene, o: &RenderOptions) {
    for (kind, a) in gpu_vs_cpu_every_accel(scene, o) {
        assert_agrees(&format!("{name} [{kind}]"), &a, AGREE, T_P50);
    }
}

fn check_file(path: &Path, width: u32, height: u32) {
    let name = path.file_name().unwrap().to_string_lossy().to_string();
    check_image(&name, &load(path), &opts(width, height));
}

#[test]
fn every_structure_agrees_on_the_scenes_in_scenes() {
    for f in [
        "ray/snowman.ray",
        "meshes/CornellBox-Original.obj",
        "meshes/cube.obj",
        "meshes/spot.obj",
        "meshes/odedstein-torus.obj",
        "nff/balls.nff",
        "nff/gears.nff",
        "nff/rings.nff",
        "nff/tetra.nff",
        "primitives/spheres.ray",
        "primitives/ellipsoids.ray",
        "primitives/cylinders.ray",
        "primitives/cones.ray",
        "primitives/boxes.ray",
        "primitives/rotated-boxes.ray",
        "primitives/planes.ray",
        "primitives/hexagons.nff",
        "primitives/stars.nff",
    ] {
        check_file(&scene_file(f), 160, 120);
    }
}

#[test]
fn every_structure_agrees_on_the_shared_ray_and_nff_scenes() {
    for f in [
        "ray/test.ray",
        "ray/sphere.ray",
        "ray/square.ray",
        "ray/dog.ray",
        "nff/balls.nff",
        "nff/gears.nff",
        "nff/rings.nff",
        "nff/tetra.nff",
    ] {
        let Some(p) = shared(&format!("scenes/{f}")) else {
            return;
        };
        check_file(&p, 200, 150);
    }
}

#[test]
fn every_structure_agrees_on_the_shared_meshes() {
    for f in [
        "stanford-bunny.obj",
        "teapot.obj",
        "suzanne.obj",
        "spot.obj",
        "cube_no_bottom.obj",
        "odedstein-sphere.obj",
        "cube.obj",
        "odedstein-torus.obj",
        "cornell/CornellBox-Original.obj",
        "dragon/dragon_vrip_res4.ply.gz",
        "dragon/dragon_vrip_res3.ply.gz",
        "dragon/dragon_vrip_res2.ply.gz",
    ] {
        let Some(p) = shared(&format!("scenes/meshes/{f}")) else {
            return;
        };
        check_file(&p, 200, 150);
    }
}

/// The full dragon (871,414 triangles) at a reduced resolution.
#[test]
fn every_structure_agrees_on_the_full_dragon() {
    let Some(dir) = shared("scenes/meshes/dragon") else {
        return;
    };
    let mut bytes = Vec::new();
    for part in 0..3 {
        bytes.extend(std::fs::read(dir.join(format!("dragon_vrip.ply.gz.part{part}"))).unwrap());
    }
    let scene = Scene::from_bytes(&dir.join("dragon_vrip.ply.gz"), &bytes)
        .unwrap_or_else(|e| panic!("{e}"));
    check_image("dragon", &scene, &opts(160, 120));
}

/// Seeded rays against `scene`: from outside its bounds towards it, from inside, axis-parallel
/// with ±0 in the other components, and from points on the boxes of `cells` (leaf and cell
/// boundaries of the structure under test).
fn random_rays(scene: &Scene, cells: &[pinhole::geom::Aabb], n: usize, seed: u64) -> Vec<Ray> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let b = scene.bounds();
    let size = b.diagonal().max(DVec3::splat(1e-3));
    let unit =
        |rng: &mut rand_chacha::ChaCha8Rng| DVec3::new(rng.random(), rng.random(), rng.random());
    let mut rays = Vec::with_capacity(n);
    for i in 0..n {
        let inside = b.min + unit(&mut rng) * size;
        let (origin, dir) = match i % 4 {
            // From a shell around the bounds towards a point inside.
            0 => {
                let o = b.center() + (unit(&mut rng) - 0.5).normalize_or(DVec3::X) * size.length();
                (o, inside - o)
            }
            1 => (inside, unit(&mut rng) * 2.0 - 1.0),
            2 => {
                // Axis-parallel with ±0 components.
                let s = |neg: bool| if neg { -0.0 } else { 0.0 };
                let mut d = DVec3::new(s(rng.random()), s(rng.random()), s(rng.random()));
                d[rng.random_range(0..3usize)] = if rng.random() { 1.0 } else { -1.0 };
                (inside, d)
            }
            _ => {
                // On a face of a cell or leaf box.
                let c = cells[rng.random_range(0..cells.len())];
                let mut o = c.min + unit(&mut rng) * c.diagonal();
                let a = rng.random_range(0..3usize);
                o[a] = if rng.random() { c.min[a] } else { c.max[a] };
                if rng.random() {
                    (o, unit(&mut rng) * 2.0 - 1.0)
                } else {
                    // Lying in the face: along another axis, ±0 across the face.
                    let s = |neg: bool| if neg { -0.0 } else { 0.0 };
                    let mut d = DVec3::new(s(rng.random()), s(rng.random()), s(rng.random()));
                    d[(a + rng.random_range(1..3usize)) % 3] =
                        if rng.random() { 1.0 } else { -1.0 };
                    (o, d)
                }
            }
        };
        rays.push(Ray::new(origin, dir.normalize_or(DVec3::Z)));
    }
    // The rays the GPU sees are rounded to f32; the reference casts those very rays.
    rays.iter()
        .map(|r| Ray::new(r.origin.as_vec3().as_dvec3(), r.dir.as_vec3().as_dvec3()))
        .collect()
}

/// The rays in the GPU frame of `caster`'s scene (its precision strategy's origin).
fn gpu_rays(caster: &Caster, rays: &[Ray], t_max: &[f64], any_hit: bool) -> Vec<GpuRay> {
    let p = &caster.scene.prepared;
    rays.iter()
        .zip(t_max)
        .map(|(r, &t)| p.gpu_ray(r.origin, r.dir, t, any_hit))
        .collect()
}

/// Per structure, on GPU: the closest hit equals the BVH kernel's (the same f32 primitive code,
/// so the same primitive at the bit-identical distance, or a primitive at the very same
/// distance), and the any-hit answer equals the f64 reference's for limits halfway to the
/// closest hit and twice as far (far from the f32/f64 boundary). The structure's f64 traversal
/// equals brute force in f64.
fn check_random_rays(scene: &Scene, seed: u64) {
    let g = gpu();
    let upload = |kind: AccelKind| {
        Caster::with_accel(
            &g.device,
            &g.queue,
            scene,
            kind.into(),
            &BuildParams::default(),
        )
        .unwrap_or_else(|e| panic!("{kind}: {e}"))
    };
    let probe = |caster: &mut Caster, rays: &[GpuRay]| {
        let out = caster
            .renderer
            .probe(
                &g.device,
                &g.queue,
                &caster.scene,
                rays,
                pinhole::Methods::default(),
            )
            .unwrap_or_else(|e| panic!("{}: {e}", caster.scene.prepared.accel.kind()));
        g.errors.check("probe").unwrap_or_else(|e| panic!("{e}"));
        out
    };
    // Each structure is built and uploaded once; the BVH kernel is every structure's yardstick.
    let mut bvh = upload(AccelKind::Bvh);
    for kind in AccelKind::ALL {
        let mut caster = upload(kind);
        let cells: Vec<_> = caster
            .scene
            .prepared
            .accel
            .accel
            .leaves()
            .into_iter()
            .map(|(b, _)| b)
            .collect();
        let rays = random_rays(scene, &cells, 4000, seed);
        let unbounded = vec![f64::INFINITY; rays.len()];
        let first = gpu_rays(&bvh, &rays, &unbounded, false);
        let (bvh_aov, bvh_ids) = probe(&mut bvh, &first);
        let first = gpu_rays(&caster, &rays, &unbounded, false);
        let (aov, ids) = probe(&mut caster, &first);
        // Any hit on the GPU, at limits well short of and well past the kernel's own closest
        // hit (the same f32 arithmetic: a ray starting on a surface may meet it at a tiny t in
        // f32 and not in f64); checked below.
        const FACTORS: [(f64, &str); 2] = [(0.5, "short of"), (2.0, "past")];
        let limit = |t: Option<f64>, factor: f64| t.map_or(1e30, |t| t * factor);
        let blocked: Vec<Vec<u32>> = FACTORS
            .iter()
            .map(|&(factor, _)| {
                let limits: Vec<f64> = ids
                    .iter()
                    .zip(&aov)
                    .map(|(&id, a)| limit((id != u32::MAX).then_some(a.t as f64), factor))
                    .collect();
                let limited = gpu_rays(&caster, &rays, &limits, true);
                probe(&mut caster, &limited).1
            })
            .collect();
        let reference = Reference::new(scene, &caster.scene.prepared.accel);
        // A ray that starts within rounding of a surface may meet it at a tiny t (in f32 its
        // "hit" is rounding, not the surface; in f64 a t of 1e-16); whether a structure tests
        // that surface at all depends on its cells (a BVH's flat leaf box below the ray is
        // culled, a grid cell around it is not; a kd-tree gives a primitive lying in its split
        // plane to one side). Such rays say nothing about traversal: they are counted, not
        // compared.
        let near = scene.bounds().diagonal().length() * 1e-5;
        let walks: Vec<Option<(f64, u32)>> = rays
            .iter()
            .map(|r| reference.cast(r, f64::INFINITY).map(|h| (h.t, h.prim)))
            .collect();
        let mut near_start = 0;
        let mut hits = 0;
        for i in 0..rays.len() {
            // f64: the structure's walk against brute force over every primitive.
            let walk = walks[i];
            let brute = scene
                .shapes
                .iter()
                .enumerate()
                .filter_map(|(p, s)| {
                    s.geometry
                        .intersect(&rays[i], pinhole::reference::REFERENCE_METHODS)
                        .map(|t| (t, p as u32))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let tiny = |id: u32, t: f32| id != u32::MAX && (t as f64) < near;
            if tiny(ids[i], aov[i].t)
                || tiny(bvh_ids[i], bvh_aov[i].t)
                || brute.is_some_and(|b| b.0 < near)
            {
                near_start += 1;
                continue;
            }
            if ids[i] != bvh_ids[i] {
                assert_eq!(
                    aov[i].t, bvh_aov[i].t,
                    "{kind}, ray {i} {:?}: primitive {} vs the BVH's {}",
                    rays[i], ids[i], bvh_ids[i]
                );
            } else if ids[i] != u32::MAX {
                assert_eq!(
                    aov[i].t.to_bits(),
                    bvh_aov[i].t.to_bits(),
                    "{kind}, ray {i}"
                );
                hits += 1;
            }
            match (walk, brute) {
                (None, None) => {}
                (Some(w), Some(b)) => assert!(
                    w.1 == b.1 || w.0 == b.0,
                    "{kind}, ray {i}: f64 walk {w:?} vs brute force {b:?}"
                ),
                _ => panic!("{kind}, ray {i}: f64 walk {walk:?} vs brute force {brute:?}"),
            }
        }
        assert!(
            hits > rays.len() / 10,
            "{kind}: only {hits} of {} rays hit",
            rays.len()
        );
        eprintln!(
            "{kind}: {hits} hits agree with the BVH kernel; {near_start} of {} rays start on a surface",
            rays.len()
        );
        // A quarter of the rays start on cell faces, and the snowman's ground plane is also the
        // kd-tree's favourite split plane: up to a tenth may start on a surface.
        assert!(
            near_start * 10 <= rays.len(),
            "{kind}: {near_start} rays hit within f32 rounding of their origin"
        );
        // The same limits in f64, against the f64 closest hit.
        let closest: Vec<Option<f64>> = walks.iter().map(|w| w.map(|(t, _)| t)).collect();
        for (&(factor, label), blocked) in FACTORS.iter().zip(&blocked) {
            for i in 0..rays.len() {
                let want = ids[i] != u32::MAX && factor > 1.0;
                assert_eq!(
                    blocked[i] == 1,
                    want,
                    "{kind}, ray {i} {:?}: GPU occluded with t_max {label} its closest hit",
                    rays[i]
                );
                let want = closest[i].is_some() && factor > 1.0;
                assert_eq!(
                    reference.occluded(&rays[i], limit(closest[i], factor)),
                    want,
                    "{kind}, ray {i}: f64 occluded {label} its closest hit"
                );
            }
        }
    }
}

#[test]
fn random_rays_through_both_queries_on_a_mesh() {
    check_random_rays(&load(&scene_file("meshes/spot.obj")), 1);
}

#[test]
fn random_rays_through_both_queries_on_quadrics_and_planes() {
    check_random_rays(&load(&scene_file("ray/snowman.ray")), 2);
    check_random_rays(&load(&scene_file("nff/balls.nff")), 3);
}

#[test]
fn random_rays_through_both_queries_on_polygons() {
    check_random_rays(&load(&scene_file("primitives/stars.nff")), 4);
}
