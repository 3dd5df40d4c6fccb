//! The CPU reference: the kernel's ray casting redone in f64, through the f64 traversal of the
//! acceleration structure in use, for tests and error figures to diff the GPU against (as
//! vello's `compare_gpu_cpu` does).
//!
//! It shares with the GPU path only the scene and the structure's topology. The topology cannot
//! change which hit is closest, only how fast it is found (each structure's f64 traversal is
//! itself checked against brute force); the flattening, the f32 packing, the kernel and its
//! traversal are all independent of this code.

use crate::Methods;
use crate::accel::SceneAccel;
use crate::geom::{Ray, polygon, quadric, sphere, triangle};
use crate::gpu::layout::GpuAov;
use crate::scene::{CameraFrame, Geometry, Scene};
use glam::{DAffine3, DVec3};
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
        let local = |to_world: &DAffine3| {
            let inv = to_world.inverse();
            (
                inv.transform_point3(ray.origin),
                inv.transform_vector3(ray.dir),
            )
        };
        match self {
            Geometry::Sphere { center, radius } => {
                sphere::intersect(ray, *center, *radius, methods.sphere)
            }
            Geometry::Triangle { p, .. } => {
                triangle::intersect(ray, p, methods.triangle).map(|h| h.t)
            }
            Geometry::Ellipsoid { to_world } => {
                let (o, d) = local(to_world);
                quadric::unit_sphere(o, d)
            }
            Geometry::Cylinder { to_world, caps } => {
                let (o, d) = local(to_world);
                quadric::unit_cylinder(o, d, *caps)
            }
            Geometry::Cone {
                to_world,
                ratio,
                caps,
            } => {
                let (o, d) = local(to_world);
                quadric::unit_cone(o, d, *ratio, *caps)
            }
            Geometry::Box { to_world } => {
                let (o, d) = local(to_world);
                quadric::unit_box(o, d)
            }
            Geometry::Polygon {
                points,
                normal,
                convex,
            } => polygon::polygon(ray, points, *normal, *convex),
            Geometry::Plane { normal, offset } => polygon::plane(ray, *normal, *offset),
        }
    }

    /// The unit shading normal at the point `p` of the surface (vertex normals interpolated for
    /// smooth triangles), not turned to face any ray.
    pub fn normal_at(&self, p: DVec3) -> DVec3 {
        // Object-space normal back to world space through the inverse transpose.
        let via = |to_world: &DAffine3, f: &dyn Fn(DVec3) -> DVec3| {
            let inv = to_world.inverse();
            (inv.matrix3.transpose() * f(inv.transform_point3(p))).normalize_or_zero()
        };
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
            Geometry::Ellipsoid { to_world } => via(to_world, &|q| q),
            Geometry::Cylinder { to_world, caps } => {
                via(to_world, &|q| quadric::cylinder_normal(q, *caps))
            }
            Geometry::Cone {
                to_world,
                ratio,
                caps,
            } => via(to_world, &|q| quadric::cone_normal(q, *ratio, *caps)),
            Geometry::Box { to_world } => via(to_world, &quadric::box_normal),
            Geometry::Polygon { normal, .. } | Geometry::Plane { normal, .. } => *normal,
        }
    }
}

/// The reference caster for one scene and its acceleration structure.
pub struct Reference<'a> {
    scene: &'a Scene,
    accel: &'a SceneAccel,
}

impl<'a> Reference<'a> {
    /// The structure it walks (whose frame the GPU's coordinates are in).
    pub fn accel(&self) -> &'a SceneAccel {
        self.accel
    }

    /// A caster over `scene` (in world coordinates, as loaded), whose bounded primitives
    /// `accel` holds in its own frame (see [`SceneAccel::origin`]).
    pub fn new(scene: &'a Scene, accel: &'a SceneAccel) -> Self {
        Reference { scene, accel }
    }

    fn intersect(&self, prim: u32, ray: &Ray, t_max: f64) -> Option<f64> {
        self.scene.shapes[prim as usize]
            .geometry
            .intersect(ray, REFERENCE_METHODS)
            .filter(|&t| t < t_max)
    }

    /// The closest hit of `ray` with t < `t_max`: the planes, then the structure's f64 walk.
    pub fn cast(&self, ray: &Ray, t_max: f64) -> Option<RefHit> {
        let mut best: Option<(f64, u32)> = None;
        let mut t_limit = t_max;
        for &prim in &self.accel.unbounded {
            if let Some(t) = self.intersect(prim, ray, t_limit) {
                t_limit = t;
                best = Some((t, prim));
            }
        }
        let prims = &self.accel.prims;
        let mut test = |slot: u32, t: f64| self.intersect(prims[slot as usize], ray, t);
        if let Some((t, slot)) = self
            .accel
            .accel
            .closest(&self.walk(ray), t_limit, &mut test)
        {
            best = Some((t, prims[slot as usize]));
        }
        best.map(|(t, prim)| RefHit {
            t,
            prim,
            normal: self.scene.shapes[prim as usize]
                .geometry
                .normal_at(ray.at(t)),
        })
    }

    /// Whether anything is hit with 0 < t < `t_max` (the f64 twin of the kernel's `occluded`).
    pub fn occluded(&self, ray: &Ray, t_max: f64) -> bool {
        if self
            .accel
            .unbounded
            .iter()
            .any(|&p| self.intersect(p, ray, t_max).is_some())
        {
            return true;
        }
        let prims = &self.accel.prims;
        let mut test = |slot: u32, t: f64| self.intersect(prims[slot as usize], ray, t);
        self.accel.accel.occluded(&self.walk(ray), t_max, &mut test)
    }

    /// `ray` in the structure's frame: its boxes and cells are over the scene moved by
    /// −origin, while the primitives are tested in world coordinates, in f64, as the file has
    /// them (the direction, and so t, is the same in both).
    fn walk(&self, ray: &Ray) -> Ray {
        if self.accel.scale == 1.0 {
            return Ray {
                origin: ray.origin - self.accel.origin,
                ..*ray
            };
        }
        // In a scaled frame the direction scales too, so that t stays the world's.
        Ray::new(self.accel.to_frame(ray.origin), ray.dir * self.accel.scale)
    }

    /// Cast every pixel of `frame` (rows in parallel); row-major, top row first.
    pub fn render(&self, frame: &CameraFrame) -> Vec<Option<RefHit>> {
        (0..frame.height)
            .into_par_iter()
            .flat_map_iter(|y| {
                let row = y as usize * frame.width as usize;
                (row..row + frame.width as usize).map(move |i| {
                    let (ray, t0) = pixel_ray(frame, i);
                    self.cast(&ray, f64::INFINITY)
                        .map(|h| RefHit { t: h.t + t0, ..h })
                })
            })
            .collect()
    }
}

/// The ray of pixel `i` (row-major) of `frame`, from its near plane, and the distance `t0` from
/// the eye to that plane (which reported distances include), as the kernel casts it.
pub fn pixel_ray(frame: &CameraFrame, i: usize) -> (Ray, f64) {
    let w = frame.width as usize;
    let dir = frame.direction((i % w) as u32, (i / w) as u32);
    let t0 = frame.near_distance(dir);
    (Ray::new(frame.eye + dir * t0, dir), t0)
}

/// How a GPU image agrees with the reference.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Agreement {
    /// Pixels (or rays) compared.
    pub pixels: usize,
    /// Where one hit and the other missed.
    pub hit_mismatches: usize,
    /// Where both hit but different primitives, and the GPU's is not a tie.
    pub prim_mismatches: usize,
    /// Where both hit different primitives that the ray meets, in f64, at the same distance
    /// (relative difference ≤ [`TIE_TOLERANCE`]): coincident surfaces, such as a cylinder ending
    /// in a sphere of its radius. Either answer is right; these do not count as disagreement.
    pub ties: usize,
    /// Fraction of pixels with the same hit/miss and primitive (ties counted as agreeing).
    pub agree_fraction: f64,
    /// Median relative t error |t_gpu − t_ref| / t_ref over pixels where both hit the same primitive.
    pub rel_t_p50: f64,
    /// 99th percentile of the same.
    pub rel_t_p99: f64,
    /// Largest of the same.
    pub rel_t_max: f64,
    /// Largest angle between GPU and reference normals, in degrees (same primitive).
    pub normal_max_deg: f64,
    /// 99th percentile of the same angle.
    pub normal_p99_deg: f64,
}

/// Relative difference of two f64 hit distances below which two primitives are a tie: ten times
/// the f32 kernel's typical t error, far below any visible gap.
pub const TIE_TOLERANCE: f64 = 1e-5;

/// Compare GPU AOVs and primitive indices with reference hits, pixel by pixel.
///
/// `t_of(i, prim)` gives the f64 distance at which ray `i` meets primitive `prim` (if it does),
/// to tell ties from real mismatches.
pub fn compare(
    gpu_aov: &[GpuAov],
    gpu_ids: &[u32],
    reference: &[Option<RefHit>],
    t_of: impl Fn(usize, u32) -> Option<f64>,
) -> Agreement {
    assert_eq!(gpu_aov.len(), reference.len());
    assert_eq!(gpu_ids.len(), reference.len());
    let mut a = Agreement {
        pixels: reference.len(),
        ..Default::default()
    };
    let mut errs = Vec::new();
    let mut angles = Vec::new();
    for (i, ((aov, &id), r)) in gpu_aov.iter().zip(gpu_ids).zip(reference).enumerate() {
        let gpu_hit = id != u32::MAX;
        match r {
            None if !gpu_hit => {}
            Some(r) if gpu_hit => {
                if r.prim != id {
                    match t_of(i, id) {
                        Some(t) if (t - r.t).abs() <= TIE_TOLERANCE * r.t => a.ties += 1,
                        _ => a.prim_mismatches += 1,
                    }
                    continue;
                }
                errs.push(((aov.t as f64 - r.t) / r.t).abs());
                let n = DVec3::from_array(aov.normal.map(|x| x as f64));
                let cos = n.normalize_or_zero().dot(r.normal).clamp(-1.0, 1.0);
                angles.push(cos.acos().to_degrees());
            }
            _ => a.hit_mismatches += 1,
        }
    }
    errs.sort_by(f64::total_cmp);
    angles.sort_by(f64::total_cmp);
    let q = |v: &[f64], f: f64| -> f64 {
        if v.is_empty() {
            0.0
        } else {
            v[((v.len() - 1) as f64 * f).round() as usize]
        }
    };
    a.rel_t_p50 = q(&errs, 0.5);
    a.rel_t_p99 = q(&errs, 0.99);
    a.rel_t_max = errs.last().copied().unwrap_or(0.0);
    a.normal_p99_deg = q(&angles, 0.99);
    a.normal_max_deg = angles.last().copied().unwrap_or(0.0);
    let bad = a.hit_mismatches + a.prim_mismatches;
    a.agree_fraction = if a.pixels == 0 {
        1.0
    } else {
        1.0 - bad as f64 / a.pixels as f64
    };
    a
}

/// [`compare`] for a camera image: the tie test re-casts pixel `i` of `frame` against the one
/// primitive in f64.
pub fn compare_image(
    scene: &Scene,
    frame: &CameraFrame,
    gpu_aov: &[GpuAov],
    gpu_ids: &[u32],
    reference: &[Option<RefHit>],
) -> Agreement {
    compare(gpu_aov, gpu_ids, reference, |i, prim| {
        let (ray, t0) = pixel_ray(frame, i);
        let t = scene
            .shapes
            .get(prim as usize)?
            .geometry
            .intersect(&ray, REFERENCE_METHODS)?;
        Some(t + t0)
    })
}

/// `shaders/shade.wgsl` `offset_ray`, bit for bit: `p` moved off its surface along `n` by
/// Wächter & Binder's 256 f32 ulps per coordinate, or by 1/65536 where |p| < 1/32.
pub fn offset_ray(p: glam::Vec3, n: glam::Vec3) -> glam::Vec3 {
    let step = |p: f32, n: f32| {
        if p.abs() < 1.0 / 32.0 {
            p + n / 65536.0
        } else {
            let of = (256.0 * n) as i32;
            f32::from_bits((p.to_bits() as i32 + if p < 0.0 { -of } else { of }) as u32)
        }
    };
    glam::Vec3::new(step(p.x, n.x), step(p.y, n.y), step(p.z, n.z))
}

/// What the kernel's shading includes, for [`Reference::shade`] to do the same.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShadeOptions {
    /// Phong highlights (the kernel has them where a material is specular).
    pub specular: bool,
    /// Shadow rays.
    pub shadows: bool,
}

/// A pixel's colour in f64, and which lights reach it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shaded {
    /// Linear colour, unclamped.
    pub color: DVec3,
    /// Bit i set where light i (of the first 32) was cast to and blocked.
    pub blocked: u32,
}

impl Reference<'_> {
    /// The colour of `hit` on `ray`, as `shade_surface` in `shaders/shade.wgsl` computes it, in
    /// f64: emission + ambient, and per light that reaches the point Lambert and Phong
    /// highlights; with shadows, a shadow ray per light the surface faces, from the hit point
    /// moved off its surface by 10⁻¹² of its largest coordinate (f64's rounding there is
    /// 10⁻¹⁶), through the f64 any-hit walk.
    pub fn shade(&self, ray: &Ray, hit: &RefHit, opts: ShadeOptions) -> Shaded {
        self.shade_from(ray, hit, opts, false)
    }

    /// [`Reference::shade`], with the shadow rays started where the kernel starts them when
    /// `kernel_offset`: moved by Wächter & Binder's 256 f32 ulps per coordinate (1/65536 near
    /// 0), far more than f64 needs. Where that changes the answer, a blocker lies within the
    /// offset of the surface (a crevice where two shapes touch).
    pub fn shade_from(
        &self,
        ray: &Ray,
        hit: &RefHit,
        opts: ShadeOptions,
        kernel_offset: bool,
    ) -> Shaded {
        let scene = self.scene;
        let shape = &scene.shapes[hit.prim as usize];
        let m = &scene.materials[shape.material as usize];
        let d = ray.dir.normalize();
        let n = if hit.normal.dot(d) > 0.0 {
            -hit.normal
        } else {
            hit.normal
        };
        let p = ray.at(hit.t);
        let o = if kernel_offset {
            // In the structure's frame, where the kernel's f32 coordinates (and so its ulps) are.
            let a = self.accel;
            a.to_world(offset_ray(a.to_frame(p).as_vec3(), n.as_vec3()).as_dvec3())
        } else {
            // 10⁴ times f64's rounding of the hit point, and no more: a lift relative to the
            // scene's size would step over blockers next to the surface far from the origin.
            p + n * (1e-12 * p.abs().max_element().max(1e-3))
        };
        let mut c = m.emissive + m.ambient * scene.ambient;
        let mut blocked = 0u32;
        for (i, l) in scene.lights.iter().enumerate() {
            let (to_light, dist, intensity) = match *l {
                crate::scene::Light::Directional { direction, color } => {
                    (-direction, f64::INFINITY, color)
                }
                crate::scene::Light::Point {
                    position,
                    color,
                    attenuation: a,
                } => {
                    let v = position - p;
                    let dist = v.length();
                    let att = a.x + dist * (a.y + dist * a.z);
                    (v / dist, dist, color / att.max(1e-20))
                }
                crate::scene::Light::Spot {
                    position,
                    direction,
                    color,
                    attenuation: a,
                    cutoff,
                    dropoff,
                } => {
                    let v = position - p;
                    let dist = v.length();
                    let to = v / dist;
                    let att = a.x + dist * (a.y + dist * a.z);
                    let cos_axis = (-to).dot(direction);
                    let spot = if cos_axis >= cutoff.cos() {
                        cos_axis.max(0.0).powf(dropoff)
                    } else {
                        0.0
                    };
                    (to, dist, color / att.max(1e-20) * spot)
                }
            };
            let n_dot_l = n.dot(to_light);
            if n_dot_l <= 0.0 || intensity == DVec3::ZERO {
                continue;
            }
            if opts.shadows && self.occluded(&Ray::new(o, to_light), dist) {
                if i < 32 {
                    blocked |= 1 << i;
                }
                continue;
            }
            c += m.diffuse * intensity * n_dot_l;
            if opts.specular && m.specular != DVec3::ZERO {
                let r_dot_v = (2.0 * n_dot_l * n - to_light).dot(-d);
                if r_dot_v > 0.0 {
                    c += m.specular * intensity * r_dot_v.powf(m.shininess);
                }
            }
        }
        Shaded { color: c, blocked }
    }
}

/// How a GPU image's colours agree with the f64 shading of the same hits.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ColourAgreement {
    /// Pixels compared.
    pub pixels: usize,
    /// Pixels whose every channel is within 1/255 of the reference's.
    pub within: usize,
    /// Pixels further off where the geometry differs (hit/miss or primitive, ties included).
    pub geometry: usize,
    /// Pixels further off on a shadow boundary: f64 shadow rays from the GPU's own hit point,
    /// or from points 10⁻⁵ (relative) around the reference's on its surface, decide some light
    /// differently from those from the reference's hit point (the f32 shadow ray passed on the
    /// other side of a blocker's silhouette).
    pub shadow_boundary: usize,
    /// Pixels further off in a crevice: started where the kernel starts them (Wächter &
    /// Binder's offset), the f64 shadow rays decide some light differently, because a blocker
    /// lies within that offset of the surface (two shapes touching).
    pub crevice: usize,
    /// Pixels further off for no reason above: shading bugs.
    pub unexplained: usize,
    /// Largest channel difference, in 1/255 steps, over the unexplained pixels.
    pub unexplained_max: u8,
    /// Fraction within 1/255.
    pub within_fraction: f64,
    /// Up to 8 unexplained pixels: (x, y, GPU rgb, reference rgb), for diagnosis.
    pub unexplained_examples: Vec<(u32, u32, [u8; 3], [u8; 3])>,
}

/// Compare the GPU's colours (rgba8, row-major) with the reference shading of its own hits,
/// pixel by pixel, explaining the pixels that differ by more than 1/255.
pub fn compare_colour(
    reference: &Reference,
    frame: &CameraFrame,
    rgba: &[u8],
    gpu_aov: &[GpuAov],
    gpu_ids: &[u32],
    hits: &[Option<RefHit>],
    opts: ShadeOptions,
) -> ColourAgreement {
    let to_byte = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as i32;
    let background = reference.scene.background;
    let per_pixel: Vec<(bool, u8, u8, [u8; 3])> = (0..hits.len())
        .into_par_iter()
        .map(|i| {
            let (ray, t0) = pixel_ray(frame, i);
            let (want, mask) = match &hits[i] {
                Some(h) => {
                    let s = reference.shade(&ray, &RefHit { t: h.t - t0, ..*h }, opts);
                    (s.color, Some(s.blocked))
                }
                None => (background, None),
            };
            let got = &rgba[i * 4..i * 4 + 3];
            let diff = (0..3)
                .map(|c| (to_byte(want[c]) - got[c] as i32).unsigned_abs())
                .max()
                .unwrap_or(0)
                .min(255) as u8;
            let want_bytes = [0, 1, 2].map(|c| to_byte(want[c]) as u8);
            if diff <= 1 {
                return (true, 0, 0, want_bytes);
            }
            let gpu_hit = gpu_ids[i] != u32::MAX;
            match (&hits[i], mask) {
                (Some(h), Some(mask)) if gpu_hit && gpu_ids[i] == h.prim => {
                    // The same surface: a shadow boundary if the f64 shadow rays decide some
                    // light differently from the GPU's own hit point, or from points around
                    // the hit within what f32 rounding moves a shadow ray by at its blocker.
                    let t = gpu_aov[i].t as f64 - t0;
                    let own = reference.shade(&ray, &RefHit { t, ..*h }, opts);
                    let boundary = own.blocked != mask || {
                        let p = ray.at(h.t - t0);
                        let delta = 1e-5 * p.abs().max_element().max(h.t);
                        let (u, v) = h.normal.any_orthonormal_pair();
                        [u, -u, v, -v].iter().any(|&w| {
                            let q = p + w * delta;
                            let jittered = Ray::new(frame.eye, q - frame.eye);
                            let s = (q - frame.eye).length();
                            let moved = RefHit { t: s, ..*h };
                            reference.shade(&jittered, &moved, opts).blocked != mask
                        })
                    };
                    let crevice = !boundary
                        && reference
                            .shade_from(&ray, &RefHit { t: h.t - t0, ..*h }, opts, true)
                            .blocked
                            != mask;
                    let why = if boundary {
                        2
                    } else if crevice {
                        4
                    } else {
                        3
                    };
                    (false, why, diff, want_bytes)
                }
                (None, _) if !gpu_hit => (false, 3, diff, want_bytes),
                _ => (false, 1, diff, want_bytes),
            }
        })
        .collect();
    let mut a = ColourAgreement {
        pixels: hits.len(),
        ..Default::default()
    };
    for (i, (ok, why, diff, want)) in per_pixel.into_iter().enumerate() {
        match (ok, why) {
            (true, _) => a.within += 1,
            (false, 1) => a.geometry += 1,
            (false, 2) => a.shadow_boundary += 1,
            (false, 4) => a.crevice += 1,
            _ => {
                a.unexplained += 1;
                a.unexplained_max = a.unexplained_max.max(diff);
                if a.unexplained_examples.len() < 8 {
                    let w = frame.width as usize;
                    let got = [rgba[i * 4], rgba[i * 4 + 1], rgba[i * 4 + 2]];
                    a.unexplained_examples
                        .push(((i % w) as u32, (i / w) as u32, got, want));
                }
            }
        }
    }
    a.within_fraction = if a.pixels == 0 {
        1.0
    } else {
        a.within as f64 / a.pixels as f64
    };
    a
}
