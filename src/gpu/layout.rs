//! The structs the kernels read and write, byte for byte.
//!
//! Each is `#[repr(C)]` + `Pod`, laid out in 16-byte rows (a vec3 and a scalar), with its size
//! asserted at compile time. Each is kept in sync with its twin in `shaders/` (named in its doc);
//! WGSL aligns vec3 to 16 bytes, and the rows make that alignment explicit on both sides.

use bytemuck::{Pod, Zeroable};

/// Camera and shading constants of a frame. Kept in sync with `Frame` in `shaders/types.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuFrame {
    /// Eye position.
    pub eye: [f32; 3],
    /// Image width in pixels.
    pub width: u32,
    /// Unit view direction.
    pub towards: [f32; 3],
    /// Image height in pixels.
    pub height: u32,
    /// Up × tan θ.
    pub up: [f32; 3],
    /// Distance shown white in the depth view.
    pub depth_near: f32,
    /// Right × tan θ × aspect.
    pub right: [f32; 3],
    /// Distance shown black in the depth view.
    pub depth_far: f32,
    /// Colour of rays that hit nothing.
    pub background: [f32; 3],
    /// Node visits + primitive tests shown red in the cost view.
    pub cost_scale: f32,
    /// Near-plane distance along `towards` (0: none).
    pub near: f32,
    /// Unused.
    pub _pad: [u32; 3],
}
const _: () = assert!(size_of::<GpuFrame>() == 96);

/// The region of the image one dispatch covers. Kept in sync with `Tile` in `shaders/types.wgsl`.
///
/// Stored in a read-only storage buffer at 256-byte strides (the dynamic-offset alignment); not
/// a uniform buffer, see [`crate::gpu::kernel::BindingType::Params`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuTile {
    /// Top-left pixel.
    pub origin: [u32; 2],
    /// Width and height in pixels.
    pub size: [u32; 2],
}
const _: () = assert!(size_of::<GpuTile>() == 16);

/// Blocks per tile record that packet kernels start their walk at an entry of their own
/// ([`crate::gpu::entry`]). Kept in sync with `TileRecord.entries` in `shaders/types.wgsl`.
pub const TILE_ENTRIES: usize = 4096;

/// A dispatch's record in the tile buffer: the tile, and where each block of
/// `1 << entry_shift` pixels of it starts its camera rays' packet walk (row by row,
/// `entry_columns` a row; all ones: at the root). Kept in sync with `TileRecord` in
/// `shaders/types.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuTileRecord {
    /// The pixels of the dispatch.
    pub tile: GpuTile,
    /// Log2 of the blocks' edge in pixels (at least 3: a workgroup's 8).
    pub entry_shift: u32,
    /// Blocks a row.
    pub entry_columns: u32,
    /// Packet kernels: where this dispatch's workgroups start in the cast-block list (one
    /// `x | y << 16` per workgroup, in workgroup blocks from the tile's origin; src/gpu/entry.rs
    /// `EntryTree::fill_record`).
    pub blocks_at: u32,
    /// Unused.
    pub _pad: u32,
    /// Each block's walk entry item (shaders/accel/bvh.wgsl `bvh_item`), or all ones.
    pub entries: [u32; TILE_ENTRIES],
}
const _: () = assert!(size_of::<GpuTileRecord>() == 32 + 4 * TILE_ENTRIES);

impl GpuTileRecord {
    /// The record of `tile` whose blocks all start at the root.
    pub fn new(tile: GpuTile) -> Self {
        GpuTileRecord {
            tile,
            entry_shift: 16,
            entry_columns: 1,
            blocks_at: 0,
            _pad: 0,
            entries: [u32::MAX; TILE_ENTRIES],
        }
    }
}

/// Shading inputs of a material. Kept in sync with `Material` in `shaders/types.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuMaterial {
    /// Lambertian reflectance.
    pub diffuse: [f32; 3],
    /// Phong exponent.
    pub shininess: f32,
    /// Emission plus ambient reflectance × the scene's ambient light.
    pub base: [f32; 3],
    /// Unused.
    pub _pad0: u32,
    /// Phong highlight colour.
    pub specular: [f32; 3],
    /// Unused.
    pub _pad1: u32,
}
const _: () = assert!(size_of::<GpuMaterial>() == 48);

/// A light. Kept in sync with `Light` in `shaders/types.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuLight {
    /// Position (point, spot) or unit travel direction (directional).
    pub vector: [f32; 3],
    /// 0 point, 1 directional, 2 spot.
    pub kind: u32,
    /// Colour and intensity.
    pub color: [f32; 3],
    /// cos of the spot cone's half angle.
    pub spot_cos: f32,
    /// Constant, linear, quadratic attenuation.
    pub attenuation: [f32; 3],
    /// Spot fall-off exponent.
    pub spot_exponent: f32,
    /// Spot axis.
    pub spot_dir: [f32; 3],
    /// Unused.
    pub _pad: u32,
}
const _: () = assert!(size_of::<GpuLight>() == 64);

/// A triangle's corners. Kept in sync with `Triangle` in `shaders/triangle.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuTriangle {
    /// Corner 0.
    pub p0: [f32; 3],
    /// Unused.
    pub _pad0: u32,
    /// Corner 1.
    pub p1: [f32; 3],
    /// Unused.
    pub _pad1: u32,
    /// Corner 2.
    pub p2: [f32; 3],
    /// Unused.
    pub _pad2: u32,
}
const _: () = assert!(size_of::<GpuTriangle>() == 48);

/// Vertex normals of a triangle; w = 1 where smooth, 0 where flat.
/// Kept in sync with `TriangleNormals` in `shaders/triangle.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuTriangleNormals {
    /// Normal at corner 0, and the smooth flag.
    pub n0: [f32; 4],
    /// Normal at corner 1.
    pub n1: [f32; 4],
    /// Normal at corner 2.
    pub n2: [f32; 4],
}
const _: () = assert!(size_of::<GpuTriangleNormals>() == 48);

/// A sphere. Kept in sync with `Sphere` in `shaders/sphere.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuSphere {
    /// Centre.
    pub center: [f32; 3],
    /// Radius.
    pub radius: f32,
}
const _: () = assert!(size_of::<GpuSphere>() == 16);

/// World-to-object rows of a 3×4 affine map: an ellipsoid (the unit sphere) or a box (the
/// unit cube) is just this. Kept in sync with `Affine` in `shaders/affine.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuAffine {
    /// Rows of the 3×4 matrix: linear part in xyz, translation in w.
    pub rows: [[f32; 4]; 3],
}
const _: () = assert!(size_of::<GpuAffine>() == 48);

impl GpuAffine {
    /// The world-to-object map of a shape whose object-to-world map is `to_world`, inverted in
    /// f64 before rounding.
    pub fn to_object(to_world: &glam::DAffine3) -> GpuAffine {
        let inv = to_world.inverse();
        let row = |i: usize| {
            let r = inv.matrix3.row(i);
            [
                r.x as f32,
                r.y as f32,
                r.z as f32,
                inv.translation[i] as f32,
            ]
        };
        GpuAffine {
            rows: [row(0), row(1), row(2)],
        }
    }
}

/// A cylinder (the unit cylinder under a map). Kept in sync with `Cylinder` in
/// `shaders/cylinder.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuCylinder {
    /// World to object.
    pub m: GpuAffine,
    /// 1 if both ends are closed.
    pub caps: u32,
    /// Unused.
    pub _pad: [u32; 3],
}
const _: () = assert!(size_of::<GpuCylinder>() == 64);

/// A cone frustum (the canonical cone under a map). Kept in sync with `Cone` in
/// `shaders/cone.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuCone {
    /// World to object.
    pub m: GpuAffine,
    /// Top radius over base radius.
    pub ratio: f32,
    /// 1 if the ends are closed.
    pub caps: u32,
    /// Unused.
    pub _pad: [u32; 2],
}
const _: () = assert!(size_of::<GpuCone>() == 64);

/// A polygon's header; its corners are 2D points in the shared point array. Kept in sync with
/// `Polygon` in `shaders/polygon.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuPolygon {
    /// First corner.
    pub p0: [f32; 3],
    /// Index of its first 2D point.
    pub first: u32,
    /// Unit normal.
    pub normal: [f32; 3],
    /// Corner count in the low 30 bits, the projection's dropped axis in the top 2.
    pub count_axis: u32,
}
const _: () = assert!(size_of::<GpuPolygon>() == 32);

/// An infinite plane n·p = offset. Kept in sync with `Plane` in `shaders/plane.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuPlane {
    /// Unit normal.
    pub normal: [f32; 3],
    /// n·p on the plane.
    pub offset: f32,
}
const _: () = assert!(size_of::<GpuPlane>() == 16);

/// Per slot: the primitive's index in the scene and its material.
/// Kept in sync with `hit_info: array<vec2<u32>>` in the generated prelude (src/gpu/kernel.rs).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuHitInfo {
    /// Index in [`crate::scene::Scene::shapes`].
    pub prim: u32,
    /// Index in the material buffer.
    pub material: u32,
}
const _: () = assert!(size_of::<GpuHitInfo>() == 8);

/// A ray for the probe kernel. Kept in sync with `ProbeRay` in `shaders/types.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuRay {
    /// Origin.
    pub origin: [f32; 3],
    /// Largest t that counts as a hit.
    pub t_max: f32,
    /// Direction (any length).
    pub dir: [f32; 3],
    /// Nonzero: the `occluded` query (any hit before `t_max`) instead of the closest hit.
    pub any_hit: u32,
}
const _: () = assert!(size_of::<GpuRay>() == 32);

/// What the kernel writes per pixel (or per probe ray) when it has AOVs: the surface normal and
/// the hit distance (+∞ for a miss). Kept in sync with `aov: array<vec4<f32>>`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuAov {
    /// Unit surface normal, not turned to face the ray (zero for a miss).
    pub normal: [f32; 3],
    /// Distance along the unit ray direction; +∞ for a miss.
    pub t: f32,
}
const _: () = assert!(size_of::<GpuAov>() == 16);
