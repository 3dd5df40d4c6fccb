//! Differential fuzzing of the GPU kernel against the f64 reference ([`mod@crate::reference`]).
//!
//! One *execution* is one small random scene (1–6 bounded primitives of every kind the project
//! has, random transforms, and sometimes planes) and a few rays cast through it twice: through
//! the generic probe kernel on the GPU and through [`Reference`] in f64. A ray fails when the
//! two disagree beyond the f32 tolerance documented at [`Tolerance`].
//!
//! Everything is deterministic per `(seed, index)`: execution `i` of seed `s` is generated from
//! its own generator state ([`generate`]), so a failure is reproduced by its two numbers alone,
//! whatever the batch it ran in.
//!
//! Throughput comes from amortisation: the generic kernel (every kind compiled in) depends on a
//! scene only through its counts of bounded primitives and planes, so at most
//! `MAX_BOUNDED × (MAX_PLANES + 1)` pipelines are ever compiled, each once ([`Batcher`]).
//! Executions with the same counts are packed into one buffer per binding, at aligned
//! offsets, and cast by one submission: one dispatch and one bind group per scene, one
//! readback per batch.

use crate::Methods;
use crate::accel::SceneAccel;
use crate::geom::Ray;
use crate::gpu::GpuError;
use crate::gpu::kernel::{Binding, BindingType, Entry, KernelSpec, LightSet, Resource, ShadeMode};
use crate::gpu::layout::{GpuAov, GpuRay};
use crate::gpu::pack::Prepared;
use crate::precision::Precision;
use crate::reference::{REFERENCE_METHODS, Reference, TIE_TOLERANCE};
use crate::scene::{Geometry, Kind, Material, Scene, Shape};
use glam::{DAffine3, DMat3, DQuat, DVec3};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

/// Most bounded primitives per scene.
pub const MAX_BOUNDED: usize = 6;
/// Most planes per scene.
pub const MAX_PLANES: usize = 2;

/// SplitMix64: tiny, fast and deterministic on every platform (the library has no `rand`).
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// The generator of execution `index` of `seed`.
    pub fn new(seed: u64, index: u64) -> Rng {
        let mut r = Rng(seed ^ 0x9e37_79b9_7f4a_7c15);
        let s = r.next_u64();
        let mut r = Rng(s ^ index.wrapping_mul(0xd1b5_4a32_d192_ed03));
        r.next_u64();
        r
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.f64()
    }

    /// 10^x for x uniform in [lo, hi).
    pub fn log10(&mut self, lo: f64, hi: f64) -> f64 {
        10f64.powf(self.range(lo, hi))
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.f64() < p
    }

    /// Uniform in 0..n.
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    /// A uniformly distributed unit vector.
    pub fn unit(&mut self) -> DVec3 {
        loop {
            let v = DVec3::new(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            );
            let l = v.length_squared();
            if l > 1e-4 && l <= 1.0 {
                return v / l.sqrt();
            }
        }
    }

    /// A point uniform in [-1, 1]³.
    pub fn cube(&mut self) -> DVec3 {
        DVec3::new(
            self.range(-1.0, 1.0),
            self.range(-1.0, 1.0),
            self.range(-1.0, 1.0),
        )
    }

    /// A uniformly random rotation.
    pub fn rotation(&mut self) -> DMat3 {
        DMat3::from_quat(DQuat::from_axis_angle(
            self.unit(),
            self.range(0.0, std::f64::consts::TAU),
        ))
    }
}

/// Which magnitudes scenes are drawn from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Offsets from the world origin up to 10⁶, scene sizes 10⁻³..10⁴, shape sizes down to
    /// 10⁻³ of the scene: what the kernel promises to get right.
    #[default]
    Normal,
    /// Offsets up to 10³⁷ and sizes 10⁻³⁰..10³⁷ (still finite in f32 where possible): beyond what
    /// f32 can hold; failures here are expected and reported, not the kernel's contract.
    Extreme,
}

impl Mode {
    /// The name used on the command line and in the corpus.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Normal => "normal",
            Mode::Extreme => "extreme",
        }
    }
}

/// One probe ray of a case, in world coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Probe {
    /// World origin.
    pub origin: DVec3,
    /// Unit direction.
    pub dir: DVec3,
    /// Limit (infinite for closest-hit rays unless set).
    pub t_max: f64,
    /// The any-hit (`occluded`) query instead of the closest hit.
    pub any_hit: bool,
}

/// One execution: a scene and its rays.
#[derive(Clone, Debug)]
pub struct Case {
    /// Seed it was drawn from.
    pub seed: u64,
    /// Execution index within the seed.
    pub index: u64,
    /// Mode it was drawn in.
    pub mode: Mode,
    /// The scene (world coordinates, one default material).
    pub scene: Scene,
    /// The rays.
    pub probes: Vec<Probe>,
}

/// A scene of `shapes`, each with the one default material.
pub fn scene_of(shapes: Vec<Geometry>) -> Scene {
    let mut s = Scene::empty(Path::new("fuzz-diff"));
    if s.materials.is_empty() {
        s.materials.push(Material::default());
    }
    s.shapes = shapes
        .into_iter()
        .map(|geometry| Shape {
            geometry,
            material: 0,
            source: None,
        })
        .collect();
    s
}

/// A random object-to-world map: rotation × axis scales (each `size` × 10^[-1, 0], sometimes
/// one axis much thinner), sometimes with a shear.
fn transform(rng: &mut Rng, center: DVec3, size: f64, mode: Mode) -> DAffine3 {
    let mut s = DVec3::new(
        size * rng.log10(-1.0, 0.0),
        size * rng.log10(-1.0, 0.0),
        size * rng.log10(-1.0, 0.0),
    );
    if rng.chance(0.1) {
        let thin = match mode {
            Mode::Normal => rng.log10(-3.0, -1.0),
            Mode::Extreme => rng.log10(-8.0, -1.0),
        };
        s[rng.below(3)] *= thin;
    }
    let mut m = rng.rotation() * DMat3::from_diagonal(s);
    if rng.chance(0.2) {
        let k = rng.range(-1.0, 1.0);
        m *= DMat3::from_cols(DVec3::X, DVec3::new(k, 1.0, 0.0), DVec3::Z);
    }
    let mut t = center;
    if rng.chance(0.5) {
        // The canonical shapes sit at [0,1]³ or around 0: centre them on `center` half the time.
        t -= m * DVec3::splat(0.5);
    }
    DAffine3 {
        matrix3: m,
        translation: t,
    }
}

fn frobenius(a: DMat3) -> f64 {
    (a.x_axis.length_squared() + a.y_axis.length_squared() + a.z_axis.length_squared()).sqrt()
}

/// How much the kernel's object-space f32 arithmetic amplifies rounding for `g`, beyond u·S
/// (see [`Tolerance`]): for ellipsoids, cylinders and cones, whose quadratic mixes the object
/// axes, the condition ‖M‖_F‖M⁻¹‖_F of the map (≥ the ratio of its largest to smallest axis);
/// for boxes, whose slabs keep the axes apart, only that of its non-orthogonality (1 for a
/// rotated, scaled box); 1 for the rest.
pub fn amplification(g: &Geometry) -> f64 {
    match g {
        Geometry::Ellipsoid { to_world }
        | Geometry::Cylinder { to_world, .. }
        | Geometry::Cone { to_world, .. } => {
            let m = to_world.matrix3;
            frobenius(m) * frobenius(m.inverse())
        }
        Geometry::Box { to_world } => {
            let m = to_world.matrix3;
            let n = DMat3::from_cols(
                m.x_axis.normalize(),
                m.y_axis.normalize(),
                m.z_axis.normalize(),
            );
            (frobenius(n) * frobenius(n.inverse()) / 3.0).max(1.0)
        }
        _ => 1.0,
    }
}

/// Corners of a planar polygon of 4..=8 corners around `c`: convex (an ellipse's points at
/// sorted angles) or a star (alternating radii).
fn polygon(rng: &mut Rng, c: DVec3, size: f64, convex: bool) -> Vec<DVec3> {
    let n = 4 + rng.below(5);
    let r = rng.rotation();
    let (a, b) = (size, size * rng.range(0.2, 1.0));
    let mut angles: Vec<f64> = (0..n)
        .map(|i| (i as f64 + rng.range(-0.3, 0.3)) / n as f64 * std::f64::consts::TAU)
        .collect();
    angles.sort_by(f64::total_cmp);
    angles
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            let k = if convex || i % 2 == 0 {
                1.0
            } else {
                rng.range(0.15, 0.7)
            };
            c + r * DVec3::new(a * k * t.cos(), b * k * t.sin(), 0.0)
        })
        .collect()
}

/// One random bounded shape around `c` of size `size`.
fn shape(rng: &mut Rng, c: DVec3, size: f64, mode: Mode) -> Geometry {
    loop {
        let g = match rng.below(9) {
            0 => Geometry::Sphere {
                center: c,
                radius: size * rng.log10(-1.0, 0.0),
            },
            1 | 2 => {
                let a = c + rng.unit() * size;
                let b = c + rng.unit() * size;
                let p = if rng.chance(0.1) {
                    // A sliver: the third corner near the first edge.
                    let m = (a + b) * 0.5 + rng.unit() * size * rng.log10(-4.0, -1.0);
                    [a, b, m]
                } else {
                    [a, b, c + rng.unit() * size]
                };
                let n = rng
                    .chance(0.3)
                    .then(|| [rng.unit(), rng.unit(), rng.unit()]);
                Geometry::Triangle { p, n }
            }
            3 => {
                let to_world = transform(rng, c, size, mode);
                Geometry::Ellipsoid { to_world }
            }
            4 => {
                let to_world = transform(rng, c, size, mode);
                let caps = rng.chance(0.5);
                Geometry::Cylinder { to_world, caps }
            }
            5 => {
                let to_world = transform(rng, c, size, mode);
                let ratio = if rng.chance(0.3) {
                    0.0
                } else {
                    rng.range(0.0, 1.0)
                };
                let caps = rng.chance(0.5);
                Geometry::Cone {
                    to_world,
                    ratio,
                    caps,
                }
            }
            6 => {
                if rng.chance(0.3) {
                    let h = DVec3::new(
                        size * rng.log10(-1.0, 0.0),
                        size * rng.log10(-1.0, 0.0),
                        size * rng.log10(-1.0, 0.0),
                    );
                    match Geometry::aabb(c - h, c + h) {
                        Ok(g) => g,
                        Err(_) => continue,
                    }
                } else {
                    Geometry::Box {
                        to_world: transform(rng, c, size, mode),
                    }
                }
            }
            k => {
                let pts = polygon(rng, c, size, k == 7);
                match Geometry::polygon(&pts, None) {
                    Ok(g) => g,
                    Err(_) => continue,
                }
            }
        };
        return g;
    }
}

/// Execution `index` of `seed`: its scene and `rays` rays.
pub fn generate(seed: u64, index: u64, mode: Mode, rays: usize) -> Case {
    let mut rng = Rng::new(seed, index);
    let (offset, scale) = match mode {
        Mode::Normal => (
            if rng.chance(0.3) {
                DVec3::ZERO
            } else {
                rng.unit() * rng.log10(-1.0, 6.0)
            },
            rng.log10(-3.0, 4.0),
        ),
        Mode::Extreme => (
            if rng.chance(0.3) {
                DVec3::ZERO
            } else {
                rng.unit() * rng.log10(0.0, 37.0)
            },
            rng.log10(-30.0, 37.0),
        ),
    };
    let bounded = 1 + rng.below(MAX_BOUNDED);
    let planes = if rng.chance(0.25) {
        1 + rng.below(MAX_PLANES)
    } else {
        0
    };
    let mut shapes = Vec::new();
    for _ in 0..bounded {
        let c = offset + rng.cube() * scale;
        let size = if rng.chance(0.15) {
            match mode {
                Mode::Normal => rng.log10(-3.0, 4.0),
                Mode::Extreme => rng.log10(-30.0, 37.0),
            }
        } else {
            scale * rng.log10(-1.5, 0.0)
        };
        shapes.push(shape(&mut rng, c, size, mode));
    }
    let mut scene = scene_of(shapes.clone());
    let b = scene.bounds();
    let (center, extent) = (b.center(), (b.max - b.min).max_element().max(1e-300));
    for _ in 0..planes {
        let normal = rng.unit();
        let p = center + rng.cube() * extent;
        // Insert the plane at a random place, so that primitive indices of planes vary.
        let at = rng.below(shapes.len() + 1);
        shapes.insert(
            at,
            Geometry::Plane {
                normal,
                offset: normal.dot(p),
            },
        );
    }
    scene = scene_of(shapes);
    let mut probes = Vec::with_capacity(rays);
    for _ in 0..rays {
        let target_shape = rng.below(scene.shapes.len());
        let g = &scene.shapes[target_shape].geometry;
        let (tc, ts) = match g {
            Geometry::Plane { .. } => (center + rng.cube() * extent, extent),
            g => {
                let gb = g.bounds();
                (gb.center(), (gb.max - gb.min).max_element() * 0.5)
            }
        };
        let origin = if rng.chance(0.2) {
            // Inside the scene's bounds (maybe inside a shape).
            center + rng.cube() * extent * 0.5
        } else {
            center + rng.unit() * extent * rng.range(1.0, 4.0)
        };
        let mut target = tc + rng.cube() * ts * rng.range(0.0, 1.3);
        if let Geometry::Sphere { center: sc, radius } = g
            && rng.chance(0.3)
        {
            // At the silhouette seen from the origin: near-grazing rays.
            let v = (*sc - origin).normalize_or_zero();
            let (u, _) = v.any_orthonormal_pair();
            target = *sc + u * *radius * rng.range(0.98, 1.02);
        }
        let mut dir = (target - origin).normalize_or_zero();
        if rng.chance(0.1) {
            // Axis-aligned: zero components (1/0 in the slab tests).
            let a = dir.abs().max_position();
            let mut d = DVec3::ZERO;
            d[a] = dir[a].signum();
            dir = d;
        } else if rng.chance(0.05) {
            dir[rng.below(3)] = 0.0;
            dir = dir.normalize_or_zero();
        }
        if dir == DVec3::ZERO || !dir.is_finite() {
            dir = rng.unit();
        }
        let any_hit = rng.chance(0.25);
        let t_max = if any_hit || rng.chance(0.1) {
            (target - origin).length() * rng.range(0.3, 1.7)
        } else {
            f64::INFINITY
        };
        probes.push(Probe {
            origin,
            dir,
            t_max,
            any_hit,
        });
    }
    Case {
        seed,
        index,
        mode,
        scene,
        probes,
    }
}

/// The per-ray tolerance.
///
/// The kernel computes in f32 with unit roundoff u = 2⁻²⁴ in the frame the precision strategy
/// packs in (the default, [`Precision::Scene`], measures from the centre of the scene's
/// bounds). Every coordinate it touches along a ray — the primitives' data, the ray's origin,
/// the hit point — is at most S = max(|scene bounds|, |plane offsets|, |origin|, t) from that
/// frame's origin, so its answer is the exact answer for a scene and ray moved by about u·S
/// (backward error), times the [`amplification`] `a` of the primitives involved (for affine
/// quadrics, the condition of their map: the quadratic is solved in object space, where the
/// error of a thin axis pollutes the others). With
/// ε = [`Tolerance::C`] · (u · S · a + u₆₄ · W), where u₆₄ · W is the f64 reference's own rounding
/// of the world coordinates W it works in (a plane with offset 10⁵ is only known to 10⁻¹¹), a
/// ray *agrees* when
///
/// - both miss; or both report the same primitive with |t_gpu − t_ref| ≤ ε (equivalently a
///   relative t error ≤ C·u·S/t, ≥ 2·10⁻⁶ since S ≥ t); or
/// - they report different primitives whose f64 distances along the ray differ by at most
///   max(ε, [`TIE_TOLERANCE`]·t) (a tie, as [`crate::reference::compare`] counts it);
///
/// and it is *explained* — the GPU's answer is the f64 answer of a ray or scene moved by about
/// ε, so not a failure — in these cases (the names are the tally's):
///
/// - *moved rays* are the ray with its origin moved by ε, ε/8, ε/64 and ε/512 along ±x, ±y, ±z
///   and 8 random directions; moved by ≤ ε onto points of the GPU's primitive (corners, edge
///   midpoints and random points of a triangle or polygon, the centre and random points of
///   the bounds of the rest: random moves step over a primitive smaller than ε); and moved by
///   ≤ ε through a point of the primitive's surface within ε of the GPU's hit point (and points
///   between it and the primitive's centre);
/// - "ill-conditioned t" (same primitive) and "near-tie" (another primitive): the GPU's t lies
///   within the range ± 2ε of the f64 distances of the moved rays whose closest hit is the GPU's
///   primitive (a plane met at a grazing angle moves by ε/cos θ);
/// - "near-grazing": the GPU hits and a moved ray's closest hit is the GPU's primitive, or the
///   GPU misses and a moved ray misses;
/// - "hit within ε of the surface": a moved ray meets the GPU's primitive within 2ε of the
///   GPU's t, with no f64 hit nearer than that by more than 2ε;
/// - "independent rounding" (another primitive): a moved ray meets the GPU's primitive within
///   2ε of its t, and each primitive the ray meets nearer is pushed back beyond that (or
///   missed) by some ray moved by ε — each primitive's f32 data rounds on its own, so no
///   single moved ray need explain both (a polygon seen edge-on beside a tiny shape);
/// - "ill-conditioned primitive": the triangle's corners moved by ≤ ε give the GPU's answer;
/// - any-hit rays: the closest f64 hit lies within ε of `t_max` ("any-hit limit at a
///   surface"), or a moved ray (towards every primitive when the GPU says occluded) gives the
///   GPU's answer ("near-grazing (any-hit)").
///
/// Everything else is a failure. The factor 2 on ε in the range tests allows for the GPU's
/// own rounding of t on top of the moved ray's.
///
/// The reference is cast on the ray the GPU saw: the origin rounded to f32 in the GPU's frame
/// and the direction rounded to f32, so that only arithmetic, not input rounding, differs.
#[derive(Clone, Copy, Debug)]
pub struct Tolerance;

impl Tolerance {
    /// Multiple of u·S that ε allows (f32 kernels lose a few bits in the quadratic, the
    /// affine map and the box slabs; 32 u is 2·10⁻⁶ S).
    pub const C: f64 = 32.0;
    /// The f32 unit roundoff.
    pub const U: f64 = 1.0 / 16_777_216.0;
    /// The f64 unit roundoff, for the reference's own error on world coordinates.
    pub const U64: f64 = f64::EPSILON / 2.0;
}

/// What the GPU answered for one ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GpuAnswer {
    /// Closest hit: (t, scene primitive) or none.
    Closest(Option<(f64, u32)>),
    /// Any-hit: occluded or not.
    Occluded(bool),
}

/// The outcome of one ray.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Within ε.
    Agree,
    /// Outside ε but explained (the reason).
    Explained(&'static str),
    /// A failure: what disagrees.
    Fail(String),
}

/// A failing ray.
#[derive(Clone, Debug)]
pub struct Finding {
    /// Seed.
    pub seed: u64,
    /// Execution index.
    pub index: u64,
    /// Ray index within the case.
    pub ray: usize,
    /// What disagrees.
    pub what: String,
}

/// The f32-rounded ray the GPU saw, back in world coordinates, in f64.
pub fn as_seen(accel: &SceneAccel, p: &Probe) -> Ray {
    Ray::new(
        accel.to_world(accel.to_frame(p.origin).as_vec3().as_dvec3()),
        p.dir.as_vec3().as_dvec3(),
    )
}

/// The case's scene prepared for the generic kernel, with the default precision strategy's
/// origin, and the GPU rays.
pub fn prepare(case: &Case) -> (Prepared, Vec<GpuRay>) {
    let origin = Precision::default().origin(&case.scene, case.scene.camera.eye);
    let prepared = Prepared::generic_at(&case.scene, origin);
    let rays = case
        .probes
        .iter()
        .map(|p| prepared.gpu_ray(p.origin, p.dir, p.t_max, p.any_hit))
        .collect();
    (prepared, rays)
}

/// S of [`Tolerance`] without the ray's terms: the largest coordinate of the scene in the GPU's
/// frame.
fn scene_scale(case: &Case, origin: DVec3) -> f64 {
    let b = case.scene.bounds();
    let mut s: f64 = 0.0;
    if !b.is_empty() {
        s = (b.min - origin)
            .abs()
            .max((b.max - origin).abs())
            .max_element();
    }
    for sh in &case.scene.shapes {
        if let Geometry::Plane { normal, offset } = sh.geometry {
            s = s.max((offset - normal.dot(origin)).abs());
        }
    }
    s
}

/// The point of segment ab nearest to p.
fn on_segment(p: DVec3, a: DVec3, b: DVec3) -> DVec3 {
    let ab = b - a;
    let l = ab.length_squared();
    if l == 0.0 {
        return a;
    }
    a + ab * ((p - a).dot(ab) / l).clamp(0.0, 1.0)
}

/// A point of `g`'s surface near the world point `p` (not always the nearest one: any surface
/// point within ε of a GPU hit shows that the hit lies within ε of the surface), kept 5 % of
/// the object's extent inside the edges of quadrics, so that a ray through it meets it rather
/// than grazing an edge.
pub fn surface_point(g: &Geometry, p: DVec3) -> DVec3 {
    let via = |m: &DAffine3, f: &dyn Fn(DVec3) -> DVec3| {
        m.transform_point3(f(m.inverse().transform_point3(p)))
    };
    let ring = |q: DVec3, r: f64, z: f64| {
        let xy = glam::DVec2::new(q.x, q.y).normalize_or(glam::DVec2::X) * r;
        DVec3::new(xy.x, xy.y, z)
    };
    let disk = |q: DVec3, r: f64, z: f64| {
        let xy = glam::DVec2::new(q.x, q.y).clamp_length_max(r);
        DVec3::new(xy.x, xy.y, z)
    };
    let nearest = |m: &DAffine3, cands: Vec<DVec3>| {
        cands
            .into_iter()
            .map(|c| m.transform_point3(c))
            .min_by(|a, b| (*a - p).length().total_cmp(&(*b - p).length()))
            .unwrap_or(p)
    };
    match g {
        Geometry::Sphere { center, radius } => {
            *center + (p - *center).normalize_or(DVec3::X) * *radius
        }
        Geometry::Ellipsoid { to_world } => via(to_world, &|q| q.normalize_or(DVec3::X)),
        Geometry::Cylinder { to_world, caps } => {
            let q = to_world.inverse().transform_point3(p);
            let mut c = vec![ring(q, 1.0, q.z.clamp(0.05, 0.95))];
            if *caps {
                c.push(disk(q, 0.95, 0.0));
                c.push(disk(q, 0.95, 1.0));
            }
            nearest(to_world, c)
        }
        Geometry::Cone {
            to_world,
            ratio,
            caps,
        } => {
            let q = to_world.inverse().transform_point3(p);
            let z = q.z.clamp(0.05, 0.95);
            let mut c = vec![ring(q, 1.0 + (ratio - 1.0) * z, z)];
            if *caps {
                c.push(disk(q, 0.95, 0.0));
                if *ratio > 0.0 {
                    c.push(disk(q, 0.95 * ratio, 1.0));
                }
            }
            nearest(to_world, c)
        }
        Geometry::Box { to_world } => {
            let q = to_world
                .inverse()
                .transform_point3(p)
                .clamp(DVec3::splat(0.05), DVec3::splat(0.95));
            let c = (0..6)
                .map(|f| {
                    let mut x = q;
                    x[f % 3] = (f / 3) as f64;
                    x
                })
                .collect();
            nearest(to_world, c)
        }
        Geometry::Triangle { p: v, .. } => {
            let n = (v[1] - v[0]).cross(v[2] - v[0]);
            let mut cands = vec![
                on_segment(p, v[0], v[1]),
                on_segment(p, v[1], v[2]),
                on_segment(p, v[2], v[0]),
            ];
            if let Some(n) = n.try_normalize() {
                let x = p - n * n.dot(p - v[0]);
                let inside = (0..3).all(|i| (v[(i + 1) % 3] - v[i]).cross(x - v[i]).dot(n) >= 0.0);
                if inside {
                    cands.push(x);
                }
            }
            cands
                .into_iter()
                .min_by(|a, b| (*a - p).length().total_cmp(&(*b - p).length()))
                .unwrap_or(p)
        }
        Geometry::Polygon {
            points,
            normal,
            convex,
        } => {
            let x = p - *normal * normal.dot(p - points[0]);
            let probe = Ray::new(x + *normal, -*normal);
            let mut cands: Vec<DVec3> = (0..points.len())
                .map(|i| on_segment(p, points[i], points[(i + 1) % points.len()]))
                .collect();
            if crate::geom::polygon::polygon(&probe, points, *normal, *convex).is_some() {
                cands.push(x);
            }
            cands
                .into_iter()
                .min_by(|a, b| (*a - p).length().total_cmp(&(*b - p).length()))
                .unwrap_or(p)
        }
        Geometry::Plane { normal, offset } => p - *normal * (normal.dot(p) - offset),
    }
}

/// `g` with its data moved by up to `eps` (world units) in random directions: the corners of a
/// triangle (whose plane a sliver's rounding tilts), or nothing for the other kinds (whose f32
/// data the ray moves of [`Tolerance`] stand for).
fn perturbed(g: &Geometry, eps: f64, rng: &mut Rng) -> Option<Geometry> {
    match g {
        Geometry::Triangle { p, n } => Some(Geometry::Triangle {
            p: p.map(|v| v + rng.unit() * eps * rng.f64()),
            n: *n,
        }),
        _ => None,
    }
}

/// Judge one ray of `case`: the GPU's answer against the f64 reference.
pub fn judge(
    case: &Case,
    reference: &Reference,
    origin: DVec3,
    ray_index: usize,
    gpu: GpuAnswer,
) -> Verdict {
    let p = &case.probes[ray_index];
    let ray = as_seen(reference.accel(), p);
    let n = case.scene.shapes.len() as u32;
    let amp = |prim: Option<u32>| {
        prim.and_then(|i| case.scene.shapes.get(i as usize))
            .map_or(1.0, |s| amplification(&s.geometry))
    };
    let s0 = scene_scale(case, origin).max((ray.origin - origin).abs().max_element());
    // The reference's own rounding: f64 arithmetic on world coordinates (a plane's offset of
    // 10⁵ is only known to 10⁻¹¹).
    let world = scene_scale(case, DVec3::ZERO).max(ray.origin.abs().max_element());
    let eps_for = |t: f64, a: f64| {
        Tolerance::C * (Tolerance::U * s0.max(t) * a + Tolerance::U64 * world.max(t))
    };
    // Moves depend on the ray alone, so that a shrunk case is judged as its original was.
    let ray_seed = [ray.origin, ray.dir]
        .iter()
        .flat_map(|v| v.to_array())
        .fold(0u64, |h, x| (h ^ x.to_bits()).wrapping_mul(0x100_0000_01b3));
    let jitters = |eps: f64| -> Vec<Ray> {
        let mut rng = Rng::new(ray_seed, 0x5eed);
        let mut dirs = vec![
            DVec3::X,
            DVec3::NEG_X,
            DVec3::Y,
            DVec3::NEG_Y,
            DVec3::Z,
            DVec3::NEG_Z,
        ];
        for _ in 0..8 {
            dirs.push(rng.unit());
        }
        let mut out = Vec::new();
        for k in [1.0, 0.125, 1.0 / 64.0, 1.0 / 512.0] {
            for d in &dirs {
                out.push(Ray::new(ray.origin + *d * eps * k, ray.dir));
            }
        }
        out
    };
    // Rays moved by at most ε towards points of `prim`'s bounds (its centre and 16 random
    // points): for a primitive smaller than ε, random moves of ε step over it.
    let towards = |prim: u32, eps: f64| -> Vec<Ray> {
        let g = &case.scene.shapes[prim as usize].geometry;
        if !g.kind().bounded() {
            return Vec::new();
        }
        let mut rng = Rng::new(ray_seed ^ 0x7a29, u64::from(prim));
        let d = ray.dir.normalize();
        let mut targets = Vec::new();
        let mut fan = |pts: &[DVec3], rng: &mut Rng| {
            // Corners, edge midpoints and random points of the fan's triangles: on the surface
            // even of a sliver, whose bounds are mostly off it.
            for (i, &a) in pts.iter().enumerate() {
                targets.push(a);
                targets.push((a + pts[(i + 1) % pts.len()]) * 0.5);
            }
            for _ in 0..16 {
                let k = 1 + rng.below(pts.len() - 2);
                let (u, v) = (rng.f64(), rng.f64());
                let (u, v) = if u + v > 1.0 {
                    (1.0 - u, 1.0 - v)
                } else {
                    (u, v)
                };
                targets.push(pts[0] + (pts[k] - pts[0]) * u + (pts[k + 1] - pts[0]) * v);
            }
        };
        match g {
            Geometry::Triangle { p, .. } => fan(p, &mut rng),
            Geometry::Polygon { points, .. } => fan(points, &mut rng),
            _ => {
                let b = g.bounds();
                targets.push(b.center());
                for _ in 0..16 {
                    let f = DVec3::new(rng.f64(), rng.f64(), rng.f64());
                    targets.push(b.min + (b.max - b.min) * f);
                }
            }
        }
        targets
            .into_iter()
            .filter_map(|x| {
                let q = ray.origin + d * (x - ray.origin).dot(d);
                let delta = x - q;
                (delta.length() <= eps).then(|| Ray::new(ray.origin + delta, ray.dir))
            })
            .collect()
    };
    let near = |prim: u32, eps: f64| -> Vec<Ray> {
        let mut v = jitters(eps);
        v.extend(towards(prim, eps));
        v
    };
    // Rays moved by ≤ ε to pass through a point of `prim`'s surface near the GPU's hit at t,
    // and through points between it and the primitive's centre (a ray through the surface
    // point itself may only graze).
    let surface_moves = |prim: u32, t: f64, eps: f64| -> Vec<Ray> {
        let g = &case.scene.shapes[prim as usize].geometry;
        let hit = ray.at(t);
        let x = surface_point(g, hit);
        if (x - hit).length() > eps {
            return Vec::new();
        }
        let c = if g.kind().bounded() {
            g.bounds().center()
        } else {
            x
        };
        let d = ray.dir.normalize();
        [0.0, 1e-3, 1e-2, 0.1, 0.5]
            .iter()
            .filter_map(|&f| {
                let y = x + (c - x) * f;
                let q = ray.origin + d * (y - ray.origin).dot(d);
                let delta = y - q;
                (delta.length() <= eps).then(|| Ray::new(ray.origin + delta, ray.dir))
            })
            .collect()
    };
    // Some moved ray meets `prim` within 2ε of the GPU's t, with nothing nearer in f64.
    let consistent = |prim: u32, t: f64, eps: f64, rays: &[Ray]| -> bool {
        let g = &case.scene.shapes[prim as usize].geometry;
        rays.iter().any(|r| {
            g.intersect(r, REFERENCE_METHODS)
                .is_some_and(|tt| (tt - t).abs() <= 2.0 * eps && tt < p.t_max)
                && reference
                    .cast(r, p.t_max)
                    .is_none_or(|h| h.t >= t - 2.0 * eps)
        })
    };
    // Each primitive rounds on its own: `prim` is met within 2ε of t by some moved ray, and
    // every other primitive the ray meets nearer than that is met no nearer (or not at all)
    // by some ray moved by ε (a polygon seen edge-on next to a tiny shape).
    let independent = |prim: u32, t: f64, eps: f64, rays: &[Ray]| -> bool {
        let g = &case.scene.shapes[prim as usize].geometry;
        let meets = rays.iter().any(|r| {
            g.intersect(r, REFERENCE_METHODS)
                .is_some_and(|tt| (tt - t).abs() <= 2.0 * eps && tt < p.t_max)
        });
        let moved = jitters(eps);
        meets
            && (0..n).filter(|&q| q != prim).all(|q| {
                let gq = &case.scene.shapes[q as usize].geometry;
                let before = |r: &Ray| {
                    gq.intersect(r, REFERENCE_METHODS)
                        .is_some_and(|tq| tq < p.t_max && tq < t - 2.0 * eps)
                };
                !before(&ray) || moved.iter().any(|r| !before(r))
            })
    };
    // The GPU's t lies (± 2ε) within the f64 distances of the moved rays whose closest hit is
    // `prim` (and `base`, the unmoved ray's, if any).
    let in_range = |prim: u32, t: f64, eps: f64, rays: &[Ray], base: Option<f64>| -> bool {
        let ts: Vec<f64> = rays
            .iter()
            .filter_map(|r| reference.cast(r, p.t_max))
            .filter(|h| h.prim == prim)
            .map(|h| h.t)
            .chain(base)
            .collect();
        let lo = ts.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = ts.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        !ts.is_empty() && t >= lo - 2.0 * eps && t <= hi + 2.0 * eps
    };
    // The distances at which `prim`, its data moved by ≤ ε, meets the ray (empty where moving
    // it means nothing, see `perturbed`).
    let wobbled = |prim: u32, eps: f64| -> Vec<Option<f64>> {
        let g = &case.scene.shapes[prim as usize].geometry;
        let mut rng = Rng::new(ray_seed ^ 0xb0b, u64::from(prim));
        (0..32)
            .filter_map(|_| perturbed(g, eps, &mut rng))
            .map(|g| {
                g.intersect(&ray, REFERENCE_METHODS)
                    .filter(|&t| t < p.t_max)
            })
            .collect()
    };
    match gpu {
        GpuAnswer::Occluded(got) => {
            let want = reference.occluded(&ray, p.t_max);
            if got == want {
                return Verdict::Agree;
            }
            let closest = reference.cast(&ray, f64::INFINITY);
            // The GPU does not say which primitive it found: allow the worst one's rounding.
            let a = (0..n).map(|i| amp(Some(i))).fold(1.0, f64::max);
            let eps = eps_for(p.t_max, a);
            if let Some(h) = closest
                && (h.t - p.t_max).abs() <= eps
            {
                return Verdict::Explained("any-hit limit at a surface");
            }
            let mut moved = jitters(eps);
            if got {
                for prim in 0..n {
                    moved.extend(towards(prim, eps));
                }
            }
            if moved.iter().any(|r| reference.occluded(r, p.t_max) == got) {
                return Verdict::Explained("near-grazing (any-hit)");
            }
            Verdict::Fail(format!(
                "any-hit: GPU {got}, reference {want} (t_max {:e}, closest f64 hit {:?}, S {s0:.1e}, kinds {})",
                p.t_max,
                closest.map(|h| (h.t, h.prim)),
                case.scene
                    .shapes
                    .iter()
                    .map(|s| s.geometry.kind().name())
                    .collect::<Vec<_>>()
                    .join("/")
            ))
        }
        GpuAnswer::Closest(got) => {
            let want = reference.cast(&ray, p.t_max);
            if let Some((t, prim)) = got
                && (prim >= n || !t.is_finite() || t < 0.0)
            {
                return Verdict::Fail(format!(
                    "GPU hit is malformed: t {t:e}, primitive {prim} of {n}"
                ));
            }
            let a = amp(got.map(|g| g.1)).max(amp(want.map(|h| h.prim)));
            let t_scale = got.map_or(0.0, |g| g.0).max(want.map_or(0.0, |h| h.t));
            let eps = eps_for(t_scale, a);
            let t_of = |r: &Ray, prim: u32| {
                case.scene.shapes[prim as usize]
                    .geometry
                    .intersect(r, REFERENCE_METHODS)
                    .filter(|&t| t < p.t_max)
            };
            let cands = |pg: u32, tg: f64| {
                let mut v = near(pg, eps);
                v.extend(surface_moves(pg, tg, eps));
                v
            };
            match (got, want) {
                (None, None) => return Verdict::Agree,
                (Some((tg, pg)), Some(w)) if pg == w.prim => {
                    if (tg - w.t).abs() <= eps {
                        return Verdict::Agree;
                    }
                    let rays = cands(pg, tg);
                    if in_range(pg, tg, eps, &rays, Some(w.t)) {
                        return Verdict::Explained("ill-conditioned t");
                    }
                    let ws: Vec<f64> = wobbled(pg, eps).into_iter().flatten().collect();
                    let lo = ws.iter().copied().fold(w.t, f64::min);
                    let hi = ws.iter().copied().fold(w.t, f64::max);
                    if tg >= lo - eps && tg <= hi + eps {
                        return Verdict::Explained("ill-conditioned primitive");
                    }
                    if consistent(pg, tg, eps, &rays) {
                        return Verdict::Explained("hit within ε of the surface");
                    }
                }
                (Some((tg, pg)), Some(w)) => {
                    if let Some(t) = t_of(&ray, pg)
                        && (t - w.t).abs() <= eps.max(TIE_TOLERANCE * w.t)
                    {
                        return Verdict::Explained("tie");
                    }
                    let rays = cands(pg, tg);
                    if in_range(pg, tg, eps, &rays, None) {
                        return Verdict::Explained("near-tie");
                    }
                    if consistent(pg, tg, eps, &rays) {
                        return Verdict::Explained("hit within ε of the surface");
                    }
                    if independent(pg, tg, eps, &rays) {
                        return Verdict::Explained("independent rounding");
                    }
                    if tg > w.t
                        && wobbled(w.prim, eps)
                            .iter()
                            .any(|t| t.is_none_or(|t| t >= tg - eps))
                    {
                        return Verdict::Explained("ill-conditioned primitive");
                    }
                }
                (Some((tg, pg)), None) => {
                    let rays = cands(pg, tg);
                    if rays
                        .iter()
                        .any(|r| reference.cast(r, p.t_max).is_some_and(|h| h.prim == pg))
                    {
                        return Verdict::Explained("near-grazing");
                    }
                    if wobbled(pg, eps).iter().any(Option::is_some) {
                        return Verdict::Explained("ill-conditioned primitive");
                    }
                    if consistent(pg, tg, eps, &rays) {
                        return Verdict::Explained("hit within ε of the surface");
                    }
                }
                (None, Some(w)) => {
                    if jitters(eps)
                        .iter()
                        .any(|r| reference.cast(r, p.t_max).is_none())
                    {
                        return Verdict::Explained("near-grazing");
                    }
                    if wobbled(w.prim, eps).iter().any(Option::is_none) {
                        return Verdict::Explained("ill-conditioned primitive");
                    }
                }
            }
            let w = want.map(|h| (h.t, h.prim));
            let what = match (got, w) {
                (Some(_), None) | (None, Some(_)) => "hit/miss",
                (Some(g), Some(w)) if g.1 != w.1 => "primitive",
                _ => "t",
            };
            let kinds: Vec<&str> = [got.map(|g| g.1), w.map(|w| w.1)]
                .into_iter()
                .flatten()
                .map(|i| case.scene.shapes[i as usize].geometry.kind().name())
                .collect();
            Verdict::Fail(format!(
                "{what}: GPU {got:?}, reference {w:?} (ε {eps:.3e}, S {s0:.1e}, t_max {:e}, kinds {})",
                p.t_max,
                kinds.join("/")
            ))
        }
    }
}

/// A compiled probe pipeline.
struct Pipeline {
    bindings: Vec<Binding>,
    layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
}

/// Compiles each generic probe kernel once and casts batches of scenes through it.
#[derive(Default)]
pub struct Batcher {
    pipelines: HashMap<KernelSpec, Pipeline>,
    /// Kernels compiled so far, and the wall time spent compiling them.
    pub compiled: (usize, f64),
}

/// The probe kernel's spec for a generic `prepared` scene, with what the probe entry does not
/// read (lights) normalised, so that scenes with the same counts share it.
pub fn probe_spec(prepared: &Prepared, methods: Methods) -> KernelSpec {
    let mut spec = prepared.kernel_spec(Entry::Probe, ShadeMode::Shaded, true, methods);
    spec.lights = LightSet::default();
    spec
}

fn gpu_err(e: impl std::fmt::Display) -> GpuError {
    GpuError::Validation(e.to_string())
}

impl Batcher {
    /// A batcher with nothing compiled.
    pub fn new() -> Batcher {
        Batcher::default()
    }

    fn pipeline(&mut self, device: &wgpu::Device, spec: &KernelSpec) -> Result<(), GpuError> {
        if self.pipelines.contains_key(spec) {
            return Ok(());
        }
        let start = std::time::Instant::now();
        let name = spec.name();
        let source = spec.source().map_err(|message| GpuError::Shader {
            kernel: name.clone(),
            message,
        })?;
        let bindings = spec.bindings();
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(&name),
            source: wgpu::ShaderSource::Wgsl(source.as_str().into()),
        });
        let entries: Vec<wgpu::BindGroupLayoutEntry> = bindings
            .iter()
            .map(|b| wgpu::BindGroupLayoutEntry {
                binding: b.binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage {
                        read_only: b.ty != BindingType::StorageWrite,
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(&name),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(&name),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(&name),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some(Entry::Probe.name()),
            compilation_options: Default::default(),
            cache: None,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Shader {
                kernel: name,
                message: e.to_string(),
            });
        }
        self.compiled.0 += 1;
        self.compiled.1 += start.elapsed().as_secs_f64();
        self.pipelines.insert(
            spec.clone(),
            Pipeline {
                bindings,
                layout,
                pipeline,
            },
        );
        Ok(())
    }

    /// Cast each scene's rays with the probe kernel of `spec` (which every scene must share):
    /// per scene, per ray, the AOV and the primitive id, as [`crate::gpu::renderer::Renderer::probe`]
    /// returns them.
    #[allow(clippy::type_complexity)]
    pub fn cast(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        spec: &KernelSpec,
        scenes: &[(&Prepared, &[GpuRay])],
    ) -> Result<Vec<(Vec<GpuAov>, Vec<u32>)>, GpuError> {
        self.pipeline(device, spec)?;
        let pipe = &self.pipelines[spec];
        let align = device.limits().min_storage_buffer_offset_alignment.max(16) as usize;
        // Per binding, one buffer holding every scene's data at aligned offsets.
        let mut data: HashMap<Resource, Vec<u8>> = HashMap::new();
        let mut ranges: Vec<HashMap<Resource, (u64, u64)>> = vec![HashMap::new(); scenes.len()];
        let mut out_ranges = Vec::with_capacity(scenes.len());
        let (mut aov_len, mut id_len) = (0usize, 0usize);
        for (i, (prepared, rays)) in scenes.iter().enumerate() {
            for b in &pipe.bindings {
                let bytes: &[u8] = match b.resource {
                    Resource::Rays => bytemuck::cast_slice(rays),
                    Resource::Aov | Resource::PrimIds => continue,
                    r => prepared
                        .buffers
                        .get(&r.data())
                        .map_or(&[][..], Vec::as_slice),
                };
                let buf = data.entry(b.resource).or_default();
                let at = buf.len().next_multiple_of(align);
                buf.resize(at, 0);
                buf.extend_from_slice(bytes);
                // Empty arrays are never read; a binding still needs some bytes.
                let len = bytes.len().max(16);
                buf.resize(at + len, 0);
                ranges[i].insert(b.resource, (at as u64, len as u64));
            }
            let n = rays.len().max(1);
            let a = aov_len.next_multiple_of(align);
            let d = id_len.next_multiple_of(align);
            aov_len = a + n * 16;
            id_len = d + n * 4;
            out_ranges.push(((a as u64, n as u64 * 16), (d as u64, n as u64 * 4)));
        }
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let buffers: HashMap<Resource, wgpu::Buffer> = data
            .iter()
            .map(|(&r, bytes)| {
                let size = (bytes.len() as u64).next_multiple_of(4).max(16);
                let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("fuzz-diff input"),
                    size,
                    usage: wgpu::BufferUsages::STORAGE,
                    mapped_at_creation: true,
                });
                {
                    let mut view = buffer.slice(..).get_mapped_range_mut().map_err(gpu_err)?;
                    view.slice(..bytes.len()).copy_from_slice(bytes);
                }
                buffer.unmap();
                Ok((r, buffer))
            })
            .collect::<Result<_, GpuError>>()?;
        let mk = |size: usize, usage| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("fuzz-diff output"),
                size: (size as u64).next_multiple_of(4).max(16),
                usage,
                mapped_at_creation: false,
            })
        };
        let out_usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
        let read_usage = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
        let aov = mk(aov_len, out_usage);
        let ids = mk(id_len, out_usage);
        let aov_read = mk(aov_len, read_usage);
        let ids_read = mk(id_len, read_usage);
        let groups: Vec<wgpu::BindGroup> = (0..scenes.len())
            .map(|i| {
                let entries: Vec<wgpu::BindGroupEntry> = pipe
                    .bindings
                    .iter()
                    .map(|b| {
                        let ((ao, al), (io, il)) = out_ranges[i];
                        let (buffer, offset, size) = match b.resource {
                            Resource::Aov => (&aov, ao, al),
                            Resource::PrimIds => (&ids, io, il),
                            r => {
                                let (o, l) = ranges[i][&r];
                                (&buffers[&r], o, l)
                            }
                        };
                        wgpu::BindGroupEntry {
                            binding: b.binding,
                            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                                buffer,
                                offset,
                                size: wgpu::BufferSize::new(size),
                            }),
                        }
                    })
                    .collect();
                device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("fuzz-diff scene"),
                    layout: &pipe.layout,
                    entries: &entries,
                })
            })
            .collect();
        let mut enc = device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipe.pipeline);
            let (wx, _) = Entry::Probe.workgroup();
            for (g, (_, rays)) in groups.iter().zip(scenes) {
                pass.set_bind_group(0, g, &[]);
                pass.dispatch_workgroups((rays.len() as u32).div_ceil(wx).max(1), 1, 1);
            }
        }
        enc.copy_buffer_to_buffer(&aov, 0, &aov_read, 0, aov.size());
        enc.copy_buffer_to_buffer(&ids, 0, &ids_read, 0, ids.size());
        queue.submit([enc.finish()]);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Validation(format!("fuzz-diff batch: {e}")));
        }
        let (tx, rx) = std::sync::mpsc::channel();
        for b in [&aov_read, &ids_read] {
            let tx = tx.clone();
            b.slice(..).map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
        }
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::Poll(e.to_string()))?;
        for _ in 0..2 {
            rx.recv()
                .map_err(|_| GpuError::DeviceLost("mapping abandoned".into()))?
                .map_err(gpu_err)?;
        }
        let av = aov_read
            .slice(..)
            .get_mapped_range()
            .map_err(gpu_err)?
            .to_vec();
        let iv = ids_read
            .slice(..)
            .get_mapped_range()
            .map_err(gpu_err)?
            .to_vec();
        let out = scenes
            .iter()
            .zip(&out_ranges)
            .map(|((_, rays), &((ao, _), (io, _)))| {
                let n = rays.len();
                let a: &[GpuAov] = bytemuck::cast_slice(&av[ao as usize..ao as usize + n * 16]);
                let d: &[u32] = bytemuck::cast_slice(&iv[io as usize..io as usize + n * 4]);
                (a.to_vec(), d.to_vec())
            })
            .collect();
        aov_read.unmap();
        ids_read.unmap();
        Ok(out)
    }
}

/// Counts over a run.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Tally {
    /// Executions (scenes) run.
    pub execs: u64,
    /// Rays judged.
    pub rays: u64,
    /// Rays within ε.
    pub agree: u64,
    /// Rays outside ε but explained, by reason.
    pub explained: std::collections::BTreeMap<&'static str, u64>,
    /// Failures found (each ray once).
    pub failures: Vec<(u64, u64, usize, String)>,
}

/// Cast and judge a set of cases (any counts: they are grouped by kernel here).
pub fn run_cases(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    batcher: &mut Batcher,
    cases: &[Case],
    methods: Methods,
    tally: &mut Tally,
) -> Result<(), GpuError> {
    use rayon::prelude::*;
    let prepared: Vec<(Prepared, Vec<GpuRay>)> = cases.par_iter().map(prepare).collect();
    let mut groups: HashMap<KernelSpec, Vec<usize>> = HashMap::new();
    for (i, (p, _)) in prepared.iter().enumerate() {
        groups.entry(probe_spec(p, methods)).or_default().push(i);
    }
    let mut answers: Vec<Option<(Vec<GpuAov>, Vec<u32>)>> = vec![None; cases.len()];
    let mut specs: Vec<_> = groups.into_iter().collect();
    specs.sort_by_key(|(_, v)| v[0]);
    for (spec, idx) in specs {
        let scenes: Vec<(&Prepared, &[GpuRay])> = idx
            .iter()
            .map(|&i| (&prepared[i].0, prepared[i].1.as_slice()))
            .collect();
        let out = batcher.cast(device, queue, &spec, &scenes)?;
        for (i, o) in idx.into_iter().zip(out) {
            answers[i] = Some(o);
        }
    }
    let verdicts: Vec<Vec<Verdict>> = cases
        .par_iter()
        .zip(&prepared)
        .zip(&answers)
        .map(|((case, (p, _)), ans)| {
            let (aov, ids) = ans.as_ref().expect("every case was cast");
            let reference = Reference::new(&case.scene, &p.accel);
            (0..case.probes.len())
                .map(|r| {
                    judge(
                        case,
                        &reference,
                        p.origin(),
                        r,
                        gpu_answer(case, p, aov, ids, r),
                    )
                })
                .collect()
        })
        .collect();
    for (case, vs) in cases.iter().zip(verdicts) {
        tally.execs += 1;
        for (r, v) in vs.into_iter().enumerate() {
            tally.rays += 1;
            match v {
                Verdict::Agree => tally.agree += 1,
                Verdict::Explained(why) => *tally.explained.entry(why).or_default() += 1,
                Verdict::Fail(what) => tally.failures.push((case.seed, case.index, r, what)),
            }
        }
    }
    Ok(())
}

/// What the GPU answered for ray `r` of `case`, its t back in world units (the structure's
/// frame may be scaled, [`SceneAccel::scale`]).
fn gpu_answer(case: &Case, p: &Prepared, aov: &[GpuAov], ids: &[u32], r: usize) -> GpuAnswer {
    if case.probes[r].any_hit {
        GpuAnswer::Occluded(ids[r] == 1)
    } else if ids[r] == u32::MAX {
        GpuAnswer::Closest(None)
    } else {
        GpuAnswer::Closest(Some((aov[r].t as f64 / p.accel.scale, ids[r])))
    }
}

/// Cast one case alone and judge each of its rays.
pub fn run_one(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    batcher: &mut Batcher,
    case: &Case,
) -> Result<Vec<Verdict>, GpuError> {
    Ok(cast_one(device, queue, batcher, case)?.verdicts)
}

/// One case cast alone: what the GPU answered and how each ray was judged.
struct CastOne {
    prepared: Prepared,
    aov: Vec<GpuAov>,
    ids: Vec<u32>,
    verdicts: Vec<Verdict>,
}

fn cast_one(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    batcher: &mut Batcher,
    case: &Case,
) -> Result<CastOne, GpuError> {
    let (p, rays) = prepare(case);
    let spec = probe_spec(&p, Methods::default());
    let (aov, ids) = batcher
        .cast(device, queue, &spec, &[(&p, &rays)])?
        .pop()
        .expect("one scene");
    let reference = Reference::new(&case.scene, &p.accel);
    let verdicts = (0..case.probes.len())
        .map(|r| {
            judge(
                case,
                &reference,
                p.origin(),
                r,
                gpu_answer(case, &p, &aov, &ids, r),
            )
        })
        .collect();
    Ok(CastOne {
        prepared: p,
        aov,
        ids,
        verdicts,
    })
}

/// Shrink a failing case to its failing ray and the fewest shapes that still fail: shapes are
/// dropped one at a time while ray `ray` still fails.
pub fn shrink(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    batcher: &mut Batcher,
    case: &Case,
    ray: usize,
) -> Result<Case, GpuError> {
    let mut c = case.clone();
    c.probes = vec![case.probes[ray]];
    let fails = |b: &mut Batcher, c: &Case| -> Result<bool, GpuError> {
        Ok(matches!(run_one(device, queue, b, c)?[0], Verdict::Fail(_)))
    };
    if !fails(batcher, &c)? {
        return Ok(c);
    }
    let mut i = 0;
    while i < c.scene.shapes.len() && c.scene.shapes.len() > 1 {
        let mut t = c.clone();
        t.scene.shapes.remove(i);
        if t.scene.shapes.iter().any(|s| s.geometry.kind().bounded()) && fails(batcher, &t)? {
            c = t;
        } else {
            i += 1;
        }
    }
    Ok(c)
}

fn v3(v: DVec3) -> String {
    format!("DVec3::new({:?}, {:?}, {:?})", v.x, v.y, v.z)
}

fn affine(m: &DAffine3) -> String {
    format!(
        "DAffine3 {{ matrix3: DMat3::from_cols({}, {}, {}), translation: {} }}",
        v3(m.matrix3.x_axis),
        v3(m.matrix3.y_axis),
        v3(m.matrix3.z_axis),
        v3(m.translation)
    )
}

/// A geometry as a Rust expression (f64s printed to round-trip exactly), for regression tests.
pub fn geometry_literal(g: &Geometry) -> String {
    match g {
        Geometry::Sphere { center, radius } => {
            format!(
                "Geometry::Sphere {{ center: {}, radius: {radius:?} }}",
                v3(*center)
            )
        }
        Geometry::Triangle { p, n } => format!(
            "Geometry::Triangle {{ p: [{}, {}, {}], n: {} }}",
            v3(p[0]),
            v3(p[1]),
            v3(p[2]),
            match n {
                Some(n) => format!("Some([{}, {}, {}])", v3(n[0]), v3(n[1]), v3(n[2])),
                None => "None".into(),
            }
        ),
        Geometry::Ellipsoid { to_world } => {
            format!("Geometry::Ellipsoid {{ to_world: {} }}", affine(to_world))
        }
        Geometry::Cylinder { to_world, caps } => format!(
            "Geometry::Cylinder {{ to_world: {}, caps: {caps} }}",
            affine(to_world)
        ),
        Geometry::Cone {
            to_world,
            ratio,
            caps,
        } => format!(
            "Geometry::Cone {{ to_world: {}, ratio: {ratio:?}, caps: {caps} }}",
            affine(to_world)
        ),
        Geometry::Box { to_world } => format!("Geometry::Box {{ to_world: {} }}", affine(to_world)),
        Geometry::Polygon {
            points,
            normal,
            convex,
        } => format!(
            "Geometry::Polygon {{ points: vec![{}], normal: {}, convex: {convex} }}",
            points.iter().map(|p| v3(*p)).collect::<Vec<_>>().join(", "),
            v3(*normal)
        ),
        Geometry::Plane { normal, offset } => format!(
            "Geometry::Plane {{ normal: {}, offset: {offset:?} }}",
            v3(*normal)
        ),
    }
}

/// A case as Rust source: its shapes and rays, for pasting into a regression test.
pub fn case_literal(case: &Case) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "// fuzz-diff --mode {} --seed {} execution {}",
        case.mode.name(),
        case.seed,
        case.index
    );
    let _ = writeln!(s, "let shapes = vec![");
    for sh in &case.scene.shapes {
        let _ = writeln!(s, "    {},", geometry_literal(&sh.geometry));
    }
    let _ = writeln!(s, "];");
    let _ = writeln!(s, "let probes = [");
    for p in &case.probes {
        let _ = writeln!(
            s,
            "    Probe {{ origin: {}, dir: {}, t_max: {}, any_hit: {} }},",
            v3(p.origin),
            v3(p.dir),
            if p.t_max.is_finite() {
                format!("{:?}", p.t_max)
            } else {
                "f64::INFINITY".into()
            },
            p.any_hit
        );
    }
    let _ = writeln!(s, "];");
    s
}

/// What the GPU and the reference answer for each ray of `case`, as text (for reports).
pub fn describe(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    batcher: &mut Batcher,
    case: &Case,
) -> Result<String, GpuError> {
    // One cast serves both the answers shown and the verdicts (it used to cast the case twice).
    let CastOne {
        prepared: p,
        aov,
        ids,
        verdicts,
    } = cast_one(device, queue, batcher, case)?;
    let reference = Reference::new(&case.scene, &p.accel);
    let mut s = String::new();
    for (r, pr) in case.probes.iter().enumerate() {
        let ray = as_seen(&p.accel, pr);
        if pr.any_hit {
            let _ = writeln!(
                s,
                "ray {r} (any-hit, t_max {:e}): GPU occluded {}, reference {} → {:?}",
                pr.t_max,
                ids[r] == 1,
                reference.occluded(&ray, pr.t_max),
                verdicts[r]
            );
        } else {
            let g = (ids[r] != u32::MAX)
                .then(|| (aov[r].t as f64 / p.accel.scale, ids[r], aov[r].normal));
            let w = reference
                .cast(&ray, pr.t_max)
                .map(|h| (h.t, h.prim, h.normal));
            let _ = writeln!(s, "ray {r}: GPU {g:?}, reference {w:?} → {:?}", verdicts[r]);
            let each: Vec<Option<f64>> = case
                .scene
                .shapes
                .iter()
                .map(|sh| sh.geometry.intersect(&ray, REFERENCE_METHODS))
                .collect();
            let _ = writeln!(s, "    f64 t of each primitive: {each:?}");
        }
    }
    let _ = writeln!(
        s,
        "GPU frame origin {:?}; kinds {:?}",
        p.origin(),
        case.scene
            .shapes
            .iter()
            .map(|s| s.geometry.kind())
            .collect::<Vec<Kind>>()
    );
    Ok(s)
}

/// What [`drive`] runs.
#[derive(Clone, Copy, Debug)]
pub struct DriveOptions {
    /// Seed.
    pub seed: u64,
    /// Magnitudes.
    pub mode: Mode,
    /// First execution index.
    pub start: u64,
    /// Executions to run.
    pub execs: u64,
    /// Rays per execution.
    pub rays: usize,
    /// Executions per batch (per submission, for each kernel).
    pub batch: usize,
    /// Stop once this many rays have failed (0: never).
    pub stop_after: usize,
}

impl Default for DriveOptions {
    fn default() -> Self {
        DriveOptions {
            seed: 1,
            mode: Mode::Normal,
            start: 0,
            execs: 1000,
            rays: 8,
            batch: 1024,
            stop_after: 0,
        }
    }
}

/// Run executions `start..start + execs` of `seed` in batches, calling `progress` after each
/// batch with the tally so far, the kernels compiled and the seconds spent compiling them, and
/// the seconds elapsed.
pub fn drive(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    batcher: &mut Batcher,
    opts: &DriveOptions,
    mut progress: impl FnMut(&Tally, (usize, f64), f64),
) -> Result<Tally, GpuError> {
    use rayon::prelude::*;
    let start = std::time::Instant::now();
    let mut tally = Tally::default();
    let end = opts.start + opts.execs;
    let mut i = opts.start;
    while i < end {
        let n = (end - i).min(opts.batch.max(1) as u64);
        let cases: Vec<Case> = (i..i + n)
            .into_par_iter()
            .map(|k| generate(opts.seed, k, opts.mode, opts.rays))
            .collect();
        run_cases(
            device,
            queue,
            batcher,
            &cases,
            Methods::default(),
            &mut tally,
        )?;
        i += n;
        progress(&tally, batcher.compiled, start.elapsed().as_secs_f64());
        if opts.stop_after > 0 && tally.failures.len() >= opts.stop_after {
            break;
        }
    }
    Ok(tally)
}
