//! Uniform grid: the scene's bounds cut into equal cells, each listing the primitives whose shape
//! overlaps it, walked by a 3D-DDA (Amanatides & Woo 1987) on the GPU
//! (`shaders/accel/grid.wgsl`) and in f64 here.
//!
//! # Resolution
//!
//! Woo's rule (Graphics Gems III, 1992; Cleary & Wyvill 1988): about D cells per primitive,
//! shaped like the scene, so that cells are near-cubes:
//!
//! ```text
//! n_a = clamp(round(extent_a · cbrt(D · N / V)), 1, MAX_AXIS),   V = extent_x · extent_y · extent_z
//! ```
//!
//! with D = [`BuildParams::grid_density`] (default [`DEFAULT_DENSITY`]). A flat or thin scene
//! (an axis where that formula gives less than one cell, such as a single plane of triangles,
//! V = 0) gets one cell on that axis, and its D · N cells are spread over the other axes by the
//! same rule in two dimensions (`n_a = extent_a · sqrt(D · N / area)`), or one. [`resolution`]
//! does this. The product is kept within [`MAX_CELLS`].
//!
//! # Layout
//!
//! Three buffers: the [`GpuGridHeader`] (the grid's frame), `nodes` = the cells' offsets
//! (`n_cells + 1` u32: cell c's slots are `refs[offsets[c] .. offsets[c + 1]]`, cells numbered x
//! fastest, then y, then z) and `refs`, one list of slots for all cells. Empty cells cost one
//! u32.
//!
//! # Frame in f32
//!
//! The grid's min corner and cell size are f32 values (min rounded down, size rounded up, so the
//! grid still holds the scene), and the f64 cell boundaries `min + i · size` are computed from
//! those very values. The GPU's cell boundaries are then the f64 ones up to about one f32
//! rounding of the coordinates, the size of the hair by which [`super::SceneAccel`] widens cells
//! for the overlap test. Where the two still differ, a hit found in one cell is kept while the
//! walk goes on, so only a ray that never enters any cell of a primitive (through a corner
//! sliver a hair wide) could miss it.
//!
//! # References and the cap
//!
//! A primitive is referenced from every cell its shape overlaps ([`Input::overlaps`]) among the
//! cells its bounds cover (closed boxes: touching counts). Where the references would exceed
//! [`BuildParams::max_refs_per_prim`] · N (large primitives in fine cells), the build halves D and
//! tries again, and says so in [`Accel::warnings`]; the 1×1×1 grid (N references) always fits.

use super::{Accel, AccelBuffer, AccelKind, AccelStats, BuildParams, Input, PrimTest};
use crate::geom::{Aabb, Ray};
use bytemuck::{Pod, Zeroable};
use glam::DVec3;
use std::sync::atomic::{AtomicUsize, Ordering};

/// D of Woo's rule when the parameters do not say: cells per primitive. The lead calibrates it
/// by measurement; [`BuildParams::default`] takes it from here.
pub const DEFAULT_DENSITY: f64 = 2.0;

/// Most cells along one axis. The WGSL walk is bounded by nx + ny + nz iterations, which must
/// stay far below the ~65,535 iterations after which llvmpipe may stop a loop; and f32 cell
/// indices stay exact.
pub const MAX_AXIS: u32 = 8192;

/// Most cells in all: 2^24 cells are 64 MiB of offsets (about D · N for N = 8M primitives at the
/// default density).
pub const MAX_CELLS: u64 = 1 << 24;

/// What the density is multiplied by each time the references exceed their cap.
const CAP_SHRINK: f64 = 0.5;

/// Primitives per parallel work item when the references are found on several threads; fewer
/// primitives than this are done on one.
const PARALLEL_CHUNK: usize = 1024;

/// The grid's frame and resolution, as the kernel reads it. Kept in sync with `GridHeader` in
/// `shaders/accel/grid.wgsl`.
///
/// | row | vec3 | u32 |
/// |---|---|---|
/// | 0 | `min`: smallest corner (f32, rounded down) | `nx`: cells along x |
/// | 1 | `max`: largest corner, `min + n · cell` rounded up | `ny` |
/// | 2 | `cell`: cell size (rounded up) | `nz` |
/// | 3 | `inv_cell`: 1 / `cell`, to find the start cell | `cells`: nx · ny · nz |
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuGridHeader {
    /// Smallest corner of the grid.
    pub min: [f32; 3],
    /// Cells along x.
    pub nx: u32,
    /// Largest corner of the grid (the box the ray is clipped to).
    pub max: [f32; 3],
    /// Cells along y.
    pub ny: u32,
    /// Size of one cell; cell boundary i along axis a is `min[a] + i · cell[a]`.
    pub cell: [f32; 3],
    /// Cells along z.
    pub nz: u32,
    /// 1 / `cell`.
    pub inv_cell: [f32; 3],
    /// Number of cells, nx · ny · nz.
    pub cells: u32,
}
const _: () = assert!(size_of::<GpuGridHeader>() == 64);

/// The grid's geometry in f64: min corner, cell size (both f32 values, see the module docs) and
/// cells per axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Smallest corner.
    pub min: DVec3,
    /// Cell size per axis (> 0).
    pub cell: DVec3,
    /// Cells per axis (each ≥ 1).
    pub res: [u32; 3],
}

impl Frame {
    /// Boundary `i` (0 ..= n) along axis `a`.
    pub fn boundary(&self, a: usize, i: u32) -> f64 {
        self.min[a] + i as f64 * self.cell[a]
    }

    /// The grid's box.
    pub fn bounds(&self) -> Aabb {
        let max = DVec3::new(
            self.boundary(0, self.res[0]),
            self.boundary(1, self.res[1]),
            self.boundary(2, self.res[2]),
        );
        Aabb::new(self.min, max)
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.res.iter().map(|&n| n as usize).product()
    }

    /// Linear index of cell `c` (x fastest).
    pub fn index(&self, c: [u32; 3]) -> usize {
        c[0] as usize
            + self.res[0] as usize * (c[1] as usize + self.res[1] as usize * c[2] as usize)
    }

    /// The closed box of cell `c`.
    pub fn cell_box(&self, c: [u32; 3]) -> Aabb {
        let lo = DVec3::new(
            self.boundary(0, c[0]),
            self.boundary(1, c[1]),
            self.boundary(2, c[2]),
        );
        let hi = DVec3::new(
            self.boundary(0, c[0] + 1),
            self.boundary(1, c[1] + 1),
            self.boundary(2, c[2] + 1),
        );
        Aabb::new(lo, hi)
    }

    /// The cell along axis `a` whose closed slab holds `x` (the nearest end cell for `x` outside
    /// the grid); of two cells sharing a boundary at `x`, the upper one.
    pub fn locate(&self, a: usize, x: f64) -> u32 {
        let n = self.res[a];
        let guess = ((x - self.min[a]) / self.cell[a]).floor();
        // `as` saturates (and maps NaN to 0), so any guess is an index to correct from.
        let mut c = (guess.max(0.0) as u64).min(n as u64 - 1) as u32;
        while c > 0 && x < self.boundary(a, c) {
            c -= 1;
        }
        while c + 1 < n && x >= self.boundary(a, c + 1) {
            c += 1;
        }
        c
    }

    /// The cells along axis `a` whose closed slab meets [lo, hi] (touching counts), as an
    /// inclusive range; clamped to the grid.
    pub fn span(&self, a: usize, lo: f64, hi: f64) -> (u32, u32) {
        let mut first = self.locate(a, lo);
        // `lo` exactly on a boundary also touches the cell below it.
        while first > 0 && self.boundary(a, first) >= lo {
            first -= 1;
        }
        let last = self.locate(a, hi).max(first);
        (first, last)
    }

    /// The kernel's copy.
    pub fn header(&self) -> GpuGridHeader {
        let (_, max) = super::bvh::round_out(&self.bounds());
        let f = |v: DVec3| [v.x as f32, v.y as f32, v.z as f32];
        let cell = f(self.cell);
        GpuGridHeader {
            min: f(self.min),
            nx: self.res[0],
            max,
            ny: self.res[1],
            cell,
            nz: self.res[2],
            inv_cell: [1.0 / cell[0], 1.0 / cell[1], 1.0 / cell[2]],
            cells: self.cells() as u32,
        }
    }
}

/// Cells per axis for `n` primitives in a box of `extent` at density `density` (Woo's rule, see
/// the module docs), and whether [`MAX_AXIS`] or [`MAX_CELLS`] cut it down.
///
/// Axes where the rule gives less than one cell get exactly one, and the rule is applied again
/// to the others with their own "volume" (area, length), so that a flat scene still has about
/// D · N cells. An axis of zero extent always has one cell.
pub fn resolution(extent: DVec3, n: usize, density: f64) -> ([u32; 3], bool) {
    // max() drops a NaN density; a non-positive one asks for the single cell.
    let mut target = (density * n as f64).max(1.0);
    let mut capped = false;
    if target > MAX_CELLS as f64 {
        target = MAX_CELLS as f64;
        capped = true;
    }
    loop {
        let mut res = [1u32; 3];
        let mut free: Vec<usize> = (0..3)
            .filter(|&a| extent[a] > 0.0 && extent[a].is_finite())
            .collect();
        while !free.is_empty() {
            let volume: f64 = free.iter().map(|&a| extent[a]).product();
            let per_length = (target / volume).powf(1.0 / free.len() as f64);
            let thin: Vec<usize> = free
                .iter()
                .copied()
                .filter(|&a| extent[a] * per_length < 1.0)
                .collect();
            if thin.is_empty() {
                for &a in &free {
                    let r = (extent[a] * per_length).round();
                    if r > MAX_AXIS as f64 {
                        capped = true;
                    }
                    // `as` saturates; the clamp keeps an infinite or NaN ratio a valid count.
                    res[a] = (r as u64).clamp(1, MAX_AXIS as u64) as u32;
                }
                break;
            }
            free.retain(|a| !thin.contains(a));
        }
        let cells: u64 = res.iter().map(|&r| r as u64).product();
        if cells <= MAX_CELLS {
            return (res, capped);
        }
        // Rounding up on every axis overshot the cap: ask for fewer.
        capped = true;
        target *= 0.9 * MAX_CELLS as f64 / cells as f64;
    }
}

/// The box the grid is laid over: the primitives' bounds, widened by a hair (f32 rounding of
/// shapes and of the frame), and given a small thickness along any axis where they are flat,
/// so that cells have a positive size and a ray in the scene's plane still has an interval.
fn grid_box(bounds: &Aabb) -> Aabb {
    let b = super::pad(*bounds);
    let magnitude = b.min.abs().max(b.max.abs()).max_element();
    let extent = b.diagonal().max_element();
    // Far above f32 rounding of the coordinates, far below the scene's size; 1e-20 for a scene
    // that is one point at the origin.
    let thickness = (extent * 1e-3).max(magnitude * 1e-6).max(1e-20);
    let half = (DVec3::splat(thickness) - b.diagonal()).max(DVec3::ZERO) * 0.5;
    Aabb::new(b.min - half, b.max + half)
}

/// The frame for `res` cells over `bounds`: min rounded down to f32, cell size rounded up so
/// that `min + n · cell` still reaches the box's max.
fn frame_over(b: &Aabb, res: [u32; 3]) -> Frame {
    let (min32, _) = super::bvh::round_out(b);
    let min = DVec3::from_array(min32.map(|v| v as f64));
    let mut cell = DVec3::ZERO;
    for a in 0..3 {
        let want = (b.max[a] - min[a]) / res[a] as f64;
        let mut c = want as f32;
        while (c as f64) < want || min[a] + res[a] as f64 * c as f64 <= b.max[a] {
            c = c.next_up();
            if !c.is_finite() {
                break;
            }
        }
        // A degenerate frame (coordinates beyond f32) still gets a positive size.
        cell[a] = if c > 0.0 && c.is_finite() {
            c as f64
        } else {
            want.max(f64::MIN_POSITIVE)
        };
    }
    Frame { min, cell, res }
}

/// A built uniform grid.
#[derive(Debug)]
pub struct Grid {
    /// Its frame and resolution.
    pub frame: Frame,
    /// Per cell, where its slots start in `refs`; `cells + 1` entries.
    pub offsets: Vec<u32>,
    /// Every cell's slots, cell after cell (ascending within a cell).
    pub refs: Vec<u32>,
    /// Slot → input primitive: the identity (cells name primitives through `refs`, so their
    /// order is free; the input's own order keeps a mesh's locality).
    pub order: Vec<u32>,
    /// D of the build that was kept (lower than asked where the reference cap was hit).
    pub density: f64,
    /// D asked for.
    pub requested_density: f64,
    /// Whether the reference cap lowered the density.
    pub refs_capped: bool,
    /// Whether [`MAX_AXIS`] or [`MAX_CELLS`] cut the resolution.
    pub cells_capped: bool,
    /// The cap on references that applied.
    pub max_refs: usize,
}

impl Grid {
    /// Build over `input` with `params.grid_density` cells per primitive, lowering it while
    /// the references exceed `params.max_refs_per_prim` per primitive.
    pub fn build(input: &Input, params: &BuildParams) -> Grid {
        let n = input.bounds.len();
        assert!(n < u32::MAX as usize, "too many primitives for u32 slots");
        // Primitives with a box that holds no finite point cannot be hit; they keep a slot but
        // no reference, and do not stretch the grid.
        let usable = |b: &Aabb| !b.is_empty() && b.min.is_finite() && b.max.is_finite();
        let scene = input
            .bounds
            .iter()
            .filter(|b| usable(b))
            .fold(Aabb::EMPTY, |a, b| a.union(b));
        let requested_density = params.grid_density;
        // At least one reference per primitive is always possible (the 1×1×1 grid); refs are
        // u32 offsets.
        let max_refs = (params.max_refs_per_prim * n as f64)
            .max(n as f64)
            .min(u32::MAX as f64 - 1.0) as usize;
        if scene.is_empty() {
            let frame = Frame {
                min: DVec3::ZERO,
                cell: DVec3::ONE,
                res: [1, 1, 1],
            };
            return Grid {
                frame,
                offsets: vec![0, 0],
                refs: Vec::new(),
                order: (0..n as u32).collect(),
                density: requested_density,
                requested_density,
                refs_capped: false,
                cells_capped: false,
                max_refs,
            };
        }
        let gbox = grid_box(&scene);
        let mut density = requested_density;
        let mut refs_capped = false;
        loop {
            // The rule reads the scene's own extent, so that a flat scene is flat to it (the
            // grid box's thickness is only there for the arithmetic).
            let (res, cells_capped) = resolution(scene.diagonal(), n, density);
            let frame = frame_over(&gbox, res);
            // The single cell holds every usable primitive once, within any cap.
            let cap = if res == [1, 1, 1] {
                usize::MAX
            } else {
                max_refs
            };
            if let Some(pairs) = find_refs(&frame, input, cap) {
                let (offsets, refs) = bucket(&frame, &pairs);
                return Grid {
                    frame,
                    offsets,
                    refs,
                    order: (0..n as u32).collect(),
                    density,
                    requested_density,
                    refs_capped,
                    cells_capped,
                    max_refs,
                };
            }
            refs_capped = true;
            density *= CAP_SHRINK;
        }
    }

    /// Slots of cell `i` (linear index).
    pub fn cell_slots(&self, i: usize) -> &[u32] {
        &self.refs[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// Bytes of the three GPU buffers (as [`Accel::gpu_buffers`] makes them).
    pub fn gpu_bytes(&self) -> usize {
        size_of::<GpuGridHeader>() + 4 * (self.offsets.len() + self.refs.len().max(1))
    }

    /// The 3D-DDA both queries share, in f64: cells in the order the ray crosses them, from
    /// the one it starts in or enters the grid through; in each, every slot is tested against
    /// the closest hit so far, and the walk ends once that hit lies inside the current cell
    /// (no later cell can hold a nearer one) or, with `any_hit`, at the first hit. Returns the
    /// hit and the (cells visited, primitives tested).
    pub fn walk(
        &self,
        ray: &Ray,
        t_max: f64,
        test: &mut PrimTest,
        any_hit: bool,
    ) -> (Option<(f64, u32)>, (usize, usize)) {
        let f = &self.frame;
        let gb = f.bounds();
        let (o, d) = (ray.origin, ray.dir);
        // Clip to the grid box; a zero direction component keeps the ray in one slab (the
        // closed one it starts in, or none).
        let (mut t0, mut t1) = (0.0f64, t_max);
        for a in 0..3 {
            if d[a] == 0.0 {
                if !(o[a] >= gb.min[a] && o[a] <= gb.max[a]) {
                    return (None, (0, 0));
                }
                continue;
            }
            let (n, x) = ((gb.min[a] - o[a]) / d[a], (gb.max[a] - o[a]) / d[a]);
            t0 = t0.max(n.min(x));
            t1 = t1.min(n.max(x));
        }
        if t0 > t1 || t0.is_nan() || t1.is_nan() {
            return (None, (0, 0));
        }
        let p = o + d * t0;
        let mut c = [0u32; 3];
        for (a, ca) in c.iter_mut().enumerate() {
            *ca = f.locate(a, if d[a] == 0.0 { o[a] } else { p[a] });
        }
        let next = |a: usize, c: u32| -> f64 {
            if d[a] > 0.0 {
                (f.boundary(a, c + 1) - o[a]) / d[a]
            } else if d[a] < 0.0 {
                (f.boundary(a, c) - o[a]) / d[a]
            } else {
                f64::INFINITY
            }
        };
        let mut t_next = [next(0, c[0]), next(1, c[1]), next(2, c[2])];
        let mut best = None;
        let mut limit = t_max;
        let (mut steps, mut tests) = (0, 0);
        // Each axis moves one way and at most n − 1 times before the ray leaves, so a line
        // crosses at most nx + ny + nz − 2 cells: the bound never cuts a walk short.
        let bound = f.res.iter().sum::<u32>();
        for _ in 0..bound {
            steps += 1;
            for &slot in self.cell_slots(f.index(c)) {
                tests += 1;
                if let Some(t) = test(slot, limit)
                    && t < limit
                {
                    limit = t;
                    best = Some((t, slot));
                    if any_hit {
                        return (best, (steps, tests));
                    }
                }
            }
            let t_exit = t_next[0].min(t_next[1]).min(t_next[2]);
            if limit <= t_exit {
                break;
            }
            let a = if t_next[0] == t_exit {
                0
            } else if t_next[1] == t_exit {
                1
            } else {
                2
            };
            if d[a] > 0.0 {
                if c[a] + 1 == f.res[a] {
                    break;
                }
                c[a] += 1;
            } else {
                if c[a] == 0 {
                    break;
                }
                c[a] -= 1;
            }
            t_next[a] = next(a, c[a]);
        }
        (best, (steps, tests))
    }
}

/// The (cell, slot) pairs, in chunks of consecutive slots: each primitive in every cell its
/// shape overlaps among those its bounds touch; `None` as soon as more than `cap` are found.
fn find_refs(frame: &Frame, input: &Input, cap: usize) -> Option<Vec<Vec<(u32, u32)>>> {
    use rayon::prelude::*;
    let found = AtomicUsize::new(0);
    let chunk = |prims: std::ops::Range<usize>| -> Option<Vec<(u32, u32)>> {
        let mut out = Vec::new();
        for prim in prims {
            if found.load(Ordering::Relaxed) + out.len() > cap {
                return None;
            }
            let slot = prim as u32;
            let b = &input.bounds[prim];
            if b.is_empty() || !b.min.is_finite() || !b.max.is_finite() {
                continue;
            }
            let [(x0, x1), (y0, y1), (z0, z1)] =
                [0, 1, 2].map(|a| frame.span(a, b.min[a], b.max[a]));
            if (x0, y0, z0) == (x1, y1, z1) {
                // Bounds inside one cell: the shape, inside its bounds, meets that cell.
                out.push((frame.index([x0, y0, z0]) as u32, slot));
                continue;
            }
            for z in z0..=z1 {
                for y in y0..=y1 {
                    for x in x0..=x1 {
                        let c = [x, y, z];
                        if (input.overlaps)(prim, &frame.cell_box(c)) {
                            out.push((frame.index(c) as u32, slot));
                        }
                    }
                }
            }
        }
        let total = found.fetch_add(out.len(), Ordering::Relaxed) + out.len();
        (total <= cap).then_some(out)
    };
    let n = input.bounds.len();
    if n >= 2 * PARALLEL_CHUNK {
        (0..n.div_ceil(PARALLEL_CHUNK))
            .into_par_iter()
            .map(|i| chunk(i * PARALLEL_CHUNK..((i + 1) * PARALLEL_CHUNK).min(n)))
            .collect()
    } else {
        chunk(0..n).map(|v| vec![v])
    }
}

/// Counting sort of the pairs by cell: the offsets (`cells + 1`) and the slot list. Pairs come
/// in slot order, so each cell's slots come out ascending.
fn bucket(frame: &Frame, parts: &[Vec<(u32, u32)>]) -> (Vec<u32>, Vec<u32>) {
    let pairs = || parts.iter().flatten();
    let cells = frame.cells();
    let mut offsets = vec![0u32; cells + 1];
    for &(c, _) in pairs() {
        offsets[c as usize + 1] += 1;
    }
    for i in 0..cells {
        offsets[i + 1] += offsets[i];
    }
    let mut cursor = offsets.clone();
    let mut refs = vec![0u32; parts.iter().map(Vec::len).sum()];
    for &(c, slot) in pairs() {
        let at = &mut cursor[c as usize];
        refs[*at as usize] = slot;
        *at += 1;
    }
    (offsets, refs)
}

impl Accel for Grid {
    fn kind(&self) -> AccelKind {
        AccelKind::Grid
    }

    fn order(&self) -> &[u32] {
        &self.order
    }

    fn gpu_buffers(&self) -> Vec<(AccelBuffer, Vec<u8>)> {
        // wgpu binds no empty buffer; a slot list with no reference gets one unread entry.
        let refs: &[u32] = if self.refs.is_empty() {
            &[0]
        } else {
            &self.refs
        };
        vec![
            (
                AccelBuffer::Header,
                bytemuck::bytes_of(&self.frame.header()).to_vec(),
            ),
            (
                AccelBuffer::Nodes,
                bytemuck::cast_slice(&self.offsets).to_vec(),
            ),
            (AccelBuffer::Refs, bytemuck::cast_slice(refs).to_vec()),
        ]
    }

    /// The DDA keeps no stack; the kernel's is one unused entry.
    fn stack_size(&self) -> u32 {
        1
    }

    /// Cells are the nodes; `leaves` are the cells with a reference, `empty_leaves` the rest.
    ///
    /// Cost model, in the surface-area style of the trees: a random line through the grid box
    /// meets a cell with probability area(cell) / area(grid) (Crofton), so the expected cells
    /// visited are cells · area(cell) / area(grid), and the expected primitive tests refs ·
    /// area(cell) / area(grid) (every reference of every cell crossed; no mailbox, and, like the
    /// BVH's figure, no credit for stopping at the first hit).
    fn stats(&self) -> AccelStats {
        let cells = self.frame.cells();
        let mut leaves = 0;
        let mut max_leaf_size = 0;
        for i in 0..cells {
            let k = self.cell_slots(i).len();
            if k > 0 {
                leaves += 1;
            }
            max_leaf_size = max_leaf_size.max(k);
        }
        let ratio =
            self.frame.cell_box([0, 0, 0]).surface_area() / self.frame.bounds().surface_area();
        let n = self.order.len();
        AccelStats {
            nodes: cells,
            leaves,
            empty_leaves: cells - leaves,
            depth: 0,
            max_leaf_size,
            refs: self.refs.len(),
            refs_per_prim: if n == 0 {
                0.0
            } else {
                self.refs.len() as f64 / n as f64
            },
            resolution: Some(self.frame.res),
            gpu_bytes: self.gpu_bytes(),
            expected_steps: cells as f64 * ratio,
            expected_tests: self.refs.len() as f64 * ratio,
            sah_cost: None,
            capped: self.refs_capped || self.cells_capped,
        }
    }

    fn warnings(&self) -> Vec<String> {
        let [nx, ny, nz] = self.frame.res;
        let mut w = Vec::new();
        if self.refs_capped {
            let n = self.order.len().max(1) as f64;
            w.push(format!(
                "the uniform grid at density {} would hold more than {} references ({:.1} per primitive): built at density {} instead ({nx}×{ny}×{nz} cells, {:.1} references per primitive)",
                self.requested_density,
                self.max_refs,
                self.max_refs as f64 / n,
                self.density,
                self.refs.len() as f64 / n,
            ));
        }
        if self.cells_capped {
            w.push(format!(
                "the uniform grid's resolution was capped at {MAX_CELLS} cells and {MAX_AXIS} per axis: {nx}×{ny}×{nz} cells"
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

    /// Every cell, empty ones included (as many as `stats().nodes`).
    fn leaves(&self) -> Vec<(Aabb, Vec<u32>)> {
        let [nx, ny, nz] = self.frame.res;
        let mut out = Vec::with_capacity(self.frame.cells());
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let c = [x, y, z];
                    out.push((
                        self.frame.cell_box(c),
                        self.cell_slots(self.frame.index(c)).to_vec(),
                    ));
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
    use crate::gpu::kernel::{self, Entry, KernelSpec, LightSet, ShadeMode};
    use crate::scene::Kind;

    /// A grid over boxes-as-primitives, whose exact overlap test is box overlap.
    fn build(boxes: &[Aabb], params: &BuildParams) -> Grid {
        build_with_bounds(boxes, boxes, params)
    }

    /// The same with declared bounds that may be larger than the boxes (a shape thinner than
    /// its bounding box).
    fn build_with_bounds(bounds: &[Aabb], boxes: &[Aabb], params: &BuildParams) -> Grid {
        let overlaps = |i: usize, c: &Aabb| boxes[i].overlaps(c);
        let clip = |i: usize, c: &Aabb| boxes[i].intersection(c);
        let input = Input {
            bounds,
            overlaps: &overlaps,
            clip: &clip,
        };
        Grid::build(&input, params)
    }

    /// The shared checks, plus the figures that must hold for any grid.
    fn check(grid: &Grid, boxes: &[Aabb], spread: f64, seed: u64) -> usize {
        check_references(grid, boxes, true);
        let s = grid.stats();
        assert_eq!(s.nodes, grid.leaves().len());
        assert_eq!(s.nodes, s.leaves + s.empty_leaves);
        assert_eq!(grid.offsets.len(), s.nodes + 1);
        assert_eq!(*grid.offsets.last().unwrap() as usize, grid.refs.len());
        assert!(grid.refs.len() <= grid.max_refs.max(boxes.len()));
        assert_eq!(grid.stack_size(), 1);
        let buffers = grid.gpu_buffers();
        assert_eq!(
            s.gpu_bytes,
            buffers.iter().map(|(_, b)| b.len()).sum::<usize>()
        );
        let rays = random_rays(500, seed, spread);
        check_against_brute_force(grid, boxes, &rays)
    }

    #[test]
    fn random_sets_agree_with_brute_force() {
        for (n, seed, spread) in [
            (1, 1, 20.0),
            (2, 2, 20.0),
            (50, 3, 20.0),
            (3000, 4, 20.0),
            (5000, 5, 60.0),
        ] {
            let boxes = random_boxes(n, seed, spread);
            let grid = build(&boxes, &BuildParams::default());
            let hits = check(&grid, &boxes, spread, seed);
            assert!(n < 3000 || hits > 50, "only {hits} rays hit");
            let s = grid.stats();
            assert!(!s.capped, "{:?}", grid.warnings());
            if n >= 50 {
                // Woo's rule: about D cells per primitive.
                let want = DEFAULT_DENSITY * n as f64;
                assert!(
                    (s.nodes as f64) > want * 0.5 && (s.nodes as f64) < want * 2.0,
                    "{s:?}"
                );
            }
        }
    }

    #[test]
    fn one_box_gets_a_tiny_grid() {
        let boxes = vec![Aabb::new(
            DVec3::new(1.0, 2.0, 3.0),
            DVec3::new(2.0, 2.5, 5.0),
        )];
        let grid = build(&boxes, &BuildParams::default());
        check(&grid, &boxes, 5.0, 7);
        assert!(grid.frame.cells() <= 3, "{:?}", grid.frame.res);
        assert!(grid.warnings().is_empty());
    }

    #[test]
    fn identical_boxes_share_their_cells() {
        let boxes = vec![Aabb::new(DVec3::splat(1.0), DVec3::splat(2.0)); 300];
        let grid = build(&boxes, &BuildParams::default());
        check(&grid, &boxes, 3.0, 8);
        // One cube: every cell is covered by all of them, and the cap does not bind (it cannot
        // help: no resolution separates them).
        let s = grid.stats();
        assert_eq!(s.empty_leaves, 0);
        assert_eq!(s.max_leaf_size, 300);
    }

    #[test]
    fn zero_size_boxes_and_points() {
        // Every box one point: the grid has no extent to cut.
        let p = DVec3::new(-3.0, 4.0, 0.0);
        let boxes = vec![Aabb::new(p, p); 10];
        let grid = build(&boxes, &BuildParams::default());
        check_references(&grid, &boxes, true);
        assert_eq!(grid.frame.res, [1, 1, 1]);
        assert_eq!(grid.refs.len(), 10);
        let ray = Ray::new(p - DVec3::X, DVec3::X);
        let mut test =
            |slot: u32, t: f64| box_hit(&boxes[grid.order[slot as usize] as usize], &ray, t);
        assert_eq!(
            grid.closest(&ray, f64::INFINITY, &mut test).map(|h| h.0),
            Some(1.0)
        );
    }

    #[test]
    fn flat_set_is_cut_in_its_plane_only() {
        let mut boxes = random_boxes(2000, 9, 30.0);
        for b in &mut boxes {
            b.min.z = 5.0;
            b.max.z = 5.0;
        }
        let grid = build(&boxes, &BuildParams::default());
        let [nx, ny, nz] = grid.frame.res;
        assert_eq!(nz, 1);
        let cells = (nx * ny) as f64;
        assert!(cells > 2000.0 && cells < 8000.0, "{nx}×{ny}");
        let hits = check(&grid, &boxes, 30.0, 9);
        assert!(hits > 20, "only {hits} rays hit");
        // Rays across the plane, straight down through it.
        let rays: Vec<Ray> = (0..200)
            .map(|i| {
                let o = DVec3::new(i as f64 * 0.15, (i * 7 % 200) as f64 * 0.15, 9.0);
                Ray::new(o, DVec3::new(0.0, -0.0, -1.0))
            })
            .collect();
        assert!(check_against_brute_force(&grid, &boxes, &rays) > 50);
    }

    #[test]
    fn thin_diagonal_shapes_skip_the_cells_their_bounds_cover() {
        // Small boxes along the main diagonal, each declared with bounds reaching 6 units along
        // it (like a long thin diagonal triangle's bounding box): the bounds cover a cube of
        // cells, the shape only the diagonal ones.
        let boxes: Vec<Aabb> = (0..400)
            .map(|i| {
                let c = DVec3::splat(i as f64 * 0.1);
                Aabb::new(c - DVec3::splat(0.05), c + DVec3::splat(0.05))
            })
            .collect();
        let bounds: Vec<Aabb> = boxes
            .iter()
            .map(|b| Aabb::new(b.min - DVec3::splat(3.0), b.max + DVec3::splat(3.0)))
            .collect();
        let grid = build_with_bounds(&bounds, &boxes, &BuildParams::default());
        check(&grid, &boxes, 40.0, 10);
        let s = grid.stats();
        // The cells are about 4.3 units wide: each box overlaps 1 to 8 of them, its bounds 8 to 27.
        assert!(s.refs_per_prim < 3.0, "{s:?}");
        assert!(s.empty_leaves > s.leaves, "{s:?}");
    }

    #[test]
    fn reference_cap_lowers_the_density_and_warns() {
        // Big boxes in a small space: at D = 8 each overlaps dozens of cells.
        let boxes: Vec<Aabb> = random_boxes(400, 11, 10.0)
            .into_iter()
            .map(|b| Aabb::new(b.min - DVec3::splat(2.0), b.max + DVec3::splat(2.0)))
            .collect();
        let params = BuildParams {
            grid_density: 8.0,
            max_refs_per_prim: 4.0,
            ..BuildParams::default()
        };
        let grid = build(&boxes, &params);
        let s = grid.stats();
        assert!(s.capped && grid.refs_capped);
        assert!(s.refs as f64 <= 4.0 * 400.0, "{s:?}");
        assert!(grid.density < 8.0);
        let w = grid.warnings();
        assert_eq!(w.len(), 1);
        assert!(
            w[0].contains("references") && w[0].contains("density"),
            "{w:?}"
        );
        check(&grid, &boxes, 10.0, 11);
        // Uncapped, the same boxes need more.
        let free = build(
            &boxes,
            &BuildParams {
                max_refs_per_prim: 1e9,
                ..params
            },
        );
        assert!(free.stats().refs > 1600 && !free.stats().capped);
        // A cap below one reference per primitive still builds: the single cell.
        let tiny = build(
            &boxes,
            &BuildParams {
                max_refs_per_prim: 0.1,
                ..params
            },
        );
        assert_eq!(tiny.frame.res, [1, 1, 1]);
        assert!(tiny.stats().capped);
    }

    #[test]
    fn resolution_follows_woos_rule() {
        // A cube: cbrt(D·N) per axis.
        assert_eq!(
            resolution(DVec3::splat(10.0), 1000, 8.0),
            ([20, 20, 20], false)
        );
        // Shaped like the scene.
        assert_eq!(
            resolution(DVec3::new(40.0, 10.0, 10.0), 2000, 2.0),
            ([40, 10, 10], false)
        );
        // Flat: the cells go into the plane.
        let (r, _) = resolution(DVec3::new(10.0, 10.0, 0.0), 5000, 2.0);
        assert_eq!(r, [100, 100, 1]);
        // Thin but not flat: the same.
        let (r, _) = resolution(DVec3::new(10.0, 10.0, 1e-3), 5000, 2.0);
        assert_eq!(r, [100, 100, 1]);
        // A line, a point.
        assert_eq!(
            resolution(DVec3::new(0.0, 5.0, 0.0), 100, 2.0).0,
            [1, 200, 1]
        );
        assert_eq!(resolution(DVec3::ZERO, 100, 2.0).0, [1, 1, 1]);
        // One primitive.
        let (r, _) = resolution(DVec3::splat(1.0), 1, 2.0);
        assert!(r.iter().product::<u32>() <= 2);
        // Odd densities.
        for d in [0.0, -1.0, f64::NAN] {
            assert_eq!(resolution(DVec3::splat(1.0), 100, d).0, [1, 1, 1]);
        }
        // Caps: total and per axis.
        let (r, capped) = resolution(DVec3::splat(1.0), 100_000_000, 2.0);
        assert!(capped && r.iter().map(|&n| n as u64).product::<u64>() <= MAX_CELLS);
        let (r, capped) = resolution(DVec3::new(1.0, 0.0, 0.0), 100_000, 2.0);
        assert!(capped && r == [MAX_AXIS, 1, 1]);
        let (r, capped) = resolution(DVec3::splat(f64::INFINITY), 100, 2.0);
        assert!(!capped && r == [1, 1, 1]);
    }

    #[test]
    fn frame_holds_the_scene_and_locates_boundaries() {
        let boxes = random_boxes(500, 12, 7.3);
        let grid = build(&boxes, &BuildParams::default());
        let f = &grid.frame;
        let scene = boxes.iter().fold(Aabb::EMPTY, |a, b| a.union(b));
        assert!(f.bounds().contains(&scene));
        for a in 0..3 {
            assert_eq!(f.min[a], f.min[a] as f32 as f64);
            assert_eq!(f.cell[a], f.cell[a] as f32 as f64);
            for i in 0..f.res[a] {
                let b = f.boundary(a, i);
                assert_eq!(f.locate(a, b), i, "boundary {i} belongs to the cell above");
                assert_eq!(f.span(a, b, b), (i.saturating_sub(1), i));
            }
        }
        let h = f.header();
        assert_eq!(h.cells as usize, f.cells());
        assert!((0..3).all(|a| h.max[a] as f64 >= f.bounds().max[a]));
    }

    #[test]
    fn empty_input_builds_an_empty_grid() {
        let grid = build(&[], &BuildParams::default());
        let s = grid.stats();
        assert_eq!((s.nodes, s.leaves, s.refs), (1, 0, 0));
        assert!(grid.gpu_buffers().iter().all(|(_, b)| !b.is_empty()));
        let ray = Ray::new(DVec3::ZERO, DVec3::X);
        assert!(
            grid.closest(&ray, f64::INFINITY, &mut |_, _| Some(1.0))
                .is_none()
        );
        // Unusable bounds do not stretch the grid or get references.
        let boxes = [Aabb::new(DVec3::ZERO, DVec3::ONE), Aabb::EMPTY];
        let bounds = [
            boxes[0],
            Aabb::new(DVec3::splat(f64::NAN), DVec3::splat(f64::NAN)),
        ];
        let grid = build_with_bounds(&bounds, &boxes, &BuildParams::default());
        assert_eq!(grid.order.len(), 2);
        assert!(grid.refs.iter().all(|&s| grid.order[s as usize] == 0));
    }

    #[test]
    fn expected_cost_follows_the_area_model() {
        // A cube of n³ cells: a random line crosses n cells on average (Crofton).
        let boxes = random_boxes(4000, 13, 20.0);
        let grid = build(&boxes, &BuildParams::default());
        let s = grid.stats();
        let [nx, ny, nz] = grid.frame.res;
        let mean = (nx + ny + nz) as f64 / 3.0;
        assert!((s.expected_steps / mean - 1.0).abs() < 0.2, "{s:?}");
        assert!(
            (s.expected_tests / (s.expected_steps * s.refs as f64 / s.nodes as f64) - 1.0).abs()
                < 1e-9
        );
    }

    /// Build time on many boxes, on all threads and on one. A measurement, not a check:
    /// `cargo test --release --lib grid::tests::build_time -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn build_time() {
        for n in [100_000, 1_000_000] {
            let spread = (n as f64).cbrt() * 2.0;
            let boxes = random_boxes(n, 21, spread);
            let timed = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                pool.install(|| {
                    let start = std::time::Instant::now();
                    let g = build(&boxes, &BuildParams::default());
                    (g, start.elapsed().as_secs_f64() * 1e3)
                })
            };
            let (g, ms_all) = timed(rayon::current_num_threads());
            let (_, ms_one) = timed(1);
            let bvh_start = std::time::Instant::now();
            let _ = crate::accel::bvh::Bvh::build(&boxes);
            let bvh_ms = bvh_start.elapsed().as_secs_f64() * 1e3;
            let s = g.stats();
            eprintln!(
                "{n} boxes: grid {:?}, {:.2} refs/prim, {} MB on the GPU; build {ms_all:.0} ms on {} threads, {ms_one:.0} ms on 1 (BVH {bvh_ms:.0} ms)",
                s.resolution.unwrap_or_default(),
                s.refs_per_prim,
                s.gpu_bytes / 1_000_000,
                rayon::current_num_threads()
            );
        }
    }

    fn spec(entry: Entry, kinds: &[Kind], shade: ShadeMode) -> KernelSpec {
        KernelSpec {
            entry,
            accel: AccelKind::Grid,
            counters: false,
            kinds: kinds.iter().copied().collect(),
            triangle: Default::default(),
            sphere: Default::default(),
            smooth: false,
            shade,
            lights: LightSet {
                count: 1,
                directional: true,
                spot: false,
                specular: true,
                one_material: None,
            },
            shadows: true,
            aov: false,
            planes: 1,
            bounded: 10,
            stack_size: 1,
            packet: false,
            packet_words: false,
            packet_pair: false,
            triangles_at: None,
        }
    }

    #[test]
    fn header_matches_its_wgsl_twin() {
        let src = spec(Entry::Probe, &[Kind::Sphere], ShadeMode::Shaded)
            .source()
            .unwrap();
        let module = kernel::validate(&src).unwrap_or_else(|e| panic!("{e}"));
        crate::gpu::kernel::twin!(
            module,
            "GridHeader",
            GpuGridHeader,
            [min, nx, max, ny, cell, nz, inv_cell, cells]
        );
    }

    #[test]
    fn grid_kernels_validate() {
        let sets: [&[Kind]; 5] = [
            &[Kind::Triangle],
            &[Kind::Sphere, Kind::Plane],
            &[Kind::Triangle, Kind::Sphere, Kind::Box],
            &[
                Kind::Polygon,
                Kind::ConvexPolygon,
                Kind::Cylinder,
                Kind::Cone,
                Kind::Ellipsoid,
            ],
            &Kind::ALL,
        ];
        for kinds in sets {
            for shade in ShadeMode::ALL {
                let s = spec(Entry::Cast, kinds, shade);
                let src = s.source().unwrap();
                kernel::validate(&src).unwrap_or_else(|e| panic!("{}\n{e}", s.name()));
                assert!(src.contains("fn grid_walk") && src.contains("refs[r]"));
                assert_eq!(src.contains("cost_steps += 1u"), shade == ShadeMode::Cost);
            }
            let mut s = spec(Entry::Cast, kinds, ShadeMode::Depth);
            s.counters = true;
            s.aov = true;
            kernel::validate(&s.source().unwrap()).unwrap_or_else(|e| panic!("{}\n{e}", s.name()));
            let s = spec(Entry::Probe, kinds, ShadeMode::Shaded);
            kernel::validate(&s.source().unwrap()).unwrap_or_else(|e| panic!("{}\n{e}", s.name()));
        }
        // Planes only: no structure, no grid code.
        let s = spec(Entry::Cast, &[Kind::Plane], ShadeMode::Cost);
        let src = s.source().unwrap();
        kernel::validate(&src).unwrap();
        assert!(!src.contains("fn grid_walk"));
    }
}

/// Scene-level checks: the grid over real primitives (through the same [`Input`] as
/// [`super::SceneAccel`] builds), on the CPU and on the GPU where one is present.
#[cfg(test)]
mod scene_tests {
    use super::*;
    use crate::accel::{AccelChoice, SceneAccel};
    use crate::scene::Scene;
    use std::path::Path;
    use std::time::Instant;

    fn load(rel: &str) -> Scene {
        // An absolute `rel` stays as it is.
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
        Scene::load(&path).unwrap_or_else(|e| panic!("{rel}: {e}"))
    }

    /// The grid over `scene`'s bounded primitives, with the scene index of each input primitive.
    fn scene_grid(scene: &Scene, params: &BuildParams) -> (Grid, Vec<u32>, f64) {
        let ids: Vec<u32> = (0..scene.shapes.len() as u32)
            .filter(|&i| scene.shapes[i as usize].geometry.kind().bounded())
            .collect();
        let bounds: Vec<Aabb> = ids
            .iter()
            .map(|&i| super::super::pad(scene.shapes[i as usize].geometry.bounds()))
            .collect();
        let overlaps = |i: usize, b: &Aabb| {
            scene.shapes[ids[i] as usize]
                .geometry
                .overlaps(&super::super::pad(*b))
        };
        let clip = |_: usize, b: &Aabb| *b;
        let input = Input {
            bounds: &bounds,
            overlaps: &overlaps,
            clip: &clip,
        };
        let start = Instant::now();
        let grid = Grid::build(&input, params);
        (grid, ids, start.elapsed().as_secs_f64() * 1e3)
    }

    /// Camera rays of the scene's own view, `w` × `h`.
    fn camera_rays(scene: &Scene, w: u32, h: u32) -> Vec<Ray> {
        let frame = scene.camera.frame(w, h);
        (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| Ray::new(frame.eye, frame.direction(x, y)))
            .collect()
    }

    /// The grid's f64 walk finds what brute force over every primitive finds, on both scenes.
    #[test]
    fn scenes_agree_with_brute_force() {
        for rel in ["scenes/meshes/spot.obj", "scenes/nff/balls.nff"] {
            let scene = load(rel);
            let (grid, ids, _) = scene_grid(&scene, &BuildParams::default());
            assert!(grid.warnings().is_empty(), "{:?}", grid.warnings());
            let methods = crate::reference::REFERENCE_METHODS;
            let hit = |p: u32, ray: &Ray, t_max: f64| {
                scene.shapes[p as usize]
                    .geometry
                    .intersect(ray, methods)
                    .filter(|&t| t < t_max)
            };
            let mut hits = 0;
            for ray in camera_rays(&scene, 40, 30) {
                let brute = ids
                    .iter()
                    .filter_map(|&p| hit(p, &ray, f64::INFINITY))
                    .min_by(f64::total_cmp);
                let mut test =
                    |slot: u32, t: f64| hit(ids[grid.order[slot as usize] as usize], &ray, t);
                let got = grid.closest(&ray, f64::INFINITY, &mut test).map(|h| h.0);
                assert_eq!(got, brute, "{rel}: {ray:?}");
                if let Some(t) = brute {
                    hits += 1;
                    let mut test =
                        |slot: u32, tl: f64| hit(ids[grid.order[slot as usize] as usize], &ray, tl);
                    assert!(!grid.occluded(&ray, t * 0.999, &mut test));
                    assert!(grid.occluded(&ray, t * 1.001, &mut test));
                }
            }
            assert!(hits > 100, "{rel}: {hits} hits");
        }
    }

    /// The probe kernel over the grid against the f64 reference over the same grid, on lavapipe
    /// or whatever adapter there is; skipped without one.
    #[test]
    fn gpu_smoke() {
        use crate::gpu::layout::GpuRay;
        use crate::gpu::pack::Prepared;
        use crate::reference::{Reference, TIE_TOLERANCE};
        use crate::render::Caster;
        let gpu = match crate::gpu::Gpu::new() {
            Ok(g) => g,
            Err(e) => {
                use std::io::Write;
                let _ = writeln!(std::io::stderr(), "SKIPPED: no GPU adapter ({e})");
                return;
            }
        };
        // A flat scene too: a 12 × 12 sheet of quads in z = 0.
        let dir = tempfile::Builder::new()
            .prefix("pinhole-grid-")
            .tempdir()
            .unwrap();
        let sheet = dir.path().join("sheet.obj");
        let mut obj = String::new();
        for y in 0..=12 {
            for x in 0..=12 {
                obj += &format!("v {x} {y} 0\n");
            }
        }
        for y in 0..12 {
            for x in 0..12 {
                let v = |dx: usize, dy: usize| (y + dy) * 13 + x + dx + 1;
                obj += &format!(
                    "f {} {} {}\nf {} {} {}\n",
                    v(0, 0),
                    v(1, 0),
                    v(1, 1),
                    v(0, 0),
                    v(1, 1),
                    v(0, 1)
                );
            }
        }
        std::fs::write(&sheet, obj).unwrap();
        let sheet = sheet.to_string_lossy().into_owned();
        for rel in [
            "scenes/meshes/spot.obj",
            "scenes/nff/balls.nff",
            sheet.as_str(),
        ] {
            let scene = load(rel);
            let prepared = Prepared::with_accel(&scene, AccelChoice::Grid, &BuildParams::default());
            assert_eq!(prepared.accel.kind(), AccelKind::Grid);
            let mut caster = Caster::from_prepared(&gpu.device, &gpu.queue, prepared)
                .unwrap_or_else(|e| panic!("{e}"));
            let b = caster.scene.prepared.bounds;
            // Camera rays, and random rays from inside and around the bounds, some axis-parallel.
            let mut rays: Vec<Ray> = camera_rays(&scene, 48, 36);
            // Origins in and around a cube over the bounds (so that a flat scene's rays do not
            // all start in its plane).
            let unit = crate::accel::testing::random_rays(1000, 5, 1.0);
            let size = b.diagonal();
            let cube = DVec3::splat(size.max_element());
            rays.extend(
                unit.iter()
                    .map(|r| Ray::new(b.center() + (r.origin - DVec3::splat(0.5)) * cube, r.dir)),
            );
            // The f32 rays the GPU sees.
            let rays: Vec<Ray> = rays
                .iter()
                .map(|r| Ray::new(r.origin.as_vec3().as_dvec3(), r.dir.as_vec3().as_dvec3()))
                .collect();
            let reference = Reference::new(&scene, &caster.scene.prepared.accel);
            let want: Vec<_> = rays
                .iter()
                .map(|r| reference.cast(r, f64::INFINITY))
                .collect();
            // Closest hits, then any hit below and above the reference's distance.
            let mut gpu_rays: Vec<GpuRay> = Vec::new();
            let ray32 = |r: &Ray, t_max: f64, any_hit: u32| {
                caster
                    .scene
                    .prepared
                    .gpu_ray(r.origin, r.dir, t_max, any_hit != 0)
            };
            for r in &rays {
                gpu_rays.push(ray32(r, 3.0e38, 0));
            }
            let mut occ_want = Vec::new();
            for (r, w) in rays.iter().zip(&want) {
                let limits = match w {
                    Some(h) => vec![h.t * 0.99, h.t * 1.01],
                    None => vec![1e30],
                };
                for t in limits {
                    gpu_rays.push(ray32(r, t, 1));
                    occ_want.push(reference.occluded(r, t));
                }
            }
            let (aov, ids) = caster
                .renderer
                .probe(
                    &gpu.device,
                    &gpu.queue,
                    &caster.scene,
                    &gpu_rays,
                    Default::default(),
                )
                .unwrap_or_else(|e| panic!("{e}"));
            let (mut disagree, mut hits, mut worst) = (0, 0, 0.0f64);
            for (i, (r, w)) in rays.iter().zip(&want).enumerate() {
                let got = (ids[i] != u32::MAX).then(|| (aov[i].t as f64, ids[i]));
                match (got, w) {
                    (None, None) => {}
                    (Some((tg, pg)), Some(h)) => {
                        let tie = pg != h.prim
                            && scene.shapes[pg as usize]
                                .geometry
                                .intersect(r, crate::reference::REFERENCE_METHODS)
                                .is_some_and(|t| (t - h.t).abs() <= TIE_TOLERANCE * h.t);
                        if pg == h.prim || tie {
                            hits += 1;
                            worst = worst.max((tg - h.t).abs() / h.t.max(1e-3 * size.length()));
                        } else {
                            disagree += 1;
                        }
                    }
                    _ => disagree += 1,
                }
            }
            let occ_disagree = occ_want
                .iter()
                .zip(&ids[rays.len()..])
                .filter(|(w, g)| **w != (**g == 1))
                .count();
            let _ = writeln_stderr(&format!(
                "{rel}: grid {:?}, {} rays, {hits} hits, {disagree} closest-hit disagreements, {occ_disagree} of {} any-hit disagreements, worst t error {worst:.2e}",
                caster.scene.prepared.accel.accel.stats().resolution,
                rays.len(),
                occ_want.len()
            ));
            assert!(hits > 300, "{rel}: only {hits} hits");
            assert!(
                disagree * 200 <= rays.len(),
                "{rel}: {disagree} of {} rays disagree",
                rays.len()
            );
            assert!(
                occ_disagree * 200 <= occ_want.len(),
                "{rel}: {occ_disagree} any-hit disagreements"
            );
            assert!(worst < 1e-3, "{rel}: t error {worst}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn writeln_stderr(s: &str) -> std::io::Result<()> {
        use std::io::Write;
        writeln!(std::io::stderr(), "{s}")
    }

    /// Build time, shape and cost of the grid against D, on the two scenes: the surface-area
    /// estimate and the f64 walk's counts over the scene's camera rays. A measurement, not a
    /// check: `cargo test --release --lib grid::scene_tests::density_sweep -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn density_sweep() {
        for rel in ["scenes/meshes/spot.obj", "scenes/nff/balls.nff"] {
            let scene = load(rel);
            let rays = camera_rays(&scene, 320, 240);
            let bvh = SceneAccel::build(&scene, AccelChoice::Bvh, &BuildParams::default());
            let bs = bvh.accel.stats();
            let _ = writeln_stderr(&format!(
                "{rel}: {} primitives; BVH expected steps {:.1} tests {:.1} auto cost {:.1}",
                bvh.prims.len(),
                bs.expected_steps,
                bs.expected_tests,
                crate::accel::auto_cost(AccelKind::Bvh, &bs)
            ));
            let _ = writeln_stderr(
                "   D  build ms  resolution        cells  empty  max  refs/prim  E[steps]  E[tests]  auto   steps/ray  tests/ray  walk ns/ray",
            );
            for d in [0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 32.0] {
                let params = BuildParams {
                    grid_density: d,
                    ..Default::default()
                };
                let (grid, ids, ms) = scene_grid(&scene, &params);
                let s = grid.stats();
                let methods = crate::reference::REFERENCE_METHODS;
                let start = Instant::now();
                let (mut steps, mut tests) = (0usize, 0usize);
                for ray in &rays {
                    let mut test = |slot: u32, t: f64| {
                        scene.shapes[ids[grid.order[slot as usize] as usize] as usize]
                            .geometry
                            .intersect(ray, methods)
                            .filter(|&x| x < t)
                    };
                    let (_, (a, b)) = grid.walk(ray, f64::INFINITY, &mut test, false);
                    steps += a;
                    tests += b;
                }
                let ns = start.elapsed().as_secs_f64() * 1e9 / rays.len() as f64;
                let n = rays.len() as f64;
                let _ = writeln_stderr(&format!(
                    "{d:>5} {ms:>8.1}  {:<16} {:>7} {:>5.0}% {:>4} {:>9.2} {:>9.1} {:>9.1} {:>5.1} {:>10.1} {:>10.1} {:>11.0}{}",
                    format!("{:?}", s.resolution.unwrap_or_default()),
                    s.nodes,
                    100.0 * s.empty_leaves as f64 / s.nodes as f64,
                    s.max_leaf_size,
                    s.refs_per_prim,
                    s.expected_steps,
                    s.expected_tests,
                    crate::accel::auto_cost(AccelKind::Grid, &s),
                    steps as f64 / n,
                    tests as f64 / n,
                    ns,
                    if s.capped { "  capped" } else { "" }
                ));
            }
        }
    }
}
