//! kd-tree (axis-aligned BSP tree): a surface-area-heuristic build with perfect splits in
//! O(N log N) (Wald & Havran 2006, "On building fast kd-trees for ray tracing, and on doing that
//! in O(N log N)"), flattened into 8-byte nodes (pbrt's `KdAccelNode`) that
//! `shaders/accel/kdtree.wgsl` walks front to back.
//!
//! # Build
//!
//! Every primitive has, per axis, either a *start* and an *end* event (its clipped bounds' min
//! and max) or one *planar* event (min = max). The events of the root are sorted once per axis
//! by (position, type) with end < planar < start. At a node, one sweep per axis over its sorted
//! events counts the primitives left of, in and right of every candidate plane and evaluates the
//! SAH there (W&H Algorithm 4); the chosen split classifies each primitive as left-only,
//! right-only or straddling from the events of the split axis; the one-sided primitives' events
//! go to their child in order (still sorted), and only the straddlers are clipped to each
//! child's box (`Input::clip`, perfect splits), given new events, sorted (few of them: about
//! √N per node) and merged in. No list is ever re-sorted whole, so a level costs O(N) and the
//! build O(N log N).
//!
//! Positions are rounded outwards to f32 when events are made, so every split plane and every
//! node box is an f32 value: the GPU's planes are the builder's exactly.
//!
//! Which leaves reference a primitive follows from `Input::clip` alone: a straddler whose
//! clipped part in a child is empty stays out of it (for scenes, `Geometry::clip_bounds` runs
//! the exact overlap test, and clips triangles and polygons with Sutherland–Hodgman). A
//! primitive whose clipped part only touches the plane from one side (its bounds end there) goes
//! to that side only; one lying in the plane goes to the side the SAH chose for planar ones.
//!
//! Two things keep the constant factor down (the 871k-triangle dragon builds in 3–4 s on two
//! cores, 6 s of CPU, in the dev profile; about 4.5 times the BVH): a split with one side empty (most splits of a big build: the SAH carving empty
//! space) hands the node's events to the other child unchanged, and the per-split work arrays
//! live per thread instead of being allocated by each of the millions of nodes.
//!
//! ## Cost model
//!
//! `C(split) = λ · (K_T + K_I · (A_L/A · N_L + A_R/A · N_R))` against `C(leaf) = K_I · N`, with
//! K_T = [`TRAVERSAL_COST`] = 1, K_I = [`INTERSECTION_COST`] = 2 (a plane test costs half a
//! primitive test, as [`super::step_cost`] assumes for the kd-tree, so the tree minimises what
//! `auto` estimates), and λ = [`EMPTY_FACTOR`] = 0.8 where one side is empty (W&H's bonus for
//! cutting off empty space, applied to the whole cost as they do). A candidate lies strictly
//! inside the node. Primitives lying in the split plane go to the side the SAH prices lower
//! (left on a tie), as in W&H.
//!
//! ## Termination
//!
//! A node becomes a leaf where the SAH says so (no split cheaper than the leaf), where it
//! reaches the depth limit `min(round(8 + 1.3 · log2 N), MAX_DEPTH)` (pbrt's rule; [`MAX_DEPTH`]
//! = 64, far below the kernel's `MAX_STACK` of 256), or where the split would take the total
//! number of references past `max_refs_per_prim · N` (the guard against reference blow-up in
//! scenes of long overlapping primitives). The reference cap sets `capped` and a warning. The
//! depth limit does not: with the empty-space bonus the SAH keeps carving empty space around
//! isolated primitives, so ordinary scenes reach pbrt's limit routinely (it is the rule that
//! ends those cuts, not a failure); [`KdTree::depth_capped`] counts the leaves it stopped.
//!
//! The reference budget is passed down the recursion, so that the build stays deterministic
//! with threads: a sequential subtree hands what it did not use to its sibling, and where two
//! children are built in parallel the budget is shared in proportion to their sizes (so a
//! subtree may stop while the tree as a whole is still below the cap).
//!
//! # Traversal
//!
//! pbrt's: the ray is clipped to the root box; at an interior node the child on the origin's
//! side is near (a ray starting in the plane takes the side it moves into); the far child is
//! pushed with `[t_split, t_max]` where the ray reaches it. The near-only / far-only decisions
//! are widened by SLAB_ROBUST, so a crossing within rounding of the interval's end visits both.
//! A ray parallel to the plane (direction component ±0; in WGSL |d| < 1e-20, where
//! `safe_inverse` substitutes ±1e20) stays on its origin's side, and one lying in the plane
//! visits both children over the same interval. A hit ends the walk once it lies inside the
//! current leaf's interval (t ≤ the leaf's exit, widened by SLAB_ROBUST) and no in-plane node is
//! pending (its interval overlaps everything after it); otherwise the closest so far is kept and
//! pending nodes entered beyond it are dropped.
//!
//! # Figures
//!
//! `expected_steps` = Σ over nodes of area / root area and `expected_tests` = Σ over leaves of
//! area × references / root area: a random line through the root box meets a convex cell with
//! probability area / root area, and the walk (without early termination) visits every node
//! whose cell the ray meets and tests every reference of those leaves, a primitive once per
//! leaf it lies in.

use super::{Accel, AccelBuffer, AccelKind, AccelStats, BuildParams, Input, PrimTest};
use crate::geom::{Aabb, Ray};
use bytemuck::{Pod, Zeroable};
use glam::DVec3;

/// Deepest level a leaf may sit at (the root is level 0), whatever N: the WGSL traversal stack
/// holds one entry per level (see [`KdTree::stack_size`]).
pub const MAX_DEPTH: usize = 64;

/// K_T: cost of one interior node visit, in the SAH.
pub const TRAVERSAL_COST: f64 = 1.0;

/// K_I: cost of one primitive test, in the SAH.
pub const INTERSECTION_COST: f64 = 2.0;

/// λ: the SAH cost of a split with one empty side is multiplied by this (rays through the empty
/// side are culled at no primitive cost).
pub const EMPTY_FACTOR: f64 = 0.8;

/// `axis` value of a leaf in [`KdNode::info`].
pub const LEAF: u32 = 3;

/// Nodes with at least this many primitives build their children on two threads.
const PARALLEL_THRESHOLD: usize = 4096;

/// Nodes with at least this many primitives also sweep and split their three axes in parallel.
const PARALLEL_AXES: usize = 65536;

/// Widening of the f64 traversal's interval comparisons: a few ulps (2γ₃ in f64 is 6.7e−16), the
/// twin of SLAB_ROBUST in the WGSL walk.
const F64_ROBUST: f64 = 1.0 + 1e-15;

/// The largest primitive count: event words keep a node-local primitive index in 30 bits.
const MAX_PRIMS: usize = 1 << 30;

/// A node of the flattened tree, as the kernel reads it (pbrt's 8-byte `KdAccelNode`).
///
/// Depth-first order: an interior node's lower child (below the plane) directly follows it, so
/// only the upper child's index is stored. Kept in sync with `KdNode` in
/// `shaders/accel/kdtree.wgsl`.
///
/// | field | interior node | leaf |
/// |---|---|---|
/// | `split_or_first` | the split plane's position, as f32 bits | first index into `refs` |
/// | `info` bits 0–1 | split axis (0, 1, 2) | 3 ([`LEAF`]) |
/// | `info` bits 2–31 | index of the upper child (the lower is at `self + 1`) | number of references (≥ 0) |
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct KdNode {
    /// Split position as f32 bits (interior) or first slot-list entry (leaf).
    pub split_or_first: u32,
    /// Axis or [`LEAF`] in bits 0–1; upper child (interior) or count (leaf) above.
    pub info: u32,
}
const _: () = assert!(size_of::<KdNode>() == 8);

impl KdNode {
    fn leaf(first: u32, count: u32) -> KdNode {
        KdNode {
            split_or_first: first,
            info: count << 2 | LEAF,
        }
    }

    fn is_leaf(&self) -> bool {
        self.info & 3 == LEAF
    }

    fn axis(&self) -> usize {
        (self.info & 3) as usize
    }

    fn split(&self) -> f32 {
        f32::from_bits(self.split_or_first)
    }

    /// Upper child (interior) or reference count (leaf).
    fn upper(&self) -> u32 {
        self.info >> 2
    }
}

/// The tree's frame, as the kernel reads it. Kept in sync with `KdHeader` in
/// `shaders/accel/kdtree.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct KdHeader {
    /// Root box's smallest corner (f32 values, which the node boxes share).
    pub min: [f32; 3],
    /// Number of nodes: each is entered at most once per ray, which bounds the walk's loop.
    pub node_count: u32,
    /// Root box's largest corner.
    pub max: [f32; 3],
    /// Deepest leaf level (the stack the walk needs).
    pub depth: u32,
}
const _: () = assert!(size_of::<KdHeader>() == 32);

/// A built kd-tree.
#[derive(Debug)]
pub struct KdTree {
    /// The flattened tree, root first.
    pub nodes: Vec<KdNode>,
    /// Leaves' slot lists (a leaf's are `refs[first .. first + count]`); one 0 where there are
    /// none, so the GPU buffer is never empty.
    pub refs: Vec<u32>,
    /// The root box (f32 values).
    pub bounds: Aabb,
    /// Slot → primitive: the identity (a spatial partition names primitives by input index).
    pub order: Vec<u32>,
    /// Its figures.
    pub stats: AccelStats,
    /// Leaves that stopped at the depth limit although the SAH would split them (a normal end,
    /// not a cap: see the module's notes on termination).
    pub depth_capped: usize,
    /// Splits refused because the reference budget was spent.
    pub refs_capped: usize,
    /// The depth limit this tree was built with.
    pub max_depth: usize,
    /// The reference cap, `max_refs_per_prim · N`.
    pub max_refs: usize,
    /// Why the whole tree is one leaf, where the scene was beyond what the layout holds.
    pub unsplit: Option<&'static str>,
}

// ---- events ----------------------------------------------------------------------------------

/// One event: bits 32–63 the position as an order-preserving key, bits 30–31 the type, bits
/// 0–29 the primitive's index in its node. Sorting the words sorts by (position, type, primitive).
type Event = u64;

const END: u32 = 0;
const PLANAR: u32 = 1;
const START: u32 = 2;

/// f32 → u32 preserving order (−0 is made +0 first, so equal positions have equal keys).
#[inline(always)]
fn key(pos: f32) -> u32 {
    let b = (pos + 0.0).to_bits();
    if b >> 31 == 1 { !b } else { b | 0x8000_0000 }
}

#[inline(always)]
fn unkey(k: u32) -> f32 {
    f32::from_bits(if k >> 31 == 1 { k & 0x7fff_ffff } else { !k })
}

#[inline(always)]
fn event(pos: f32, ty: u32, prim: u32) -> Event {
    (key(pos) as u64) << 32 | (ty << 30 | prim) as u64
}

#[inline(always)]
fn ev_key(e: Event) -> u32 {
    (e >> 32) as u32
}

#[inline(always)]
fn ev_type(e: Event) -> u32 {
    (e as u32) >> 30
}

#[inline(always)]
fn ev_prim(e: Event) -> usize {
    (e as u32 & 0x3fff_ffff) as usize
}

#[inline(always)]
fn with_prim(e: Event, prim: u32) -> Event {
    (e & !0x3fff_ffff) | prim as u64
}

#[inline(always)]
fn down(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) > x { f.next_down() } else { f }
}

#[inline(always)]
fn up(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) < x { f.next_up() } else { f }
}

/// The f32 extent of `b` on `axis`, rounded outwards and kept inside the node box `node`.
#[inline(always)]
fn extent(b: &Aabb, node: &Aabb, axis: usize) -> (f32, f32) {
    let (nlo, nhi) = (node.min[axis] as f32, node.max[axis] as f32);
    let lo = down(b.min[axis]).clamp(nlo, nhi);
    let hi = up(b.max[axis]).clamp(lo, nhi);
    (lo, hi)
}

/// Append the events on `axis` of primitive `prim` with (clipped) bounds `b` inside `node`.
fn push_events(list: &mut Vec<Event>, b: &Aabb, node: &Aabb, axis: usize, prim: u32) {
    let (lo, hi) = extent(b, node, axis);
    if lo == hi {
        list.push(event(lo, PLANAR, prim));
    } else {
        list.push(event(lo, START, prim));
        list.push(event(hi, END, prim));
    }
}

/// Merge the sorted `new` into the sorted tail `list[start..]`, in place from the back.
fn merge_tail(list: &mut Vec<Event>, start: usize, new: &[Event]) {
    if new.is_empty() {
        return;
    }
    let mut i = list.len();
    let mut j = new.len();
    list.resize(list.len() + new.len(), 0);
    let mut k = list.len();
    while j > 0 {
        k -= 1;
        if i > start && list[i - 1] > new[j - 1] {
            list[k] = list[i - 1];
            i -= 1;
        } else {
            list[k] = new[j - 1];
            j -= 1;
        }
    }
}

// ---- build -----------------------------------------------------------------------------------

/// A node's primitives (input indices) and their events, which name them by position in
/// `prims`: per axis a sorted run, `events[ends[a - 1] .. ends[a]]` (from 0 for axis 0).
struct Node {
    prims: Vec<u32>,
    events: Vec<Event>,
    ends: [usize; 3],
}

impl Node {
    fn axis(&self, a: usize) -> &[Event] {
        let start = if a == 0 { 0 } else { self.ends[a - 1] };
        &self.events[start..self.ends[a]]
    }
}

/// The best plane found by the sweep.
#[derive(Clone, Copy, Debug)]
struct Split {
    cost: f64,
    axis: usize,
    pos: f32,
    /// Primitives lying in the plane go left.
    planar_left: bool,
    /// References of the two children (before straddlers are clipped; an upper bound).
    n_left: usize,
    n_right: usize,
}

/// The SAH's constants.
#[derive(Clone, Copy, Debug)]
struct Costs {
    traversal: f64,
    intersection: f64,
    empty_factor: f64,
}

impl Costs {
    #[inline(always)]
    fn sah(&self, p_left: f64, p_right: f64, n_left: usize, n_right: usize) -> f64 {
        let lambda = if n_left == 0 || n_right == 0 {
            self.empty_factor
        } else {
            1.0
        };
        lambda
            * (self.traversal
                + self.intersection * (p_left * n_left as f64 + p_right * n_right as f64))
    }
}

/// W&H Algorithm 4 on one axis: the cheapest plane strictly inside the node.
fn sweep(costs: &Costs, axis: usize, bx: &Aabb, n: usize, events: &[Event]) -> Option<Split> {
    let d = bx.diagonal();
    let area = bx.surface_area();
    // Node boxes are finite f32 boxes (the build checks the root), so no NaN reaches here.
    if area <= 0.0 || d[axis] <= 0.0 {
        return None;
    }
    let (j, k) = ((axis + 1) % 3, (axis + 2) % 3);
    let cap = d[j] * d[k];
    let ring = d[j] + d[k];
    let inv_area = 1.0 / area;
    let (lo, hi) = (bx.min[axis], bx.max[axis]);
    let (mut n_left, mut n_right) = (0usize, n);
    let mut best: Option<Split> = None;
    let mut i = 0;
    while i < events.len() {
        let kk = ev_key(events[i]);
        let (mut ends, mut planars, mut starts) = (0, 0, 0);
        while i < events.len() && ev_key(events[i]) == kk {
            match ev_type(events[i]) {
                END => ends += 1,
                PLANAR => planars += 1,
                _ => starts += 1,
            }
            i += 1;
        }
        n_right -= planars + ends;
        let p = unkey(kk) as f64;
        if p > lo && p < hi {
            let p_left = 2.0 * (cap + (p - lo) * ring) * inv_area;
            let p_right = 2.0 * (cap + (hi - p) * ring) * inv_area;
            let left = costs.sah(p_left, p_right, n_left + planars, n_right);
            let right = costs.sah(p_left, p_right, n_left, n_right + planars);
            let (cost, planar_left) = if left <= right {
                (left, true)
            } else {
                (right, false)
            };
            if best.is_none_or(|b| cost < b.cost) {
                let (nl, nr) = if planar_left {
                    (n_left + planars, n_right)
                } else {
                    (n_left, n_right + planars)
                };
                best = Some(Split {
                    cost,
                    axis,
                    pos: unkey(kk),
                    planar_left,
                    n_left: nl,
                    n_right: nr,
                });
            }
        }
        n_left += starts + planars;
    }
    best
}

fn find_split(costs: &Costs, bx: &Aabb, node: &Node) -> Option<Split> {
    let n = node.prims.len();
    let sw = |a: usize| sweep(costs, a, bx, n, node.axis(a));
    let (a, (b, c)) = if n >= PARALLEL_AXES {
        rayon::join(|| sw(0), || rayon::join(|| sw(1), || sw(2)))
    } else {
        (sw(0), (sw(1), sw(2)))
    };
    // Lowest cost; on a tie the lower axis.
    [a, b, c]
        .into_iter()
        .flatten()
        .fold(None, |best: Option<Split>, s| match best {
            Some(b) if b.cost <= s.cost => Some(b),
            _ => Some(s),
        })
}

/// The two child boxes of a split.
fn child_boxes(bx: &Aabb, axis: usize, pos: f32) -> (Aabb, Aabb) {
    let mut left = *bx;
    let mut right = *bx;
    left.max[axis] = pos as f64;
    right.min[axis] = pos as f64;
    (left, right)
}

// Per-primitive flags of a split: in the left child, in the right child, straddling (its
// events are remade from its clipped bounds rather than passed down).
const IN_LEFT: u8 = 1;
const IN_RIGHT: u8 = 2;
const STRADDLES: u8 = 4;

/// Work arrays of [`split_node`], kept per thread so that the millions of small nodes of a big
/// build do not each allocate them.
#[derive(Default)]
struct Scratch {
    flags: Vec<u8>,
    map: Vec<[u32; 2]>,
    straddlers: Vec<u32>,
    clipped: Vec<(Aabb, Aabb)>,
    new: [Vec<Event>; 2],
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// W&H Algorithm 5 and the event split: the children's primitives and sorted events. Large
/// nodes clip their straddlers in parallel (and use their own work arrays, since a thread
/// waiting in rayon may run another node's split meanwhile).
fn split_node(input: &Input, node: Node, bx: &Aabb, s: &Split) -> (Node, Node) {
    // Cutting off empty space (most splits of a big build): every primitive lies on one side,
    // none straddles, and the node's events, all within the child's box, pass down unchanged.
    let empty = || Node {
        prims: Vec::new(),
        events: Vec::new(),
        ends: [0; 3],
    };
    if s.n_left == 0 {
        return (empty(), node);
    }
    if s.n_right == 0 {
        return (node, empty());
    }
    if node.prims.len() >= PARALLEL_THRESHOLD {
        return split_with(input, node, bx, s, &mut Scratch::default(), true);
    }
    SCRATCH.with(|cell| split_with(input, node, bx, s, &mut cell.borrow_mut(), false))
}

fn split_with(
    input: &Input,
    node: Node,
    bx: &Aabb,
    s: &Split,
    w: &mut Scratch,
    parallel: bool,
) -> (Node, Node) {
    let n = node.prims.len();
    let split_key = key(s.pos);
    let flags = &mut w.flags;
    flags.clear();
    flags.resize(n, IN_LEFT | IN_RIGHT | STRADDLES);
    for &e in node.axis(s.axis) {
        let (p, k) = (ev_prim(e), ev_key(e));
        match ev_type(e) {
            END if k <= split_key => flags[p] = IN_LEFT,
            START if k >= split_key => flags[p] = IN_RIGHT,
            PLANAR => {
                flags[p] = if k < split_key || (k == split_key && s.planar_left) {
                    IN_LEFT
                } else {
                    IN_RIGHT
                }
            }
            _ => {}
        }
    }
    let (lbox, rbox) = child_boxes(bx, s.axis, s.pos);

    // Perfect splits: the straddlers clipped to each child. One whose clipped part in a child is
    // empty (its bounds cross the plane, its shape does not) stays out of that child.
    w.straddlers.clear();
    w.straddlers
        .extend((0..n as u32).filter(|&p| flags[p as usize] & STRADDLES != 0));
    let clip_both = |&p: &u32| {
        let prim = node.prims[p as usize] as usize;
        ((input.clip)(prim, &lbox), (input.clip)(prim, &rbox))
    };
    w.clipped.clear();
    if parallel && w.straddlers.len() >= PARALLEL_THRESHOLD {
        use rayon::prelude::*;
        w.straddlers
            .par_iter()
            .map(clip_both)
            .collect_into_vec(&mut w.clipped);
    } else {
        w.clipped.extend(w.straddlers.iter().map(clip_both));
    }
    for (&p, (l, r)) in w.straddlers.iter().zip(&w.clipped) {
        flags[p as usize] = STRADDLES
            | if l.is_empty() { 0 } else { IN_LEFT }
            | if r.is_empty() { 0 } else { IN_RIGHT };
    }

    // Child-local indices, assigned in parent order so that remapping keeps events sorted.
    let map = &mut w.map;
    map.clear();
    map.resize(n, [0; 2]);
    let mut lprims = Vec::with_capacity(s.n_left);
    let mut rprims = Vec::with_capacity(s.n_right);
    for p in 0..n {
        if flags[p] & IN_LEFT != 0 {
            map[p][0] = lprims.len() as u32;
            lprims.push(node.prims[p]);
        }
        if flags[p] & IN_RIGHT != 0 {
            map[p][1] = rprims.len() as u32;
            rprims.push(node.prims[p]);
        }
    }

    // Per axis: the one-sided primitives' events go to their child in order (the straddlers'
    // old ones are dropped), then the straddlers' new events, sorted, are merged in.
    let per_prim = node.events.len() as f64 / n.max(1) as f64;
    let mut levents = Vec::with_capacity((per_prim * lprims.len() as f64) as usize + 8);
    let mut revents = Vec::with_capacity((per_prim * rprims.len() as f64) as usize + 8);
    let mut lends = [0; 3];
    let mut rends = [0; 3];
    for axis in 0..3 {
        let (lstart, rstart) = (levents.len(), revents.len());
        for &e in node.axis(axis) {
            let p = ev_prim(e);
            match flags[p] {
                IN_LEFT => levents.push(with_prim(e, map[p][0])),
                IN_RIGHT => revents.push(with_prim(e, map[p][1])),
                _ => {}
            }
        }
        let [lnew, rnew] = &mut w.new;
        lnew.clear();
        rnew.clear();
        for (&p, (l, r)) in w.straddlers.iter().zip(&w.clipped) {
            let m = map[p as usize];
            if !l.is_empty() {
                push_events(lnew, l, &lbox, axis, m[0]);
            }
            if !r.is_empty() {
                push_events(rnew, r, &rbox, axis, m[1]);
            }
        }
        lnew.sort_unstable();
        rnew.sort_unstable();
        merge_tail(&mut levents, lstart, lnew);
        merge_tail(&mut revents, rstart, rnew);
        lends[axis] = levents.len();
        rends[axis] = revents.len();
    }
    (
        Node {
            prims: lprims,
            events: levents,
            ends: lends,
        },
        Node {
            prims: rprims,
            events: revents,
            ends: rends,
        },
    )
}

struct Ctx<'a, 'b> {
    input: &'a Input<'b>,
    max_depth: usize,
    costs: Costs,
}

/// The flat tree as it is written, with the figures gathered on the way.
#[derive(Default)]
struct Out {
    nodes: Vec<KdNode>,
    refs: Vec<u32>,
    leaves: usize,
    empty_leaves: usize,
    depth: usize,
    max_leaf_size: usize,
    /// Σ area over nodes and Σ area × count over leaves (the expected-work model).
    area_steps: f64,
    area_tests: f64,
    depth_capped: usize,
    refs_capped: usize,
}

impl Out {
    fn leaf(&mut self, index: usize, prims: &[u32], area: f64, depth: usize) {
        self.leaves += 1;
        self.empty_leaves += prims.is_empty() as usize;
        self.depth = self.depth.max(depth);
        self.max_leaf_size = self.max_leaf_size.max(prims.len());
        self.area_tests += area * prims.len() as f64;
        self.nodes[index] = KdNode::leaf(self.refs.len() as u32, prims.len() as u32);
        self.refs.extend_from_slice(prims);
    }

    /// Append a subtree built on its own, moving its indices past what is here.
    fn append(&mut self, o: Out) {
        let (node_off, ref_off) = (self.nodes.len() as u32, self.refs.len() as u32);
        self.nodes.extend(o.nodes.into_iter().map(|mut nd| {
            if nd.is_leaf() {
                nd.split_or_first += ref_off;
            } else {
                nd.info += node_off << 2;
            }
            nd
        }));
        self.refs.extend_from_slice(&o.refs);
        self.leaves += o.leaves;
        self.empty_leaves += o.empty_leaves;
        self.depth = self.depth.max(o.depth);
        self.max_leaf_size = self.max_leaf_size.max(o.max_leaf_size);
        self.area_steps += o.area_steps;
        self.area_tests += o.area_tests;
        self.depth_capped += o.depth_capped;
        self.refs_capped += o.refs_capped;
    }
}

/// Build the subtree of `node` in box `bx` into `out`, depth first (the lower child right
/// after its parent); `budget` is how many references above one per primitive of this subtree
/// it may still add. Returns the budget left.
fn build_rec(ctx: &Ctx, node: Node, bx: Aabb, depth: usize, budget: usize, out: &mut Out) -> usize {
    let index = out.nodes.len();
    out.nodes.push(KdNode::zeroed());
    let area = bx.surface_area();
    out.area_steps += area;
    let n = node.prims.len();
    if n == 0 {
        out.leaf(index, &[], area, depth);
        return budget;
    }
    let split = match find_split(&ctx.costs, &bx, &node) {
        Some(s) if s.cost < ctx.costs.intersection * n as f64 => s,
        _ => {
            out.leaf(index, &node.prims, area, depth);
            return budget;
        }
    };
    if depth >= ctx.max_depth {
        out.depth_capped += 1;
        out.leaf(index, &node.prims, area, depth);
        return budget;
    }
    let extra = (split.n_left + split.n_right).saturating_sub(n);
    if extra > budget {
        out.refs_capped += 1;
        out.leaf(index, &node.prims, area, depth);
        return budget;
    }
    let (left, right) = split_node(ctx.input, node, &bx, &split);
    let used = (left.prims.len() + right.prims.len()).saturating_sub(n);
    let budget = budget - used.min(budget);
    let (lbox, rbox) = child_boxes(&bx, split.axis, split.pos);
    let (upper, left_over) = if n >= PARALLEL_THRESHOLD {
        let (nl, nr) = (left.prims.len(), right.prims.len());
        let lb = (((budget as f64) * nl as f64 / (nl + nr).max(1) as f64) as usize).min(budget);
        let mut upper_out = Out::default();
        let (la, lr) = rayon::join(
            || build_rec(ctx, left, lbox, depth + 1, lb, out),
            || build_rec(ctx, right, rbox, depth + 1, budget - lb, &mut upper_out),
        );
        let upper = out.nodes.len();
        out.append(upper_out);
        (upper, la + lr)
    } else {
        let rest = build_rec(ctx, left, lbox, depth + 1, budget, out);
        let upper = out.nodes.len();
        (upper, build_rec(ctx, right, rbox, depth + 1, rest, out))
    };
    out.nodes[index] = KdNode {
        split_or_first: split.pos.to_bits(),
        info: (upper as u32) << 2 | split.axis as u32,
    };
    left_over
}

/// pbrt's depth limit, 8 + 1.3 · log2 N rounded, within [`MAX_DEPTH`].
pub fn max_depth(n: usize) -> usize {
    ((8.0 + 1.3 * (n.max(1) as f64).log2()).round() as usize).min(MAX_DEPTH)
}

/// Whether a box is finite in f32 (so that its areas and plane tests are numbers).
fn finite_f32(b: &Aabb) -> bool {
    let ok = |x: f64| (x as f32).is_finite();
    (0..3).all(|a| ok(b.min[a]) && ok(b.max[a]))
}

impl KdTree {
    /// Build over `input` with `params.max_refs_per_prim` as the reference cap; `order` is the
    /// identity, slots are input indices.
    pub fn build(input: &Input, params: &BuildParams) -> KdTree {
        let n = input.bounds.len();
        let order: Vec<u32> = (0..n as u32).collect();
        // Leaves address `refs` with u32 indices.
        let max_refs =
            (params.max_refs_per_prim.max(0.0) * n as f64).min(u32::MAX as f64 / 2.0) as usize;

        // Primitives whose bounds hold no point (or are not numbers) can be hit nowhere.
        let usable = |b: &Aabb| !b.is_empty() && b.min.is_finite() && b.max.is_finite();
        let scene = input
            .bounds
            .iter()
            .filter(|b| usable(b))
            .fold(Aabb::EMPTY, |a, b| a.union(b));
        let bounds = if scene.is_empty() {
            Aabb::new(DVec3::ZERO, DVec3::ZERO)
        } else {
            let (min, max) = super::bvh::round_out(&scene);
            Aabb::new(
                DVec3::from_array(min.map(f64::from)),
                DVec3::from_array(max.map(f64::from)),
            )
        };

        let max_depth = max_depth(n);
        let ctx = Ctx {
            input,
            max_depth,
            costs: Costs {
                traversal: TRAVERSAL_COST,
                intersection: INTERSECTION_COST,
                empty_factor: EMPTY_FACTOR,
            },
        };
        let prims: Vec<u32> = (0..n as u32)
            .filter(|&p| usable(&input.bounds[p as usize]))
            .collect();
        // A scene beyond what the event words or f32 planes hold is one leaf: slow and correct.
        let unsplit = if n >= MAX_PRIMS {
            Some("more primitives than the kd-tree's event words hold (2^30)")
        } else if !finite_f32(&bounds) {
            Some("scene bounds beyond the f32 range")
        } else {
            None
        };
        let mut out = Out::default();
        if prims.is_empty() || unsplit.is_some() {
            out.nodes.push(KdNode::zeroed());
            out.area_steps = bounds.surface_area();
            out.leaf(0, &prims, bounds.surface_area(), 0);
        } else {
            let mut events = Vec::with_capacity(6 * prims.len());
            let mut ends = [0; 3];
            for (axis, end) in ends.iter_mut().enumerate() {
                for (local, &p) in prims.iter().enumerate() {
                    push_events(
                        &mut events,
                        &input.bounds[p as usize],
                        &bounds,
                        axis,
                        local as u32,
                    );
                }
                *end = events.len();
            }
            {
                use rayon::prelude::*;
                let (a, rest) = events.split_at_mut(ends[0]);
                let (b, c) = rest.split_at_mut(ends[1] - ends[0]);
                rayon::join(
                    || a.par_sort_unstable(),
                    || rayon::join(|| b.par_sort_unstable(), || c.par_sort_unstable()),
                );
            }
            let budget = max_refs.saturating_sub(prims.len());
            build_rec(
                &ctx,
                Node {
                    prims,
                    events,
                    ends,
                },
                bounds,
                0,
                budget,
                &mut out,
            );
        }

        let mut stats = AccelStats {
            nodes: out.nodes.len(),
            leaves: out.leaves,
            empty_leaves: out.empty_leaves,
            depth: out.depth,
            max_leaf_size: out.max_leaf_size,
            refs: out.refs.len(),
            ..Default::default()
        };
        stats.refs_per_prim = if n == 0 {
            0.0
        } else {
            stats.refs as f64 / n as f64
        };
        let root_area = bounds.surface_area();
        if root_area > 0.0 {
            stats.expected_steps = out.area_steps / root_area;
            stats.expected_tests = out.area_tests / root_area;
        } else {
            stats.expected_steps = stats.nodes as f64;
            stats.expected_tests = stats.refs as f64;
        }
        stats.capped = out.refs_capped > 0 || unsplit.is_some();
        let mut refs = out.refs;
        if refs.is_empty() {
            refs.push(0);
        }
        stats.gpu_bytes = size_of_val(out.nodes.as_slice())
            + size_of_val(refs.as_slice())
            + size_of::<KdHeader>();
        assert!(
            stats.depth <= MAX_DEPTH,
            "kd-tree depth {} beyond {MAX_DEPTH}",
            stats.depth
        );
        KdTree {
            nodes: out.nodes,
            refs,
            bounds,
            order,
            stats,
            depth_capped: out.depth_capped,
            refs_capped: out.refs_capped,
            max_depth,
            max_refs,
            unsplit,
        }
    }

    /// The GPU header.
    pub fn header(&self) -> KdHeader {
        let f = |v: DVec3| v.as_vec3().to_array();
        KdHeader {
            min: f(self.bounds.min),
            node_count: self.nodes.len() as u32,
            max: f(self.bounds.max),
            depth: self.stats.depth as u32,
        }
    }

    /// The ray's parameter interval inside the root box, clipped to [0, t_max].
    fn root_interval(&self, ray: &Ray, t_max: f64) -> Option<(f64, f64)> {
        let (mut t0, mut t1) = (0.0f64, t_max);
        for a in 0..3 {
            if ray.dir[a] == 0.0 {
                if ray.origin[a] < self.bounds.min[a] || ray.origin[a] > self.bounds.max[a] {
                    return None;
                }
                continue;
            }
            let n = (self.bounds.min[a] - ray.origin[a]) * ray.inv_dir[a];
            let f = (self.bounds.max[a] - ray.origin[a]) * ray.inv_dir[a];
            t0 = t0.max(n.min(f));
            t1 = t1.min(n.max(f));
        }
        let t1 = t1 * F64_ROBUST;
        (t0 <= t1).then_some((t0, t1))
    }

    /// The f64 walk both queries share, step for step the WGSL `kd_walk`; with `any_hit` it
    /// stops at the first hit.
    fn walk(
        &self,
        ray: &Ray,
        t_max: f64,
        test: &mut PrimTest,
        any_hit: bool,
        steps: &mut usize,
    ) -> Option<(f64, u32)> {
        let (mut t_min, mut t_far) = self.root_interval(ray, t_max)?;
        let mut hit_t = t_max;
        let mut best = None;
        // (node, t_min, t_max, in the plane); at most one entry per ancestor of the current node.
        let mut stack: Vec<(usize, f64, f64, bool)> = Vec::with_capacity(self.stats.depth.max(1));
        // Pending in-plane entries, whose intervals overlap everything after them.
        let mut in_plane = 0usize;
        let mut index = 0usize;
        loop {
            let node = self.nodes[index];
            *steps += 1;
            if !node.is_leaf() {
                let axis = node.axis();
                let split = node.split() as f64;
                let below = index + 1;
                let above = node.upper() as usize;
                let (o, d) = (ray.origin[axis], ray.dir[axis]);
                if d == 0.0 {
                    if o == split {
                        // In the plane: both sides, over the same interval.
                        stack.push((above, t_min, t_far, true));
                        in_plane += 1;
                        index = below;
                    } else {
                        index = if o < split { below } else { above };
                    }
                    continue;
                }
                let t_plane = (split - o) * ray.inv_dir[axis];
                let below_first = o < split || (o == split && d < 0.0);
                let (near, far) = if below_first {
                    (below, above)
                } else {
                    (above, below)
                };
                if t_plane <= 0.0 || t_plane > t_far * F64_ROBUST {
                    index = near;
                } else if t_plane * F64_ROBUST < t_min {
                    index = far;
                } else {
                    let ts = t_plane.clamp(t_min, t_far);
                    stack.push((far, ts, t_far, false));
                    index = near;
                    t_far = ts;
                }
                continue;
            }
            let first = node.split_or_first as usize;
            for &slot in &self.refs[first..first + node.upper() as usize] {
                if let Some(t) = test(slot, hit_t)
                    && t < hit_t
                {
                    hit_t = t;
                    best = Some((t, slot));
                    if any_hit {
                        return best;
                    }
                }
            }
            // Every pending node other than an in-plane one starts at or beyond this leaf's exit,
            // so a hit inside the leaf is the closest.
            if hit_t <= t_far * F64_ROBUST && in_plane == 0 {
                return best;
            }
            // The next pending node that can still hold a closer hit.
            loop {
                let Some((i, a, b, plane)) = stack.pop() else {
                    return best;
                };
                in_plane -= plane as usize;
                if a <= hit_t {
                    index = i;
                    t_min = a;
                    t_far = b;
                    break;
                }
            }
        }
    }
}

impl Accel for KdTree {
    fn kind(&self) -> AccelKind {
        AccelKind::Kdtree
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
                bytemuck::bytes_of(&self.header()).to_vec(),
            ),
        ]
    }

    /// The depth: a push happens at an interior node and holds one of its children, and every
    /// entry below the top was pushed at a strictly shallower level, so a walk at a leaf of
    /// depth D holds at most D entries (one per ancestor).
    fn stack_size(&self) -> u32 {
        self.stats.depth.max(1) as u32
    }

    fn stats(&self) -> AccelStats {
        self.stats
    }

    fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        if let Some(why) = self.unsplit {
            w.push(format!("the kd-tree is one leaf: {why}"));
        }
        if self.refs_capped > 0 {
            w.push(format!(
                "the kd-tree reached its reference cap ({} = max_refs_per_prim × {} primitives): {} nodes were left unsplit",
                self.max_refs,
                self.order.len(),
                self.refs_capped
            ));
        }
        w
    }

    fn closest(&self, ray: &Ray, t_max: f64, test: &mut PrimTest) -> Option<(f64, u32)> {
        self.walk(ray, t_max, test, false, &mut 0)
    }

    fn occluded(&self, ray: &Ray, t_max: f64, test: &mut PrimTest) -> bool {
        self.walk(ray, t_max, test, true, &mut 0).is_some()
    }

    fn leaves(&self) -> Vec<(Aabb, Vec<u32>)> {
        let mut out = Vec::new();
        let mut todo = vec![(0usize, self.bounds)];
        while let Some((i, bx)) = todo.pop() {
            let node = self.nodes[i];
            if node.is_leaf() {
                let first = node.split_or_first as usize;
                out.push((bx, self.refs[first..first + node.upper() as usize].to_vec()));
            } else {
                let (l, r) = child_boxes(&bx, node.axis(), node.split());
                todo.push((node.upper() as usize, r));
                todo.push((i + 1, l));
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
    use std::time::Instant;

    /// Boxes as primitives: overlap is box overlap, the clipped part is the box ∩ the node.
    fn build_boxes(boxes: &[Aabb], params: &BuildParams) -> KdTree {
        let overlaps = |i: usize, b: &Aabb| boxes[i].overlaps(b);
        let clip = |i: usize, b: &Aabb| boxes[i].intersection(b);
        let input = Input {
            bounds: boxes,
            overlaps: &overlaps,
            clip: &clip,
        };
        KdTree::build(&input, params)
    }

    /// The flat tree is well formed: children after their parent and in range, planes strictly
    /// inside their node's box, leaves' lists in range, the depth within the limit, the leaves
    /// tiling the root box (their volumes add up).
    fn check_structure(kd: &KdTree) {
        let mut volume = 0.0;
        let mut todo = vec![(0usize, kd.bounds, 0usize)];
        let mut seen = 0;
        while let Some((i, bx, depth)) = todo.pop() {
            seen += 1;
            let node = kd.nodes[i];
            assert!(depth <= kd.stats.depth && depth <= kd.max_depth);
            if node.is_leaf() {
                let first = node.split_or_first as usize;
                assert!(first + node.upper() as usize <= kd.refs.len());
                let d = bx.diagonal();
                volume += d.x * d.y * d.z;
            } else {
                let (a, s) = (node.axis(), node.split() as f64);
                assert!(s > bx.min[a] && s < bx.max[a], "plane {s} outside {bx:?}");
                let upper = node.upper() as usize;
                assert!(upper > i + 1 && upper < kd.nodes.len());
                let (l, r) = child_boxes(&bx, a, node.split());
                todo.push((i + 1, l, depth + 1));
                todo.push((upper, r, depth + 1));
            }
        }
        assert_eq!(seen, kd.nodes.len(), "every node reachable once");
        let d = kd.bounds.diagonal();
        let root = d.x * d.y * d.z;
        assert!(
            (volume - root).abs() <= 1e-9 * root.max(1e-300),
            "{volume} vs {root}"
        );
        assert!(kd.stats.depth <= kd.max_depth);
        assert!(kd.stack_size() >= 1 && kd.stack_size() as usize >= kd.stats.depth);
    }

    fn check_all(boxes: &[Aabb], seed: u64, spread: f64) -> KdTree {
        let kd = build_boxes(boxes, &BuildParams::default());
        check_structure(&kd);
        check_references(&kd, boxes, true);
        let mut rays = random_rays(600, seed, spread);
        rays.extend(in_plane_rays(&kd, 200, seed));
        check_against_brute_force(&kd, boxes, &rays);
        kd
    }

    /// Rays lying in the tree's split planes (origin on a plane, that axis's component ±0), the
    /// case where both children must be visited over the same interval.
    fn in_plane_rays(kd: &KdTree, n: usize, seed: u64) -> Vec<Ray> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let planes: Vec<(usize, f64)> = kd
            .nodes
            .iter()
            .filter(|n| !n.is_leaf())
            .map(|n| (n.axis(), n.split() as f64))
            .collect();
        if planes.is_empty() {
            return Vec::new();
        }
        let lo = kd.bounds.min;
        let size = kd.bounds.diagonal();
        (0..n)
            .map(|i| {
                let (axis, s) = planes[rng.random_range(0..planes.len())];
                let mut o = lo + DVec3::new(rng.random(), rng.random(), rng.random()) * size * 1.4
                    - size * 0.2;
                o[axis] = s;
                let mut d = DVec3::new(rng.random(), rng.random(), rng.random()) * 2.0 - DVec3::ONE;
                d[axis] = if i % 2 == 0 { 0.0 } else { -0.0 };
                if i % 3 == 0 {
                    // Also axis-parallel within the plane.
                    let b = (axis + 1 + i % 2) % 3;
                    let c = 3 - axis - b;
                    d[c] = if rng.random() { 0.0 } else { -0.0 };
                    d[b] = if rng.random() { 1.0 } else { -1.0 };
                }
                Ray::new(o, d.normalize_or(DVec3::X))
            })
            .collect()
    }

    #[test]
    fn random_box_sets_agree_with_brute_force() {
        for (n, seed, spread) in [(1, 1, 20.0), (2, 2, 20.0), (50, 3, 20.0), (5000, 4, 100.0)] {
            let boxes = random_boxes(n, seed, spread);
            let kd = check_all(&boxes, seed, spread);
            let s = kd.stats();
            println!("{n} boxes: {s:?}");
            assert!(!s.capped && kd.warnings().is_empty());
            if n == 5000 {
                assert!(s.leaves > 500 && s.refs_per_prim < 8.0, "{s:?}");
            }
        }
    }

    #[test]
    fn identical_boxes_make_one_leaf() {
        let boxes = vec![Aabb::new(DVec3::ZERO, DVec3::ONE); 1000];
        let kd = check_all(&boxes, 5, 1.0);
        // Every event lies on the root's boundary: no candidate plane.
        assert_eq!(kd.nodes.len(), 1);
        assert_eq!(kd.stats.max_leaf_size, 1000);
        assert!(!kd.stats.capped);
    }

    #[test]
    fn flat_and_planar_sets() {
        // Boxes flattened onto z = 3: every primitive is planar on z, the root box has no depth.
        let mut boxes = random_boxes(2000, 6, 20.0);
        for b in &mut boxes {
            b.min.z = 3.0;
            b.max.z = 3.0;
        }
        let kd = check_all(&boxes, 6, 20.0);
        assert!(kd.stats.leaves > 50, "{:?}", kd.stats);
        // Planar boxes on a few shared planes across the volume (walls), plus boxes on a lattice
        // so that split planes fall on the coordinates the rays start from.
        let mut walls = Vec::new();
        for i in 0..300 {
            let x = (i % 6) as f64 * 2.5;
            let y = (i / 6) as f64 * 0.4;
            walls.push(Aabb::new(
                DVec3::new(x, y, 0.0),
                DVec3::new(x, y + 0.3, 5.0),
            ));
            let c = DVec3::new((i % 7) as f64, (i % 5) as f64, (i % 3) as f64) * 2.5;
            walls.push(Aabb::new(c, c + DVec3::splat(2.5)));
        }
        check_all(&walls, 7, 20.0);
    }

    #[test]
    fn empty_and_degenerate_input() {
        let kd = build_boxes(&[], &BuildParams::default());
        assert_eq!(kd.nodes.len(), 1);
        assert_eq!(kd.stack_size(), 1);
        assert!(kd.gpu_buffers().iter().all(|(_, b)| !b.is_empty()));
        let ray = Ray::new(DVec3::ZERO, DVec3::X);
        assert!(
            kd.closest(&ray, f64::INFINITY, &mut |_, _| Some(1.0))
                .is_none()
        );
        // Empty and NaN bounds are referenced nowhere and break nothing.
        let nan = Aabb::new(DVec3::splat(f64::NAN), DVec3::splat(f64::NAN));
        let boxes = vec![
            Aabb::EMPTY,
            nan,
            Aabb::new(DVec3::ZERO, DVec3::ONE),
            Aabb::new(DVec3::splat(2.0), DVec3::splat(3.0)),
        ];
        let kd = build_boxes(&boxes, &BuildParams::default());
        assert!(kd.leaves().iter().all(|(_, s)| s.iter().all(|&p| p >= 2)));
        // Tiny and huge scenes: f32 planes at both ends of the range.
        for scale in [1e-30, 1e30] {
            let boxes: Vec<Aabb> = random_boxes(300, 8, 20.0)
                .iter()
                .map(|b| Aabb::new(b.min * scale, b.max * scale))
                .collect();
            let kd = build_boxes(&boxes, &BuildParams::default());
            check_structure(&kd);
            check_references(&kd, &boxes, true);
            assert!(kd.stats.leaves > 10, "{scale}: {:?}", kd.stats);
        }
        // Beyond the f32 range: one leaf and a warning, still correct.
        let boxes = vec![
            Aabb::new(DVec3::ZERO, DVec3::ONE),
            Aabb::new(DVec3::splat(1e39), DVec3::splat(2e39)),
        ];
        let kd = build_boxes(&boxes, &BuildParams::default());
        assert_eq!(kd.nodes.len(), 1);
        assert!(kd.stats.capped && !kd.warnings().is_empty());
    }

    #[test]
    fn reference_cap_stops_splitting_and_warns() {
        // Long overlapping slabs: every split duplicates most of them.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let boxes: Vec<Aabb> = (0..2000)
            .map(|i| {
                let c = DVec3::new(rng.random(), rng.random(), rng.random()) * 20.0;
                let mut h = DVec3::splat(0.2);
                h[i % 3] = 15.0;
                Aabb::new(c - h, c + h)
            })
            .collect();
        let free = build_boxes(&boxes, &BuildParams::default());
        let params = BuildParams {
            max_refs_per_prim: 1.5,
            ..Default::default()
        };
        let kd = build_boxes(&boxes, &params);
        println!("free: {:?}\ncapped: {:?}", free.stats, kd.stats);
        assert!(free.stats.refs_per_prim > 1.5, "{:?}", free.stats);
        assert!(kd.stats.capped && kd.refs_capped > 0);
        assert!(kd.stats.refs as f64 <= 1.5 * boxes.len() as f64);
        assert!(
            kd.warnings().iter().any(|w| w.contains("reference cap")),
            "{:?}",
            kd.warnings()
        );
        check_structure(&kd);
        check_references(&kd, &boxes, true);
        check_against_brute_force(&kd, &boxes, &random_rays(300, 9, 20.0));
        // A cap below one reference per primitive leaves the root whole.
        let none = build_boxes(
            &boxes,
            &BuildParams {
                max_refs_per_prim: 0.5,
                ..Default::default()
            },
        );
        assert_eq!(none.nodes.len(), 1);
        assert!(none.stats.capped);
    }

    #[test]
    fn depth_limit_holds_where_every_split_peels_one_box() {
        // Boxes at 2^i along a diagonal: the cheapest plane always cuts off the largest box, so
        // an unlimited build would go one level per box.
        let boxes: Vec<Aabb> = (0..400)
            .map(|i| {
                let c = 1.05f64.powi(i);
                Aabb::new(DVec3::splat(c), DVec3::splat(c * 1.01))
            })
            .collect();
        let kd = build_boxes(&boxes, &BuildParams::default());
        println!("{:?}", kd.stats);
        assert_eq!(kd.stats.depth, max_depth(400));
        assert!(kd.depth_capped > 0);
        check_structure(&kd);
        check_references(&kd, &boxes, true);
        check_against_brute_force(&kd, &boxes, &random_rays(300, 10, 30.0));
        assert_eq!(max_depth(871_414), 34);
        assert_eq!(max_depth(1 << 60), MAX_DEPTH);
    }

    #[test]
    fn perfect_splits_use_the_clipped_bounds() {
        // Thin diagonal rods whose bounds are fat boxes: a clipper that knows the rod keeps it
        // out of the nodes its box reaches and the rod does not.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let rods: Vec<(DVec3, DVec3)> = (0..500)
            .map(|_| {
                let a = DVec3::new(rng.random(), rng.random(), rng.random()) * 20.0;
                let d =
                    DVec3::new(rng.random(), rng.random(), rng.random()) * 6.0 - DVec3::splat(3.0);
                (a, a + d)
            })
            .collect();
        let bounds: Vec<Aabb> = rods
            .iter()
            .map(|&(a, b)| Aabb::from_points([a, b]))
            .collect();
        // The rod's part inside the box, by clipping its parameter interval to the slabs.
        let seg = |i: usize, b: &Aabb| {
            let (a, e) = rods[i];
            let (mut t0, mut t1) = (0.0f64, 1.0f64);
            for k in 0..3 {
                let d = e[k] - a[k];
                if d == 0.0 {
                    if a[k] < b.min[k] || a[k] > b.max[k] {
                        return Aabb::EMPTY;
                    }
                    continue;
                }
                let (n, f) = ((b.min[k] - a[k]) / d, (b.max[k] - a[k]) / d);
                t0 = t0.max(n.min(f));
                t1 = t1.min(n.max(f));
            }
            if t0 > t1 {
                return Aabb::EMPTY;
            }
            Aabb::from_points([a + (e - a) * t0, a + (e - a) * t1]).intersection(b)
        };
        let overlaps = |i: usize, b: &Aabb| !seg(i, b).is_empty();
        let input = Input {
            bounds: &bounds,
            overlaps: &overlaps,
            clip: &seg,
        };
        let kd = KdTree::build(&input, &BuildParams::default());
        let boxy = build_boxes(&bounds, &BuildParams::default());
        println!("rods: {:?}\nboxes: {:?}", kd.stats, boxy.stats);
        check_structure(&kd);
        // Every leaf holds exactly the rods that meet it (a hair of slack for the rounding of
        // the clipped ends to f32).
        for (cell, slots) in kd.leaves() {
            let grown = Aabb::new(cell.min - DVec3::splat(1e-5), cell.max + DVec3::splat(1e-5));
            let shrunk = Aabb::new(cell.min + DVec3::splat(1e-5), cell.max - DVec3::splat(1e-5));
            for p in 0..rods.len() {
                let listed = slots.contains(&(p as u32));
                if !shrunk.is_empty() && !seg(p, &shrunk).is_empty() {
                    assert!(listed, "leaf {cell:?} misses rod {p}");
                }
                if listed {
                    assert!(
                        !seg(p, &grown).is_empty(),
                        "leaf {cell:?} lists rod {p}, which misses it"
                    );
                }
            }
        }
        assert!(kd.stats.expected_tests < boxy.stats.expected_tests);
    }

    #[test]
    fn build_time_grows_like_n_log_n() {
        let time = |n: usize| {
            let boxes = random_boxes(n, 12, (n as f64).cbrt() * 2.0);
            let start = Instant::now();
            let kd = build_boxes(&boxes, &BuildParams::default());
            (start.elapsed().as_secs_f64(), kd.stats)
        };
        let _ = time(20_000); // warm up the thread pool and the allocator
        let (a, sa) = time(20_000);
        let (b, sb) = time(80_000);
        println!(
            "kd-tree build: 20k boxes {:.1} ms ({} nodes, {:.2} refs/prim), 80k boxes {:.1} ms ({} nodes, {:.2} refs/prim), ratio {:.2} (N log N predicts 4.6)",
            a * 1e3,
            sa.nodes,
            sa.refs_per_prim,
            b * 1e3,
            sb.nodes,
            sb.refs_per_prim,
            b / a
        );
        // Loose: a quadratic build would be 16×; shared cores make timings noisy.
        assert!(b / a < 10.0, "ratio {}", b / a);
    }

    #[test]
    fn node_and_header_match_their_wgsl_twins() {
        use crate::geom::{SphereMethod, TriangleMethod};
        use crate::gpu::kernel::*;
        use crate::scene::Kind;
        let spec = |kinds: &[Kind], entry: Entry, shade: ShadeMode| KernelSpec {
            entry,
            accel: AccelKind::Kdtree,
            counters: shade == ShadeMode::Cost,
            kinds: kinds.iter().copied().collect(),
            triangle: TriangleMethod::default(),
            sphere: SphereMethod::default(),
            smooth: false,
            shade,
            lights: LightSet {
                count: 1,
                directional: true,
                spot: true,
                specular: true,
                one_material: None,
            },
            shadows: true,
            aov: entry == Entry::Cast,
            planes: 1,
            bounded: 10,
            stack_size: 30,
            packet: false,
            packet_words: false,
            packet_pair: false,
            triangles_at: None,
        };
        let src = spec(&[Kind::Triangle], Entry::Probe, ShadeMode::Shaded)
            .source()
            .unwrap();
        let module = validate(&src).unwrap_or_else(|e| panic!("{e}"));
        crate::gpu::kernel::twin!(module, "KdNode", KdNode, [split_or_first, info]);
        crate::gpu::kernel::twin!(module, "KdHeader", KdHeader, [min, node_count, max, depth]);
        let sets: [&[Kind]; 4] = [
            &[Kind::Triangle],
            &[Kind::Sphere, Kind::Plane],
            &[
                Kind::Triangle,
                Kind::Box,
                Kind::Polygon,
                Kind::ConvexPolygon,
            ],
            &Kind::ALL,
        ];
        for kinds in sets {
            for entry in [Entry::Cast, Entry::Probe] {
                for shade in ShadeMode::ALL {
                    let s = spec(kinds, entry, shade);
                    let src = s.source().unwrap();
                    assert!(src.contains("fn kd_walk"));
                    validate(&src).unwrap_or_else(|e| panic!("{}\n{e}", s.name()));
                    if shade == ShadeMode::Cost && entry == Entry::Cast {
                        assert!(
                            src.contains("cost_steps += 1u") && src.contains("cost_tests += 1u")
                        );
                    }
                }
            }
        }
    }

    /// Rays at a scene: from around its bounds towards random points in it, and from inside.
    fn scene_rays(bounds: &Aabb, n: usize, seed: u64) -> Vec<Ray> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let size = bounds.diagonal();
        let mut point = |s: f64| {
            bounds.min - size * (s - 1.0) * 0.5
                + DVec3::new(rng.random(), rng.random(), rng.random()) * size * s
        };
        (0..n)
            .map(|i| {
                let o = point(if i % 2 == 0 { 3.0 } else { 1.0 });
                let t = point(1.0);
                Ray::new(o, (t - o).normalize_or(DVec3::X))
            })
            .collect()
    }

    /// Rays lying in the planes of the leaves' faces (split planes and the root's faces), with
    /// that component +0 or −0.
    fn leaf_plane_rays(accel: &dyn Accel, bounds: &Aabb, n: usize, seed: u64) -> Vec<Ray> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let leaves = accel.leaves();
        (0..n)
            .map(|i| {
                let (cell, _) = &leaves[rng.random_range(0..leaves.len())];
                let axis = i % 3;
                let mut o = bounds.min
                    + DVec3::new(rng.random(), rng.random(), rng.random()) * bounds.diagonal();
                o[axis] = if i % 6 < 3 {
                    cell.min[axis]
                } else {
                    cell.max[axis]
                };
                let mut d = DVec3::new(rng.random(), rng.random(), rng.random()) * 2.0 - DVec3::ONE;
                d[axis] = if i % 2 == 0 { 0.0 } else { -0.0 };
                Ray::new(o, d.normalize_or(DVec3::X))
            })
            .collect()
    }

    /// The kd-tree's f64 walk finds what the BVH's finds on real scenes (triangles clipped by
    /// Sutherland–Hodgman, spheres by their bounds), and its figures.
    fn check_scene(path: &str) -> (crate::accel::SceneAccel, crate::scene::Scene) {
        use crate::accel::{AccelChoice, SceneAccel};
        use crate::reference::Reference;
        let scene = crate::scene::Scene::load(std::path::Path::new(path))
            .unwrap_or_else(|e| panic!("{path}: {e}"));
        let params = BuildParams::default();
        let kd = SceneAccel::build(&scene, AccelChoice::Kdtree, &params);
        let bvh = SceneAccel::build(&scene, AccelChoice::Bvh, &params);
        let s = kd.accel.stats();
        println!(
            "{path}: {} prims, build {:.1} ms (BVH {:.1} ms); {} nodes, {} leaves ({} empty), depth {}, max leaf {}, {:.2} refs/prim, {} GPU bytes, expected {:.1} steps + {:.1} tests (BVH {:.1} + {:.1}); auto cost {:.1} vs BVH {:.1}",
            kd.prims.len(),
            kd.build_ms,
            bvh.build_ms,
            s.nodes,
            s.leaves,
            s.empty_leaves,
            s.depth,
            s.max_leaf_size,
            s.refs_per_prim,
            s.gpu_bytes,
            s.expected_steps,
            s.expected_tests,
            bvh.accel.stats().expected_steps,
            bvh.accel.stats().expected_tests,
            crate::accel::auto_cost(AccelKind::Kdtree, &s),
            crate::accel::auto_cost(AccelKind::Bvh, &bvh.accel.stats()),
        );
        assert!(kd.accel.warnings().is_empty(), "{:?}", kd.accel.warnings());
        let (rk, rb) = (Reference::new(&scene, &kd), Reference::new(&scene, &bvh));
        // Where the two walks disagree, brute force over every shape decides (the BVH's slab
        // test misses boxes whose face holds a ray with a ±0 component).
        let brute = |ray: &Ray, t_max: f64| {
            scene
                .shapes
                .iter()
                .filter_map(|sh| {
                    sh.geometry
                        .intersect(ray, crate::reference::REFERENCE_METHODS)
                })
                .filter(|&t| t < t_max)
                .min_by(f64::total_cmp)
        };
        let (mut hits, mut bvh_wrong) = (0, 0);
        let mut rays = scene_rays(&kd.bounds, 2000, 13);
        rays.extend(leaf_plane_rays(kd.accel.as_ref(), &kd.bounds, 1000, 15));
        for (i, ray) in rays.iter().enumerate() {
            let (a, b) = (rk.cast(ray, f64::INFINITY), rb.cast(ray, f64::INFINITY));
            let (ta, tb) = (a.as_ref().map(|h| h.t), b.as_ref().map(|h| h.t));
            let same = |x: Option<f64>, y: Option<f64>| match (x, y) {
                (None, None) => true,
                (Some(x), Some(y)) => (x - y).abs() <= 1e-9 * y,
                _ => false,
            };
            if !same(ta, tb) {
                let want = brute(ray, f64::INFINITY);
                assert!(
                    same(ta, want),
                    "ray {i} {ray:?}: kd-tree {a:?}, BVH {b:?}, brute force {want:?}"
                );
                bvh_wrong += 1;
            }
            hits += ta.is_some() as usize;
            let t = ta.unwrap_or(1e30);
            for t_max in [t * 0.5, t * 1.01] {
                let got = rk.occluded(ray, t_max);
                if got != rb.occluded(ray, t_max) {
                    assert_eq!(got, brute(ray, t_max).is_some(), "ray {i}, t_max {t_max}");
                }
            }
        }
        if bvh_wrong > 0 {
            println!(
                "  the BVH's walk disagreed with brute force on {bvh_wrong} rays (the kd-tree's did not)"
            );
        }
        assert!(hits > 200, "{hits}");
        // Measured work of the f64 walks (closest hit, early termination included), over the
        // bounded primitives as SceneAccel builds them.
        let ids = &kd.prims;
        let geo = |slot: usize| &scene.shapes[ids[slot] as usize].geometry;
        let mut bounds: Vec<Aabb> = Vec::new();
        for (slot, _) in ids.iter().enumerate() {
            let b = geo(slot).bounds();
            let flat = matches!(
                geo(slot).kind(),
                crate::scene::Kind::Triangle
                    | crate::scene::Kind::ConvexPolygon
                    | crate::scene::Kind::Polygon
            );
            bounds.push(if flat { b } else { crate::accel::pad(b) });
        }
        let overlaps = |i: usize, b: &Aabb| geo(i).overlaps(&crate::accel::pad(*b));
        let clip = |i: usize, b: &Aabb| crate::accel::pad(geo(i).clip_bounds(b)).intersection(b);
        let input = Input {
            bounds: &bounds,
            overlaps: &overlaps,
            clip: &clip,
        };
        let cpu = || {
            let mut u: libc::rusage = unsafe { std::mem::zeroed() };
            unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
            (u.ru_utime.tv_sec + u.ru_stime.tv_sec) as f64
                + (u.ru_utime.tv_usec + u.ru_stime.tv_usec) as f64 * 1e-6
        };
        let (c0, w0) = (cpu(), Instant::now());
        let tree = KdTree::build(&input, &params);
        let (c1, w1) = (cpu(), w0.elapsed().as_secs_f64());
        let _bvh = crate::accel::bvh::Bvh::build(&bounds);
        let (c2, w2) = (cpu(), w0.elapsed().as_secs_f64() - w1);
        println!(
            "  own build: kd-tree {:.2} s wall, {:.2} s CPU; BVH {:.2} s wall, {:.2} s CPU",
            w1,
            c1 - c0,
            w2,
            c2 - c1
        );
        let (mut steps, mut tests, mut btests) = (0usize, 0usize, 0usize);
        let rays = scene_rays(&kd.bounds, 2000, 14);
        for ray in &rays {
            let methods = crate::reference::REFERENCE_METHODS;
            let mut test = |slot: u32, t: f64| {
                tests += 1;
                geo(slot as usize)
                    .intersect(ray, methods)
                    .filter(|&x| x < t)
            };
            tree.walk(ray, f64::INFINITY, &mut test, false, &mut steps);
            let mut btest = |slot: u32, t: f64| {
                btests += 1;
                let g = &scene.shapes[bvh.prims[slot as usize] as usize].geometry;
                g.intersect(ray, methods).filter(|&x| x < t)
            };
            bvh.accel.closest(ray, f64::INFINITY, &mut btest);
        }
        println!(
            "  leaves stopped by the depth limit: {} of {}",
            tree.depth_capped, tree.stats.leaves
        );
        println!(
            "  measured per ray (f64 walk, closest): {:.1} nodes, {:.1} tests (BVH {:.1} tests)",
            steps as f64 / rays.len() as f64,
            tests as f64 / rays.len() as f64,
            btests as f64 / rays.len() as f64
        );
        (kd, scene)
    }

    #[test]
    fn scenes_agree_with_the_bvh() {
        let root = env!("CARGO_MANIFEST_DIR");
        for f in [
            "scenes/meshes/spot.obj",
            "scenes/nff/balls.nff",
            "scenes/meshes/CornellBox-Original.obj",
        ] {
            check_scene(&format!("{root}/{f}"));
        }
    }

    /// Build time and figures on a big mesh: `PINHOLE_KD_SCENE=path cargo test --lib
    /// kdtree::tests::big_scene -- --ignored --nocapture` (the dragon: join
    /// `dragon_vrip.ply.gz.part*`).
    #[test]
    #[ignore]
    fn big_scene() {
        let Ok(path) = std::env::var("PINHOLE_KD_SCENE") else {
            eprintln!("SKIPPED: set PINHOLE_KD_SCENE");
            return;
        };
        check_scene(&path);
    }

    /// The kernel's walk on lavapipe (or whatever adapter there is) against the f64 reference
    /// through the same tree: closest hits and any-hit answers, on rays at the scene, from
    /// inside, and lying in the tree's planes with ±0 components.
    #[test]
    fn gpu_walk_agrees_with_the_reference() {
        use crate::accel::AccelChoice;
        use crate::gpu::layout::GpuRay;
        use crate::reference::Reference;
        let gpu = match crate::gpu::Gpu::new() {
            Ok(g) => g,
            Err(e) => {
                eprintln!("SKIPPED: no GPU adapter ({e})");
                return;
            }
        };
        let root = env!("CARGO_MANIFEST_DIR");
        for f in [
            "scenes/meshes/spot.obj",
            "scenes/nff/balls.nff",
            "scenes/meshes/CornellBox-Original.obj",
        ] {
            let path = format!("{root}/{f}");
            let scene = crate::scene::Scene::load(std::path::Path::new(&path))
                .unwrap_or_else(|e| panic!("{path}: {e}"));
            let prepared = crate::gpu::pack::Prepared::with_accel(
                &scene,
                AccelChoice::Kdtree,
                &BuildParams::default(),
            );
            let bounds = prepared.accel.bounds;
            let mut rays = scene_rays(&bounds, 3000, 21);
            let n_general = rays.len();
            rays.extend(leaf_plane_rays(
                prepared.accel.accel.as_ref(),
                &bounds,
                1000,
                22,
            ));
            // The reference casts the f32-rounded ray the GPU sees.
            let rays: Vec<Ray> = rays
                .iter()
                .map(|r| Ray::new(r.origin.as_vec3().as_dvec3(), r.dir.as_vec3().as_dvec3()))
                .collect();
            let mut caster =
                crate::render::Caster::from_prepared(&gpu.device, &gpu.queue, prepared)
                    .unwrap_or_else(|e| panic!("{e}"));
            let reference = Reference::new(&scene, &caster.scene.prepared.accel);
            let cpu: Vec<_> = rays
                .iter()
                .map(|r| reference.cast(r, f64::INFINITY))
                .collect();
            // Every other ray asks the any-hit query, with a limit past the closest hit or, for
            // half of those, short of it.
            let limit = |i: usize| match &cpu[i] {
                Some(h) if i % 4 == 1 => h.t * 0.5,
                Some(h) => h.t * 1.5,
                None => 1e30,
            };
            let gpu_rays: Vec<GpuRay> = rays
                .iter()
                .enumerate()
                .map(|(i, r)| {
                    let t_max = if i % 2 == 1 { limit(i) } else { 3e38 };
                    caster
                        .scene
                        .prepared
                        .gpu_ray(r.origin, r.dir, t_max, i % 2 == 1)
                })
                .collect();
            let (aov, ids) = caster
                .renderer
                .probe(
                    &gpu.device,
                    &gpu.queue,
                    &caster.scene,
                    &gpu_rays,
                    crate::Methods::default(),
                )
                .unwrap_or_else(|e| panic!("{e}"));
            gpu.errors.check("probe").unwrap_or_else(|e| panic!("{e}"));
            // A walk that skips a leaf loses hits (a miss or a farther one); a hit the f64
            // routine does not see is the f32 routine's own (a ray in a triangle's plane).
            let tol = |t: f64| 1e-4 * t + 1e-5 * bounds.diagonal().length();
            // Rays in the tree's planes lie, by construction, in planes through vertices (the
            // planes are events): they graze edges and faces, where the f32 routines on f32
            // vertices and the f64 ones on f64 vertices may each see a hit the other does not.
            let general = n_general;
            let (mut lost, mut extra, mut hits) = (Vec::new(), Vec::new(), 0);
            for (i, r) in rays.iter().enumerate() {
                if i % 2 == 1 {
                    let want = reference.occluded(r, gpu_rays[i].t_max as f64);
                    match (ids[i] == 1, want) {
                        (false, true) => lost.push(format!(
                            "ray {i} any-hit: GPU none, CPU {:?}",
                            cpu[i].as_ref().map(|c| (c.t, c.prim))
                        )),
                        (true, false) => extra.push(i),
                        _ => {}
                    }
                    continue;
                }
                let g = (ids[i] != u32::MAX).then(|| (aov[i].t as f64, ids[i]));
                match (g, &cpu[i]) {
                    (None, None) => {}
                    (Some((tg, _)), Some(c)) if (tg - c.t).abs() <= tol(c.t) => hits += 1,
                    (Some((tg, _)), Some(c)) if tg < c.t => extra.push(i),
                    (Some(_), None) => extra.push(i),
                    (g, c) => lost.push(format!(
                        "ray {i} {r:?}: GPU {g:?}, CPU {:?}",
                        c.as_ref().map(|c| (c.t, c.prim))
                    )),
                }
            }
            let odd: Vec<usize> = extra.iter().copied().filter(|&i| i < general).collect();
            println!(
                "{f}: {} rays, {hits} closest hits agree, {} lost, {} found only by the f32 routines ({} of them not in the tree's planes)",
                rays.len(),
                lost.len(),
                extra.len(),
                odd.len()
            );
            for l in &lost {
                println!("  {l}");
            }
            // f32 against f64 may differ on a grazing ray or two; a traversal bug loses many.
            assert!(
                lost.len() * 500 <= rays.len(),
                "{f}: {} hits lost:\n{}",
                lost.len(),
                lost[..lost.len().min(20)].join("\n")
            );
            // A walk cannot make hits up: an extra one off the tree's planes would be suspect.
            assert!(
                odd.len() * 500 <= rays.len(),
                "{f}: extra hits on rays {odd:?}"
            );
            assert!(hits > 300, "{f}: {hits}");
        }
    }
}
