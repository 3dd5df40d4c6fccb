//! The CPU reference: the kernel's ray casting redone in f64, with its own plain traversal of the
//! build tree, for tests and error figures to diff the GPU against (as vello's
//! `compare_gpu_cpu` does).
//!
//! It shares with the GPU path only the scene and the BVH's topology. The topology cannot change
//! which hit is closest, only how fast it is found; the flattening, the f32 packing, the kernel and
//! its traversal are all independent of this code.

use crate::Methods;
use crate::bvh::{BuildContent, BuildNode, Bvh};
use crate::geom::{Ray, sphere, triangle};
use crate::gpu::layout::GpuAov;
use crate::scene::{CameraFrame, Geometry, Scene};
use glam::DVec3;
use rayon::prelude::*;

/// The methods the reference uses: the most accurate ones, in f64.
pub const REFERENCE_METHODS: Methods = Methods {
    triangle: triangle::TriangleMethod::Watertight,
    sphere: sphere::SphereMethod::Stable,
};

/// A hit found by the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefHit {
    /// Distance along the ray direction (in units of its length).
    pub t: f64,
    /// Scene primitive index.
    pub prim: u32,
    /// Unit surface normal, not turned to face the ray.
    pub normal: DVec3,
}

impl Geometry {
    /// The nearest t > 0 where `ray` meets the shape, with the given methods.
    pub fn intersect(&self, ray: &Ray, methods: Methods) -> Option<f64> {
        match self {
            Geometry::Sphere { center, radius } => {
                sphere::intersect(ray, *center, *radius, methods.sphere)
            }
            Geometry::Triangle { p, .. } => {
                triangle::intersect(ray, p, methods.triangle).map(|h| h.t)
            }
            Geometry::Ellipsoid { to_world } => {
                let inv = to_world.inverse();
                let local = Ray::new(
                    inv.transform_point3(ray.origin),
                    inv.transform_vector3(ray.dir),
                );
                sphere::intersect(&local, DVec3::ZERO, 1.0, methods.sphere)
            }
        }
    }

    /// The unit shading normal at the point `p` of the surface (vertex normals interpolated for
    /// smooth triangles), not turned to face any ray.
    pub fn normal_at(&self, p: DVec3) -> DVec3 {
        match self {
            Geometry::Sphere { center, .. } => (p - *center).normalize_or_zero(),
            Geometry::Triangle { p: v, n } => {
                let ng = (v[1] - v[0]).cross(v[2] - v[0]);
                match n {
                    Some(ns) => {
                        let q = p - v[0];
                        let inv = 1.0 / ng.dot(ng);
                        let b2 = (v[1] - v[0]).cross(q).dot(ng) * inv;
                        let b1 = q.cross(v[2] - v[0]).dot(ng) * inv;
                        (ns[0] * (1.0 - b1 - b2) + ns[1] * b1 + ns[2] * b2).normalize_or_zero()
                    }
                    None => ng.normalize_or_zero(),
                }
            }
            Geometry::Ellipsoid { to_world } => {
                let inv = to_world.inverse();
                let local = inv.transform_point3(p);
                (inv.matrix3.transpose() * local).normalize_or_zero()
            }
        }
    }
}

/// The closest hit of `ray` in the scene, walking the build tree nearer child first.
pub fn cast(scene: &Scene, bvh: &Bvh, ray: &Ray, t_max: f64) -> Option<RefHit> {
    let mut best: Option<(f64, u32)> = None;
    let mut t_limit = t_max;
    visit(&bvh.root, scene, bvh, ray, &mut t_limit, &mut best);
    best.map(|(t, prim)| RefHit {
        t,
        prim,
        normal: scene.shapes[prim as usize].geometry.normal_at(ray.at(t)),
    })
}

fn visit(
    node: &BuildNode,
    scene: &Scene,
    bvh: &Bvh,
    ray: &Ray,
    t_limit: &mut f64,
    best: &mut Option<(f64, u32)>,
) {
    if node.bounds.hit(ray, *t_limit).is_none() {
        return;
    }
    match &node.content {
        BuildContent::Leaf { first, count } => {
            for slot in *first..first + count {
                let prim = bvh.order[slot as usize];
                if let Some(t) = scene.shapes[prim as usize]
                    .geometry
                    .intersect(ray, REFERENCE_METHODS)
                    && t < *t_limit
                {
                    *t_limit = t;
                    *best = Some((t, prim));
                }
            }
        }
        BuildContent::Interior { children, .. } => {
            let ta = children[0]
                .bounds
                .hit(ray, *t_limit)
                .unwrap_or(f64::INFINITY);
            let tb = children[1]
                .bounds
                .hit(ray, *t_limit)
                .unwrap_or(f64::INFINITY);
            let (first, second) = if ta <= tb { (0, 1) } else { (1, 0) };
            visit(&children[first], scene, bvh, ray, t_limit, best);
            visit(&children[second], scene, bvh, ray, t_limit, best);
        }
    }
}

/// Cast every pixel of `frame` (rows in parallel); row-major, top row first.
pub fn render(scene: &Scene, bvh: &Bvh, frame: &CameraFrame) -> Vec<Option<RefHit>> {
    (0..frame.height)
        .into_par_iter()
        .flat_map_iter(|y| {
            (0..frame.width).map(move |x| {
                let ray = Ray::new(frame.eye, frame.direction(x, y));
                cast(scene, bvh, &ray, f64::INFINITY)
            })
        })
        .collect()
}

/// How a GPU image agrees with the reference.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Agreement {
    /// Pixels (or rays) compared.
    pub pixels: usize,
    /// Where one hit and the other missed.
    pub hit_mismatches: usize,
    /// Where both hit but different primitives.
    pub prim_mismatches: usize,
    /// Fraction of pixels with the same hit/miss and primitive.
    pub agree_fraction: f64,
    /// Median relative t error |t_gpu − t_ref| / t_ref over pixels where both hit the same primitive.
    pub rel_t_p50: f64,
    /// 99th percentile of the same.
    pub rel_t_p99: f64,
    /// Largest of the same.
    pub rel_t_max: f64,
    /// Largest angle between GPU and reference normals, in degrees (same primitive).
    pub normal_max_deg: f64,
}

/// Compare GPU AOVs and primitive indices with reference hits, pixel by pixel.
pub fn compare(gpu_aov: &[GpuAov], gpu_ids: &[u32], reference: &[Option<RefHit>]) -> Agreement {
    assert_eq!(gpu_aov.len(), reference.len());
    assert_eq!(gpu_ids.len(), reference.len());
    let mut a = Agreement {
        pixels: reference.len(),
        ..Default::default()
    };
    let mut errs = Vec::new();
    for ((aov, &id), r) in gpu_aov.iter().zip(gpu_ids).zip(reference) {
        let gpu_hit = id != u32::MAX;
        match r {
            None if !gpu_hit => {}
            Some(r) if gpu_hit => {
                if r.prim != id {
                    a.prim_mismatches += 1;
                    continue;
                }
                errs.push(((aov.t as f64 - r.t) / r.t).abs());
                let n = DVec3::from_array(aov.normal.map(|x| x as f64));
                let cos = n.normalize_or_zero().dot(r.normal).clamp(-1.0, 1.0);
                a.normal_max_deg = a.normal_max_deg.max(cos.acos().to_degrees());
            }
            _ => a.hit_mismatches += 1,
        }
    }
    errs.sort_by(f64::total_cmp);
    let q = |f: f64| -> f64 {
        if errs.is_empty() {
            0.0
        } else {
            errs[((errs.len() - 1) as f64 * f).round() as usize]
        }
    };
    a.rel_t_p50 = q(0.5);
    a.rel_t_p99 = q(0.99);
    a.rel_t_max = errs.last().copied().unwrap_or(0.0);
    let bad = a.hit_mismatches + a.prim_mismatches;
    a.agree_fraction = if a.pixels == 0 {
        1.0
    } else {
        1.0 - bad as f64 / a.pixels as f64
    };
    a
}
