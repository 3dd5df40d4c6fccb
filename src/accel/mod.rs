//! Acceleration structures: what finds, among the scene's bounded primitives, the ones a ray may
//! hit, on the GPU and in the f64 reference.
//!
//! Four structures, one submodule each, all behind [`Accel`]:
//!
//! | module | structure | references per primitive |
//! |---|---|---|
//! | [`bvh`] | binary BVH, binned SAH (the default) | exactly 1 |
//! | [`grid`] | uniform grid, 3D-DDA (Amanatides & Woo 1987) | ≥ 1 |
//! | [`octree`] | adaptive octree, ordered front-to-back stack | ≥ 1 |
//! | [`kdtree`] | axis-aligned BSP (kd-tree), SAH with perfect splits (Wald & Havran 2006) | ≥ 1 |
//!
//! Each module holds its builder (f64, on the CPU), its flat GPU layout (`#[repr(C)]` Pod structs
//! whose offsets a test checks against the WGSL twins in `shaders/accel/<name>.wgsl`), and its
//! f64 traversal, which the CPU reference walks so that every structure's traversal is diffed
//! against brute force.
//!
//! # Slots and references
//!
//! The GPU keeps every primitive kind's array in *slot* order, and a structure names primitives
//! by slot. [`Accel::order`] maps slots to input primitives (every primitive exactly once). A
//! BVH's leaves are runs of consecutive slots; the spatial partitions (grid, octree, kd-tree)
//! reference a primitive from every cell its shape overlaps, through one slot list (`refs`).
//!
//! # The WGSL contract
//!
//! `shaders/accel/<name>.wgsl` declares its node struct with `alias AccelNode = …;` (the element
//! of the `nodes` binding) and, where it has one, `alias AccelHeader = …;` (the `accel` binding),
//! and defines
//!
//! ```text
//! fn accel_trace(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit: Hit) -> Hit
//! fn accel_occluded(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> bool
//! ```
//!
//! `accel_trace` returns the closest hit nearer than `hit.t` (or `hit` itself), `accel_occluded`
//! whether any primitive is hit nearer than `t_max`, stopping at the first. Both test primitives
//! only through `closer(slot, o, d, &hit) -> bool` (from `shaders/trace.wgsl`: it calls the
//! generated `intersect_slot`, counts the test and keeps the nearer hit) and count their steps in
//! `cost_steps` inside `// #if COST` blocks. `shaders/trace.wgsl` wraps
//! them into the `trace` and `occluded` queries that entry points call.

pub mod bvh;
pub mod grid;
pub mod kdtree;
pub mod octree;

use crate::geom::{Aabb, Ray};
use crate::scene::{Kind, Scene};
use glam::DVec3;
use std::fmt;
use std::time::Instant;

/// Which acceleration structure.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum AccelKind {
    /// Binary bounding volume hierarchy, binned SAH.
    #[default]
    Bvh,
    /// Uniform grid of voxels.
    Grid,
    /// Adaptive octree.
    Octree,
    /// Axis-aligned BSP tree (kd-tree) with the surface area heuristic.
    Kdtree,
}

impl AccelKind {
    /// Every structure, in menu order.
    pub const ALL: [AccelKind; 4] = [
        AccelKind::Bvh,
        AccelKind::Grid,
        AccelKind::Octree,
        AccelKind::Kdtree,
    ];

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            AccelKind::Bvh => "bvh",
            AccelKind::Grid => "grid",
            AccelKind::Octree => "octree",
            AccelKind::Kdtree => "kdtree",
        }
    }

    /// A one-line description, for menus and reports.
    pub fn describe(self) -> &'static str {
        match self {
            AccelKind::Bvh => "BVH (binned SAH)",
            AccelKind::Grid => "uniform grid (3D-DDA)",
            AccelKind::Octree => "octree (front-to-back)",
            AccelKind::Kdtree => "kd-tree (SAH, perfect splits)",
        }
    }

    /// The GPU buffers its traversal reads.
    pub fn buffers(self) -> &'static [AccelBuffer] {
        match self {
            AccelKind::Bvh => &[AccelBuffer::Nodes],
            _ => &[AccelBuffer::Nodes, AccelBuffer::Refs, AccelBuffer::Header],
        }
    }

    /// Its traversal module, `shaders/accel/<name>.wgsl`, as listed in the kernel's modules.
    pub fn module(self) -> &'static str {
        match self {
            AccelKind::Bvh => "accel/bvh.wgsl",
            AccelKind::Grid => "accel/grid.wgsl",
            AccelKind::Octree => "accel/octree.wgsl",
            AccelKind::Kdtree => "accel/kdtree.wgsl",
        }
    }
}

impl fmt::Display for AccelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The buffers a structure hands the GPU; each is bound only by kernels of structures that
/// have it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum AccelBuffer {
    /// `array<AccelNode>`: the nodes or cells.
    Nodes,
    /// `array<u32>`: slot lists of cells or leaves (spatial partitions only).
    Refs,
    /// One `AccelHeader` struct: the grid's or tree's frame (bounds, resolution).
    Header,
}

/// What a structure is built from: the primitives' bounds and an exact overlap test.
pub struct Input<'a> {
    /// Conservative bounds of each primitive (already padded for f32 rounding).
    pub bounds: &'a [Aabb],
    /// Whether primitive `i`'s shape meets the closed box (not just its bounds): spatial
    /// partitions reference a primitive only from the cells it really overlaps. It must be
    /// conservative (never false where the shape, rounded to f32, touches the box).
    pub overlaps: &'a (dyn Fn(usize, &Aabb) -> bool + Sync),
    /// The bounds of the part of primitive `i` inside the box ("perfect splits" for the
    /// kd-tree's SAH); conservative (may be larger than that part, never smaller), and empty
    /// where the primitive misses the box.
    pub clip: &'a (dyn Fn(usize, &Aabb) -> Aabb + Sync),
}

impl Input<'_> {
    /// Bounds of all primitives.
    pub fn scene_bounds(&self) -> Aabb {
        self.bounds.iter().fold(Aabb::EMPTY, |a, b| a.union(b))
    }
}

/// Tunable build parameters, with defaults chosen by measurement (see each module).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct BuildParams {
    /// Uniform grid: cells per primitive, D in Woo's rule (cells = D · N, shaped like the scene
    /// bounds).
    pub grid_density: f64,
    /// Cap on references per primitive for the spatial partitions: a build that would exceed
    /// `max_refs_per_prim · N` references stops refining and warns.
    pub max_refs_per_prim: f64,
    /// BVH: most primitives in a leaf where a split can separate them (the SAH picks leaves
    /// below that size).
    pub bvh_max_leaf: usize,
}

impl Default for BuildParams {
    fn default() -> Self {
        BuildParams {
            grid_density: grid::DEFAULT_DENSITY,
            max_refs_per_prim: 16.0,
            bvh_max_leaf: bvh::MAX_LEAF_SIZE,
        }
    }
}

/// Figures that describe a built structure, the same for every kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct AccelStats {
    /// Nodes (trees) or cells (grid).
    pub nodes: usize,
    /// Leaves (trees) or cells holding at least one reference (grid).
    pub leaves: usize,
    /// Leaves or cells holding no primitive.
    pub empty_leaves: usize,
    /// Deepest leaf level, root = 0 (0 for the grid).
    pub depth: usize,
    /// Largest leaf or cell, in references.
    pub max_leaf_size: usize,
    /// Primitive references in all leaves or cells.
    pub refs: usize,
    /// `refs` per primitive (1 for the BVH).
    pub refs_per_prim: f64,
    /// Cells per axis (grid only).
    pub resolution: Option<[u32; 3]>,
    /// Bytes of the structure's GPU buffers.
    pub gpu_bytes: usize,
    /// Expected traversal steps of a ray through the scene bounds, from surface-area
    /// probabilities (a node or cell is entered with probability area / root area).
    pub expected_steps: f64,
    /// Expected primitive tests of the same ray.
    pub expected_tests: f64,
    /// The BVH's surface area heuristic cost: for a ray through the root's box, the expected
    /// node visits (each weighted by [`bvh::TRAVERSAL_COST`]) plus primitive tests, the
    /// figure the builder minimises; `None` for the other structures.
    pub sah_cost: Option<f64>,
    /// Whether the build stopped refining at a cap on depth or references.
    pub capped: bool,
}

/// The outcome of testing one primitive: `Some(t)` where it is hit at 0 < t < the given limit.
pub type PrimTest<'a> = dyn FnMut(u32, f64) -> Option<f64> + 'a;

/// A built acceleration structure.
pub trait Accel: Send + Sync + fmt::Debug {
    /// Which structure this is.
    fn kind(&self) -> AccelKind;

    /// Slot → input primitive index; a permutation of the input.
    fn order(&self) -> &[u32];

    /// Its GPU buffers, as bytes in the layout of `shaders/accel/<name>.wgsl`.
    fn gpu_buffers(&self) -> Vec<(AccelBuffer, Vec<u8>)>;

    /// Entries the WGSL traversal stack needs for this structure (≥ 1).
    fn stack_size(&self) -> u32;

    /// Its figures.
    fn stats(&self) -> AccelStats;

    /// What the build had to give up (caps reached), for the user.
    fn warnings(&self) -> Vec<String>;

    /// The closest primitive hit nearer than `t_max`, as (t, slot): the f64 twin of
    /// `accel_trace`. `test(slot, t_limit)` intersects one primitive.
    fn closest(&self, ray: &Ray, t_max: f64, test: &mut PrimTest) -> Option<(f64, u32)>;

    /// Whether some primitive is hit nearer than `t_max`: the f64 twin of `accel_occluded`.
    fn occluded(&self, ray: &Ray, t_max: f64, test: &mut PrimTest) -> bool;

    /// Every leaf or cell with its box and the slots it references, for invariant checks
    /// (every primitive reachable from each cell it overlaps, and from no other).
    fn leaves(&self) -> Vec<(Aabb, Vec<u32>)>;
}

/// Build the structure `kind` over `input`.
pub fn build(kind: AccelKind, input: &Input, params: &BuildParams) -> Box<dyn Accel> {
    match kind {
        AccelKind::Bvh => Box::new(bvh::Bvh::build_with(input.bounds, params.bvh_max_leaf)),
        AccelKind::Grid => Box::new(grid::Grid::build(input, params)),
        AccelKind::Octree => Box::new(octree::Octree::build(input, params)),
        AccelKind::Kdtree => Box::new(kdtree::KdTree::build(input, params)),
    }
}

/// Which structure to build: one by name, or `auto`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum AccelChoice {
    /// Binary BVH.
    #[default]
    Bvh,
    /// Uniform grid.
    Grid,
    /// Octree.
    Octree,
    /// kd-tree.
    Kdtree,
    /// The structure with the lowest estimated cost (see [`auto_cost`]).
    Auto,
}

impl AccelChoice {
    /// The structure named, or `None` for `auto`.
    pub fn kind(self) -> Option<AccelKind> {
        match self {
            AccelChoice::Bvh => Some(AccelKind::Bvh),
            AccelChoice::Grid => Some(AccelKind::Grid),
            AccelChoice::Octree => Some(AccelKind::Octree),
            AccelChoice::Kdtree => Some(AccelKind::Kdtree),
            AccelChoice::Auto => None,
        }
    }
}

impl From<AccelKind> for AccelChoice {
    fn from(k: AccelKind) -> Self {
        match k {
            AccelKind::Bvh => AccelChoice::Bvh,
            AccelKind::Grid => AccelChoice::Grid,
            AccelKind::Octree => AccelChoice::Octree,
            AccelKind::Kdtree => AccelChoice::Kdtree,
        }
    }
}

/// Cost of one traversal step of each structure, in units of one primitive test, for
/// [`auto_cost`]. A BVH step tests two child boxes; a grid step is one DDA increment; an octree
/// step orders up to four children; a kd-tree step is one plane test.
pub fn step_cost(kind: AccelKind) -> f64 {
    match kind {
        AccelKind::Bvh => 1.0,
        AccelKind::Grid => 0.5,
        AccelKind::Octree => 1.0,
        AccelKind::Kdtree => 0.5,
    }
}

/// The estimated cost of a ray through the scene bounds: expected steps × [`step_cost`] +
/// expected primitive tests, from the structure's surface-area figures. Made without rendering.
pub fn auto_cost(kind: AccelKind, stats: &AccelStats) -> f64 {
    step_cost(kind) * stats.expected_steps + stats.expected_tests
}

/// What `auto` weighed and picked.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AutoReport {
    /// The structure picked.
    pub picked: AccelKind,
    /// Per structure: estimated cost per ray ([`auto_cost`]) and build time in ms.
    pub candidates: Vec<AutoCandidate>,
}

/// One structure `auto` considered.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct AutoCandidate {
    /// The structure.
    pub kind: AccelKind,
    /// Its estimated cost per ray, in primitive tests.
    pub cost: f64,
    /// Its build time in ms.
    pub build_ms: f64,
}

impl AutoReport {
    /// One line saying what was picked and why.
    pub fn reason(&self) -> String {
        let mut c = self.candidates.clone();
        c.sort_by(|a, b| a.cost.total_cmp(&b.cost));
        let list: Vec<String> = c
            .iter()
            .map(|c| format!("{} {:.1}", c.kind, c.cost))
            .collect();
        format!(
            "auto picked {}: lowest estimated cost per ray (primitive tests + weighted steps: {})",
            self.picked,
            list.join(", ")
        )
    }
}

/// Widen a curved primitive's bounds by a relative hair, so that the f32 surface (rounded
/// centre, radius, matrix) cannot poke out of its f64 box.
pub fn pad(b: Aabb) -> Aabb {
    if b.is_empty() {
        return b;
    }
    let e = b.diagonal().max_element() * 1e-6 + b.min.abs().max(b.max.abs()).max_element() * 1e-7;
    Aabb::new(b.min - DVec3::splat(e), b.max + DVec3::splat(e))
}

/// A scene's structure over its bounded primitives, with the map from slots to the scene.
#[derive(Debug)]
pub struct SceneAccel {
    /// The structure; its input primitives are `prims`.
    pub accel: Box<dyn Accel>,
    /// Slot → scene primitive index, for the bounded primitives (slots `0..prims.len()`).
    pub prims: Vec<u32>,
    /// Scene indices of the unbounded primitives (planes), which take the slots after.
    pub unbounded: Vec<u32>,
    /// Bounds of the bounded primitives, in the structure's frame (world − `origin`).
    pub bounds: Aabb,
    /// Wall time of the build (of the picked structure, for `auto`).
    pub build_ms: f64,
    /// What `auto` weighed, where it chose.
    pub auto: Option<AutoReport>,
    /// The world point the structure's coordinates are measured from: it was built over the
    /// scene moved by −`origin` ([`crate::precision`]), and rays walk it from `o − origin`.
    pub origin: DVec3,
    /// The power of two the moved scene was scaled by, so that its extent is near 1 in the
    /// structure's frame: 1 for every scene of ordinary size (within 2⁻²⁰..2²⁰ of the origin),
    /// so that those pack bit for bit as the file has them. Scaling by a power of two is exact
    /// in f64 and f32 alike (while nothing overflows or goes subnormal), so it moves a huge or
    /// tiny scene into f32's range without costing a bit of precision: a point p is at
    /// `(p − origin) · scale` there, and a ray's t is `t · scale` along a unit direction.
    pub scale: f64,
}

impl SceneAccel {
    /// Build the chosen structure over `scene`'s bounded primitives.
    pub fn build(scene: &Scene, choice: AccelChoice, params: &BuildParams) -> SceneAccel {
        let mut ids = Vec::new();
        let mut bounds = Vec::new();
        let mut unbounded = Vec::new();
        for (i, s) in scene.shapes.iter().enumerate() {
            let kind = s.geometry.kind();
            if !kind.bounded() {
                unbounded.push(i as u32);
                continue;
            }
            ids.push(i as u32);
            let b = s.geometry.bounds();
            // Flat primitives are rounded to f32 vertex by vertex, and their boxes are rounded
            // outwards by the flattening; curved ones need the pad.
            let flat = matches!(kind, Kind::Triangle | Kind::ConvexPolygon | Kind::Polygon);
            bounds.push(if flat { b } else { pad(b) });
        }
        // Cells are widened by the same hair as curved bounds, so that a shape whose f32 copy
        // reaches a hair past a cell boundary is still referenced there.
        let overlaps =
            |i: usize, b: &Aabb| scene.shapes[ids[i] as usize].geometry.overlaps(&pad(*b));
        // Clipped bounds, for the kd-tree, whose split planes are f32 values: a flat shape's f32
        // vertices round to the nearest f32 and so never cross a plane its f64 vertices do not
        // (no pad, which would make every vertex shared with a neighbour straddle); a curved
        // one is padded as its bounds are.
        let clip = |i: usize, b: &Aabb| {
            let shape = &scene.shapes[ids[i] as usize].geometry;
            if matches!(
                shape.kind(),
                Kind::Triangle | Kind::ConvexPolygon | Kind::Polygon
            ) {
                shape.clip_bounds(b)
            } else {
                pad(shape.clip_bounds(b)).intersection(b)
            }
        };
        let input = Input {
            bounds: &bounds,
            overlaps: &overlaps,
            clip: &clip,
        };
        let timed = |kind: AccelKind| {
            let start = Instant::now();
            let a = build(kind, &input, params);
            (a, start.elapsed().as_secs_f64() * 1e3)
        };
        let (accel, build_ms, auto) = match choice.kind() {
            Some(kind) => {
                let (a, ms) = timed(kind);
                (a, ms, None)
            }
            None => {
                let mut built: Vec<(Box<dyn Accel>, f64)> =
                    AccelKind::ALL.into_iter().map(timed).collect();
                let candidates: Vec<AutoCandidate> = built
                    .iter()
                    .map(|(a, ms)| AutoCandidate {
                        kind: a.kind(),
                        cost: auto_cost(a.kind(), &a.stats()),
                        build_ms: *ms,
                    })
                    .collect();
                let best = (0..candidates.len())
                    .min_by(|&a, &b| candidates[a].cost.total_cmp(&candidates[b].cost))
                    .expect("at least one structure");
                let (a, ms) = built.swap_remove(best);
                let report = AutoReport {
                    picked: a.kind(),
                    candidates,
                };
                (a, ms, Some(report))
            }
        };
        let prims = accel.order().iter().map(|&i| ids[i as usize]).collect();
        SceneAccel {
            accel,
            prims,
            unbounded,
            bounds: bounds.iter().fold(Aabb::EMPTY, |a, b| a.union(b)),
            build_ms,
            auto,
            origin: DVec3::ZERO,
            scale: 1.0,
        }
    }

    /// Build over `scene` moved by −`origin` (see [`crate::precision`]); also returns the moved
    /// scene, which is what the GPU arrays are packed from.
    pub fn build_at<'a>(
        scene: &'a Scene,
        choice: AccelChoice,
        params: &BuildParams,
        origin: DVec3,
    ) -> (SceneAccel, std::borrow::Cow<'a, Scene>) {
        let scale = frame_scale(scene, origin);
        let moved = if origin == DVec3::ZERO && scale == 1.0 {
            std::borrow::Cow::Borrowed(scene)
        } else {
            let mut m = scene.translated(-origin);
            if scale != 1.0 {
                m.scale(scale);
            }
            std::borrow::Cow::Owned(m)
        };
        let mut accel = SceneAccel::build(&moved, choice, params);
        accel.origin = origin;
        accel.scale = scale;
        (accel, moved)
    }

    /// A world point in the structure's frame: `(p − origin) · scale`.
    pub fn to_frame(&self, p: DVec3) -> DVec3 {
        (p - self.origin) * self.scale
    }

    /// A point of the structure's frame in world coordinates.
    pub fn to_world(&self, p: DVec3) -> DVec3 {
        p / self.scale + self.origin
    }

    /// Slot → scene primitive index for every slot: the bounded ones, then the planes.
    pub fn slots(&self) -> impl Iterator<Item = u32> + '_ {
        self.prims.iter().chain(&self.unbounded).copied()
    }

    /// The kind of the structure.
    pub fn kind(&self) -> AccelKind {
        self.accel.kind()
    }
}

/// The power of two that brings `scene`, moved by −`origin`, to an extent near 1, or 1 when
/// its largest coordinate there already lies within 2⁻²⁰..2²⁰ (see [`SceneAccel::scale`]).
pub fn frame_scale(scene: &Scene, origin: DVec3) -> f64 {
    let b = scene.bounds();
    if b.is_empty() {
        return 1.0;
    }
    let reach = (b.min - origin)
        .abs()
        .max((b.max - origin).abs())
        .max_element();
    if !(reach.is_finite() && reach > 0.0) {
        return 1.0;
    }
    let e = reach.log2().round();
    if e.abs() <= 20.0 { 1.0 } else { (-e).exp2() }
}

#[cfg(test)]
pub(crate) mod testing {
    //! Checks every structure must pass, shared by the modules' tests.

    use super::*;
    use glam::DVec3;
    use rand::{RngExt, SeedableRng};

    /// Random small boxes standing in for primitives (a primitive *is* its box here, so the
    /// exact overlap test is box overlap and brute force is a slab test per box).
    pub fn random_boxes(n: usize, seed: u64, spread: f64) -> Vec<Aabb> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let c = DVec3::new(rng.random(), rng.random(), rng.random()) * spread;
                let h = DVec3::new(rng.random(), rng.random(), rng.random()) * 0.5;
                Aabb::new(c - h, c + h)
            })
            .collect()
    }

    /// Box `a` meets the interior of `cell` (touching its boundary is not enough).
    pub fn box_overlap_open(a: &Aabb, cell: &Aabb) -> bool {
        a.min.cmplt(cell.max).all() && cell.min.cmplt(a.max).all()
    }

    /// Rays from outside and inside the boxes, axis-parallel with ±0 components, and starting on
    /// coordinates the structures may use as cell or node boundaries (integers and halves of
    /// the spread).
    pub fn random_rays(n: usize, seed: u64, spread: f64) -> Vec<Ray> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut rays = Vec::new();
        for i in 0..n {
            let inside = DVec3::new(rng.random(), rng.random(), rng.random()) * spread;
            let outside = DVec3::new(rng.random(), rng.random(), rng.random()) * spread * 3.0
                - DVec3::splat(spread);
            let mut d = DVec3::new(rng.random(), rng.random(), rng.random()) * 2.0 - DVec3::ONE;
            let origin = match i % 4 {
                0 => inside,
                1 => outside,
                // On a boundary-like plane: a coordinate rounded to a multiple of spread / 8.
                2 => {
                    let mut o = inside;
                    let a = i % 3;
                    o[a] = (o[a] * 8.0 / spread).round() * spread / 8.0;
                    o
                }
                _ => inside,
            };
            if i % 4 == 3 {
                // Axis-parallel, with the other components +0 or −0.
                let a = rng.random_range(0..3usize);
                let s = |b: bool| if b { 0.0 } else { -0.0 };
                d = DVec3::new(s(rng.random()), s(rng.random()), s(rng.random()));
                d[a] = if rng.random() { 1.0 } else { -1.0 };
            }
            rays.push(Ray::new(origin, d.normalize_or(DVec3::X)));
        }
        rays
    }

    /// Brute force over boxes-as-primitives: closest entry distance t > 0 (a box the ray starts
    /// in is hit at its exit, like a closed primitive seen from inside).
    pub fn box_hit(b: &Aabb, ray: &Ray, t_max: f64) -> Option<f64> {
        let mut t0 = f64::NEG_INFINITY;
        let mut t1 = f64::INFINITY;
        for a in 0..3 {
            if ray.dir[a] == 0.0 {
                if ray.origin[a] < b.min[a] || ray.origin[a] > b.max[a] {
                    return None;
                }
                continue;
            }
            let n = (b.min[a] - ray.origin[a]) * ray.inv_dir[a];
            let f = (b.max[a] - ray.origin[a]) * ray.inv_dir[a];
            t0 = t0.max(n.min(f));
            t1 = t1.min(n.max(f));
        }
        if t0 > t1 {
            return None;
        }
        let t = if t0 > 0.0 { t0 } else { t1 };
        (t > 0.0 && t < t_max).then_some(t)
    }

    /// `accel`'s closest and any-hit answers equal brute force on random rays; returns how many
    /// rays hit something (so callers can check the test was not vacuous).
    pub fn check_against_brute_force(accel: &dyn Accel, boxes: &[Aabb], rays: &[Ray]) -> usize {
        let order = accel.order();
        let mut hits = 0;
        for (i, ray) in rays.iter().enumerate() {
            let brute = boxes
                .iter()
                .enumerate()
                .filter_map(|(p, b)| box_hit(b, ray, f64::INFINITY).map(|t| (t, p as u32)))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let mut test =
                |slot: u32, t_max: f64| box_hit(&boxes[order[slot as usize] as usize], ray, t_max);
            let got = accel
                .closest(ray, f64::INFINITY, &mut test)
                .map(|(t, slot)| (t, order[slot as usize]));
            match (brute, got) {
                (None, None) => {}
                (Some((tb, _)), Some((tg, _))) => {
                    assert!(
                        (tb - tg).abs() <= 1e-12 * tb.max(1.0),
                        "ray {i}: t {tg} vs brute force {tb}"
                    );
                    hits += 1;
                }
                _ => panic!("ray {i} {ray:?}: {:?} vs brute force {brute:?}", got),
            }
            // Any hit, with limits below, at and above the closest hit.
            let limits = match brute {
                Some((t, _)) => vec![t * 0.5, t, t * 1.5],
                None => vec![1e3],
            };
            for t_max in limits {
                let want = boxes.iter().any(|b| box_hit(b, ray, t_max).is_some());
                let mut test = |slot: u32, t_lim: f64| {
                    box_hit(&boxes[order[slot as usize] as usize], ray, t_lim)
                };
                assert_eq!(
                    accel.occluded(ray, t_max, &mut test),
                    want,
                    "ray {i}, t_max {t_max}"
                );
            }
        }
        hits
    }

    /// Every slot once in the order; every leaf references exactly the primitives whose box
    /// overlaps the leaf's box (so each is reachable from every cell it overlaps, and from no
    /// other). Trees whose leaves are not cells of a partition (the BVH) skip the second part.
    pub fn check_references(accel: &dyn Accel, boxes: &[Aabb], partition: bool) {
        let order = accel.order();
        let mut seen = vec![0u32; boxes.len()];
        for &p in order {
            seen[p as usize] += 1;
        }
        assert!(seen.iter().all(|&s| s == 1), "order is not a permutation");
        let stats = accel.stats();
        let mut refs = 0;
        for (cell, slots) in accel.leaves() {
            refs += slots.len();
            if !partition {
                continue;
            }
            let mut got: Vec<u32> = slots.iter().map(|&s| order[s as usize]).collect();
            got.sort_unstable();
            let before = got.len();
            got.dedup();
            assert_eq!(before, got.len(), "a cell references a primitive twice");
            // Required: every primitive overlapping the cell's interior. Allowed: those that
            // only touch its boundary (a builder may give a primitive lying in a split plane to
            // either side).
            let inner = |p: &u32| box_overlap_open(&boxes[*p as usize], &cell);
            let closed = |p: &u32| boxes[*p as usize].overlaps(&cell);
            for p in (0..boxes.len() as u32).filter(inner) {
                assert!(
                    got.binary_search(&p).is_ok(),
                    "cell {cell:?} misses primitive {p}"
                );
            }
            for p in &got {
                assert!(
                    closed(p),
                    "cell {cell:?} references primitive {p}, which it does not touch"
                );
            }
        }
        assert_eq!(refs, stats.refs);
    }
}
