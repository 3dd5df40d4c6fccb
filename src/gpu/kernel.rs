//! Assembling the WGSL kernel a scene needs, and nothing more.
//!
//! A kernel is the concatenation of modules from `shaders/` and a generated prelude (constants,
//! the bindings it uses) and dispatch (the switch over the primitive kinds present). Modules mark
//! optional code with `// #if FLAG` / `// #else` / `// #endif` lines, where FLAG may be negated
//! with `!`. A scene with only triangles gets a kernel without sphere code, without the kind switch
//! and without the primitive-reference indirection; a kernel without AOVs writes only colour.
//!
//! The binding table here is the single source of both the WGSL declarations and the wgpu bind
//! group layout, so the two cannot drift apart.

use crate::accel::{AccelBuffer, AccelKind};
use crate::geom::{SphereMethod, TriangleMethod};
use crate::scene::Kind;
use std::collections::BTreeSet;
use std::fmt::Write as _;

/// The WGSL sources, compiled into the binary.
pub const MODULES: &[(&str, &str)] = &[
    ("types.wgsl", include_str!("../../shaders/types.wgsl")),
    ("ray.wgsl", include_str!("../../shaders/ray.wgsl")),
    ("trace.wgsl", include_str!("../../shaders/trace.wgsl")),
    (
        "accel/bvh.wgsl",
        include_str!("../../shaders/accel/bvh.wgsl"),
    ),
    (
        "accel/grid.wgsl",
        include_str!("../../shaders/accel/grid.wgsl"),
    ),
    (
        "accel/octree.wgsl",
        include_str!("../../shaders/accel/octree.wgsl"),
    ),
    (
        "accel/kdtree.wgsl",
        include_str!("../../shaders/accel/kdtree.wgsl"),
    ),
    ("affine.wgsl", include_str!("../../shaders/affine.wgsl")),
    ("quadric.wgsl", include_str!("../../shaders/quadric.wgsl")),
    ("disk.wgsl", include_str!("../../shaders/disk.wgsl")),
    ("triangle.wgsl", include_str!("../../shaders/triangle.wgsl")),
    (
        "triangle_lecture.wgsl",
        include_str!("../../shaders/triangle_lecture.wgsl"),
    ),
    (
        "triangle_mt.wgsl",
        include_str!("../../shaders/triangle_mt.wgsl"),
    ),
    (
        "triangle_watertight.wgsl",
        include_str!("../../shaders/triangle_watertight.wgsl"),
    ),
    ("sphere.wgsl", include_str!("../../shaders/sphere.wgsl")),
    (
        "sphere_algebraic.wgsl",
        include_str!("../../shaders/sphere_algebraic.wgsl"),
    ),
    (
        "sphere_geometric.wgsl",
        include_str!("../../shaders/sphere_geometric.wgsl"),
    ),
    (
        "sphere_stable.wgsl",
        include_str!("../../shaders/sphere_stable.wgsl"),
    ),
    (
        "ellipsoid.wgsl",
        include_str!("../../shaders/ellipsoid.wgsl"),
    ),
    ("cylinder.wgsl", include_str!("../../shaders/cylinder.wgsl")),
    ("cone.wgsl", include_str!("../../shaders/cone.wgsl")),
    ("box.wgsl", include_str!("../../shaders/box.wgsl")),
    ("polygon.wgsl", include_str!("../../shaders/polygon.wgsl")),
    (
        "polygon_convex.wgsl",
        include_str!("../../shaders/polygon_convex.wgsl"),
    ),
    (
        "polygon_evenodd.wgsl",
        include_str!("../../shaders/polygon_evenodd.wgsl"),
    ),
    ("plane.wgsl", include_str!("../../shaders/plane.wgsl")),
    ("shade.wgsl", include_str!("../../shaders/shade.wgsl")),
    ("cast.wgsl", include_str!("../../shaders/cast.wgsl")),
    ("probe.wgsl", include_str!("../../shaders/probe.wgsl")),
];

/// Every flag a module may test; a flag not listed here is an error, so typos cannot hide code.
pub const FLAGS: &[&str] = &[
    "TRIANGLE",
    "SPHERE",
    "ELLIPSOID",
    "CYLINDER",
    "CONE",
    "BOX",
    "CONVEX_POLYGON",
    "POLYGON",
    "PLANE",
    "ACCEL",
    "MULTI_KIND",
    "SMOOTH",
    "AOV",
    "HIT_INFO",
    "SHADED",
    "SHADE_NORMAL",
    "SHADE_DEPTH",
    "SHADE_ID",
    "SHADE_COST",
    "COST",
    "COUNTERS",
    "LIGHTS",
    "LIGHT_DIRECTIONAL",
    "LIGHT_SPOT",
    "SPECULAR",
    "LIGHT_TABLE",
    "ONE_MATERIAL",
    "SHADOWS",
    "RESUME",
    "PACKET",
    "PACKET_WORDS",
    "PACKET_SHADOWS",
    "PACKET_HIT",
    "PACKET_PAIR",
    "WALK_TRIANGLES",
];

/// The largest traversal stack a kernel may declare; every structure's builder stays within it.
pub const MAX_STACK: u32 = 256;

/// The loop iterations llvmpipe allows one SIMD group of one dispatch, all loops together
/// (Mesa's `LP_MAX_TGSI_LOOP_ITERATIONS`, gallivm/lp_bld_limits.h); past it every loop stops
/// silently. Other drivers have no such limit; the budgets are kept for all alike, so that one
/// kernel behaves the same everywhere.
pub const LOOP_LIMIT: u32 = 65_535;

/// 16-byte rows of a spill record before the walk's own state, kept in sync with
/// shaders/cast.wgsl SPILL_HEAD: pixel x and y, t0, hit t; hit slot, the phase (0: the camera
/// ray's walk; k + 1: the shadow walk of light k), two cost counters; two more and two shadow
/// counters; the colour shaded so far. Rows, not words, because on llvmpipe each store is a
/// loop over the lanes whether or not a lane stores: a vec4 is one loop, four words four.
pub const SPILL_HEAD: u32 = 4;

/// Bit position of the kind code in a primitive reference (`kind << KIND_SHIFT | local index`).
pub const KIND_SHIFT: u32 = 28;

/// How the kernel colours a pixel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ShadeMode {
    /// As the scene file describes it: emission + ambient, and from each light Lambert and
    /// Phong highlights where the materials have them, with shadow rays.
    #[default]
    Shaded,
    /// Emission + ambient + Lambert only: no highlights, no shadows (for comparison).
    Lambert,
    /// The surface normal as colour, 0.5 + 0.5·n.
    Normal,
    /// Hit distance, white near and black far.
    Depth,
    /// A colour per primitive index.
    Id,
    /// Traversal cost (steps through nodes or cells + primitive tests) as a heat map.
    Cost,
}

impl ShadeMode {
    /// Every mode, for menus.
    pub const ALL: [ShadeMode; 6] = [
        ShadeMode::Shaded,
        ShadeMode::Lambert,
        ShadeMode::Normal,
        ShadeMode::Depth,
        ShadeMode::Id,
        ShadeMode::Cost,
    ];

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ShadeMode::Shaded => "shaded",
            ShadeMode::Lambert => "lambert",
            ShadeMode::Normal => "normal",
            ShadeMode::Depth => "depth",
            ShadeMode::Id => "id",
            ShadeMode::Cost => "cost",
        }
    }
}

/// Which entry point a kernel is built around.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Entry {
    /// One camera ray per pixel (`shaders/cast.wgsl`).
    Cast,
    /// Rays from a buffer (`shaders/probe.wgsl`), for tests and error measurements.
    Probe,
}

impl Entry {
    /// The WGSL entry-point name.
    pub fn name(self) -> &'static str {
        match self {
            Entry::Cast => "cast_rays",
            Entry::Probe => "probe_rays",
        }
    }

    /// Workgroup size, kept in sync with the `@workgroup_size` of the entry point.
    pub fn workgroup(self) -> (u32, u32) {
        match self {
            Entry::Cast => (8, 8),
            Entry::Probe => (64, 1),
        }
    }
}

/// The light kinds a scene has, and what of its materials decides the shading code.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct LightSet {
    /// Number of lights.
    pub count: u32,
    /// Any directional light.
    pub directional: bool,
    /// Any spot light.
    pub spot: bool,
    /// Any material with a Phong highlight (specular colour not black).
    pub specular: bool,
    /// The one material every shape uses, where they all use the same (the `ONE_MATERIAL`
    /// flag: the shading reads it once, not at each lane's own index).
    pub one_material: Option<u32>,
}

/// The most lights a kernel copies into a private table before any control flow (the
/// `LIGHT_TABLE` flag, shaders/shade.wgsl `light`); with more, the shading reads each at its
/// use, as each lane's own read.
pub const LIGHT_TABLE_MAX: u32 = 16;

/// Everything that decides what code a kernel contains.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct KernelSpec {
    /// Entry point.
    pub entry: Entry,
    /// Acceleration structure, whose traversal module the kernel includes.
    pub accel: AccelKind,
    /// Whether to write traversal steps and primitive tests per pixel (cast kernels).
    pub counters: bool,
    /// Primitive kinds present (at least one).
    pub kinds: BTreeSet<Kind>,
    /// Triangle routine.
    pub triangle: TriangleMethod,
    /// Sphere routine.
    pub sphere: SphereMethod,
    /// Whether some triangle has vertex normals.
    pub smooth: bool,
    /// Colouring.
    pub shade: ShadeMode,
    /// Lights, for the shaded mode.
    pub lights: LightSet,
    /// Whether the shaded mode casts shadow rays (`--shadows`).
    pub shadows: bool,
    /// Whether to write t, normal and primitive index per pixel.
    pub aov: bool,
    /// Number of planes (unbounded primitives, tested outside the BVH).
    pub planes: u32,
    /// Number of primitives in the structure: the planes' slots follow theirs.
    pub bounded: u32,
    /// Entries of the traversal stack, as the structure asks for (for a BVH its depth: the
    /// traversal pushes at most one node per level below the root), at most [`MAX_STACK`]. A
    /// stack no bigger than the tree needs is cheaper on every GPU (and much cheaper on
    /// llvmpipe, where each invocation zero-fills its stack).
    pub stack_size: u32,
    /// Whether a BVH cast kernel may walk camera rays a subgroup at a time (the `PACKET` flag,
    /// shaders/accel/bvh.wgsl `bvh_packet`): set where the device has
    /// [`wgpu::Features::SUBGROUP`] (see [`super::packet_walk`]); kernels that count traversal
    /// steps keep the per-ray walk, whose counts the tests check.
    pub packet: bool,
    /// With `packet`: the packet walk reads each iteration's fetch (16 words) as a pair of words
    /// per lane and hands the words round with subgroupBroadcast, and sums its votes by
    /// broadcasts from the 8 lanes (the `PACKET_WORDS` flag; needs subgroups of exactly 8
    /// lanes, see [`super::packet_words`]).
    pub packet_words: bool,
    /// With `packet`, in a triangle-only scene (`triangles_at`): each lane walks two camera
    /// rays, so that a subgroup of 8 walks 16 (the `PACKET_PAIR` flag, shaders/accel/bvh.wgsl
    /// `bvh_packet_pair`); a workgroup then covers [`KernelSpec::cast_block`] pixels.
    pub packet_pair: bool,
    /// Where the BVH node buffer holds the triangles too, after the nodes (triangle-only scenes
    /// whose two fit one binding, src/gpu/pack.rs): the index, in 16-byte words, of slot 0's
    /// triangle. The walk then fetches a triangle as it fetches a pair of nodes, one fetch an
    /// iteration (the `WALK_TRIANGLES` flag, shaders/accel/bvh.wgsl `bvh_fetch`).
    pub triangles_at: Option<u32>,
}

/// What a binding holds; the renderer maps each to its buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Resource {
    /// [`super::layout::GpuFrame`] parameters.
    Frame,
    /// [`super::layout::GpuTile`] parameters, dynamic offset.
    Tile,
    /// One of the acceleration structure's buffers.
    Accel(AccelBuffer),
    /// Per pixel two `vec4<u32>`: traversal steps, primitive tests, deepest stack, refused
    /// pushes; shadow rays cast, shadow rays blocked, 0, 0.
    Counters,
    /// The rgba8 colour image (storage texture).
    Color,
    /// [`super::layout::GpuAov`] per pixel or ray.
    Aov,
    /// Primitive index per pixel or ray.
    PrimIds,
    /// [`super::layout::GpuMaterial`] array.
    Materials,
    /// [`super::layout::GpuLight`] array.
    Lights,
    /// [`super::layout::GpuHitInfo`] per slot.
    HitInfo,
    /// `kind << KIND_SHIFT | local index` per slot (scenes of several kinds only).
    PrimRefs,
    /// [`super::layout::GpuRay`] array (probe kernels).
    Rays,
    /// The array of one primitive kind.
    Kind(Kind),
    /// [`super::layout::GpuTriangleNormals`] array.
    TriangleNormals,
    /// 2D corner points of all polygons, `vec2<f32>` each.
    PolygonPoints,
    /// Four atomic words: rays that did not finish, spill records asked for, 0, 0.
    Status,
    /// Spill records written by this dispatch (rays whose walk ran out of budget).
    SpillOut,
    /// Spill records a resume dispatch continues.
    SpillIn,
    /// The BVH's nodes again, as `array<vec2<u32>>` (the packet walk's two words per lane).
    NodeWords,
    /// The BVH's nodes again, as `array<vec4<u32>>` (the walk's fetch of a pair of children, or
    /// of a triangle where the node buffer holds them too).
    NodeQuads,
    /// Packet kernels' cast dispatches: each workgroup's block, `x | y << 16` in workgroup
    /// blocks from the tile's origin, from the record's `blocks_at` on (src/gpu/entry.rs
    /// `EntryTree::fill_record`: blocks whose rays all miss are left out).
    CastBlocks,
}

impl Resource {
    /// The resource whose data this binding reads: the BVH's node buffer bound again as words
    /// ([`Resource::NodeWords`], [`Resource::NodeQuads`]) is the structure's nodes; any other is
    /// itself. Every caller that binds a scene's buffers maps through this.
    pub fn data(self) -> Resource {
        match self {
            Resource::NodeWords | Resource::NodeQuads => Resource::Accel(AccelBuffer::Nodes),
            r => r,
        }
    }
}

/// How a binding is accessed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BindingType {
    /// `var<storage, read>` holding one record of parameters (the frame, a tile).
    ///
    /// Not `var<uniform>`, on purpose: lavapipe (Mesa 22.3, `lvp_inline_uniforms`) specialises a
    /// shader on the values of the uniforms its branches and loops test, and compiles a new
    /// variant with LLVM for every new set of values. The frame's camera and a tile's size are
    /// such values, so every new camera (each frame of a flight) and every new image size (each
    /// step of the viewer's adaptive resolution) cost a full compile of the kernel: 0.7–0.8 s
    /// for the bunny's 128×72 moving casts with Mesa's shader cache off (README, *Viewer*). A
    /// storage buffer is never inlined.
    Params {
        /// Bound with a dynamic offset.
        dynamic: bool,
    },
    /// `var<storage, read>`.
    StorageRead,
    /// `var<storage, read_write>`.
    StorageWrite,
    /// `texture_storage_2d<rgba8unorm, write>`.
    ColorTexture,
}

/// One binding of group 0.
#[derive(Clone, Copy, Debug)]
pub struct Binding {
    /// Binding number.
    pub binding: u32,
    /// What it holds.
    pub resource: Resource,
    /// WGSL variable name.
    pub name: &'static str,
    /// WGSL type.
    pub wgsl_type: &'static str,
    /// Access.
    pub ty: BindingType,
}

const fn b(
    binding: u32,
    resource: Resource,
    name: &'static str,
    wgsl_type: &'static str,
    ty: BindingType,
) -> Binding {
    Binding {
        binding,
        resource,
        name,
        wgsl_type,
        ty,
    }
}

const READ: BindingType = BindingType::StorageRead;
const WRITE: BindingType = BindingType::StorageWrite;

/// Every binding any kernel may have; a kernel declares the subset it uses.
pub const BINDINGS: &[Binding] = &[
    b(
        0,
        Resource::Frame,
        "frame_buffer",
        "Frame",
        BindingType::Params { dynamic: false },
    ),
    b(
        1,
        Resource::Tile,
        "tile_buffer",
        "TileRecord",
        BindingType::Params { dynamic: true },
    ),
    b(
        2,
        Resource::Accel(AccelBuffer::Nodes),
        "nodes",
        "array<AccelNode>",
        READ,
    ),
    b(
        3,
        Resource::Color,
        "color_out",
        "texture_storage_2d<rgba8unorm, write>",
        BindingType::ColorTexture,
    ),
    b(4, Resource::Aov, "aov", "array<vec4<f32>>", WRITE),
    b(5, Resource::PrimIds, "prim_ids", "array<u32>", WRITE),
    b(6, Resource::Materials, "materials", "array<Material>", READ),
    b(7, Resource::Lights, "lights", "array<Light>", READ),
    b(8, Resource::HitInfo, "hit_info", "array<vec2<u32>>", READ),
    b(9, Resource::PrimRefs, "prim_refs", "array<u32>", READ),
    b(10, Resource::Rays, "rays", "array<ProbeRay>", READ),
    b(
        11,
        Resource::TriangleNormals,
        "triangle_normals",
        "array<TriangleNormals>",
        READ,
    ),
    b(
        12,
        Resource::PolygonPoints,
        "polygon_points",
        "array<vec2<f32>>",
        READ,
    ),
    b(
        13,
        Resource::Accel(AccelBuffer::Refs),
        "refs",
        "array<u32>",
        READ,
    ),
    b(
        14,
        Resource::Accel(AccelBuffer::Header),
        "accel",
        "AccelHeader",
        READ,
    ),
    b(
        15,
        Resource::Counters,
        "counters",
        "array<vec4<u32>>",
        WRITE,
    ),
    b(
        16,
        Resource::Kind(Kind::Triangle),
        "triangles",
        "array<Triangle>",
        READ,
    ),
    b(
        17,
        Resource::Kind(Kind::Sphere),
        "spheres",
        "array<Sphere>",
        READ,
    ),
    b(
        18,
        Resource::Kind(Kind::Ellipsoid),
        "ellipsoids",
        "array<Ellipsoid>",
        READ,
    ),
    b(
        19,
        Resource::Kind(Kind::Cylinder),
        "cylinders",
        "array<Cylinder>",
        READ,
    ),
    b(20, Resource::Kind(Kind::Cone), "cones", "array<Cone>", READ),
    b(21, Resource::Kind(Kind::Box), "boxes", "array<Box>", READ),
    b(
        22,
        Resource::Kind(Kind::ConvexPolygon),
        "convex_polygons",
        "array<Polygon>",
        READ,
    ),
    b(
        23,
        Resource::Kind(Kind::Polygon),
        "polygons",
        "array<Polygon>",
        READ,
    ),
    b(
        24,
        Resource::Kind(Kind::Plane),
        "planes",
        "array<Plane>",
        READ,
    ),
    b(
        25,
        Resource::Status,
        "status",
        "array<atomic<u32>, 4>",
        WRITE,
    ),
    b(
        26,
        Resource::SpillOut,
        "spill_out",
        "array<vec4<u32>>",
        WRITE,
    ),
    b(27, Resource::SpillIn, "spill_in", "array<vec4<u32>>", READ),
    b(
        28,
        Resource::NodeWords,
        "node_words",
        "array<vec2<u32>>",
        READ,
    ),
    b(
        29,
        Resource::NodeQuads,
        "node_quads",
        "array<vec4<u32>>",
        READ,
    ),
    b(30, Resource::CastBlocks, "cast_blocks", "array<u32>", READ),
];

/// Per kind: its flag, its modules (after the method choice; shared ones are included once)
/// and the prefix of its WGSL functions (`<prefix>_setup`, `_intersect`, `_normal`).
fn kind_parts(kind: Kind, spec: &KernelSpec) -> (&'static str, Vec<&'static str>, &'static str) {
    match kind {
        Kind::Triangle => (
            "TRIANGLE",
            vec![
                "triangle.wgsl",
                match spec.triangle {
                    TriangleMethod::Lecture => "triangle_lecture.wgsl",
                    TriangleMethod::Mt => "triangle_mt.wgsl",
                    TriangleMethod::Watertight => "triangle_watertight.wgsl",
                },
            ],
            "triangle",
        ),
        Kind::Sphere => (
            "SPHERE",
            vec![
                "quadric.wgsl",
                "sphere.wgsl",
                match spec.sphere {
                    SphereMethod::Algebraic => "sphere_algebraic.wgsl",
                    SphereMethod::Geometric => "sphere_geometric.wgsl",
                    SphereMethod::Stable => "sphere_stable.wgsl",
                },
            ],
            "sphere",
        ),
        Kind::Ellipsoid => (
            "ELLIPSOID",
            vec!["affine.wgsl", "quadric.wgsl", "ellipsoid.wgsl"],
            "ellipsoid",
        ),
        Kind::Cylinder => (
            "CYLINDER",
            vec!["affine.wgsl", "quadric.wgsl", "disk.wgsl", "cylinder.wgsl"],
            "cylinder",
        ),
        Kind::Cone => (
            "CONE",
            vec!["affine.wgsl", "quadric.wgsl", "disk.wgsl", "cone.wgsl"],
            "cone",
        ),
        Kind::Box => ("BOX", vec!["affine.wgsl", "box.wgsl"], "box"),
        Kind::ConvexPolygon => (
            "CONVEX_POLYGON",
            vec!["polygon.wgsl", "polygon_convex.wgsl"],
            "convex_polygon",
        ),
        Kind::Polygon => (
            "POLYGON",
            vec!["polygon.wgsl", "polygon_evenodd.wgsl"],
            "polygon",
        ),
        Kind::Plane => ("PLANE", vec!["plane.wgsl"], "plane"),
    }
}

impl KernelSpec {
    /// The flags this kernel is assembled with.
    pub fn flags(&self) -> BTreeSet<&'static str> {
        let mut f = BTreeSet::new();
        for &k in &self.kinds {
            f.insert(kind_parts(k, self).0);
        }
        if self.kinds.len() > 1 {
            f.insert("MULTI_KIND");
        }
        if self.kinds.iter().any(|k| k.bounded()) {
            f.insert("ACCEL");
            let triangles_only = self.kinds.len() == 1 && self.kinds.contains(&Kind::Triangle);
            if self.accel == AccelKind::Bvh && triangles_only && self.triangles_at.is_some() {
                f.insert("WALK_TRIANGLES");
            }
        }
        if self.smooth && self.kinds.contains(&Kind::Triangle) {
            f.insert("SMOOTH");
        }
        match self.entry {
            Entry::Probe => {
                f.insert("AOV");
                f.insert("HIT_INFO");
                if self.counters {
                    f.insert("COST");
                    f.insert("COUNTERS");
                }
            }
            Entry::Cast => {
                if self.accel == AccelKind::Bvh && self.kinds.iter().any(|k| k.bounded()) {
                    f.insert("RESUME");
                }
                let shade = match self.shade {
                    ShadeMode::Shaded | ShadeMode::Lambert => "SHADED",
                    ShadeMode::Normal => "SHADE_NORMAL",
                    ShadeMode::Depth => "SHADE_DEPTH",
                    ShadeMode::Id => "SHADE_ID",
                    ShadeMode::Cost => "SHADE_COST",
                };
                f.insert(shade);
                if self.shade == ShadeMode::Cost || self.counters {
                    f.insert("COST");
                }
                if self.counters {
                    f.insert("COUNTERS");
                }
                if self.packet && f.contains("RESUME") && !f.contains("COST") {
                    f.insert("PACKET");
                    if self.packet_words {
                        f.insert("PACKET_WORDS");
                    }
                    // The walk keeps its closest hit's triangle, prim and material from the
                    // node buffer's copy (shaders/accel/bvh.wgsl packet_hit_q0).
                    if f.contains("WALK_TRIANGLES") {
                        f.insert("PACKET_HIT");
                        if self.packet_pair {
                            f.insert("PACKET_PAIR");
                        }
                    }
                }
                if self.aov {
                    f.insert("AOV");
                }
                let shaded = matches!(self.shade, ShadeMode::Shaded | ShadeMode::Lambert);
                if shaded || self.shade == ShadeMode::Id || self.aov {
                    f.insert("HIT_INFO");
                }
                if shaded && self.lights.one_material.is_some() {
                    f.insert("ONE_MATERIAL");
                }
                if shaded && self.lights.count > 0 {
                    f.insert("LIGHTS");
                    if self.lights.count <= LIGHT_TABLE_MAX {
                        f.insert("LIGHT_TABLE");
                    }
                    if self.lights.directional {
                        f.insert("LIGHT_DIRECTIONAL");
                    }
                    if self.lights.spot {
                        f.insert("LIGHT_SPOT");
                    }
                    if self.shade == ShadeMode::Shaded {
                        if self.lights.specular {
                            f.insert("SPECULAR");
                        }
                        if self.shadows {
                            f.insert("SHADOWS");
                            if self.packet_shadows(&f) {
                                f.insert("PACKET_SHADOWS");
                            }
                        }
                    }
                }
            }
        }
        f
    }

    /// The bindings this kernel declares, in binding order.
    pub fn bindings(&self) -> Vec<Binding> {
        let f = self.flags();
        let has = |flag: &str| f.contains(flag);
        BINDINGS
            .iter()
            .copied()
            .filter(|b| match b.resource {
                Resource::Frame | Resource::Tile | Resource::Color => self.entry == Entry::Cast,
                Resource::Rays => self.entry == Entry::Probe,
                Resource::Accel(r) => has("ACCEL") && self.accel.buffers().contains(&r),
                Resource::Counters => has("COUNTERS"),
                Resource::Aov | Resource::PrimIds => has("AOV"),
                Resource::Materials => has("SHADED"),
                Resource::Lights => has("LIGHTS"),
                Resource::HitInfo => has("HIT_INFO"),
                Resource::PrimRefs => has("MULTI_KIND"),
                Resource::TriangleNormals => has("SMOOTH"),
                Resource::PolygonPoints => has("POLYGON") || has("CONVEX_POLYGON"),
                Resource::Kind(k) => self.kinds.contains(&k),
                Resource::Status => true,
                Resource::SpillOut | Resource::SpillIn => has("RESUME"),
                Resource::NodeWords => has("PACKET_WORDS"),
                Resource::NodeQuads => has("ACCEL") && self.accel == AccelKind::Bvh,
                Resource::CastBlocks => self.entry == Entry::Cast && has("PACKET"),
            })
            .collect()
    }

    /// A short description: kinds and methods, shading, lights, outputs.
    pub fn name(&self) -> String {
        let kinds: Vec<String> = self.kinds.iter().map(|k| k.plural()).collect();
        let mut methods = Vec::new();
        if self.kinds.contains(&Kind::Triangle) {
            methods.push(self.triangle.name());
        }
        if self.kinds.contains(&Kind::Sphere) {
            methods.push(self.sphere.name());
        }
        let mut s = kinds.join("+");
        if !methods.is_empty() {
            let _ = write!(s, " ({})", methods.join(", "));
        }
        if self.kinds.iter().any(|k| k.bounded()) {
            let _ = write!(s, ", {}", self.accel.name());
        }
        if self.smooth && self.kinds.contains(&Kind::Triangle) {
            s.push_str(", smooth normals");
        }
        match self.entry {
            Entry::Probe => s.push_str(", probe"),
            Entry::Cast => {
                match self.shade {
                    ShadeMode::Shaded | ShadeMode::Lambert => {
                        let full = self.shade == ShadeMode::Shaded;
                        let model = if full && self.lights.specular {
                            "phong"
                        } else {
                            "lambert"
                        };
                        let n = self.lights.count;
                        let _ = write!(s, ", {model}, {n} light{}", if n == 1 { "" } else { "s" });
                        if full && self.shadows && n > 0 {
                            s.push_str(", shadows");
                        }
                    }
                    m => {
                        let _ = write!(s, ", {} view", m.name());
                    }
                }
                if self.aov {
                    s.push_str(", aov");
                }
                if self.counters {
                    s.push_str(", counters");
                }
                let f = self.flags();
                if f.contains("PACKET_PAIR") {
                    s.push_str(", packets of two rays a lane");
                } else if f.contains("PACKET") {
                    s.push_str(", packets");
                }
            }
        }
        s
    }

    /// The complete WGSL source.
    pub fn source(&self) -> Result<String, String> {
        assert!(
            !self.kinds.is_empty(),
            "a kernel needs at least one primitive kind"
        );
        let flags = self.flags();
        let module = |name: &str| -> Result<String, String> {
            let src = MODULES
                .iter()
                .find(|(n, _)| *n == name)
                .ok_or_else(|| format!("no shader module {name}"))?
                .1;
            preprocess(src, &flags).map_err(|e| format!("{name}: {e}"))
        };
        let mut out = String::new();
        let _ = writeln!(out, "// pinhole kernel: {}", self.name());
        let _ = writeln!(
            out,
            "// flags: {}",
            flags.iter().copied().collect::<Vec<_>>().join(" ")
        );
        out.push_str(&module("types.wgsl")?);
        out.push_str(&module("ray.wgsl")?);
        out.push_str(&self.prelude());
        let parts: Vec<_> = self.kinds.iter().map(|&k| kind_parts(k, self)).collect();
        // Modules shared by several kinds (quadric.wgsl) come once.
        let mut seen = BTreeSet::new();
        for (_, modules, _) in &parts {
            for m in modules {
                if seen.insert(*m) {
                    out.push_str(&module(m)?);
                }
            }
        }
        out.push_str(&self.dispatch());
        out.push_str(&module("trace.wgsl")?);
        if flags.contains("ACCEL") {
            out.push_str(&module(self.accel.module())?);
        }
        match self.entry {
            Entry::Cast => {
                out.push_str(&module("shade.wgsl")?);
                out.push_str(&module("cast.wgsl")?);
            }
            Entry::Probe => out.push_str(&module("probe.wgsl")?),
        }
        Ok(out)
    }

    /// Loop iterations the BVH walk may take per dispatch: (a camera or probe ray's walk, each
    /// shadow ray's walk). llvmpipe stops every loop of a SIMD group once the group has run
    /// [`LOOP_LIMIT`] iterations in all (shaders/accel/bvh.wgsl explains it); these keep the
    /// walk, its spill, the light loop and each shadow walk inside it together, with room for
    /// the polygon tests' own loops (polygons are rare and small; `loops_intact` catches the
    /// rest). A walk that needs more, camera or shadow ray, is spilled and resumed in another
    /// dispatch (a probe ray's is counted as unfinished).
    ///
    /// Where shadow rays walk as packets first (`PACKET_SHADOWS`), each gets half of its share,
    /// from when a shadow ray could take two walks in one pass, the packet's and its own. Now
    /// the cast pass leaves a ray the packets did not answer to the resume pass
    /// (shaders/shade.wgsl `shade_surface`), so the halves are spare there.
    ///
    /// With two rays a lane (`PACKET_PAIR`), the lane's camera walk is shared, but it spills
    /// twice, runs both rays' light loops (the 1,024 passes for all else are a ray's) and
    /// casts both rays' shadow rays, one pair walk a light (shaders/shade.wgsl
    /// `packet_shadows_pair`).
    pub fn budgets(&self) -> (u32, u32) {
        let f = self.flags();
        let rays = if f.contains("PACKET_PAIR") { 2 } else { 1 };
        let spare = LOOP_LIMIT - rays * 1024 - (1 + rays) * MAX_STACK;
        let walk = spare / 2;
        let shadow = if self.shadows && self.lights.count > 0 {
            let walks = if f.contains("PACKET_SHADOWS") { 2 } else { 1 };
            (spare - walk) / (self.lights.count * walks * rays)
        } else {
            spare - walk
        };
        (walk, shadow.max(1))
    }

    /// Whether the shadow rays of a cast kernel with these flags (the packet walk, shadows) walk
    /// as packets too (shaders/shade.wgsl `packet_shadows`): where the kernel has no planes,
    /// whose test `occluded` makes before the walk, and at most 32 lights, a bit each.
    fn packet_shadows(&self, f: &BTreeSet<&'static str>) -> bool {
        f.contains("PACKET") && !f.contains("PLANE") && self.lights.count <= 32
    }

    /// The pixels one workgroup of the cast entry point covers: its [`Entry::workgroup`], or
    /// twice as many rows where each lane casts two rays (`PACKET_PAIR`). The fill and resume
    /// entry points cast one ray an invocation.
    pub fn cast_block(&self) -> (u32, u32) {
        let (wx, wy) = Entry::Cast.workgroup();
        if self.flags().contains("PACKET_PAIR") {
            (wx, 2 * wy)
        } else {
            (wx, wy)
        }
    }

    /// 16-byte rows per spill record: the ray's head (cast.wgsl SPILL_HEAD), then the BVH
    /// walk's state (bvh.wgsl bvh_spill): a row of its position, and its stack four entries a
    /// row.
    pub fn spill_stride(&self) -> u32 {
        SPILL_HEAD + 1 + self.stack_size.clamp(1, MAX_STACK).div_ceil(4)
    }

    /// Bytes per spill record (spill_stride rows of 16 bytes).
    pub fn spill_record_bytes(&self) -> u64 {
        16 * u64::from(self.spill_stride())
    }

    fn prelude(&self) -> String {
        let flags = self.flags();
        let mut s = String::from("\n// ---- generated prelude (src/gpu/kernel.rs) ----\n");
        let _ = writeln!(
            s,
            "const STACK_SIZE: u32 = {}u;",
            self.stack_size.clamp(1, MAX_STACK)
        );
        let _ = writeln!(
            s,
            "// No hit: larger than any distance; WGSL has no infinity literal."
        );
        let _ = writeln!(s, "const MISS: f32 = 3.0e38;");
        let _ = writeln!(s, "const LIGHT_COUNT: u32 = {}u;", self.lights.count);
        let (walk, shadow) = self.budgets();
        let _ = writeln!(s, "const WALK_BUDGET: u32 = {walk}u;");
        let _ = writeln!(s, "const SHADOW_BUDGET: u32 = {shadow}u;");
        if flags.contains("RESUME") {
            let _ = writeln!(s, "const SPILL_STRIDE: u32 = {}u;", self.spill_stride());
        }
        if let (true, Some(at)) = (flags.contains("WALK_TRIANGLES"), self.triangles_at) {
            let _ = writeln!(s, "const BVH_TRIANGLES_AT: u32 = {at}u;");
        }
        if self.kinds.contains(&Kind::Plane) {
            let _ = writeln!(s, "const PLANE_COUNT: u32 = {}u;", self.planes);
            let _ = writeln!(s, "const PLANE_FIRST_SLOT: u32 = {}u;", self.bounded);
        }
        for b in self.bindings() {
            let var = match b.ty {
                BindingType::Params { .. } | BindingType::StorageRead => "var<storage, read>",
                BindingType::StorageWrite => "var<storage, read_write>",
                BindingType::ColorTexture => "var",
            };
            let _ = writeln!(
                s,
                "@group(0) @binding({}) {var} {}: {};",
                b.binding, b.name, b.wgsl_type
            );
        }
        if self.entry == Entry::Cast {
            // The cast entry points copy the frame and tile records here before anything else
            // (shaders/cast.wgsl says why), and every module reads these copies.
            s.push_str("var<private> frame: Frame;\nvar<private> tile: Tile;\n");
        }
        if flags.contains("LIGHT_TABLE") {
            // The lights, copied by shade_prologue before any control flow: on llvmpipe each
            // word read under control flow is a loop over the lanes (shaders/cast.wgsl says
            // more), and the shading reads every light for every pixel. Unrolled, so that each
            // read is at a constant index.
            let n = self.lights.count;
            let _ = writeln!(s, "var<private> light_table: array<Light, {n}>;");
            s.push_str("fn light_table_fill() {\n");
            for i in 0..n {
                let _ = writeln!(s, "    light_table[{i}] = lights[{i}];");
            }
            s.push_str("}\n");
        }
        if let (true, Some(m)) = (flags.contains("ONE_MATERIAL"), self.lights.one_material) {
            let _ = writeln!(s, "const ONE_MATERIAL_INDEX: u32 = {m}u;");
        }
        s
    }

    fn dispatch(&self) -> String {
        let mut s = String::from("\n// ---- generated dispatch (src/gpu/kernel.rs) ----\n");
        let prefixes: Vec<(u32, &str)> = self
            .kinds
            .iter()
            .map(|&k| (kind_code(k), kind_parts(k, self).2))
            .collect();
        s.push_str("fn setup_ray(o: vec3<f32>, d: vec3<f32>) {\n");
        for (_, p) in &prefixes {
            let _ = writeln!(s, "    {p}_setup(o, d);");
        }
        s.push_str("}\n\n");
        let calls = |f: &str, args: &str, default: &str| -> String {
            let mut s = String::new();
            if prefixes.len() == 1 {
                // One kind: slots index its buffer directly.
                let _ = writeln!(s, "    return {}_{f}(slot, {args});", prefixes[0].1);
            } else {
                s.push_str("    let r = prim_refs[slot];\n");
                let _ = writeln!(s, "    let local = r & {:#x}u;", (1u32 << KIND_SHIFT) - 1);
                let _ = writeln!(s, "    switch r >> {KIND_SHIFT}u {{");
                for (code, p) in &prefixes {
                    let _ = writeln!(
                        s,
                        "        case {code}u: {{ return {p}_{f}(local, {args}); }}"
                    );
                }
                let _ = writeln!(s, "        default: {{ return {default}; }}");
                s.push_str("    }\n");
            }
            s
        };
        s.push_str(
            "fn intersect_slot(slot: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {\n",
        );
        s.push_str(&calls("intersect", "o, d, t_max", "MISS"));
        s.push_str("}\n\n");
        s.push_str("fn normal_slot(slot: u32, p: vec3<f32>) -> vec3<f32> {\n");
        s.push_str(&calls("normal", "p", "vec3<f32>(0.0)"));
        s.push_str("}\n\n");
        s
    }
}

/// The kind code stored in primitive references: the kind's position in [`Kind::ALL`].
pub fn kind_code(kind: Kind) -> u32 {
    Kind::ALL
        .iter()
        .position(|&k| k == kind)
        .expect("kind listed in Kind::ALL") as u32
}

/// Keep or drop the lines between `// #if FLAG`, `// #else` and `// #endif` by `flags`.
pub fn preprocess(src: &str, flags: &BTreeSet<&str>) -> Result<String, String> {
    let mut out = String::with_capacity(src.len());
    // Per open #if: (this branch is kept, the enclosing context is kept, line of the #if).
    let mut stack: Vec<(bool, bool, usize)> = Vec::new();
    let active = |stack: &Vec<(bool, bool, usize)>| stack.last().is_none_or(|&(k, p, _)| k && p);
    for (i, line) in src.lines().enumerate() {
        let lineno = i + 1;
        let directive = line.trim_start().strip_prefix("// #");
        match directive.map(|d| d.split_whitespace().collect::<Vec<_>>()) {
            Some(words) if words.first() == Some(&"if") => {
                let expr = *words
                    .get(1)
                    .ok_or(format!("line {lineno}: #if without a flag"))?;
                let (neg, name) = match expr.strip_prefix('!') {
                    Some(n) => (true, n),
                    None => (false, expr),
                };
                if !FLAGS.contains(&name) {
                    return Err(format!("line {lineno}: unknown flag `{name}`"));
                }
                let parent = active(&stack);
                stack.push((flags.contains(name) != neg, parent, lineno));
            }
            Some(words) if words.first() == Some(&"else") => {
                let top = stack
                    .last_mut()
                    .ok_or(format!("line {lineno}: #else without #if"))?;
                top.0 = !top.0;
            }
            Some(words) if words.first() == Some(&"endif") => {
                stack
                    .pop()
                    .ok_or(format!("line {lineno}: #endif without #if"))?;
            }
            _ => {
                if active(&stack) {
                    out.push_str(line);
                }
                out.push('\n');
            }
        }
    }
    if let Some(&(_, _, line)) = stack.last() {
        return Err(format!("line {line}: #if is never closed"));
    }
    Ok(out)
}

/// Check a `#[repr(C)]` struct against its WGSL twin in a parsed kernel: the struct named
/// `wgsl_name` must have exactly the members `members` (name, byte offset from
/// `std::mem::offset_of!`), in that order, and span `size` bytes (`size_of`). Sizes alone miss
/// two fields swapped; this catches that. Padding members (names starting with `_`) are left
/// out on the WGSL side, since Rust pads with arrays where WGSL needs one scalar per field; the
/// span still accounts for them.
pub fn check_twin(
    module: &naga::Module,
    wgsl_name: &str,
    size: usize,
    members: &[(&str, usize)],
) -> Result<(), String> {
    let (_, ty) = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(wgsl_name))
        .ok_or_else(|| format!("no struct `{wgsl_name}` in the module"))?;
    let naga::TypeInner::Struct { members: got, span } = &ty.inner else {
        return Err(format!("`{wgsl_name}` is not a struct"));
    };
    let got: Vec<(String, usize)> = got
        .iter()
        .map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize))
        .filter(|(name, _)| !name.starts_with('_'))
        .collect();
    let want: Vec<(String, usize)> = members.iter().map(|(n, o)| (n.to_string(), *o)).collect();
    if got != want || *span as usize != size {
        return Err(format!(
            "`{wgsl_name}`: WGSL has {got:?} in {span} bytes, Rust has {want:?} in {size} bytes"
        ));
    }
    Ok(())
}

/// In tests: `twin!(module, "WgslStruct", RustType, [field, ...])` checks `RustType` against
/// its WGSL twin with [`check_twin`], member names being the same on both sides.
#[cfg(test)]
macro_rules! twin {
    ($module:expr, $wgsl:literal, $ty:ty, [$($field:ident),* $(,)?]) => {
        $crate::gpu::kernel::check_twin(
            &$module,
            $wgsl,
            std::mem::size_of::<$ty>(),
            &[$((stringify!($field), std::mem::offset_of!($ty, $field))),*],
        )
        .unwrap_or_else(|e| panic!("{e}"))
    };
}
#[cfg(test)]
pub(crate) use twin;

/// Parse and validate WGSL with naga, as wgpu will; no GPU needed.
pub fn validate(src: &str) -> Result<naga::Module, String> {
    let module = naga::front::wgsl::parse_str(src).map_err(|e| e.emit_to_string(src))?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default() | naga::valid::Capabilities::SUBGROUP,
    )
    .validate(&module)
    .map_err(|e| e.emit_to_string(src))?;
    Ok(module)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(kinds: &[Kind]) -> KernelSpec {
        KernelSpec {
            entry: Entry::Cast,
            accel: AccelKind::Bvh,
            counters: false,
            kinds: kinds.iter().copied().collect(),
            triangle: TriangleMethod::default(),
            sphere: SphereMethod::default(),
            smooth: false,
            shade: ShadeMode::Shaded,
            lights: LightSet {
                count: 2,
                directional: true,
                spot: false,
                specular: true,
                one_material: None,
            },
            shadows: true,
            aov: false,
            planes: 2,
            bounded: 10,
            stack_size: 20,
            packet: false,
            packet_words: false,
            packet_pair: false,
            triangles_at: None,
        }
    }

    /// Each kind alone, each pair, all but one, and all: every module in every neighbourhood
    /// (all 511 subsets would take too long for a unit test and add no module pairing).
    fn kind_sets() -> Vec<Vec<Kind>> {
        let all = Kind::ALL.to_vec();
        let mut sets: Vec<Vec<Kind>> = all.iter().map(|&k| vec![k]).collect();
        for (i, &a) in all.iter().enumerate() {
            for &b in &all[i + 1..] {
                sets.push(vec![a, b]);
            }
            sets.push(all.iter().copied().filter(|&k| k != a).collect());
        }
        sets.push(all);
        sets
    }

    /// The packet walk's kernels (BVH cast kernels on a device with subgroups) are valid WGSL
    /// with the subgroup capability, and only those kernels get the flag.
    #[test]
    fn packet_kernels_validate() {
        let mut packets = 0;
        let mut packet_shadows = [0; 2];
        let mut packet_hits = 0;
        let mut pairs = 0;
        for kinds in kind_sets() {
            let bounded = kinds.iter().any(|k| k.bounded());
            for entry in [Entry::Cast, Entry::Probe] {
                for shade in ShadeMode::ALL {
                    for (shadows, words, pair) in [
                        (false, false, false),
                        (true, false, false),
                        (true, true, false),
                        (false, true, true),
                        (true, true, true),
                        (true, false, true),
                    ] {
                        let mut s = spec(&kinds);
                        s.packet = true;
                        s.packet_pair = pair;
                        s.entry = entry;
                        s.shade = shade;
                        s.shadows = shadows;
                        // Both ways of reading a fetch, with and without triangles in it.
                        s.packet_words = words;
                        s.triangles_at = (shade != ShadeMode::Depth).then_some(64);
                        let src = s.source().unwrap();
                        validate(&src).unwrap_or_else(|e| panic!("{}\n{e}", s.name()));
                        // Only BVH cast kernels that count nothing walk by packets.
                        let packet = s.flags().contains("PACKET");
                        assert_eq!(
                            packet,
                            bounded && entry == Entry::Cast && shade != ShadeMode::Cost,
                            "{}",
                            s.name()
                        );
                        assert_eq!(src.contains("subgroupAny"), packet);
                        assert_eq!(src.contains("subgroupAdd("), packet && !s.packet_words);
                        packets += usize::from(packet);
                        // Shadow rays walk as packets in shaded packet kernels with shadows, no
                        // planes and at most 32 lights.
                        let f = s.flags();
                        assert_eq!(
                            f.contains("PACKET_SHADOWS"),
                            packet
                                && f.contains("SHADOWS")
                                && !f.contains("PLANE")
                                && s.lights.count <= 32,
                            "{}",
                            s.name()
                        );
                        assert_eq!(
                            src.contains("fn packet_shadows"),
                            f.contains("PACKET_SHADOWS")
                        );
                        if f.contains("PACKET_SHADOWS") {
                            packet_shadows[usize::from(words)] += 1;
                        }
                        // The walk keeps its hit's triangle where it fetches triangles.
                        assert_eq!(
                            f.contains("PACKET_HIT"),
                            packet && f.contains("WALK_TRIANGLES"),
                            "{}",
                            s.name()
                        );
                        assert_eq!(
                            src.contains("packet_hit_q0 = f.q0"),
                            f.contains("PACKET_HIT")
                        );
                        packet_hits += usize::from(f.contains("PACKET_HIT"));
                        // Two rays a lane where asked, in kernels that keep their hit's
                        // triangle; the cast then covers twice the rows.
                        assert_eq!(
                            f.contains("PACKET_PAIR"),
                            pair && f.contains("PACKET_HIT"),
                            "{}",
                            s.name()
                        );
                        assert_eq!(
                            src.contains("cast_pair(g, lane)"),
                            f.contains("PACKET_PAIR")
                        );
                        // Packet kernels take their workgroups' blocks from the list.
                        assert_eq!(
                            src.contains("cast_blocks[tile_buffer.blocks_at + group.x]"),
                            packet
                        );
                        assert_eq!(
                            s.cast_block(),
                            if f.contains("PACKET_PAIR") {
                                (8, 16)
                            } else {
                                (8, 8)
                            }
                        );
                        pairs += usize::from(f.contains("PACKET_PAIR"));
                    }
                }
            }
        }
        assert!(packets > 10);
        assert!(packet_shadows.iter().all(|&n| n > 2), "{packet_shadows:?}");
        assert!(packet_hits > 2, "{packet_hits}");
        assert!(pairs > 2, "{pairs}");
        // The pair swaps each ray's triangle set-up in before its test (TriRay): every
        // triangle routine's pair kernel, with shadows and without, both ways of reading.
        for triangle in TriangleMethod::ALL {
            for (shadows, words) in [(false, true), (true, true), (true, false)] {
                let mut s = spec(&[Kind::Triangle]);
                s.triangle = triangle;
                s.packet = true;
                s.packet_pair = true;
                s.packet_words = words;
                s.shadows = shadows;
                s.triangles_at = Some(64);
                assert!(s.flags().contains("PACKET_PAIR"), "{}", s.name());
                validate(&s.source().unwrap()).unwrap_or_else(|e| panic!("{}\n{e}", s.name()));
            }
        }
    }

    /// The lights go into the private table up to LIGHT_TABLE_MAX of them, the one material
    /// into its copy only where the scene has one, and neither where nothing is shaded.
    #[test]
    fn light_table_and_one_material_where_they_apply() {
        let kinds = [Kind::Sphere];
        let mut s = spec(&kinds);
        let f = |s: &KernelSpec, flag| s.flags().contains(flag);
        s.lights.count = LIGHT_TABLE_MAX;
        s.lights.one_material = Some(3);
        assert!(f(&s, "LIGHT_TABLE") && f(&s, "ONE_MATERIAL"));
        assert!(
            s.source()
                .unwrap()
                .contains("const ONE_MATERIAL_INDEX: u32 = 3u;")
        );
        s.lights.count = LIGHT_TABLE_MAX + 1;
        s.lights.one_material = None;
        assert!(!f(&s, "LIGHT_TABLE") && !f(&s, "ONE_MATERIAL"));
        s.lights.count = 1;
        s.lights.one_material = Some(0);
        for shade in [
            ShadeMode::Normal,
            ShadeMode::Depth,
            ShadeMode::Id,
            ShadeMode::Cost,
        ] {
            s.shade = shade;
            assert!(!f(&s, "LIGHT_TABLE") && !f(&s, "ONE_MATERIAL"), "{shade:?}");
        }
    }

    /// Every kernel a scene can get is valid WGSL: sets of kinds with each shading mode,
    /// output and entry point, and each intersection method, checked by naga without a GPU.
    #[test]
    fn every_kernel_variant_validates() {
        let mut checked = 0;
        for kinds in kind_sets() {
            for entry in [Entry::Cast, Entry::Probe] {
                for shade in ShadeMode::ALL {
                    for aov in [false, true] {
                        for smooth in [false, true] {
                            let mut s = spec(&kinds);
                            s.entry = entry;
                            s.shade = shade;
                            s.aov = aov;
                            s.smooth = smooth;
                            // A light table (3 lights) and none (more than it holds),
                            // one material and many.
                            s.lights = LightSet {
                                count: if smooth && aov {
                                    LIGHT_TABLE_MAX + 1
                                } else {
                                    3
                                },
                                directional: true,
                                spot: smooth,
                                specular: aov,
                                one_material: smooth.then_some(1),
                            };
                            s.shadows = !aov || smooth;
                            s.triangles_at = aov.then_some(64);
                            let src = s.source().unwrap();
                            validate(&src).unwrap_or_else(|e| panic!("{}\n{e}", s.name()));
                            // Only triangle-only BVH kernels fetch triangles with the nodes.
                            assert_eq!(
                                s.flags().contains("WALK_TRIANGLES"),
                                aov && kinds == [Kind::Triangle],
                                "{}",
                                s.name()
                            );
                            checked += 1;
                        }
                    }
                }
            }
            for triangle in [
                TriangleMethod::Lecture,
                TriangleMethod::Mt,
                TriangleMethod::Watertight,
            ] {
                for sphere in [
                    SphereMethod::Algebraic,
                    SphereMethod::Geometric,
                    SphereMethod::Stable,
                ] {
                    let mut s = spec(&kinds);
                    s.triangle = triangle;
                    s.sphere = sphere;
                    s.lights = LightSet::default();
                    s.triangles_at = Some(64);
                    validate(&s.source().unwrap()).unwrap_or_else(|e| panic!("{}\n{e}", s.name()));
                    checked += 1;
                }
            }
        }
        assert!(checked > 100);
    }

    /// Every `#[repr(C)]` struct in `layout.rs` and the BVH node against its WGSL twin, member
    /// by member, in a kernel that has them all.
    #[test]
    fn gpu_structs_match_their_wgsl_twins() {
        use crate::gpu::layout::*;
        use std::mem::{offset_of, size_of};
        let mut s = spec(&Kind::ALL);
        s.smooth = true;
        s.lights.spot = true;
        let cast = validate(&s.source().unwrap()).unwrap();
        s.entry = Entry::Probe;
        let probe = validate(&s.source().unwrap()).unwrap();
        twin!(
            cast,
            "Frame",
            GpuFrame,
            [
                eye, width, towards, height, up, depth_near, right, depth_far, background,
                cost_scale, near
            ]
        );
        twin!(cast, "Tile", GpuTile, [origin, size]);
        twin!(
            cast,
            "TileRecord",
            GpuTileRecord,
            [tile, entry_shift, entry_columns, blocks_at, entries]
        );
        twin!(
            cast,
            "Material",
            GpuMaterial,
            [diffuse, shininess, base, specular]
        );
        twin!(
            cast,
            "Light",
            GpuLight,
            [
                vector,
                kind,
                color,
                spot_cos,
                attenuation,
                spot_exponent,
                spot_dir
            ]
        );
        twin!(cast, "Triangle", GpuTriangle, [p0, p1, p2]);
        twin!(cast, "TriangleNormals", GpuTriangleNormals, [n0, n1, n2]);
        twin!(cast, "Sphere", GpuSphere, [center, radius]);
        twin!(cast, "Cylinder", GpuCylinder, [m, caps]);
        twin!(cast, "Cone", GpuCone, [m, ratio, caps]);
        twin!(cast, "Polygon", GpuPolygon, [p0, first, normal, count_axis]);
        twin!(cast, "Plane", GpuPlane, [normal, offset]);
        twin!(probe, "ProbeRay", GpuRay, [origin, t_max, dir, any_hit]);
        twin!(
            cast,
            "BvhNode",
            crate::accel::bvh::FlatNode,
            [min, index, max, count]
        );
        let rows = offset_of!(GpuAffine, rows);
        check_twin(
            &cast,
            "Affine",
            size_of::<GpuAffine>(),
            &[("row0", rows), ("row1", rows + 16), ("row2", rows + 32)],
        )
        .unwrap();
        for wgsl in ["Box", "Ellipsoid"] {
            check_twin(&cast, wgsl, size_of::<GpuAffine>(), &[("m", 0)]).unwrap();
        }
        // A swap is caught.
        assert!(check_twin(&cast, "Sphere", 16, &[("radius", 0), ("center", 4)]).is_err());
    }

    #[test]
    fn each_module_parses_where_it_stands_alone() {
        // types.wgsl is the only module without dependencies; the rest are checked assembled.
        validate(MODULES[0].1).unwrap();
    }

    /// The source without comments, so that checks look at code only.
    fn code(spec: &KernelSpec) -> String {
        spec.source()
            .unwrap()
            .lines()
            .map(|l| l.split("//").next().unwrap_or(""))
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn kernels_hold_only_what_the_scene_needs() {
        let tri = code(&spec(&[Kind::Triangle]));
        for absent in [
            "sphere",
            "ellipsoid",
            "prim_refs",
            "switch r >>",
            "aov",
            "triangle_normals",
            "cost_steps +=",
        ] {
            assert!(
                !tri.contains(absent),
                "a triangles-only kernel contains `{absent}`"
            );
        }
        let mixed = code(&spec(&[Kind::Triangle, Kind::Sphere]));
        assert!(mixed.contains("fn sphere_intersect") && mixed.contains("prim_refs"));
        assert!(!mixed.contains("ellipsoid"));
        let mut no_lights = spec(&[Kind::Sphere]);
        no_lights.lights = LightSet::default();
        assert!(!code(&no_lights).contains("lights["));
        let mut cost = spec(&[Kind::Sphere]);
        cost.shade = ShadeMode::Cost;
        let src = code(&cost);
        assert!(
            src.contains("cost_steps += 1u")
                && src.contains("cost_tests += 1u")
                && !src.contains("materials")
        );
    }

    #[test]
    fn preprocessor_rejects_unknown_flags_and_unbalanced_blocks() {
        let f: BTreeSet<&str> = ["SPHERE"].into_iter().collect();
        assert!(
            preprocess("// #if SPHRE\n// #endif\n", &f)
                .unwrap_err()
                .contains("unknown flag")
        );
        assert!(
            preprocess("// #if SPHERE\n", &f)
                .unwrap_err()
                .contains("never closed")
        );
        assert!(preprocess("// #endif\n", &f).is_err());
        let out = preprocess(
            "a\n// #if SPHERE\nb\n// #else\nc\n// #endif\n// #if !SPHERE\nd\n// #endif\n",
            &f,
        )
        .unwrap();
        assert_eq!(
            out.lines().filter(|l| !l.is_empty()).collect::<Vec<_>>(),
            ["a", "b"]
        );
        // Nested blocks inside a dropped branch stay dropped.
        let out = preprocess(
            "// #if TRIANGLE\n// #if SPHERE\nx\n// #endif\n// #endif\n",
            &f,
        )
        .unwrap();
        assert!(!out.contains('x'));
    }

    #[test]
    fn names_describe_the_variant() {
        let mut s = spec(&[Kind::Triangle, Kind::Sphere]);
        assert_eq!(
            s.name(),
            "triangles+spheres (watertight, stable), bvh, phong, 2 lights, shadows"
        );
        s.shadows = false;
        s.lights.specular = false;
        assert_eq!(
            s.name(),
            "triangles+spheres (watertight, stable), bvh, lambert, 2 lights"
        );
        s.shadows = true;
        s.lights.specular = true;
        s.shade = ShadeMode::Lambert;
        assert_eq!(
            s.name(),
            "triangles+spheres (watertight, stable), bvh, lambert, 2 lights"
        );
        assert!(!s.flags().contains("SHADOWS") && !s.flags().contains("SPECULAR"));
    }
}
