//! Where a block of camera rays starts its packet walk (issue 11).
//!
//! The packet walk (shaders/accel/bvh.wgsl `bvh_packet`) begins at the root, and its first
//! visits, near the top of the tree, often take one child alone: no ray of the packet enters
//! the other. For a block of pixels that holds for every packet in it where the pyramid of the
//! block's rays (apex at the eye, sides through the block's pixel edges) misses the other child's
//! box altogether, and it can be decided once, on the CPU, for all of the block's packets: each
//! entry here is the item (bvh.wgsl `bvh_item`) of the deepest node the descent reaches while only
//! one child's box meets the pyramid, and the block's packets start there.
//!
//! The walk is the same: a skipped visit is one in which no ray enters the other child (its box
//! lies wholly outside the pyramid, widened by [`MARGIN`]), which the packet walk would have
//! taken alone too, and it visits the rest in the same order, so the hits are the same bit for
//! bit (tests/traversal.rs `the_packet_walk_gives_the_per_ray_image`; `tests` below check each
//! entry against f64 rays through the block's pixels). On llvmpipe every visit costs a pass of
//! the node loop whatever its lanes decide, so each level skipped saves one.

use glam::{DVec3, Vec3};

use crate::accel::bvh::FlatNode;
use crate::gpu::layout::{GpuTile, GpuTileRecord, TILE_ENTRIES};
use crate::scene::CameraFrame;

/// Relative widening of each box and of each side's distance, far above the f32 rounding of the
/// GPU's eye, directions and slab tests (a few units in 10⁻⁷), so that a box the test puts
/// outside the pyramid is missed by every ray the kernel casts through the block. It is relative
/// to the box's size and distance from the eye.
pub const MARGIN: f64 = 1e-4;

/// Widening relative to the size of the coordinates themselves (the largest of the eye's and the
/// box's): the f32 rounding of the GPU's eye grows with its distance from the structure's origin,
/// not with its distance from the box, so [`MARGIN`] alone would not cover it for a box near an
/// eye far out. 10⁻⁵ is more than a hundred times that rounding.
pub const COORD_MARGIN: f64 = 1e-5;

/// Levels of the tree kept for the descent (the root is level 0): enough for blocks of a few
/// dozen pixels, whose descent ends long before, in a few hundred kilobytes.
pub const TOP_LEVELS: usize = 12;

/// One node of the top of the flat BVH (src/accel/bvh.rs `FlatNode`, as the kernel reads it).
#[derive(Clone, Copy, Debug)]
struct Node {
    lo: DVec3,
    hi: DVec3,
    /// The item the walk takes up for it (bvh.wgsl `bvh_item`): a leaf's slots as
    /// `count << 24 | first`, an interior node's children as the index of the first.
    item: u32,
    /// Where its two children lie in [`EntryTree::nodes`] (side by side), or `u32::MAX` for a
    /// leaf or a node on the last kept level.
    children: u32,
}

/// The top [`TOP_LEVELS`] levels of a BVH, kept on the CPU after its upload for the descent.
#[derive(Clone, Debug)]
pub struct EntryTree {
    nodes: Vec<Node>,
}

/// Node `i` of the flat BVH in `nodes` (its node buffer as uploaded), if there is one.
fn flat(nodes: &[u8], i: u32) -> Option<FlatNode> {
    let at = i as usize * size_of::<FlatNode>();
    Some(bytemuck::pod_read_unaligned(
        nodes.get(at..at + size_of::<FlatNode>())?,
    ))
}

impl EntryTree {
    /// The top of the flat BVH in `nodes` (its node buffer as uploaded: 32-byte nodes, the root
    /// first, each interior node's children side by side at its `index`); `None` if it has no
    /// root.
    pub fn new(nodes: &[u8]) -> Option<EntryTree> {
        let node = |i: u32| {
            flat(nodes, i).map(|n| Node {
                lo: Vec3::from(n.min).as_dvec3(),
                hi: Vec3::from(n.max).as_dvec3(),
                item: (n.count << 24) | n.index,
                children: u32::MAX,
            })
        };
        let mut out = vec![node(0)?];
        // (kept index, flat index), level by level.
        let mut level = vec![(0usize, 0u32)];
        for _ in 1..TOP_LEVELS {
            let mut next = Vec::new();
            for &(k, i) in &level {
                let n = flat(nodes, i)?;
                if n.count != 0 {
                    continue;
                }
                let (Some(a), Some(b)) = (node(n.index), node(n.index + 1)) else {
                    continue;
                };
                out[k].children = out.len() as u32;
                next.push((out.len(), n.index));
                next.push((out.len() + 1, n.index + 1));
                out.push(a);
                out.push(b);
            }
            level = next;
        }
        Some(EntryTree { nodes: out })
    }

    /// Whether some kept node below `at` (or `at` itself) with no kept children meets the
    /// pyramid of `sides`: if none does, no ray through the pyramid can hit anything, since
    /// every primitive lies in the box of one such node (a leaf, or a node on the last kept
    /// level).
    fn meets_any(&self, at: usize, sides: &[DVec3; 4], eye: DVec3) -> bool {
        let n = &self.nodes[at];
        if !meets(sides, eye, n) {
            return false;
        }
        let c = n.children as usize;
        n.children == u32::MAX || self.meets_any(c, sides, eye) || self.meets_any(c + 1, sides, eye)
    }

    /// The descent from the root for the pyramid of `sides`, while exactly one child's box meets
    /// it: the kept index where it ends, and whether it ended because neither child's box meets
    /// the pyramid (then no ray through it can hit anything).
    fn descend(&self, sides: &[DVec3; 4], eye: DVec3) -> (usize, bool) {
        let mut at = 0usize;
        while let Some(c) = self.nodes.get(at).map(|n| n.children as usize) {
            let (Some(a), Some(b)) = (self.nodes.get(c), self.nodes.get(c + 1)) else {
                break;
            };
            match (meets(sides, eye, a), meets(sides, eye, b)) {
                (true, false) => at = c,
                (false, true) => at = c + 1,
                (true, true) => break,
                (false, false) => return (at, true),
            }
        }
        (at, false)
    }

    /// The item where the packets of pixels `block` start: descend from the root while exactly
    /// one child's box meets the block's pyramid. `eye` is in the structure's frame.
    pub fn block_entry(&self, cam: &CameraFrame, eye: DVec3, block: [u32; 4]) -> u32 {
        self.item(self.descend(&sides(cam, block), eye).0)
    }

    /// The item of kept node `at`, as the kernel takes it up (all ones if there is none).
    fn item(&self, at: usize) -> u32 {
        self.nodes.get(at).map_or(u32::MAX, |n| n.item)
    }

    /// Give the cast dispatch of `record` its blocks' entries (the smallest block edge whose
    /// blocks fit the record, and each block's entry, row by row, as the kernel reads them:
    /// cast.wgsl `cast_main`), and append its workgroups' blocks of `group` pixels to `out`, row
    /// by row, as `x | y << 16` in such blocks from the record's origin (cast.wgsl `cast_rays`
    /// reads them from `record.blocks_at`, which the caller sets). With `skip_empty`, a
    /// workgroup whose pyramid meets no box of a cut through the tree is left out: every ray
    /// through it misses. Returns the pixels of the workgroups left out.
    ///
    /// A workgroup inside one entry block tests only what lies below that block's entry: the
    /// boxes the descent passed by miss the larger pyramid, so they miss its own.
    pub fn fill_record(
        &self,
        record: &mut GpuTileRecord,
        cam: &CameraFrame,
        eye: DVec3,
        group: (u32, u32),
        skip_empty: bool,
        out: &mut Vec<u32>,
    ) -> u64 {
        let GpuTile { origin, size } = record.tile;
        let shift = block_shift(size[0], size[1], TILE_ENTRIES as u32);
        let rect = [
            origin[0],
            origin[1],
            origin[0] + size[0],
            origin[1] + size[1],
        ];
        let descents = self.rect_descents(cam, eye, rect, shift);
        for (e, &(at, _)) in record.entries.iter_mut().zip(&descents) {
            *e = self.item(at);
        }
        record.entry_shift = shift;
        let columns = size[0].div_ceil(1 << shift);
        record.entry_columns = columns;
        let (gw, gh) = group;
        let inside = gw <= 1 << shift && gh <= 1 << shift;
        let mut skipped = 0;
        for (bx, by, pixels) in blocks(rect, group) {
            let empty = skip_empty && {
                let (from, empty) = if inside {
                    let e = ((by * gh) >> shift) * columns + ((bx * gw) >> shift);
                    descents[e as usize]
                } else {
                    (0, false)
                };
                empty || !self.meets_any(from, &sides(cam, pixels), eye)
            };
            if empty {
                skipped += (pixels[2] - pixels[0]) as u64 * (pixels[3] - pixels[1]) as u64;
            } else {
                out.push(bx | (by << 16));
            }
        }
        skipped
    }

    /// The entries of the blocks of `1 << shift` pixels of the dispatch `rect` (image pixels
    /// `[x0, x1) × [y0, y1)`), row by row.
    pub fn rect_entries(
        &self,
        cam: &CameraFrame,
        eye: DVec3,
        rect: [u32; 4],
        shift: u32,
    ) -> Vec<u32> {
        self.rect_descents(cam, eye, rect, shift)
            .into_iter()
            .map(|(at, _)| self.item(at))
            .collect()
    }

    /// [`EntryTree::descend`] for each block of `1 << shift` pixels of `rect`, row by row.
    fn rect_descents(
        &self,
        cam: &CameraFrame,
        eye: DVec3,
        rect: [u32; 4],
        shift: u32,
    ) -> Vec<(usize, bool)> {
        let edge = 1u32 << shift;
        blocks(rect, (edge, edge))
            .map(|(_, _, block)| self.descend(&sides(cam, block), eye))
            .collect()
    }
}

/// Every workgroup block of `block` pixels of the cast dispatch `rect`, appended to `out` as
/// [`EntryTree::fill_record`] lists them (for a packet kernel whose scene has no tree to skip
/// by).
pub fn all_blocks(rect: [u32; 4], block: (u32, u32), out: &mut Vec<u32>) {
    out.extend(blocks(rect, block).map(|(bx, by, _)| bx | (by << 16)));
}

/// The blocks of `bw × bh` pixels of `rect` (image pixels `[x0, x1) × [y0, y1)`) from its
/// origin, row by row: each one's column and row in blocks, and its pixels within `rect`.
fn blocks(rect: [u32; 4], (bw, bh): (u32, u32)) -> impl Iterator<Item = (u32, u32, [u32; 4])> {
    let columns = (rect[2] - rect[0]).div_ceil(bw);
    (0..(rect[3] - rect[1]).div_ceil(bh)).flat_map(move |by| {
        (0..columns).map(move |bx| {
            let (x0, y0) = (rect[0] + bx * bw, rect[1] + by * bh);
            (
                bx,
                by,
                [x0, y0, (x0 + bw).min(rect[2]), (y0 + bh).min(rect[3])],
            )
        })
    })
}

/// The four inward side normals of the pyramid of the pixels `[x0, x1) × [y0, y1)` (pixel edges,
/// as cast.wgsl `camera_dir` maps pixel centres), with the eye at its apex.
fn sides(cam: &CameraFrame, [x0, y0, x1, y1]: [u32; 4]) -> [DVec3; 4] {
    let dir = |x: u32, y: u32| {
        let u = 2.0 * x as f64 / cam.width as f64 - 1.0;
        let v = 1.0 - 2.0 * y as f64 / cam.height as f64;
        cam.towards + cam.right * u + cam.up * v
    };
    let c = [dir(x0, y0), dir(x1, y0), dir(x1, y1), dir(x0, y1)];
    let mid = c.iter().copied().sum::<DVec3>();
    std::array::from_fn(|i| {
        let n = c[i].cross(c[(i + 1) % 4]);
        if n.dot(mid) < 0.0 { -n } else { n }
    })
}

/// Whether some point of the box, widened by [`MARGIN`], lies inside every side.
fn meets(sides: &[DVec3; 4], eye: DVec3, n: &Node) -> bool {
    if !(n.lo.cmple(n.hi).all()) {
        return false;
    }
    let size = (n.hi - n.lo).length() + (n.lo - eye).abs().max((n.hi - eye).abs()).length();
    let coords = eye.abs().max(n.lo.abs()).max(n.hi.abs()).max_element();
    let pad = MARGIN * size + COORD_MARGIN * coords;
    let lo = n.lo - DVec3::splat(pad);
    let hi = n.hi + DVec3::splat(pad);
    sides.iter().all(|s| {
        // The corner furthest along the side's normal.
        let p = DVec3::select(s.cmpge(DVec3::ZERO), hi, lo);
        s.dot(p - eye) >= -pad * s.length()
    })
}

/// The smallest block edge (a power of two, at least a workgroup's 8 pixels) whose blocks of
/// a `w × h` dispatch number at most `capacity`.
pub fn block_shift(w: u32, h: u32, capacity: u32) -> u32 {
    (3..16)
        .find(|&s| w.div_ceil(1 << s) * h.div_ceil(1 << s) <= capacity)
        .unwrap_or(16)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::AccelBuffer;
    use crate::geom::{Aabb, Ray};
    use crate::gpu::kernel::Resource;
    use crate::gpu::pack::Prepared;
    use crate::scene::Scene;
    use std::path::Path;

    /// spot (`scenes/meshes/spot.obj`), packed, and the top of its BVH.
    fn spot_tree() -> (Scene, Prepared, EntryTree) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/meshes/spot.obj");
        let scene = Scene::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let prepared = Prepared::new(&scene);
        let tree = EntryTree::new(&prepared.buffers[&Resource::Accel(AccelBuffer::Nodes)])
            .expect("a root");
        (scene, prepared, tree)
    }

    /// The f64 ray through the centre of pixel (x, y), as cast.wgsl camera_dir casts it.
    fn pixel_ray(frame: &CameraFrame, eye: DVec3, x: u32, y: u32) -> Ray {
        let u = 2.0 * (x as f64 + 0.5) / frame.width as f64 - 1.0;
        let v = 1.0 - 2.0 * (y as f64 + 0.5) / frame.height as f64;
        Ray::new(
            eye,
            (frame.towards + frame.right * u + frame.up * v).normalize(),
        )
    }

    /// Whether `ray` misses the box `[lo, hi]` widened by 10⁻⁶ of its size and distance.
    fn misses_widened(ray: &Ray, eye: DVec3, lo: DVec3, hi: DVec3) -> bool {
        let pad = 1e-6 * ((hi - lo).length() + (lo - eye).length());
        let b = Aabb::new(lo - DVec3::splat(pad), hi + DVec3::splat(pad));
        b.hit(ray, f64::INFINITY).is_none()
    }

    /// Every box the descent to a block's entry passes by (the sibling of each node it took)
    /// is missed by every ray through the block's pixel centres, even widened by 10⁻⁶ of its
    /// size and distance, so that the walk would never have entered it; and the entries go below
    /// the root for some blocks (spot, several cameras and block sizes).
    #[test]
    fn entries_pass_only_boxes_no_ray_enters() {
        let (scene, prepared, tree) = spot_tree();
        let accel = &prepared.accel;
        let (mut blocks, mut deeper, mut passed) = (0, 0, 0);
        for (w, h, shift, turn) in [(200, 150, 3, 0.0), (321, 203, 5, 0.7), (96, 96, 4, -1.3)] {
            let mut cam = scene.camera;
            // Turn the eye about a point ahead, so that the views differ.
            let at = cam.eye + cam.towards * 3.0;
            let (s, c) = f64::sin_cos(turn);
            let off = cam.eye - at;
            cam.eye = at + DVec3::new(c * off.x + s * off.z, off.y, -s * off.x + c * off.z);
            cam.towards = (at - cam.eye).normalize();
            let frame = cam.frame(w, h);
            let eye = accel.to_frame(frame.eye);
            let entries = tree.rect_entries(&frame, eye, [0, 0, w, h], shift);
            let edge = 1 << shift;
            let cols = w.div_ceil(edge);
            for (k, &entry) in entries.iter().enumerate() {
                blocks += 1;
                deeper += usize::from(entry != tree.nodes[0].item);
                let (x0, y0) = ((k as u32 % cols) * edge, (k as u32 / cols) * edge);
                let block = [x0, y0, (x0 + edge).min(w), (y0 + edge).min(h)];
                // The descent again, collecting the siblings it passed by.
                let sides = sides(&frame, block);
                let mut at = 0;
                let mut skipped = Vec::new();
                while tree.nodes[at].item != entry {
                    let c = tree.nodes[at].children as usize;
                    let (a, b) = (tree.nodes[c], tree.nodes[c + 1]);
                    let (ma, mb) = (meets(&sides, eye, &a), meets(&sides, eye, &b));
                    assert!(ma != mb, "the descent stopped before the entry");
                    skipped.push(if ma { b } else { a });
                    at = if ma { c } else { c + 1 };
                }
                for x in block[0]..block[2] {
                    for y in block[1]..block[3] {
                        let ray = pixel_ray(&frame, eye, x, y);
                        for n in &skipped {
                            assert!(
                                misses_widened(&ray, eye, n.lo, n.hi),
                                "pixel ({x}, {y}) enters a box its block's entry passed by"
                            );
                            passed += 1;
                        }
                    }
                }
            }
        }
        assert!(passed > 1000, "{passed}");
        assert!(
            deeper * 10 > blocks,
            "{deeper} of {blocks} blocks start below the root"
        );
    }

    /// Every workgroup `fill_record` leaves out is one whose rays all miss: each ray through
    /// its pixel centres misses every box of the cut it tested (the kept nodes without kept
    /// children), even widened by 10⁻⁶ of its size and distance; the list holds every other
    /// workgroup, in order, and the pixels left out are counted; spot seen from close by leaves
    /// some out, for pair and single-ray workgroups, in dispatches whose entry blocks hold
    /// whole workgroups and in ones whose do not.
    #[test]
    fn workgroups_left_out_are_missed_by_every_ray() {
        let (scene, prepared, tree) = spot_tree();
        let cut: Vec<&Node> = tree
            .nodes
            .iter()
            .filter(|n| n.children == u32::MAX)
            .collect();
        let b = scene.bounds();
        let c = (b.min + b.max) / 2.0;
        let r = (b.max - b.min).length() / 2.0;
        let mut left_out = 0;
        for (w, h, group, offset) in [
            (197, 131, (8, 16), DVec3::new(0.9, 0.1, 1.6)),
            (197, 131, (8, 8), DVec3::new(-0.4, 0.5, 1.5)),
            (600, 500, (8, 16), DVec3::new(0.9, 0.1, 1.6)),
        ] {
            let cam = crate::scene::Camera::look_at(c + offset * r, c, DVec3::Y, 0.7).unwrap();
            let frame = cam.frame(w, h);
            let eye = prepared.accel.to_frame(frame.eye);
            let rect = [3, 5, w, h];
            let mut record = GpuTileRecord::new(GpuTile {
                origin: [rect[0], rect[1]],
                size: [rect[2] - rect[0], rect[3] - rect[1]],
            });
            let (mut listed, mut all) = (Vec::new(), Vec::new());
            let skipped = tree.fill_record(&mut record, &frame, eye, group, true, &mut listed);
            // Pair workgroups lie in one entry block once the dispatch needs 16-pixel ones.
            if group.1 == 16 {
                let whole = group.1 <= 1 << record.entry_shift;
                assert_eq!(
                    whole,
                    w > 512,
                    "{w}x{h}: entry blocks of {}",
                    1 << record.entry_shift
                );
            }
            all_blocks(rect, group, &mut all);
            let mut kept = listed.iter().peekable();
            let mut pixels = 0;
            for &block in &all {
                if kept.peek() == Some(&&block) {
                    kept.next();
                    continue;
                }
                let (x0, y0) = (
                    rect[0] + (block & 0xffff) * group.0,
                    rect[1] + (block >> 16) * group.1,
                );
                for x in x0..(x0 + group.0).min(rect[2]) {
                    for y in y0..(y0 + group.1).min(rect[3]) {
                        pixels += 1;
                        let ray = pixel_ray(&frame, eye, x, y);
                        for n in &cut {
                            assert!(
                                misses_widened(&ray, eye, n.lo, n.hi),
                                "pixel ({x}, {y}) of a workgroup left out meets the cut"
                            );
                        }
                    }
                }
            }
            assert!(kept.next().is_none(), "the list is the blocks in order");
            assert_eq!(pixels, skipped);
            assert!(skipped > 0, "{w}x{h}: no workgroup left out");
            left_out += skipped;
            let mut again = Vec::new();
            tree.fill_record(&mut record, &frame, eye, group, false, &mut again);
            assert_eq!(again, all, "without skipping, every workgroup");
        }
        assert!(left_out > 1000, "{left_out}");
    }

    /// Far from the structure's origin the eye's f32 rounding outgrows a margin relative to the
    /// box's distance alone (at x = 10⁴, f32 coordinates are 10⁻³ apart): a box 0.05 outside the
    /// pyramid there is not passed by (MARGIN alone would pad it by 2·10⁻⁴), while one 1.0
    /// outside still is.
    #[test]
    fn the_margin_covers_the_eyes_rounding_far_from_the_origin() {
        let flat = |min, index, max, count| FlatNode {
            min,
            index,
            max,
            count,
        };
        // Looking down -z from (10⁴, 0, 1): child a straight ahead, child b beside the view.
        let x = 1e4f32;
        let tree = |b_lo_x: f32| {
            let nodes = [
                flat([x - 1.0, -1.0, -1.0], 1, [x + 100.0, 1.0, 0.0], 0),
                flat([x - 0.1, -0.1, -1.0], 0, [x + 0.1, 0.1, -0.5], 1),
                flat([b_lo_x, -0.1, -1.0], 1, [b_lo_x + 0.1, 0.1, -0.5], 1),
            ];
            EntryTree::new(bytemuck::cast_slice(&nodes)).unwrap()
        };
        let cam = CameraFrame {
            eye: DVec3::new(x as f64, 0.0, 1.0),
            towards: DVec3::new(0.0, 0.0, -1.0),
            up: DVec3::new(0.0, 0.5, 0.0),
            right: DVec3::new(0.5, 0.0, 0.0),
            width: 16,
            height: 16,
            near: 0.0,
        };
        // Over b's depths the block's pyramid reaches furthest at z = -1, to x = eye + 0.5 · 2.
        let edge = x as f64 + 1.0;
        let block = [0, 0, 16, 16];
        let near = tree((edge + 0.05) as f32);
        assert_eq!(near.block_entry(&cam, cam.eye, block), near.nodes[0].item);
        let far = tree((edge + 1.0) as f32);
        assert_eq!(far.block_entry(&cam, cam.eye, block), far.nodes[1].item);
    }

    #[test]
    fn block_shift_fits_the_record() {
        assert_eq!(block_shift(1024, 1024, 256), 6);
        assert_eq!(block_shift(100, 60, 256), 3);
        assert_eq!(block_shift(640, 360, 256), 5);
        assert_eq!(block_shift(1, 1, 256), 3);
    }
}
