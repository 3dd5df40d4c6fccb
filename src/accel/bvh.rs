//! Bounding volume hierarchy: a binned-SAH build tree on the CPU, flattened into the 32-byte
//! nodes the GPU walks (`shaders/accel/bvh.wgsl`), with every node's two children side by side.
//!
//! Two types, as in pbrt-v4: [`BuildNode`] is the tree the builder makes (f64 bounds, boxed
//! children; the CPU reference walks it), [`FlatNode`] is the array the kernel reads. The builder
//! never makes a tree deeper than [`MAX_DEPTH`], which is the size of the kernel's traversal
//! stack, so the stack cannot overflow whatever the scene, nor a leaf of more than
//! [`MAX_LEAF_COUNT`] primitives, which the walk packs into 8 bits.

use super::{Accel, AccelBuffer, AccelKind, AccelStats, PrimTest};
use crate::geom::{Aabb, Ray};
use bytemuck::{Pod, Zeroable};
use glam::DVec3;

/// Deepest level a leaf may sit at (the root is level 0). The WGSL traversal stack holds this
/// many entries: traversal pushes at most one node per level it descends.
pub const MAX_DEPTH: usize = 64;

/// The most primitives a leaf holds, whatever `max_leaf` asks: the walk carries a pending leaf
/// as one word, its count in the top 8 bits (shaders/accel/bvh.wgsl `bvh_item`).
pub const MAX_LEAF_COUNT: usize = 255;

/// Levels kept below the SAH's depth limit for splitting a leaf of more than
/// [`MAX_LEAF_COUNT`] primitives (one the limit forced) into halves: 2^16 × 255 leaves hold more
/// than the 2^24 primitives the GPU walk can address.
const SPLIT_LEVELS: usize = 16;

/// The SAH recursion's depth limit: a node this deep becomes a leaf, split by slot if too big.
pub const SAH_DEPTH: usize = MAX_DEPTH - SPLIT_LEVELS;

/// Number of bins per axis of the binned SAH.
const BINS: usize = 32;

/// Cost of visiting an interior node (testing its two children's boxes), relative to one
/// primitive test.
pub const TRAVERSAL_COST: f64 = 1.0;

/// Leaves never hold more primitives than this unless no split can separate them (all centroids
/// coincide) or the depth limit is reached.
/// The default of [`crate::accel::BuildParams::bvh_max_leaf`].
pub const MAX_LEAF_SIZE: usize = 8;

/// Above this many primitives a node's children are built on two threads.
const PARALLEL_THRESHOLD: usize = 4096;

/// One node of the tree the builder makes.
#[derive(Debug)]
pub struct BuildNode {
    /// Bounds of everything below.
    pub bounds: Aabb,
    /// A leaf's primitives or an interior node's children.
    pub content: BuildContent,
}

/// What a [`BuildNode`] holds.
#[derive(Debug)]
pub enum BuildContent {
    /// Primitives `order[first .. first + count]` of the [`Bvh`].
    Leaf {
        /// First slot.
        first: u32,
        /// Number of slots (≥ 1).
        count: u32,
    },
    /// Two children.
    Interior {
        /// The two subtrees; the first is the lower half along `axis`.
        children: Box<[BuildNode; 2]>,
        /// The axis the split was made on (0, 1, 2).
        axis: u8,
    },
}

/// A node of the flattened tree, as the kernel reads it.
///
/// The root is node 0; every interior node's two children lie side by side (the pairs in
/// depth-first order), so that the walk reads both children's boxes, and what each holds, in
/// one 64-byte fetch (Aila & Laine 2009 keep the same two boxes in the parent). Kept in sync
/// with `BvhNode` in `shaders/accel/bvh.wgsl`.
///
/// | field | interior node | leaf |
/// |---|---|---|
/// | `min`, `max` | bounds of the subtree | bounds of its primitives |
/// | `index` | index of the first child (the second is at `index + 1`) | first slot in the primitive arrays |
/// | `count` | 0 | number of primitives (1 ..= [`MAX_LEAF_COUNT`]) |
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct FlatNode {
    /// Smallest corner, rounded down to f32.
    pub min: [f32; 3],
    /// First child (interior) or first slot (leaf).
    pub index: u32,
    /// Largest corner, rounded up to f32.
    pub max: [f32; 3],
    /// 0 for interior nodes, else the number of primitives in the leaf.
    pub count: u32,
}
const _: () = assert!(size_of::<FlatNode>() == 32);

/// Figures that describe a built tree.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct BvhStats {
    /// Total nodes.
    pub nodes: usize,
    /// Leaves among them.
    pub leaves: usize,
    /// Deepest leaf level (root = 0).
    pub depth: usize,
    /// Largest leaf.
    pub max_leaf_size: usize,
    /// SAH cost of the tree relative to its root's area, in units of one primitive test.
    pub sah_cost: f64,
    /// Expected node visits of a ray through the root box (area-weighted).
    pub expected_steps: f64,
    /// Expected primitive tests of the same ray.
    pub expected_tests: f64,
}

/// A built hierarchy.
#[derive(Debug)]
pub struct Bvh {
    /// The build tree.
    pub root: BuildNode,
    /// Slot → primitive index: leaves refer to runs of slots.
    pub order: Vec<u32>,
    /// The flattened tree.
    pub nodes: Vec<FlatNode>,
    /// Its figures.
    pub stats: BvhStats,
}

#[derive(Clone, Copy)]
struct Item {
    bounds: Aabb,
    centroid: DVec3,
    prim: u32,
}

#[derive(Clone, Copy)]
struct Bin {
    bounds: Aabb,
    count: usize,
}

impl Bvh {
    /// Build over primitives with the given bounds; `order` then holds indices into `bounds`.
    ///
    /// With no primitives (a scene of planes only) the tree is one empty leaf, which kernels
    /// for such scenes never read.
    pub fn build(bounds: &[Aabb]) -> Bvh {
        Self::build_with(bounds, MAX_LEAF_SIZE)
    }

    /// [`Bvh::build`] with leaves of at most `max_leaf` primitives (at least 1, at most
    /// [`MAX_LEAF_COUNT`]) where a split can separate them; the SAH decides below that.
    pub fn build_with(bounds: &[Aabb], max_leaf: usize) -> Bvh {
        let max_leaf = max_leaf.clamp(1, MAX_LEAF_COUNT);
        assert!(bounds.len() < u32::MAX as usize);
        if bounds.is_empty() {
            let root = BuildNode {
                bounds: Aabb::EMPTY,
                content: BuildContent::Leaf { first: 0, count: 0 },
            };
            return Bvh {
                root,
                order: Vec::new(),
                nodes: vec![FlatNode::zeroed()],
                stats: BvhStats {
                    nodes: 1,
                    leaves: 1,
                    ..Default::default()
                },
            };
        }
        let mut items: Vec<Item> = bounds
            .iter()
            .enumerate()
            .map(|(i, b)| Item {
                bounds: *b,
                centroid: b.center(),
                prim: i as u32,
            })
            .collect();
        let root = build_node(&mut items, 0, 0, max_leaf);
        let order: Vec<u32> = items.iter().map(|it| it.prim).collect();
        let mut stats = BvhStats::default();
        let mut nodes = vec![flat_record(&root)];
        flatten(&root, 0, 0, &mut nodes, &mut stats);
        let root_area = root.bounds.surface_area();
        stats.sah_cost = if root_area > 0.0 {
            sah_cost(&root) / root_area
        } else {
            order.len() as f64
        };
        let (steps, tests) = expected_work(&root);
        if root_area > 0.0 {
            stats.expected_steps = steps / root_area;
            stats.expected_tests = tests / root_area;
        } else {
            stats.expected_steps = stats.nodes as f64;
            stats.expected_tests = order.len() as f64;
        }
        assert!(
            stats.depth <= MAX_DEPTH,
            "BVH depth {} exceeds the traversal stack ({MAX_DEPTH})",
            stats.depth
        );
        Bvh {
            root,
            order,
            nodes,
            stats,
        }
    }

    /// Bytes the flattened tree takes on the GPU.
    pub fn gpu_bytes(&self) -> usize {
        size_of_val(self.nodes.as_slice())
    }
}

/// A leaf of `items`, or where they are more than [`MAX_LEAF_COUNT`] (the SAH's depth limit
/// forced the leaf), a subtree of leaves splitting them in halves by slot.
fn leaf(items: &[Item], offset: usize, depth: usize) -> BuildNode {
    let bounds = items.iter().fold(Aabb::EMPTY, |b, it| b.union(&it.bounds));
    let n = items.len();
    if n > MAX_LEAF_COUNT && depth < MAX_DEPTH {
        let mid = n / 2;
        let a = leaf(&items[..mid], offset, depth + 1);
        let b = leaf(&items[mid..], offset + mid, depth + 1);
        return BuildNode {
            bounds,
            content: BuildContent::Interior {
                children: Box::new([a, b]),
                axis: 0,
            },
        };
    }
    BuildNode {
        bounds,
        content: BuildContent::Leaf {
            first: offset as u32,
            count: n as u32,
        },
    }
}

/// Build the subtree over `items`, which occupy slots `offset..offset + items.len()`.
fn build_node(items: &mut [Item], offset: usize, depth: usize, max_leaf: usize) -> BuildNode {
    let n = items.len();
    if n == 1 || depth >= SAH_DEPTH {
        return leaf(items, offset, depth);
    }
    let (bounds, cbounds) = node_bounds(items);
    let extent = cbounds.diagonal();
    let scale = DVec3::splat(BINS as f64) / extent;
    let bins = bin_all(items, &cbounds, scale);

    // Best split over all three axes: (cost, axis, bin index of the first right bin).
    let mut best: Option<(f64, usize, usize)> = None;
    for axis in 0..3 {
        if extent[axis] <= 0.0 {
            continue;
        }
        let bins = &bins[axis];
        // Sweep from the right to get the right-hand areas, then from the left.
        let mut right_area = [0.0; BINS];
        let mut right_count = [0usize; BINS];
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        for i in (1..BINS).rev() {
            acc = acc.union(&bins[i].bounds);
            cnt += bins[i].count;
            right_area[i] = acc.surface_area();
            right_count[i] = cnt;
        }
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        for i in 1..BINS {
            acc = acc.union(&bins[i - 1].bounds);
            cnt += bins[i - 1].count;
            if cnt == 0 || right_count[i] == 0 {
                continue;
            }
            let cost = acc.surface_area() * cnt as f64 + right_area[i] * right_count[i] as f64;
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, i));
            }
        }
    }

    let area = bounds.surface_area();
    let leaf_cost = n as f64;
    let split = best.map(|(cost, axis, bin)| {
        let c = if area > 0.0 {
            TRAVERSAL_COST + cost / area
        } else {
            f64::INFINITY
        };
        (c, axis, bin)
    });
    let (axis, mid) = match split {
        Some((cost, _, _)) if cost >= leaf_cost && n <= max_leaf => {
            return leaf(items, offset, depth);
        }
        Some((_, axis, bin)) => {
            let lo = cbounds.min[axis];
            let mid = partition(items, |it| bin_of(it.centroid[axis], lo, scale[axis]) < bin);
            (axis, mid)
        }
        None => {
            // All centroids coincide: no plane separates them. Split the list in half so that
            // leaves stay small (both halves have the same bounds, the cost is honest).
            if n <= max_leaf {
                return leaf(items, offset, depth);
            }
            (0, n / 2)
        }
    };
    debug_assert!(mid > 0 && mid < n);
    let (left, right) = items.split_at_mut(mid);
    let (a, b) = if n >= PARALLEL_THRESHOLD {
        rayon::join(
            || build_node(left, offset, depth + 1, max_leaf),
            || build_node(right, offset + mid, depth + 1, max_leaf),
        )
    } else {
        (
            build_node(left, offset, depth + 1, max_leaf),
            build_node(right, offset + mid, depth + 1, max_leaf),
        )
    };
    BuildNode {
        bounds,
        content: BuildContent::Interior {
            children: Box::new([a, b]),
            axis: axis as u8,
        },
    }
}

/// Items per chunk when a large node's bounds and bins are computed on several threads.
const PARALLEL_CHUNK: usize = 16384;

/// The bounds of the items and of their centroids; in parallel chunks for large nodes (the
/// top levels of the tree, where one node holds most primitives and the recursion has not yet
/// fanned out over the cores).
fn node_bounds(items: &[Item]) -> (Aabb, Aabb) {
    let fold = |c: &[Item]| {
        c.iter().fold((Aabb::EMPTY, Aabb::EMPTY), |(b, cb), it| {
            (b.union(&it.bounds), cb.grow(it.centroid))
        })
    };
    if items.len() < PARALLEL_THRESHOLD {
        return fold(items);
    }
    use rayon::prelude::*;
    items.par_chunks(PARALLEL_CHUNK).map(fold).reduce(
        || (Aabb::EMPTY, Aabb::EMPTY),
        |a, b| (a.0.union(&b.0), a.1.union(&b.1)),
    )
}

/// The SAH bins of all three axes (axes with no extent get garbage that is never read).
fn bin_all(items: &[Item], cbounds: &Aabb, scale: DVec3) -> [[Bin; BINS]; 3] {
    let empty = [[Bin {
        bounds: Aabb::EMPTY,
        count: 0,
    }; BINS]; 3];
    let fill = |c: &[Item]| {
        let mut bins = empty;
        for it in c {
            for (axis, axis_bins) in bins.iter_mut().enumerate() {
                let b = bin_of(it.centroid[axis], cbounds.min[axis], scale[axis]);
                axis_bins[b].count += 1;
                axis_bins[b].bounds = axis_bins[b].bounds.union(&it.bounds);
            }
        }
        bins
    };
    if items.len() < PARALLEL_THRESHOLD {
        return fill(items);
    }
    use rayon::prelude::*;
    items.par_chunks(PARALLEL_CHUNK).map(fill).reduce(
        || empty,
        |mut a, b| {
            for axis in 0..3 {
                for i in 0..BINS {
                    a[axis][i].count += b[axis][i].count;
                    a[axis][i].bounds = a[axis][i].bounds.union(&b[axis][i].bounds);
                }
            }
            a
        },
    )
}

fn bin_of(c: f64, lo: f64, scale: f64) -> usize {
    (((c - lo) * scale) as usize).min(BINS - 1)
}

/// Move the items for which `left` holds to the front; returns how many there are.
fn partition(items: &mut [Item], left: impl Fn(&Item) -> bool) -> usize {
    let mut i = 0;
    for j in 0..items.len() {
        if left(&items[j]) {
            items.swap(i, j);
            i += 1;
        }
    }
    i
}

/// `node`'s record, its `index` and `count` still to be filled in by [`flatten`].
fn flat_record(node: &BuildNode) -> FlatNode {
    let (min, max) = round_out(&node.bounds);
    FlatNode {
        min,
        index: 0,
        max,
        count: 0,
    }
}

/// Fill in the record of `node`, already at `out[at]`: a leaf's slots, or an interior node's
/// children, appended side by side, then their subtrees (depth-first, so that a subtree's pairs
/// lie together).
fn flatten(
    node: &BuildNode,
    at: usize,
    depth: usize,
    out: &mut Vec<FlatNode>,
    stats: &mut BvhStats,
) {
    stats.nodes += 1;
    match &node.content {
        BuildContent::Leaf { first, count } => {
            stats.leaves += 1;
            stats.depth = stats.depth.max(depth);
            stats.max_leaf_size = stats.max_leaf_size.max(*count as usize);
            out[at].index = *first;
            out[at].count = *count;
        }
        BuildContent::Interior { children, .. } => {
            let first = out.len();
            out[at].index = first as u32;
            out.push(flat_record(&children[0]));
            out.push(flat_record(&children[1]));
            flatten(&children[0], first, depth + 1, out, stats);
            flatten(&children[1], first + 1, depth + 1, out, stats);
        }
    }
}

impl Bvh {
    /// The f64 walk both queries share: nearer child first, dropping boxes entered beyond the
    /// closest hit so far; with `any_hit` it stops at the first hit.
    fn walk(
        &self,
        node: &BuildNode,
        ray: &Ray,
        t_limit: &mut f64,
        best: &mut Option<(f64, u32)>,
        test: &mut PrimTest,
        any_hit: bool,
    ) {
        if node.bounds.hit(ray, *t_limit).is_none() || (any_hit && best.is_some()) {
            return;
        }
        match &node.content {
            BuildContent::Leaf { first, count } => {
                for slot in *first..first + count {
                    if let Some(t) = test(slot, *t_limit)
                        && t < *t_limit
                    {
                        *t_limit = t;
                        *best = Some((t, slot));
                        if any_hit {
                            return;
                        }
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
                self.walk(&children[first], ray, t_limit, best, test, any_hit);
                self.walk(&children[second], ray, t_limit, best, test, any_hit);
            }
        }
    }
}

impl Accel for Bvh {
    fn kind(&self) -> AccelKind {
        AccelKind::Bvh
    }

    fn order(&self) -> &[u32] {
        &self.order
    }

    fn gpu_buffers(&self) -> Vec<(AccelBuffer, Vec<u8>)> {
        vec![(
            AccelBuffer::Nodes,
            bytemuck::cast_slice(&self.nodes).to_vec(),
        )]
    }

    fn stack_size(&self) -> u32 {
        self.stats.depth.max(1) as u32
    }

    fn stats(&self) -> AccelStats {
        let s = &self.stats;
        AccelStats {
            nodes: s.nodes,
            leaves: s.leaves,
            empty_leaves: if self.order.is_empty() { 1 } else { 0 },
            depth: s.depth,
            max_leaf_size: s.max_leaf_size,
            refs: self.order.len(),
            refs_per_prim: if self.order.is_empty() { 0.0 } else { 1.0 },
            resolution: None,
            gpu_bytes: self.gpu_bytes(),
            expected_steps: s.expected_steps,
            expected_tests: s.expected_tests,
            sah_cost: Some(s.sah_cost),
            capped: s.depth >= SAH_DEPTH,
        }
    }

    fn warnings(&self) -> Vec<String> {
        if self.stats.depth >= SAH_DEPTH {
            vec![format!(
                "the BVH reached its depth limit ({SAH_DEPTH}): some leaves hold more than {} primitives",
                MAX_LEAF_SIZE.min(MAX_LEAF_COUNT)
            )]
        } else {
            Vec::new()
        }
    }

    fn closest(&self, ray: &Ray, t_max: f64, test: &mut PrimTest) -> Option<(f64, u32)> {
        let mut best = None;
        let mut t_limit = t_max;
        self.walk(&self.root, ray, &mut t_limit, &mut best, test, false);
        best
    }

    fn occluded(&self, ray: &Ray, t_max: f64, test: &mut PrimTest) -> bool {
        let mut best = None;
        let mut t_limit = t_max;
        self.walk(&self.root, ray, &mut t_limit, &mut best, test, true);
        best.is_some()
    }

    fn leaves(&self) -> Vec<(Aabb, Vec<u32>)> {
        fn collect(node: &BuildNode, out: &mut Vec<(Aabb, Vec<u32>)>) {
            match &node.content {
                BuildContent::Leaf { first, count } => {
                    out.push((node.bounds, (*first..first + count).collect()))
                }
                BuildContent::Interior { children, .. } => {
                    collect(&children[0], out);
                    collect(&children[1], out);
                }
            }
        }
        let mut out = Vec::new();
        collect(&self.root, &mut out);
        out
    }
}

/// f64 bounds to f32, rounded outwards so the f32 box still holds the f64 one.
pub fn round_out(b: &Aabb) -> ([f32; 3], [f32; 3]) {
    let down = |x: f64| {
        let f = x as f32;
        if (f as f64) > x { f.next_down() } else { f }
    };
    let up = |x: f64| {
        let f = x as f32;
        if (f as f64) < x { f.next_up() } else { f }
    };
    (
        [down(b.min.x), down(b.min.y), down(b.min.z)],
        [up(b.max.x), up(b.max.y), up(b.max.z)],
    )
}

/// Σ over nodes of area (every node is a traversal step) and Σ over leaves of area × count.
fn expected_work(node: &BuildNode) -> (f64, f64) {
    let area = node.bounds.surface_area();
    match &node.content {
        BuildContent::Leaf { count, .. } => (area, area * *count as f64),
        BuildContent::Interior { children, .. } => {
            let (a, b) = (expected_work(&children[0]), expected_work(&children[1]));
            (area + a.0 + b.0, a.1 + b.1)
        }
    }
}

/// Σ over nodes of area × (traversal cost for interior nodes, primitive count for leaves).
fn sah_cost(node: &BuildNode) -> f64 {
    let area = node.bounds.surface_area();
    match &node.content {
        BuildContent::Leaf { count, .. } => area * *count as f64,
        BuildContent::Interior { children, .. } => {
            area * TRAVERSAL_COST + sah_cost(&children[0]) + sah_cost(&children[1])
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn random_boxes(n: usize, seed: u64) -> Vec<Aabb> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let c = DVec3::new(rng.random(), rng.random(), rng.random()) * 100.0;
                let h = DVec3::new(rng.random(), rng.random(), rng.random());
                Aabb::new(c - h, c + h)
            })
            .collect()
    }

    /// Every primitive in exactly one leaf, every child inside its parent, the flat array a
    /// faithful copy of the tree.
    fn check_invariants(bvh: &Bvh, bounds: &[Aabb]) {
        let mut seen = vec![0u32; bounds.len()];
        for &p in &bvh.order {
            seen[p as usize] += 1;
        }
        assert!(
            seen.iter().all(|&s| s == 1),
            "a primitive is missing or repeated"
        );

        fn walk(
            node: &BuildNode,
            bvh: &Bvh,
            bounds: &[Aabb],
            flat: usize,
            leaves_seen: &mut Vec<u32>,
        ) {
            let f = bvh.nodes[flat];
            let (min, max) = round_out(&node.bounds);
            assert_eq!((f.min, f.max), (min, max));
            match &node.content {
                BuildContent::Leaf { first, count } => {
                    assert_eq!((f.index, f.count), (*first, *count));
                    assert!((1..=MAX_LEAF_COUNT as u32).contains(count));
                    for s in *first..first + count {
                        let p = bvh.order[s as usize];
                        assert!(node.bounds.contains(&bounds[p as usize]));
                        leaves_seen.push(s);
                    }
                }
                BuildContent::Interior { children, .. } => {
                    assert_eq!(f.count, 0);
                    assert!(f.index as usize > flat, "children after their parent");
                    for c in children.iter() {
                        assert!(node.bounds.contains(&c.bounds), "child outside parent");
                    }
                    walk(&children[0], bvh, bounds, f.index as usize, leaves_seen);
                    walk(&children[1], bvh, bounds, f.index as usize + 1, leaves_seen);
                }
            }
        }
        let mut slots = Vec::new();
        walk(&bvh.root, bvh, bounds, 0, &mut slots);
        assert_eq!(bvh.nodes.len(), 2 * bvh.stats.leaves - 1);
        assert_eq!(bvh.nodes.len(), bvh.stats.nodes);
        slots.sort_unstable();
        assert!(
            slots.iter().enumerate().all(|(i, &s)| i as u32 == s),
            "slots covered once"
        );
        assert!(bvh.stats.depth <= MAX_DEPTH);
    }

    #[test]
    fn invariants_on_random_boxes() {
        for (n, seed) in [(1, 1), (2, 2), (7, 3), (100, 4), (5000, 5)] {
            let b = random_boxes(n, seed);
            let bvh = Bvh::build(&b);
            check_invariants(&bvh, &b);
            assert_eq!(bvh.stats.leaves * 2 - 1, bvh.stats.nodes);
        }
    }

    #[test]
    fn coincident_centroids_still_split_and_stay_shallow() {
        // 10,000 identical boxes: no plane separates them; leaves must stay small and the depth
        // bounded by log2.
        let b = vec![Aabb::new(DVec3::ZERO, DVec3::ONE); 10_000];
        let bvh = Bvh::build(&b);
        check_invariants(&bvh, &b);
        assert!(bvh.stats.max_leaf_size <= MAX_LEAF_SIZE);
        assert!(bvh.stats.depth <= 14, "{}", bvh.stats.depth);
    }

    #[test]
    fn depth_limit_holds_where_every_split_peels_one_box() {
        // Centroids at 2^i: every binned split puts all but the largest box in the first bin,
        // so an unbounded builder would make a tree 1,000 levels deep.
        let b: Vec<Aabb> = (0..1000)
            .map(|i| {
                let c = 2f64.powi(i);
                Aabb::new(DVec3::splat(c), DVec3::splat(c * 1.0001))
            })
            .collect();
        let bvh = Bvh::build(&b);
        check_invariants(&bvh, &b);
        // The SAH peels one box a level down to its limit, and the leaf it is then left with
        // (952 boxes) is split in halves twice to fit MAX_LEAF_COUNT.
        assert_eq!(bvh.stats.depth, SAH_DEPTH + 2);
        assert!(bvh.stats.max_leaf_size <= MAX_LEAF_COUNT);
        assert!(bvh.stats().capped);
    }

    #[test]
    fn leaves_beyond_the_count_limit_are_split() {
        // A leaf size above MAX_LEAF_COUNT is clamped to it.
        let b = vec![Aabb::new(DVec3::ZERO, DVec3::ONE); 1000];
        let bvh = Bvh::build_with(&b, 10_000);
        check_invariants(&bvh, &b);
        assert_eq!(bvh.stats.max_leaf_size, 250);
    }

    #[test]
    fn queries_agree_with_brute_force() {
        use crate::accel::testing::*;
        for (n, seed) in [(1, 11), (50, 12), (3000, 13)] {
            let boxes = random_boxes(n, seed, 20.0);
            let bvh = Bvh::build(&boxes);
            check_references(&bvh, &boxes, false);
            let rays = random_rays(400, seed, 20.0);
            let hits = check_against_brute_force(&bvh, &boxes, &rays);
            assert!(n < 50 || hits >= 5, "only {hits} rays hit");
        }
    }

    #[test]
    fn rounding_out_holds_the_f64_box() {
        let b = Aabb::new(DVec3::splat(0.1), DVec3::splat(1e5 + 0.3));
        let (min, max) = round_out(&b);
        for a in 0..3 {
            assert!((min[a] as f64) <= b.min[a] && (max[a] as f64) >= b.max[a]);
        }
    }
}
