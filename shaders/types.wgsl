// Shared structs of every pinhole kernel.
//
// Each struct here is kept in sync with its `#[repr(C)]` twin in src/gpu/layout.rs; the Rust
// side asserts the sizes at compile time and a test compares member offsets with naga's. Every
// struct is laid out in 16-byte rows (a vec3 and a scalar) so that WGSL's vec3 alignment never
// adds hidden padding. Acceleration structures declare their own nodes (shaders/accel/).

// Per-frame camera and shading constants (src/gpu/layout.rs GpuFrame).
struct Frame {
    eye: vec3<f32>,
    width: u32,
    towards: vec3<f32>,
    height: u32,
    // Up scaled by tan θ.
    up: vec3<f32>,
    depth_near: f32,
    // Right scaled by tan θ · aspect.
    right: vec3<f32>,
    depth_far: f32,
    background: vec3<f32>,
    // Upper bound for the cost heat map (traversal steps + primitive tests).
    cost_scale: f32,
    // Near ("hither") plane distance along `towards`; 0 for none.
    near: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// The part of the image one dispatch covers (src/gpu/layout.rs GpuTile).
struct Tile {
    origin: vec2<u32>,
    size: vec2<u32>,
}

// A dispatch's record in the tile buffer (src/gpu/layout.rs GpuTileRecord, TILE_STRIDE bytes):
// the tile, and for packet kernels where each block of 1 << entry_shift pixels of it (row by
// row, entry_columns a row) starts its camera rays' walk (src/gpu/entry.rs; all ones: at the
// root).
struct TileRecord {
    tile: Tile,
    entry_shift: u32,
    entry_columns: u32,
    // Packet kernels: this dispatch's first workgroup in cast_blocks (cast.wgsl cast_rays).
    blocks_at: u32,
    _pad1: u32,
    // Kept in sync with src/gpu/layout.rs TILE_ENTRIES.
    entries: array<u32, 4096>,
}

// Shading inputs of a material (src/gpu/layout.rs GpuMaterial).
struct Material {
    diffuse: vec3<f32>,
    shininess: f32,
    // emissive + ambient reflectance × the scene's ambient light.
    base: vec3<f32>,
    _pad0: u32,
    specular: vec3<f32>,
    _pad1: u32,
}

// A light (src/gpu/layout.rs GpuLight). kind: 0 point, 1 directional, 2 spot.
struct Light {
    // Position (point, spot) or the unit direction the light travels (directional).
    vector: vec3<f32>,
    kind: u32,
    color: vec3<f32>,
    // cos of the spot cone's half angle.
    spot_cos: f32,
    attenuation: vec3<f32>,
    spot_exponent: f32,
    spot_dir: vec3<f32>,
    _pad: u32,
}

// What the kernel keeps of the closest hit while it searches.
struct Hit {
    t: f32,
    // Slot of the primitive (index into the leaf-ordered arrays), NO_HIT for a miss.
    slot: u32,
}

// A ray for the probe entry point (src/gpu/layout.rs GpuRay).
struct ProbeRay {
    origin: vec3<f32>,
    t_max: f32,
    dir: vec3<f32>,
    // Nonzero: ask `occluded` (any hit before t_max) instead of `trace`.
    any_hit: u32,
}

const NO_HIT: u32 = 0xffffffffu;
