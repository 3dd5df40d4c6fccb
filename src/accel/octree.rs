//! Adaptive octree: a cube over the scene split at its centre into eight octants wherever it
//! holds too many primitives, flattened into the 32-byte nodes the GPU walks front to back
//! (`shaders/accel/octree.wgsl`) with an ordered stack.
//!
//! # The root is a cube on an f32-exact grid
//!
//! The root is a cube, not the scene's box: cubic cells stay cubic at every depth, so a flat or
//! long scene is not cut along its thin axis (where every primitive spans both halves and each
//! such split would double its references) — a cube's extra levels over a flat scene are empty
//! octants, which the child mask skips for free. Its edge is a power of two and its corner a
//! multiple of the finest cell edge, so every cell boundary at every depth the build may reach
//! is an exact f32 number: the GPU reads the very planes the builder used (no rounding of the
//! node boxes, mid-planes computed exactly as `lo + size / 2`), and the f64 traversal, which
//! walks the same flat nodes, sees the same boxes. Where the scene lies so far from the origin
//! that f32 cannot resolve deeper cells, the depth limit shrinks accordingly (and the build
//! says so in its warnings when it matters).
//!
//! # Build rules
//!
//! A node is split into its eight octants while it holds more than `leaf_size` references, lies
//! above the depth limit, and the split pays by the surface-area model (below). A primitive
//! goes into every octant its shape overlaps (`Input::overlaps`, exact); octants whose padded
//! box its bounds miss are rejected without the exact test, and a primitive whose bounds meet
//! only one octant goes there without it (its part inside the node lies in that octant). The
//! build runs level by level: the octants of a level's nodes are computed in parallel (and
//! within a node in parallel chunks for large nodes), then the splits are committed in node
//! order while the total number of references stays within `max_refs_per_prim · N`. Splits that
//! would exceed it are not made (the node becomes a leaf and the build is `capped`), so the
//! result does not depend on thread timing.
//!
//! A split is also refused where it does not pay: an octant's area is a quarter of its
//! parent's, so a ray through the node is expected to make `(k · step + Σ nᵢ) / 4` steps and
//! tests in its `k` non-empty octants instead of `n` tests (step = [`super::step_cost`]). A split
//! that does not lower that only copies references — identical or mutually overlapping
//! primitives that no plane separates — and would run into the reference cap for nothing. With
//! the default leaf size it fires rarely on real scenes (it leaves a few leaves of 9–10 in
//! `gears.nff` and `rotated-boxes.ray`).
//!
//! # Traversal and its stack bound
//!
//! Both traversals (WGSL and the f64 twin in [`Octree::walk`]) compute, at an interior node with
//! ray interval `[t0, t1]`, the ray's crossings of the three mid-planes within `(t0, t1)`; the
//! octant holding the ray at `t0` and those crossings give the ≤ 4 octants the ray passes, in
//! order, each with its own interval. Skipping empty octants (child mask) and those entered
//! beyond the closest hit, the walk enters the nearest at once and pushes the others farthest
//! first; at a leaf, or where no octant is left, it pops the next node. A leaf's hit ends the
//! walk once it lies within the leaf (`t ≤ t1`, widened for rounding); otherwise the closest
//! hit so far is kept and the walk goes on.
//!
//! Stack bound, `3 · depth` ([`Octree::stack_size`]; `depth` is the deepest leaf's level):
//! entries are pushed only while the walk stands at a node of depth ℓ with nothing deeper than ℓ
//! on the stack, and they are of depth ℓ + 1, so the stack is ordered by depth (top = deepest).
//! When the walk arrives at a node of depth ℓ the stack holds at most 3 entries of each depth
//! 1..=ℓ and none deeper: true at the root (empty); processing the node pushes ≤ 3 entries of
//! depth ℓ + 1 (of ≤ 4 octants, the one entered is not pushed) before entering one of depth
//! ℓ + 1; a pop of depth m leaves nothing deeper than m and at most 3 of each depth up to m.
//! Entries are never deeper than `depth`, so there are at most `3 · depth ≤ 3 · MAX_DEPTH ≤
//! MAX_STACK` of them. The same ordering makes entry distances non-decreasing from the top
//! down (a node's octant intervals partition its own interval, which ends where the entry
//! below it starts), so a popped entry that starts beyond the closest hit ends the walk.
//!
//! # Cost model
//!
//! `expected_steps` = Σ over stored nodes of `area(node ∩ S) / area(S)` and `expected_tests` =
//! Σ over leaves of `area(leaf ∩ S) / area(S) · refs`, with S the scene's bounds: the chance
//! that a ray through S crosses a node's part inside S (nested convex sets, Cauchy–Crofton),
//! the measure every structure shares. Empty octants are never visited and count nothing.

use super::{
    Accel, AccelBuffer, AccelKind, AccelStats, BuildParams, Input, PrimTest, pad, step_cost,
};
use crate::geom::{Aabb, Ray};
use bytemuck::{Pod, Zeroable};
use glam::DVec3;
use rayon::prelude::*;

/// The deepest level a node may sit at (root = 0). Twenty halvings make cells a millionth of
/// the root's edge, finer than the cell padding of the overlap test resolves at that scale,
/// and the traversal stack then needs `3 · 20 = 60` entries.
pub const MAX_DEPTH: usize = 20;
const _: () = assert!(3 * MAX_DEPTH <= crate::gpu::kernel::MAX_STACK as usize);

/// Leaves hold at most this many references unless a cap or the cost rule stops the split.
///
/// Measured with the `report` test: smaller leaves lower the surface-area cost somewhat (random
/// boxes: 77 at 2, 92 at 8, 129 at 16 expected steps + tests), but triangle meshes then run
/// into the reference cap (`spot.obj` and `gears.nff` reach 16 references per primitive at
/// leaf size 4, against 5.6 and 9.4 at 8). Eight is the smallest that stays clear of the cap on
/// the scenes measured.
pub const LEAF_SIZE: usize = 8;

/// Bits of an f32 significand: integers up to 2²⁴ are exact.
const F32_SIGNIFICAND: i32 = 24;

/// Smallest positive normal f32 exponent: cell edges stay above the subnormals, which GPUs
/// may flush to zero.
const F32_MIN_EXP: i32 = -126;

/// Nodes with at least this many references are split into octants on several threads.
const PARALLEL_THRESHOLD: usize = 4096;

/// References per chunk of a large node's octant classification.
const PARALLEL_CHUNK: usize = 16384;

/// A level's nodes are classified in batches of about this many references, so that the
/// octant lists of the splits a cap then refuses never take more memory than this (times 8).
const BATCH_REFS: usize = 1 << 20;

/// Widening of a leaf's exit distance in the f64 traversal, the f64 counterpart of WGSL's
/// SLAB_ROBUST (1 + 2γ(3) with f64's unit roundoff).
const SLAB_ROBUST_F64: f64 = 1.0 + 4.0 * f64::EPSILON;

/// What shapes the tree: leaf size, depth limit, reference cap.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OctreeParams {
    /// A node holding more references than this is split (if the depth, the cap and the cost
    /// rule allow).
    pub leaf_size: usize,
    /// Deepest level (clamped to [`MAX_DEPTH`], and lower where f32 cannot resolve the cells).
    pub max_depth: usize,
    /// Refinement stops where the total references would exceed this many per primitive.
    pub max_refs_per_prim: f64,
}

impl OctreeParams {
    /// The defaults, with the reference cap of `params`.
    pub fn new(params: &BuildParams) -> OctreeParams {
        OctreeParams {
            leaf_size: LEAF_SIZE,
            max_depth: MAX_DEPTH,
            max_refs_per_prim: params.max_refs_per_prim,
        }
    }
}

/// A node of the flattened tree, as the kernel reads it. Kept in sync with `OctreeNode` in
/// `shaders/accel/octree.wgsl`.
///
/// The root is node 0. An interior node's stored children (its non-empty octants) are
/// consecutive, in octant order, from `first`; octant `c` (bit 0: upper half in x, bit 1: in y,
/// bit 2: in z) is node `first + popcount(mask & ((1 << c) - 1))` where `mask` has bit `c` set.
///
/// | field | interior node | leaf |
/// |---|---|---|
/// | `lo`, `size` | the node's cube: corner and edge, exact f32 | the same |
/// | `first` | index of its first stored child | first entry of its slot list in `refs` |
/// | `count` | 0 | number of slots (`refs[first .. first + count]`) |
/// | `mask` | bit `c` set where octant `c` holds anything (≥ 1 bit) | 0 |
/// | `pad` | 0 | 0 |
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct FlatNode {
    /// Smallest corner of the node's cube.
    pub lo: [f32; 3],
    /// Edge length of the cube.
    pub size: f32,
    /// First child (interior) or first entry in `refs` (leaf).
    pub first: u32,
    /// Slots in the leaf; 0 for interior nodes.
    pub count: u32,
    /// Non-empty octants of an interior node; 0 marks a leaf.
    pub mask: u32,
    /// Keeps the struct in 16-byte rows.
    pub pad: u32,
}
const _: () = assert!(size_of::<FlatNode>() == 32);

/// The tree's frame, as the kernel reads it. Kept in sync with `OctreeHeader` in
/// `shaders/accel/octree.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Header {
    /// Smallest corner of the root cube (the same as node 0's).
    pub lo: [f32; 3],
    /// Edge length of the root cube.
    pub size: f32,
}
const _: () = assert!(size_of::<Header>() == 16);

/// Which limits the build reached.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Caps {
    /// The depth limit the build used.
    pub depth_limit: usize,
    /// Whether f32 resolution lowered it below the parameter.
    pub depth_limit_from_f32: bool,
    /// Some leaf at the depth limit holds more than the leaf size.
    pub depth: bool,
    /// Some split was refused because the references would exceed the cap.
    pub refs: bool,
}

/// A built octree.
#[derive(Debug)]
pub struct Octree {
    /// The flattened tree; node 0 is the root.
    pub nodes: Vec<FlatNode>,
    /// The leaves' slot lists, one after another.
    pub refs: Vec<u32>,
    /// The root cube.
    pub header: Header,
    /// Slot → input primitive: in order of first reference by the leaves (so that primitives of
    /// one leaf sit together in the GPU arrays), then the primitives no leaf references.
    pub order: Vec<u32>,
    /// The parameters it was built with.
    pub params: OctreeParams,
    /// Limits reached.
    pub caps: Caps,
    stats: AccelStats,
}

/// The root cube over `b`: corner, power-of-two edge, and the deepest level at which every cell
/// boundary is still an exact, normal f32 number (at most `max_depth`). `None` where `b` is
/// empty or beyond f32 range.
fn root_cube(b: &Aabb, max_depth: usize) -> Option<(DVec3, f64, usize)> {
    if b.is_empty() || !b.min.is_finite() || !b.max.is_finite() {
        return None;
    }
    let reach = b.min.abs().max(b.max.abs()).max_element();
    // A point-like scene still gets a cube with room for its cells, at the f32 grain of its
    // coordinates (or a tiny one at the origin).
    let extent = b
        .diagonal()
        .max_element()
        .max(reach * (-(F32_SIGNIFICAND as f64)).exp2())
        .max(2f64.powi(F32_MIN_EXP + 2 * MAX_DEPTH as i32));
    let mut exp = extent.log2().ceil() as i32;
    while 2f64.powi(exp) < extent {
        exp += 1;
    }
    let center = b.center();
    loop {
        let size = 2f64.powi(exp);
        // Every cube coordinate is below reach + size in magnitude; at depth d it is a multiple
        // of size · 2⁻ᵈ, exact in f32 while the multiple stays below 2²⁴.
        let m = reach + size;
        if m > f32::MAX as f64 / 4.0 {
            return None;
        }
        let mut depth = max_depth.min(MAX_DEPTH);
        while depth > 0
            && (m > 2f64.powi(F32_SIGNIFICAND + exp - depth as i32)
                || exp - (depth as i32) < F32_MIN_EXP)
        {
            depth -= 1;
        }
        let unit = 2f64.powi(exp - depth as i32);
        let lo = ((center - DVec3::splat(size * 0.5)) / unit).floor() * unit;
        if lo.cmple(b.min).all() && (lo + DVec3::splat(size)).cmpge(b.max).all() {
            return Some((lo, size, depth));
        }
        exp += 1;
    }
}

/// f64 to f32, rounded down / up.
fn down(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) > x { f.next_down() } else { f }
}
fn up(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) < x { f.next_up() } else { f }
}

/// The cube of octant `c` of the cube (`lo`, `size`).
fn octant(lo: DVec3, size: f64, c: usize) -> DVec3 {
    let h = size * 0.5;
    lo + DVec3::new(
        if c & 1 != 0 { h } else { 0.0 },
        if c & 2 != 0 { h } else { 0.0 },
        if c & 4 != 0 { h } else { 0.0 },
    )
}

fn cube(lo: DVec3, size: f64) -> Aabb {
    Aabb::new(lo, lo + DVec3::splat(size))
}

/// The primitives of each octant of the node (`lo`, `size`) among `prims` (which meet the node).
fn classify(input: &Input, prims: &[u32], lo: DVec3, size: f64) -> [Vec<u32>; 8] {
    let half = size * 0.5;
    let mid = lo + DVec3::splat(half);
    let node = cube(lo, size);
    // The scene's cells are tested widened by `pad`; the parent's widening is at least any
    // octant's, so bounds beyond it on the far side of a mid-plane cannot meet that octant.
    let margin = pad(node).max.x - node.max.x;
    let one = |out: &mut [Vec<u32>; 8], p: u32| {
        let b = &input.bounds[p as usize];
        let mut sides = [[false; 2]; 3];
        for a in 0..3 {
            sides[a] = [b.min[a] <= mid[a] + margin, b.max[a] >= mid[a] - margin];
        }
        let mut candidates = [0usize; 8];
        let mut n = 0;
        for c in 0..8 {
            if sides[0][c & 1] && sides[1][(c >> 1) & 1] && sides[2][(c >> 2) & 1] {
                candidates[n] = c;
                n += 1;
            }
        }
        if n == 1 {
            out[candidates[0]].push(p);
            return;
        }
        for &c in &candidates[..n] {
            if (input.overlaps)(p as usize, &cube(octant(lo, size, c), half)) {
                out[c].push(p);
            }
        }
    };
    let run = |chunk: &[u32]| {
        let mut out: [Vec<u32>; 8] = Default::default();
        for &p in chunk {
            one(&mut out, p);
        }
        out
    };
    if prims.len() < PARALLEL_THRESHOLD {
        return run(prims);
    }
    let parts: Vec<[Vec<u32>; 8]> = prims.par_chunks(PARALLEL_CHUNK).map(run).collect();
    let mut out: [Vec<u32>; 8] = Default::default();
    for (c, o) in out.iter_mut().enumerate() {
        o.reserve(parts.iter().map(|p| p[c].len()).sum());
        for p in &parts {
            o.extend_from_slice(&p[c]);
        }
    }
    out
}

impl Octree {
    /// Build over `input` with the defaults and the reference cap of `params`.
    pub fn build(input: &Input, params: &BuildParams) -> Octree {
        Self::build_with(input, &OctreeParams::new(params))
    }

    /// Build over `input` with explicit parameters.
    pub fn build_with(input: &Input, params: &OctreeParams) -> Octree {
        let n = input.bounds.len();
        assert!(n < u32::MAX as usize, "too many primitives for u32 slots");
        let scene = input.scene_bounds();
        let leaf_size = params.leaf_size.max(1);
        let wanted_depth = params.max_depth.min(MAX_DEPTH);
        let (lo, size, depth_limit) =
            root_cube(&scene, wanted_depth).unwrap_or((DVec3::ZERO, 0.0, 0));
        let mut caps = Caps {
            depth_limit,
            depth_limit_from_f32: depth_limit < wanted_depth,
            ..Default::default()
        };
        let header = if size > 0.0 {
            let (l, s) = (lo.as_vec3().to_array(), size as f32);
            // The cube is exact in f32, except at depth limit 0 (a scene below f32 resolution):
            // then it is only rounded outwards, which a single leaf does not mind.
            if depth_limit > 0 {
                debug_assert!(
                    l.iter().zip(lo.to_array()).all(|(&a, b)| a as f64 == b) && s as f64 == size
                );
                Header { lo: l, size: s }
            } else {
                let l = [down(lo.x), down(lo.y), down(lo.z)];
                let hi = lo + DVec3::splat(size);
                let mut s = up((0..3).map(|a| hi[a] - l[a] as f64).fold(0.0, f64::max));
                while (0..3).any(|a| ((l[a] + s) as f64) < hi[a]) {
                    s = s.next_up();
                }
                Header { lo: l, size: s }
            }
        } else if n > 0 {
            // Bounds beyond f32 range: a root leaf over (almost) all of f32 space.
            Header {
                lo: [-1e38; 3],
                size: 2e38,
            }
        } else {
            Header::default()
        };
        let cap = (params.max_refs_per_prim * n as f64).floor().max(0.0) as u64;

        let mut nodes = vec![FlatNode {
            lo: header.lo,
            size: header.size,
            ..Default::default()
        }];
        let mut leaf_prims: Vec<u32> = Vec::new();
        let mut total = n as u64;
        let mut level: Vec<(u32, Vec<u32>)> = vec![(0, (0..n as u32).collect())];
        let mut stats = AccelStats::default();
        let mut depth = 0;
        while !level.is_empty() {
            let mut next = Vec::new();
            let mut rest = level.into_iter().peekable();
            while rest.peek().is_some() {
                let mut batch = Vec::new();
                let mut weight = 0;
                while let Some(e) = rest.next_if(|_| weight < BATCH_REFS) {
                    weight += e.1.len();
                    batch.push(e);
                }
                let split: Vec<Option<[Vec<u32>; 8]>> = batch
                    .par_iter()
                    .map(|(index, prims)| {
                        (prims.len() > leaf_size && depth < depth_limit).then(|| {
                            let node = &nodes[*index as usize];
                            let lo = DVec3::from_array(node.lo.map(f64::from));
                            classify(input, prims, lo, node.size as f64)
                        })
                    })
                    .collect();
                for ((index, prims), octants) in batch.into_iter().zip(split) {
                    let count = prims.len();
                    let octants = match octants {
                        None => {
                            caps.depth |= count > leaf_size;
                            None
                        }
                        Some(o) => {
                            let m: usize = o.iter().map(Vec::len).sum();
                            let k = o.iter().filter(|o| !o.is_empty()).count();
                            // Each octant is entered with a quarter of the node's chance.
                            let after = (step_cost(AccelKind::Octree) * k as f64 + m as f64) / 4.0;
                            let pays = after < count as f64;
                            if !pays {
                                None
                            } else if m > count && total + (m - count) as u64 > cap {
                                caps.refs = true;
                                None
                            } else {
                                total = total + m as u64 - count as u64;
                                Some(o)
                            }
                        }
                    };
                    let parent = nodes[index as usize];
                    match octants {
                        None => {
                            let node = &mut nodes[index as usize];
                            node.first = leaf_prims.len() as u32;
                            node.count = count as u32;
                            if count > 0 {
                                stats.leaves += 1;
                                stats.depth = stats.depth.max(depth);
                                stats.max_leaf_size = stats.max_leaf_size.max(count);
                            } else {
                                stats.empty_leaves += 1;
                            }
                            leaf_prims.extend_from_slice(&prims);
                        }
                        Some(octants) => {
                            let first = nodes.len() as u32;
                            let mut mask = 0u32;
                            let plo = DVec3::from_array(parent.lo.map(f64::from));
                            for (c, o) in octants.into_iter().enumerate() {
                                if o.is_empty() {
                                    stats.empty_leaves += 1;
                                    continue;
                                }
                                mask |= 1 << c;
                                let lo = octant(plo, parent.size as f64, c);
                                next.push((nodes.len() as u32, o));
                                nodes.push(FlatNode {
                                    lo: lo.as_vec3().to_array(),
                                    size: parent.size * 0.5,
                                    ..Default::default()
                                });
                            }
                            let node = &mut nodes[index as usize];
                            node.first = first;
                            node.mask = mask;
                        }
                    }
                }
            }
            level = next;
            depth += 1;
        }

        // Slots in order of first reference, then the primitives no leaf holds.
        let mut slot_of = vec![u32::MAX; n];
        let mut order = Vec::with_capacity(n);
        for &p in &leaf_prims {
            if slot_of[p as usize] == u32::MAX {
                slot_of[p as usize] = order.len() as u32;
                order.push(p);
            }
        }
        for (p, slot) in slot_of.iter_mut().enumerate() {
            if *slot == u32::MAX {
                *slot = order.len() as u32;
                order.push(p as u32);
            }
        }
        let refs: Vec<u32> = leaf_prims.iter().map(|&p| slot_of[p as usize]).collect();

        stats.nodes = nodes.len();
        stats.refs = refs.len();
        stats.refs_per_prim = if n > 0 {
            refs.len() as f64 / n as f64
        } else {
            0.0
        };
        stats.gpu_bytes =
            size_of_val(nodes.as_slice()) + size_of_val(refs.as_slice()) + size_of::<Header>();
        let scene_area = scene.surface_area();
        if scene_area > 0.0 && scene_area.is_finite() {
            for node in &nodes {
                let b = cube(DVec3::from_array(node.lo.map(f64::from)), node.size as f64);
                let p = b.intersection(&scene).surface_area() / scene_area;
                stats.expected_steps += p;
                stats.expected_tests += p * node.count as f64;
            }
        } else {
            stats.expected_steps = nodes.len() as f64;
            stats.expected_tests = refs.len() as f64;
        }
        stats.capped = caps.depth || caps.refs;
        Octree {
            nodes,
            refs,
            header,
            order,
            params: *params,
            caps,
            stats,
        }
    }

    /// The cube of node `i`, in f64 (exactly the f32 values the GPU reads).
    pub fn node_box(&self, i: usize) -> Aabb {
        let n = &self.nodes[i];
        cube(DVec3::from_array(n.lo.map(f64::from)), n.size as f64)
    }

    /// The f64 walk both queries share, the twin of `octree_walk` in the WGSL: front to back
    /// through the octants the ray crosses, keeping the closest hit, ending once a hit lies
    /// within the current leaf (or at the first hit with `any_hit`). Returns the hit and the
    /// most stack entries it held.
    pub fn walk(
        &self,
        ray: &Ray,
        t_max: f64,
        test: &mut PrimTest,
        any_hit: bool,
    ) -> (Option<(f64, u32)>, usize) {
        let mut best = None;
        let mut t_limit = t_max;
        let root = cube(
            DVec3::from_array(self.header.lo.map(f64::from)),
            self.header.size as f64,
        );
        let Some(mut span) = slab(&root, ray, t_limit) else {
            return (None, 0);
        };
        let up: [bool; 3] = std::array::from_fn(|a| ray.dir[a] >= 0.0);
        // A fixed array like the kernel's: the proven bound, no allocation per ray.
        let mut stack = [(0u32, (0.0f64, 0.0f64)); 3 * MAX_DEPTH];
        let mut sp = 0;
        let mut most = 0;
        let mut index = 0u32;
        loop {
            let node = &self.nodes[index as usize];
            if node.mask == 0 {
                for r in node.first..node.first + node.count {
                    let slot = self.refs[r as usize];
                    if let Some(t) = test(slot, t_limit)
                        && t < t_limit
                    {
                        t_limit = t;
                        best = Some((t, slot));
                        if any_hit {
                            return (best, most);
                        }
                    }
                }
                if t_limit <= span.1 * SLAB_ROBUST_F64 {
                    return (best, most);
                }
            } else {
                let (t0, t1) = span;
                let half = node.size as f64 * 0.5;
                let mid = DVec3::from_array(node.lo.map(f64::from)) + DVec3::splat(half);
                let mut c0 = 0usize;
                // Crossings inside (t0, t1), as (t, octant bit).
                let mut cross = [(f64::INFINITY, 0usize); 3];
                let mut k = 0;
                for a in 0..3 {
                    let tm = crossing(mid[a], ray.origin[a], ray.dir[a], ray.inv_dir[a]);
                    if (tm <= t0) == up[a] {
                        c0 |= 1 << a;
                    }
                    if tm > t0 && tm < t1 {
                        cross[k] = (tm, 1 << a);
                        k += 1;
                    }
                }
                cross[..k].sort_by(|a, b| a.0.total_cmp(&b.0));
                let mut segments = [(0usize, 0.0, 0.0); 4];
                let mut c = c0;
                let mut start = t0;
                for (j, seg) in segments.iter_mut().enumerate().take(k + 1) {
                    let end = if j < k { cross[j].0 } else { t1 };
                    *seg = (c, start, end);
                    if j < k {
                        c ^= cross[j].1;
                        start = end;
                    }
                }
                // Farthest first; the nearest one is not pushed but entered at once.
                let mut next = None;
                for &(c, start, end) in segments[..=k].iter().rev() {
                    if node.mask >> c & 1 != 0 && start < t_limit {
                        if let Some(n) = next {
                            stack[sp] = n;
                            sp += 1;
                        }
                        let child = node.first + (node.mask & ((1 << c) - 1)).count_ones();
                        next = Some((child, (start, end)));
                    }
                }
                most = most.max(sp);
                if let Some(n) = next {
                    (index, span) = n;
                    continue;
                }
            }
            if sp == 0 {
                return (best, most);
            }
            sp -= 1;
            (index, span) = stack[sp];
            if span.0 >= t_limit {
                return (best, most);
            }
        }
    }
}

/// Where the ray crosses the plane x[a] = `mid`: ±∞ for a ray parallel to it (+∞ on the low
/// side, as if it would cross later going up; −∞ on the high side), 0 for a ray in the plane —
/// the values the WGSL's `(mid - o) * safe_inverse(d)` tends to, with −0 read as +0.
fn crossing(mid: f64, o: f64, d: f64, inv: f64) -> f64 {
    if d == 0.0 {
        if o < mid {
            f64::INFINITY
        } else if o > mid {
            f64::NEG_INFINITY
        } else {
            0.0
        }
    } else {
        (mid - o) * inv
    }
}

/// The ray's interval inside the closed box, clipped to [0, t_max]; a ray parallel to a slab
/// is inside it where its origin is (boundary included).
fn slab(b: &Aabb, ray: &Ray, t_max: f64) -> Option<(f64, f64)> {
    let mut t0 = 0.0f64;
    let mut t1 = t_max;
    for a in 0..3 {
        let o = ray.origin[a];
        if ray.dir[a] == 0.0 {
            if o < b.min[a] || o > b.max[a] {
                return None;
            }
            continue;
        }
        let n = (b.min[a] - o) * ray.inv_dir[a];
        let f = (b.max[a] - o) * ray.inv_dir[a];
        t0 = t0.max(n.min(f));
        t1 = t1.min(n.max(f));
    }
    (t0 <= t1).then_some((t0, t1))
}

impl Accel for Octree {
    fn kind(&self) -> AccelKind {
        AccelKind::Octree
    }

    fn order(&self) -> &[u32] {
        &self.order
    }

    fn gpu_buffers(&self) -> Vec<(AccelBuffer, Vec<u8>)> {
        vec![
            (
                AccelBuffer::Nodes,
                bytemuck::cast_slice(&self.nodes).to_vec(),
            ),
            (AccelBuffer::Refs, bytemuck::cast_slice(&self.refs).to_vec()),
            (
                AccelBuffer::Header,
                bytemuck::bytes_of(&self.header).to_vec(),
            ),
        ]
    }

    /// `3 · depth` (at least 1): see the module's proof.
    fn stack_size(&self) -> u32 {
        (3 * self.stats.depth as u32).max(1)
    }

    fn stats(&self) -> AccelStats {
        self.stats
    }

    fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        let leaf = self.params.leaf_size;
        if self.caps.depth {
            let why = if self.caps.depth_limit_from_f32 {
                format!(
                    ", lowered from {} because f32 cannot resolve finer cells at this scene's coordinates",
                    self.params.max_depth.min(MAX_DEPTH)
                )
            } else {
                String::new()
            };
            w.push(format!(
                "the octree reached its depth limit ({}{why}): some leaves hold more than {leaf} primitives (the largest {})",
                self.caps.depth_limit, self.stats.max_leaf_size
            ));
        }
        if self.caps.refs {
            w.push(format!(
                "the octree stopped refining at its reference cap ({} per primitive, {} references for {} primitives): some leaves hold more than {leaf} primitives (the largest {})",
                self.params.max_refs_per_prim,
                (self.params.max_refs_per_prim * self.order.len() as f64).floor(),
                self.order.len(),
                self.stats.max_leaf_size
            ));
        }
        w
    }

    fn closest(&self, ray: &Ray, t_max: f64, test: &mut PrimTest) -> Option<(f64, u32)> {
        self.walk(ray, t_max, test, false).0
    }

    fn occluded(&self, ray: &Ray, t_max: f64, test: &mut PrimTest) -> bool {
        self.walk(ray, t_max, test, true).0.is_some()
    }

    /// Every leaf with its slots, and every empty octant of an interior node with none (so
    /// that checks see that nothing was dropped there): `stats().leaves + empty_leaves` boxes.
    fn leaves(&self) -> Vec<(Aabb, Vec<u32>)> {
        let mut out = Vec::new();
        for (i, node) in self.nodes.iter().enumerate() {
            let b = self.node_box(i);
            if node.mask == 0 {
                let r = node.first as usize..(node.first + node.count) as usize;
                out.push((b, self.refs[r].to_vec()));
            } else {
                for c in (0..8).filter(|c| node.mask >> c & 1 == 0) {
                    let h = b.diagonal().x * 0.5;
                    out.push((cube(octant(b.min, b.diagonal().x, c), h), Vec::new()));
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::testing::*;
    use rand::{RngExt, SeedableRng};

    fn defaults() -> OctreeParams {
        OctreeParams::new(&BuildParams::default())
    }

    /// Boxes as primitives: the exact overlap test is closed box overlap.
    fn build(boxes: &[Aabb], params: &OctreeParams) -> Octree {
        let overlaps = |i: usize, b: &Aabb| boxes[i].overlaps(b);
        let clip = |i: usize, b: &Aabb| boxes[i].intersection(b);
        let input = Input {
            bounds: boxes,
            overlaps: &overlaps,
            clip: &clip,
        };
        Octree::build_with(&input, params)
    }

    /// The flat array is a well-formed octree: cubes halve exactly into their octants, masks
    /// and child indices agree, every node is reached once, leaves' lists lie inside `refs`,
    /// the figures add up and the caps hold.
    fn check_structure(tree: &Octree, n: usize) {
        let s = tree.stats();
        let mut reached = vec![0u32; tree.nodes.len()];
        reached[0] = 1;
        let mut empty = 0;
        let mut leaves = 0;
        let mut depth_of = vec![0usize; tree.nodes.len()];
        for (i, node) in tree.nodes.iter().enumerate() {
            assert_eq!(node.pad, 0);
            if node.mask == 0 {
                assert!((node.first + node.count) as usize <= tree.refs.len());
                assert!(node.count as usize <= s.max_leaf_size);
                if node.count > 0 {
                    leaves += 1;
                } else {
                    empty += 1;
                }
                continue;
            }
            assert!(node.mask < 256 && node.count == 0);
            let b = tree.node_box(i);
            let half = node.size * 0.5;
            for c in 0..8 {
                if node.mask >> c & 1 == 0 {
                    empty += 1;
                    continue;
                }
                let k = (node.first + (node.mask & ((1 << c) - 1)).count_ones()) as usize;
                assert!(k > i, "children come after their parent");
                reached[k] += 1;
                depth_of[k] = depth_of[i] + 1;
                let child = &tree.nodes[k];
                assert_eq!(child.size, half, "octant edge");
                let want = octant(b.min, node.size as f64, c);
                assert_eq!(
                    DVec3::from_array(child.lo.map(f64::from)),
                    want,
                    "octant corner"
                );
                // The mid-plane lo + size/2 is exact in f32.
                for a in 0..3 {
                    assert_eq!((node.lo[a] + half) as f64, b.min[a] + half as f64);
                }
            }
        }
        assert!(reached.iter().all(|&r| r == 1), "every node has one parent");
        assert_eq!((leaves, empty), (s.leaves, s.empty_leaves));
        assert_eq!(tree.leaves().len(), s.leaves + s.empty_leaves);
        assert_eq!(s.nodes, tree.nodes.len());
        assert_eq!(s.depth, depth_of.iter().copied().max().unwrap_or(0));
        assert!(s.depth <= tree.caps.depth_limit && s.depth <= MAX_DEPTH);
        assert!(tree.stack_size() <= crate::gpu::kernel::MAX_STACK);
        assert_eq!(s.refs, tree.refs.len());
        assert!(
            s.refs as f64 <= (tree.params.max_refs_per_prim * n as f64).max(n as f64),
            "{} refs for {n} primitives",
            s.refs
        );
        assert_eq!(s.capped, tree.caps.depth || tree.caps.refs);
        assert_eq!(s.capped, !tree.warnings().is_empty());
        // The root cube holds the scene.
        if n > 0 && tree.header.size > 0.0 {
            assert_eq!(
                (tree.header.lo, tree.header.size),
                (tree.nodes[0].lo, tree.nodes[0].size)
            );
        }
    }

    /// Rays from everywhere at the point `target` (± `jitter`), so that a small cluster is hit.
    fn aimed_rays(n: usize, seed: u64, spread: f64, target: DVec3, jitter: f64) -> Vec<Ray> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let o = DVec3::new(rng.random(), rng.random(), rng.random()) * spread * 3.0
                    - DVec3::splat(spread);
                let t = target
                    + (DVec3::new(rng.random(), rng.random(), rng.random()) * 2.0 - DVec3::ONE)
                        * jitter;
                Ray::new(o, (t - o).normalize_or(DVec3::X))
            })
            .collect()
    }

    /// Structure, references, both queries against brute force, and the stack bound on every
    /// ray; returns the tree and how many rays hit.
    fn check_all(boxes: &[Aabb], params: &OctreeParams, rays: &[Ray]) -> (Octree, usize) {
        let tree = build(boxes, params);
        check_structure(&tree, boxes.len());
        check_references(&tree, boxes, true);
        let hits = check_against_brute_force(&tree, boxes, rays);
        let order = tree.order.clone();
        for ray in rays {
            for any_hit in [false, true] {
                let mut test =
                    |slot: u32, t: f64| box_hit(&boxes[order[slot as usize] as usize], ray, t);
                let (_, most) = tree.walk(ray, f64::INFINITY, &mut test, any_hit);
                assert!(
                    most as u32 <= tree.stack_size(),
                    "stack {most} > {}",
                    tree.stack_size()
                );
            }
        }
        (tree, hits)
    }

    #[test]
    fn random_boxes_agree_with_brute_force() {
        for (n, seed) in [(1, 1), (2, 2), (50, 3), (3000, 4)] {
            let boxes = random_boxes(n, seed, 20.0);
            let rays = random_rays(600, seed, 20.0);
            let (tree, hits) = check_all(&boxes, &defaults(), &rays);
            assert!(n < 3000 || hits > 100, "only {hits} rays hit");
            assert!(!tree.stats().capped, "{:?}", tree.warnings());
            if n == 3000 {
                let s = tree.stats();
                assert!(s.depth >= 3 && s.refs_per_prim > 1.0, "{s:?}");
            }
        }
    }

    #[test]
    fn one_box_is_one_leaf() {
        let boxes = random_boxes(1, 9, 1.0);
        let b = boxes[0];
        let rays = aimed_rays(200, 9, 1.0, b.center(), b.diagonal().min_element());
        let (tree, hits) = check_all(&boxes, &defaults(), &rays);
        assert!(hits > 50, "{hits}");
        assert_eq!(
            (tree.nodes.len(), tree.refs.len(), tree.stack_size()),
            (1, 1, 1)
        );
        assert!(
            tree.nodes[0]
                .lo
                .iter()
                .zip(boxes[0].min.to_array())
                .all(|(&l, m)| l as f64 <= m)
        );
    }

    #[test]
    fn identical_boxes_stay_in_one_leaf_without_a_cap() {
        // No plane separates identical boxes: every split would only copy references.
        let boxes = vec![Aabb::new(DVec3::new(1.0, 2.0, 3.0), DVec3::new(2.5, 2.25, 4.0)); 500];
        let rays = aimed_rays(300, 5, 5.0, boxes[0].center(), 1.0);
        let (tree, hits) = check_all(&boxes, &defaults(), &rays);
        assert!(hits > 100);
        let s = tree.stats();
        assert_eq!((s.nodes, s.refs, s.capped), (1, 500, false), "{s:?}");
    }

    /// 300 boxes within 1e-6 of a point among 100 spread ones: the cluster's cell is split
    /// down to the depth limit, which the build reports.
    fn clustered(seed: u64) -> (Vec<Aabb>, DVec3) {
        let centre = DVec3::new(7.3, 2.1, 5.5);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut boxes = random_boxes(100, seed, 20.0);
        for _ in 0..300 {
            let c = centre + (DVec3::new(rng.random(), rng.random(), rng.random()) - 0.5) * 1e-6;
            let h = DVec3::new(rng.random(), rng.random(), rng.random()) * 1e-7;
            boxes.push(Aabb::new(c - h, c + h));
        }
        (boxes, centre)
    }

    #[test]
    fn clustered_boxes_drive_the_depth_to_its_limit() {
        let (boxes, centre) = clustered(21);
        let mut rays = aimed_rays(400, 21, 20.0, centre, 1e-6);
        rays.extend(random_rays(200, 22, 20.0));
        let (tree, hits) = check_all(&boxes, &defaults(), &rays);
        assert!(hits > 150, "{hits}");
        let s = tree.stats();
        assert_eq!(s.depth, MAX_DEPTH, "{s:?}");
        assert!(tree.caps.depth && !tree.caps.refs && s.capped);
        assert_eq!(tree.stack_size(), 3 * MAX_DEPTH as u32);
        let w = tree.warnings();
        assert!(w.len() == 1 && w[0].contains("depth limit (20)"), "{w:?}");
        // A lower limit is honoured and named.
        let low = OctreeParams {
            max_depth: 6,
            ..defaults()
        };
        let (tree, _) = check_all(&boxes, &low, &rays[..200]);
        assert_eq!(tree.stats().depth, 6);
        assert!(tree.warnings()[0].contains("depth limit (6)"));
    }

    #[test]
    fn flat_set_in_a_plane() {
        // Zero-thickness boxes in z = 3: the cube's levels across z are empty octants.
        let mut boxes = random_boxes(2000, 31, 20.0);
        for b in &mut boxes {
            b.min.z = 3.0;
            b.max.z = 3.0;
        }
        let mut rays = random_rays(600, 31, 20.0);
        // Rays lying in the plane, some axis-parallel with ±0 in z.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(32);
        for i in 0..200u32 {
            let o = DVec3::new(
                rng.random::<f64>() * 30.0 - 5.0,
                rng.random::<f64>() * 30.0 - 5.0,
                3.0,
            );
            let z = if i.is_multiple_of(2) { 0.0 } else { -0.0 };
            let d = if i % 4 < 2 {
                DVec3::new(rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5, z)
            } else {
                DVec3::new(if i.is_multiple_of(3) { -1.0 } else { 1.0 }, 0.0, z)
            };
            rays.push(Ray::new(o, d.normalize_or(DVec3::X)));
        }
        let (tree, hits) = check_all(&boxes, &defaults(), &rays);
        assert!(hits > 200, "{hits}");
        assert!(!tree.stats().capped, "{:?}", tree.warnings());
        assert!(tree.stats().empty_leaves > 0);
    }

    #[test]
    fn reference_cap_stops_refinement_and_says_so() {
        // Large overlapping boxes: each split copies many references.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(41);
        let boxes: Vec<Aabb> = (0..2000)
            .map(|_| {
                let c = DVec3::new(rng.random(), rng.random(), rng.random()) * 20.0;
                let h = DVec3::new(rng.random(), rng.random(), rng.random()) * 2.0 + 0.5;
                Aabb::new(c - h, c + h)
            })
            .collect();
        let rays = random_rays(300, 41, 20.0);
        let free = build(&boxes, &defaults());
        assert!(free.stats().refs_per_prim > 2.0, "{:?}", free.stats());
        let params = OctreeParams {
            max_refs_per_prim: 2.0,
            ..defaults()
        };
        let (tree, _) = check_all(&boxes, &params, &rays);
        let s = tree.stats();
        assert!(tree.caps.refs && s.capped && s.refs <= 4000, "{s:?}");
        let w = tree.warnings();
        assert!(
            w.iter()
                .any(|w| w.contains("reference cap (2 per primitive")),
            "{w:?}"
        );
        // A cap below one reference per primitive leaves the root a leaf.
        let none = OctreeParams {
            max_refs_per_prim: 0.5,
            ..defaults()
        };
        let (tree, _) = check_all(&boxes, &none, &rays[..50]);
        assert_eq!(tree.nodes.len(), 1);
        assert!(tree.caps.refs);
    }

    #[test]
    fn far_from_the_origin_the_depth_follows_f32_resolution() {
        // A 1-unit scene at 1e5: f32 resolves 2⁻⁷ there, so cells stop at ~2⁻⁶.
        let offset = DVec3::splat(1e5);
        let mut boxes = random_boxes(3000, 51, 1.0);
        for b in &mut boxes {
            *b = Aabb::new(b.min * 0.05 + offset, b.max * 0.05 + offset);
        }
        let mut rays: Vec<Ray> = random_rays(200, 51, 0.05)
            .into_iter()
            .map(|r| Ray::new(r.origin + offset, r.dir))
            .collect();
        rays.extend(
            aimed_rays(200, 52, 0.05, DVec3::splat(0.025), 0.03)
                .iter()
                .map(|r| Ray::new(r.origin + offset, r.dir)),
        );
        let (tree, hits) = check_all(&boxes, &defaults(), &rays);
        assert!(hits > 100, "{hits}");
        assert!(tree.caps.depth_limit < MAX_DEPTH && tree.caps.depth_limit_from_f32);
        for node in &tree.nodes {
            let m = node.lo.iter().fold(0f32, |m, x| m.max(x.abs())) + node.size;
            assert!(
                m / node.size <= (1 << 24) as f32,
                "cell below f32 resolution"
            );
        }
        if tree.caps.depth {
            assert!(tree.warnings()[0].contains("f32"));
        }
    }

    #[test]
    fn odd_inputs_do_not_panic() {
        // No primitives.
        let tree = build(&[], &defaults());
        check_structure(&tree, 0);
        let ray = Ray::new(DVec3::ZERO, DVec3::X);
        assert!(
            tree.closest(&ray, f64::INFINITY, &mut |_, _| Some(1.0))
                .is_none()
        );
        assert_eq!((tree.stats().empty_leaves, tree.stats().leaves), (1, 0));
        // Points at one spot, at the origin and away from it.
        for p in [DVec3::ZERO, DVec3::new(3.0, -2.0, 1e3)] {
            let boxes = vec![Aabb::new(p, p); 40];
            let tree = build(&boxes, &defaults());
            check_structure(&tree, 40);
            check_references(&tree, &boxes, true);
        }
        // Tiny, huge and beyond f32.
        for scale in [1e-30, 1e30, 1e300] {
            let boxes: Vec<Aabb> = random_boxes(200, 61, 20.0)
                .iter()
                .map(|b| Aabb::new(b.min * scale, b.max * scale))
                .collect();
            let tree = build(&boxes, &defaults());
            check_structure(&tree, 200);
            // Beyond f32 range the root is a leaf over what f32 can hold, not over the scene.
            if scale < 1e300 {
                check_references(&tree, &boxes, true);
            }
        }
        // Empty bounds among real ones.
        let mut boxes = random_boxes(30, 62, 20.0);
        boxes.push(Aabb::EMPTY);
        let tree = build(&boxes, &defaults());
        check_structure(&tree, 31);
        assert_eq!(tree.order.len(), 31);
    }

    #[test]
    fn cost_figures_follow_the_surface_area_model() {
        let boxes = random_boxes(2000, 71, 20.0);
        let tree = build(&boxes, &defaults());
        let s = tree.stats();
        // The root's clipped area is the scene's: one step for every ray.
        assert!(s.expected_steps >= 1.0 && s.expected_steps < s.nodes as f64);
        assert!(s.expected_tests > 0.0 && s.expected_tests < s.refs as f64);
        assert_eq!(s.gpu_bytes, 32 * s.nodes + 4 * s.refs + size_of::<Header>());
        // Splitting pays: the tree is expected to be far cheaper than testing everything.
        assert!(s.expected_steps + s.expected_tests < 0.05 * 2000.0, "{s:?}");
    }

    mod kernels {
        use super::*;
        use crate::geom::{SphereMethod, TriangleMethod};
        use crate::gpu::kernel::*;
        use crate::scene::Kind;

        fn spec(kinds: &[Kind], entry: Entry, shade: ShadeMode) -> KernelSpec {
            KernelSpec {
                entry,
                accel: AccelKind::Octree,
                counters: false,
                kinds: kinds.iter().copied().collect(),
                triangle: TriangleMethod::default(),
                sphere: SphereMethod::default(),
                smooth: false,
                shade,
                lights: LightSet {
                    count: 2,
                    directional: true,
                    spot: true,
                    specular: true,
                    one_material: None,
                },
                shadows: true,
                aov: false,
                planes: 1,
                bounded: 10,
                stack_size: 3 * MAX_DEPTH as u32,
                packet: false,
                packet_words: false,
                packet_pair: false,
                triangles_at: None,
            }
        }

        #[test]
        fn gpu_structs_match_their_wgsl_twins() {
            let src = spec(&[Kind::Triangle], Entry::Probe, ShadeMode::Shaded)
                .source()
                .unwrap();
            let module = validate(&src).unwrap_or_else(|e| panic!("{e}"));
            crate::gpu::kernel::twin!(
                module,
                "OctreeNode",
                FlatNode,
                [lo, size, first, count, mask, pad]
            );
            crate::gpu::kernel::twin!(module, "OctreeHeader", Header, [lo, size]);
        }

        #[test]
        fn cast_and_probe_kernels_validate() {
            let sets: [&[Kind]; 4] = [
                &[Kind::Triangle],
                &[Kind::Sphere, Kind::Plane],
                &[Kind::Box, Kind::Cone, Kind::Polygon],
                &Kind::ALL,
            ];
            for kinds in sets {
                for shade in ShadeMode::ALL {
                    for counters in [false, true] {
                        let mut s = spec(kinds, Entry::Cast, shade);
                        s.counters = counters;
                        let src = s.source().unwrap();
                        validate(&src).unwrap_or_else(|e| panic!("{}\n{e}", s.name()));
                        assert!(src.contains("fn octree_walk"));
                        let bound = s.bindings().iter().map(|b| b.name).collect::<Vec<_>>();
                        for name in ["nodes", "refs", "accel"] {
                            assert!(bound.contains(&name), "{} lacks {name}", s.name());
                        }
                        if shade == ShadeMode::Cost || counters {
                            assert!(
                                src.contains("cost_steps += 1u")
                                    && src.contains("cost_tests += 1u")
                            );
                        }
                    }
                }
                let s = spec(kinds, Entry::Probe, ShadeMode::Shaded);
                validate(&s.source().unwrap()).unwrap_or_else(|e| panic!("{}\n{e}", s.name()));
                // The smallest stack (a one-leaf tree) validates too.
                let mut s = spec(kinds, Entry::Probe, ShadeMode::Shaded);
                s.stack_size = 1;
                validate(&s.source().unwrap()).unwrap_or_else(|e| panic!("{}\n{e}", s.name()));
            }
        }
    }

    /// The input `SceneAccel::build` makes of a scene's bounded shapes.
    fn with_scene_input<R>(scene: &crate::scene::Scene, f: impl FnOnce(&Input) -> R) -> R {
        use crate::scene::Kind;
        let shapes: Vec<_> = scene
            .shapes
            .iter()
            .filter(|s| s.geometry.kind().bounded())
            .map(|s| &s.geometry)
            .collect();
        let bounds: Vec<Aabb> = shapes
            .iter()
            .map(|g| match g.kind() {
                Kind::Triangle | Kind::ConvexPolygon | Kind::Polygon => g.bounds(),
                _ => pad(g.bounds()),
            })
            .collect();
        let overlaps = |i: usize, b: &Aabb| shapes[i].overlaps(&pad(*b));
        let clip = |i: usize, b: &Aabb| pad(shapes[i].clip_bounds(b)).intersection(b);
        f(&Input {
            bounds: &bounds,
            overlaps: &overlaps,
            clip: &clip,
        })
    }

    fn describe(s: &AccelStats) -> String {
        format!(
            "{} nodes, depth {}, {:.2} refs/prim, max leaf {}, steps {:.1} + tests {:.1} = {:.1}{}",
            s.nodes,
            s.depth,
            s.refs_per_prim,
            s.max_leaf_size,
            s.expected_steps,
            s.expected_tests,
            s.expected_steps + s.expected_tests,
            if s.capped { ", CAPPED" } else { "" }
        )
    }

    /// Figures for the report (leaf-size sweep, build times, BVH comparison, probe timings on
    /// the GPU where there is one):
    /// `cargo test --lib accel::octree::tests::report -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn report() {
        use crate::Methods;
        use crate::accel::{AccelChoice, SceneAccel};
        use crate::gpu::layout::GpuRay;
        use crate::gpu::pack::Prepared;
        use crate::render::Caster;
        use crate::scene::Scene;
        use std::time::Instant;
        let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
        println!("threads: {}", rayon::current_num_threads());
        for n in [10_000usize, 100_000, 1_000_000] {
            let boxes = random_boxes(n, 7, 20.0 * (n as f64 / 1000.0).cbrt());
            for leaf_size in [2, 4, 8, 16] {
                let params = OctreeParams {
                    leaf_size,
                    ..defaults()
                };
                let start = Instant::now();
                let t = build(&boxes, &params);
                println!(
                    "{n} random boxes, leaf {leaf_size}: {:.0} ms, {}",
                    ms(start),
                    describe(&t.stats())
                );
            }
        }
        let gpu = crate::gpu::Gpu::new().ok();
        for path in [
            "scenes/meshes/spot.obj",
            "scenes/nff/balls.nff",
            "scenes/nff/gears.nff",
            "scenes/primitives/rotated-boxes.ray",
        ] {
            let scene = Scene::load(std::path::Path::new(path)).unwrap();
            with_scene_input(&scene, |input| {
                for leaf_size in [2, 4, 8, 16] {
                    let params = OctreeParams {
                        leaf_size,
                        ..defaults()
                    };
                    let start = Instant::now();
                    let t = Octree::build_with(input, &params);
                    println!(
                        "{path} ({} prims), leaf {leaf_size}: {:.0} ms, {}",
                        input.bounds.len(),
                        ms(start),
                        describe(&t.stats())
                    );
                }
            });
            let bvh = SceneAccel::build(&scene, AccelChoice::Bvh, &BuildParams::default());
            println!(
                "{path}: BVH {:.0} ms, {}",
                bvh.build_ms,
                describe(&bvh.accel.stats())
            );
            let Some(gpu) = &gpu else { continue };
            let mut times = Vec::new();
            for choice in [AccelChoice::Bvh, AccelChoice::Octree] {
                let prepared = Prepared::with_accel(&scene, choice, &BuildParams::default());
                let rays: Vec<GpuRay> = scene_rays(&prepared.bounds, 200_000, 91)
                    .iter()
                    .map(|r| prepared.gpu_ray(r.origin, r.dir, 1e30, false))
                    .collect();
                let mut c = Caster::from_prepared(&gpu.device, &gpu.queue, prepared).unwrap();
                let mut probe = |rays: &[GpuRay]| {
                    c.renderer
                        .probe(&gpu.device, &gpu.queue, &c.scene, rays, Methods::default())
                        .unwrap()
                };
                probe(&rays[..64]);
                let best = (0..5)
                    .map(|_| {
                        let start = Instant::now();
                        probe(&rays);
                        ms(start)
                    })
                    .fold(f64::INFINITY, f64::min);
                times.push(best);
            }
            println!(
                "{path}: probe of 200k rays on {} (best of 5): BVH {:.0} ms, octree {:.0} ms",
                gpu.info.name, times[0], times[1]
            );
        }
    }

    /// Rays at a scene's bounds: from inside, from outside, and axis-parallel with ±0
    /// components, aimed at random points inside; rounded to f32 so that both sides cast the
    /// same rays.
    fn scene_rays(b: &Aabb, n: usize, seed: u64) -> Vec<Ray> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let d = b.diagonal();
        let mut point = |grow: f64| {
            let u =
                DVec3::new(rng.random(), rng.random(), rng.random()) * (1.0 + 2.0 * grow) - grow;
            b.min + u * d
        };
        let f32ed = |v: DVec3| v.as_vec3().as_dvec3();
        (0..n)
            .map(|i| {
                let o = point(if i % 3 == 1 { 1.0 } else { 0.0 });
                let mut dir = (point(0.0) - o).normalize_or(DVec3::X);
                if i % 3 == 2 {
                    let a = i % 9 / 3;
                    let z = |k: usize| {
                        if (i / 9 + k).is_multiple_of(2) {
                            0.0
                        } else {
                            -0.0
                        }
                    };
                    dir = DVec3::new(z(0), z(1), z(2));
                    dir[a] = if i.is_multiple_of(2) { 1.0 } else { -1.0 };
                }
                Ray::new(f32ed(o), f32ed(dir))
            })
            .collect()
    }

    /// On real scenes the octree's f64 walk finds what the BVH's does (real shapes, the exact
    /// overlap tests and their padding), and, where Vulkan is available, the GPU kernel agrees
    /// with it on closest hits and occlusion.
    #[test]
    fn gpu_and_reference_agree_on_scenes() {
        use crate::Methods;
        use crate::accel::{AccelChoice, SceneAccel};
        use crate::gpu::layout::GpuRay;
        use crate::gpu::pack::Prepared;
        use crate::reference::Reference;
        use crate::render::Caster;
        use crate::scene::Scene;
        let gpu = match crate::gpu::Gpu::new() {
            Ok(g) => Some(g),
            Err(e) => {
                eprintln!("SKIPPED GPU part: {e}");
                None
            }
        };
        for path in [
            "scenes/primitives/rotated-boxes.ray",
            "scenes/nff/balls.nff",
            "scenes/meshes/spot.obj",
            "scenes/ray/snowman.ray",
        ] {
            let scene = Scene::load(std::path::Path::new(path)).unwrap();
            let params = BuildParams::default();
            let prepared = Prepared::with_accel(&scene, AccelChoice::Octree, &params);
            assert_eq!(prepared.accel.kind(), AccelKind::Octree);
            let bvh = SceneAccel::build(&scene, AccelChoice::Bvh, &params);
            let rays = scene_rays(&prepared.bounds, 3000, 81);
            let want: Vec<_> = {
                let r = Reference::new(&scene, &bvh);
                rays.iter().map(|ray| r.cast(ray, f64::INFINITY)).collect()
            };
            let got: Vec<_> = {
                let r = Reference::new(&scene, &prepared.accel);
                rays.iter().map(|ray| r.cast(ray, f64::INFINITY)).collect()
            };
            let mut hits = 0;
            for (i, (w, g)) in want.iter().zip(&got).enumerate() {
                match (w, g) {
                    (None, None) => {}
                    (Some(w), Some(g)) => {
                        assert!(
                            (w.t - g.t).abs() <= 1e-9 * w.t.max(1.0),
                            "{path} ray {i}: t {} vs BVH {}",
                            g.t,
                            w.t
                        );
                        hits += 1;
                    }
                    _ => panic!("{path} ray {i} {:?}: octree {g:?} vs BVH {w:?}", rays[i]),
                }
            }
            assert!(hits > rays.len() / 4, "{path}: only {hits} hits");
            let Some(gpu) = &gpu else { continue };
            let reference = Reference::new(&scene, &prepared.accel);
            let mut gpu_rays: Vec<GpuRay> = rays
                .iter()
                .map(|r| prepared.gpu_ray(r.origin, r.dir, 1e30, false))
                .collect();
            // Occlusion below and beyond the closest hit.
            let mut occl = Vec::new();
            for (r, h) in rays.iter().zip(&got) {
                let t_max = h.as_ref().map_or(1e6, |h| h.t);
                for scale in [0.5, 1.5] {
                    let t = t_max * scale;
                    occl.push(reference.occluded(r, t));
                    gpu_rays.push(prepared.gpu_ray(r.origin, r.dir, t, true));
                }
            }
            let mut caster = Caster::from_prepared(&gpu.device, &gpu.queue, prepared).unwrap();
            let (aov, ids) = caster
                .renderer
                .probe(
                    &gpu.device,
                    &gpu.queue,
                    &caster.scene,
                    &gpu_rays,
                    Methods::default(),
                )
                .unwrap();
            let mut same = 0;
            let mut errs = Vec::new();
            for (i, g) in got.iter().enumerate() {
                match g {
                    None if ids[i] == u32::MAX => same += 1,
                    Some(h) if ids[i] == h.prim => {
                        same += 1;
                        errs.push((aov[i].t as f64 - h.t).abs() / h.t.max(1e-9));
                    }
                    _ => {}
                }
            }
            errs.sort_by(f64::total_cmp);
            let occl_same = occl
                .iter()
                .zip(&ids[rays.len()..])
                .filter(|(w, g)| (**g == 1) == **w)
                .count();
            let n = rays.len() as f64;
            let p50 = errs.get(errs.len() / 2).copied().unwrap_or(0.0);
            eprintln!(
                "{path}: GPU closest agrees on {same}/{} rays, occluded on {occl_same}/{}, median t error {p50:.1e}",
                rays.len(),
                occl.len()
            );
            assert!(same as f64 >= 0.995 * n, "{path}: {same} of {n}");
            assert!(
                occl_same as f64 >= 0.995 * 2.0 * n,
                "{path}: occluded {occl_same} of {}",
                2.0 * n
            );
            assert!(p50 <= 1e-5, "{path}: median t error {p50}");
        }
    }
}
