//! The one render path: scene buffers in, dispatches of the assembled kernel, image out.
//!
//! [`Renderer`] takes `&wgpu::Device` and `&wgpu::Queue` from its caller (the command line, the
//! viewer, the tests) and keeps only per-device caches: compiled kernels and small parameter and
//! query buffers. Large images are cast in tiles, one submission each, so that no single
//! dispatch runs long enough to trip a driver watchdog.

use super::kernel::{Binding, BindingType, Entry, KernelSpec, Resource, ShadeMode};
use super::layout::{GpuAov, GpuFrame, GpuRay, GpuTile, GpuTileRecord};
use super::{GpuError, classify};
use crate::Methods;
use crate::geom::Aabb;
use crate::gpu::pack::Prepared;
use crate::scene::CameraFrame;
use bytemuck::Pod;
use glam::DVec3;
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

/// Default edge of a square tile, in pixels: about a million rays per dispatch.
pub const DEFAULT_TILE: u32 = 1024;

/// The entry point of resume dispatches (shaders/cast.wgsl).
const RESUME_ENTRY: &str = "resume_rays";
/// The cast kernels' entry point for pixels outside [`cull_rect`].
const FILL_ENTRY: &str = "fill_rays";

/// The runtime checks naga writes into every kernel: all of wgpu's, less the loop bounding.
///
/// Why: the loop bounding gives every loop a 64-bit pass counter of its own (naga's SPIR-V
/// writer, `write_force_bounded_loop_instructions`), read, tested and written back on every pass.
/// On llvmpipe that is a few vector instructions more in each pass of the walk's node, leaf and
/// pop loops. callgrind, kernel instructions at 1920x1080 without shadows: bunny 741.1 → 704.5 M
/// (−4.9 %), dragon 2,172.7 → 2,078.0 M (−4.4 %); the compile falls by 6-8 % (README, *Loops
/// without naga's pass counters*). Bounds checks stay: without them the same kernels took more
/// instructions, and libLLVM 70 % more to compile them.
///
/// The bounding's one requirement (wgpu's `ShaderRuntimeChecks::force_loop_bounding`) is that no
/// loop runs for ever. Every loop of the kernels ends: the BVH walks within their budgets
/// (`WALK_BUDGET`, `SHADOW_BUDGET`: `left` falls on every pass), pops within the stack's depth,
/// the octree and k-d tree walks visit each node of a finite tree at most once, the grid's march
/// within its `bound` of cells, and every `for` counts to a bound fixed before it starts
/// (lights, planes, polygon corners, a leaf's primitives, the stack's entries). On llvmpipe
/// Mesa's own limit on loop passes (bvh.wgsl) ends any loop besides.
pub const KERNEL_CHECKS: wgpu::ShaderRuntimeChecks = {
    let mut checks = wgpu::ShaderRuntimeChecks::checked();
    checks.force_loop_bounding = false;
    checks
};

/// Stride between tile records in the tile buffer: a [`GpuTileRecord`], rounded up to the
/// dynamic-offset alignment (256 bytes).
const TILE_STRIDE: u64 = (size_of::<GpuTileRecord>() as u64).next_multiple_of(256);

/// A scene's buffers on one device.
pub struct GpuScene {
    /// What was uploaded.
    pub prepared: Prepared,
    buffers: HashMap<Resource, wgpu::Buffer>,
    /// Bytes of all buffers.
    pub bytes: u64,
    /// The top of the BVH, where the packet walk's block entries are worked out
    /// ([`super::entry`]); `None` for other structures.
    pub entry_tree: Option<super::entry::EntryTree>,
}

fn check_size(device: &wgpu::Device, what: &str, bytes: u64) -> Result<(), GpuError> {
    let limits = device.limits();
    if bytes > limits.max_storage_buffer_binding_size {
        return Err(GpuError::TooLarge {
            what: what.into(),
            need: bytes,
            limit_name: "max_storage_buffer_binding_size",
            limit: limits.max_storage_buffer_binding_size,
        });
    }
    if bytes > limits.max_buffer_size {
        return Err(GpuError::TooLarge {
            what: what.into(),
            need: bytes,
            limit_name: "max_buffer_size",
            limit: limits.max_buffer_size,
        });
    }
    Ok(())
}

/// Run `f` in an out-of-memory and a validation error scope; report either as a [`GpuError`].
fn scoped<T>(device: &wgpu::Device, during: &str, f: impl FnOnce() -> T) -> Result<T, GpuError> {
    let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let validation = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let value = f();
    let v = pollster::block_on(validation.pop());
    let o = pollster::block_on(oom.pop());
    match o.or(v) {
        Some(e) => Err(classify(e, during)),
        None => Ok(value),
    }
}

/// A storage buffer holding `data`, written through a mapping at creation: no staging copy, so
/// that on an adapter whose memory is host memory (lavapipe) a scene is not held three times.
fn storage_buffer<T: Pod>(
    device: &wgpu::Device,
    what: &str,
    data: &[T],
) -> Result<wgpu::Buffer, GpuError> {
    let bytes = size_of_val(data) as u64;
    check_size(device, what, bytes)?;
    let size = bytes.max(16).next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT);
    let buffer = scoped(
        device,
        &format!("allocating the {what} ({bytes} bytes)"),
        || {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(what),
                size,
                usage: wgpu::BufferUsages::STORAGE,
                mapped_at_creation: true,
            })
        },
    )?;
    {
        let mut view = buffer
            .slice(..)
            .get_mapped_range_mut()
            .map_err(|e| GpuError::Validation(format!("mapping the {what}: {e}")))?;
        view.slice(..bytes as usize)
            .copy_from_slice(bytemuck::cast_slice(data));
    }
    buffer.unmap();
    Ok(buffer)
}

impl GpuScene {
    /// Upload a prepared scene. Every buffer is checked against the adapter's limits before
    /// any is allocated; each packed CPU array is released once it is on the GPU (so
    /// `prepared.buffers` is empty afterwards; `bytes` says how much was uploaded). A scene of
    /// triangles only in a BVH gets its triangles in the node buffer too, where the device's
    /// binding limit allows ([`Prepared::fetch_triangles_with_nodes`]).
    pub fn upload(device: &wgpu::Device, mut prepared: Prepared) -> Result<GpuScene, GpuError> {
        let what = |r: Resource| match r {
            Resource::Kind(k) => format!("{} array", k.name()),
            other => format!("{other:?} buffer"),
        };
        let limits = device.limits();
        prepared.fetch_triangles_with_nodes(
            limits
                .max_storage_buffer_binding_size
                .min(limits.max_buffer_size),
        );
        for (&r, data) in &prepared.buffers {
            check_size(device, &what(r), data.len() as u64)?;
        }
        if prepared.accel.kind() == crate::accel::AccelKind::Bvh {
            let stats = prepared.accel.accel.stats();
            let index_limit = 1u64 << 24;
            for (what, need, limit) in [
                ("primitives", prepared.bounded as u64, index_limit),
                ("nodes", stats.nodes as u64, index_limit),
                (
                    "primitives in one leaf",
                    stats.max_leaf_size as u64,
                    crate::accel::bvh::MAX_LEAF_COUNT as u64,
                ),
            ] {
                if need > limit {
                    return Err(GpuError::BvhTooLarge { what, need, limit });
                }
            }
        }
        // The top of a BVH stays for the packet walk's block entries (super::entry).
        let entry_tree = (prepared.accel.kind() == crate::accel::AccelKind::Bvh)
            .then(|| {
                prepared
                    .buffers
                    .get(&Resource::Accel(crate::accel::AccelBuffer::Nodes))
                    .and_then(|n| super::entry::EntryTree::new(n))
            })
            .flatten();
        let mut buffers = HashMap::new();
        let mut bytes = 0;
        for (&r, data) in prepared.buffers.iter_mut() {
            if data.is_empty() {
                continue;
            }
            buffers.insert(r, storage_buffer(device, &what(r), data)?);
            bytes += data.len() as u64;
            *data = Vec::new();
        }
        Ok(GpuScene {
            prepared,
            buffers,
            bytes,
            entry_tree,
        })
    }
}

/// Where a frame is cast to: the colour image and, optionally, the AOV buffers.
pub struct Target {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// rgba8 colour; storage (written by the kernel), sampled (by the viewer), copy source,
    /// and render attachment (cleared to the miss colour where a frame culls pixels).
    pub color: wgpu::Texture,
    /// View of `color`.
    pub color_view: wgpu::TextureView,
    aov: Option<(wgpu::Buffer, wgpu::Buffer)>,
    counters: Option<wgpu::Buffer>,
}

impl Target {
    /// A target of `width` × `height`, with AOV buffers if `aov`.
    pub fn new(
        device: &wgpu::Device,
        width: u32,
        height: u32,
        aov: bool,
    ) -> Result<Target, GpuError> {
        let max = device.limits().max_texture_dimension_2d;
        if width == 0 || height == 0 || width > max || height > max {
            return Err(GpuError::TooLarge {
                what: format!("{width}×{height} image"),
                need: width.max(height) as u64,
                limit_name: "max_texture_dimension_2d",
                limit: max as u64,
            });
        }
        let pixels = width as u64 * height as u64;
        let color = scoped(device, "allocating the image", || {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some("colour"),
                size: wgpu::Extent3d {
                    width,
                    height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba8Unorm,
                usage: wgpu::TextureUsages::STORAGE_BINDING
                    | wgpu::TextureUsages::TEXTURE_BINDING
                    | wgpu::TextureUsages::COPY_SRC
                    | wgpu::TextureUsages::RENDER_ATTACHMENT,
                // The kernel writes display (sRGB-encoded) values, and egui 0.37 takes texture
                // bytes as such, so the viewer samples this very view; no sRGB view is needed.
                view_formats: &[],
            })
        })?;
        let color_view = color.create_view(&Default::default());
        let aov = if aov {
            let a = pixels * size_of::<GpuAov>() as u64;
            check_size(device, "AOV image", a)?;
            let mk = |label: &str, size: u64| {
                scoped(device, "allocating the AOV images", || {
                    device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some(label),
                        size,
                        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                        mapped_at_creation: false,
                    })
                })
            };
            Some((mk("aov", a)?, mk("primitive ids", pixels * 4)?))
        } else {
            None
        };
        Ok(Target {
            width,
            height,
            color,
            color_view,
            aov,
            counters: None,
        })
    }

    /// This target with a buffer for per-pixel traversal counters (steps and primitive tests):
    /// frames cast into it use a kernel that counts, so time them into a target without.
    pub fn with_counters(mut self, device: &wgpu::Device) -> Result<Target, GpuError> {
        let size = self.width as u64 * self.height as u64 * 32;
        check_size(device, "counter image", size)?;
        self.counters = Some(scoped(device, "allocating the counter image", || {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("counters"),
                size,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            })
        })?);
        Ok(self)
    }

    /// Whether this target has AOV buffers.
    pub fn has_aov(&self) -> bool {
        self.aov.is_some()
    }

    /// Whether this target has a counter buffer.
    pub fn has_counters(&self) -> bool {
        self.counters.is_some()
    }
}

/// What a frame is cast with.
#[derive(Clone, Copy, Debug)]
pub struct FrameParams {
    /// The camera for this image size.
    pub camera: CameraFrame,
    /// Colouring.
    pub shade: ShadeMode,
    /// Intersection routines.
    pub methods: Methods,
    /// Colour for misses.
    pub background: DVec3,
    /// Traversal cost shown as full red in the cost view.
    pub cost_scale: f32,
    /// Tile edge in pixels.
    pub tile: u32,
    /// Whether the shaded mode casts shadow rays.
    pub shadows: bool,
    /// How camera rays walk the BVH.
    pub walk: crate::gpu::Walk,
    /// Whether pixels outside [`cull_rect`] are filled without a cast (unless the environment
    /// has `PINHOLE_CULL=0`, for A/B runs of commands without `--no-cull`).
    pub cull: bool,
}

/// A compiled kernel.
pub struct Kernel {
    /// What it was built from.
    pub spec: KernelSpec,
    /// Its description.
    pub name: String,
    /// Wall time to create the shader module and pipeline and run its first, empty dispatch
    /// (drivers such as llvmpipe compile on first use).
    pub compile_ms: std::sync::Mutex<f64>,
    warmed: std::sync::atomic::AtomicBool,
    /// Whether the fill pipeline has had its first, untimed dispatch.
    fill_warmed: std::sync::atomic::AtomicBool,
    bindings: Vec<Binding>,
    layout: wgpu::BindGroupLayout,
    pipeline: wgpu::ComputePipeline,
    /// The `resume_rays` entry point, for kernels that spill (the RESUME flag).
    resume_pipeline: Option<wgpu::ComputePipeline>,
    /// The `fill_rays` entry point of cast kernels: pixels outside [`cull_rect`].
    fill_pipeline: Option<wgpu::ComputePipeline>,
}

/// How a frame's GPU time was measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TimeSource {
    /// Timestamp queries around each dispatch, summed over tiles.
    Timestamps,
    /// The adapter has no timestamp queries: wall time from the first submit to completion.
    CpuWall,
}

/// What casting a frame reports.
#[derive(Clone, Copy, Debug)]
pub struct FrameTiming {
    /// GPU time of the ray-casting dispatches.
    pub gpu_ms: f64,
    /// How it was measured.
    pub source: TimeSource,
    /// Wall time from the first submit to completion.
    pub wall_ms: f64,
    /// Number of tiles (dispatches).
    pub tiles: u32,
    /// The tile edge used ([`tile_edge`] of the one asked for).
    pub tile: u32,
    /// Rays that did not finish: a walk still unfinished after [`MAX_RESUME_PASSES`] or one the
    /// full spill buffer could not take, or llvmpipe's loop limit reached anyway
    /// (shaders/trace.wgsl `loops_intact`). Their pixels may be wrong; 0 on a correct frame.
    pub unfinished: u64,
    /// Pixels whose walk (camera or shadow ray) ran out of its budget in the frame's first
    /// dispatch and were resumed in later ones.
    pub resumed: u64,
    /// Resume dispatches this frame needed (0 when every walk finished in its first).
    pub resume_passes: u32,
    /// Pixels written as misses without a cast: they lie outside [`cull_rect`], or in a
    /// packet kernel's workgroup whose rays all miss (src/gpu/entry.rs `fill_record`).
    pub culled: u64,
    /// CPU time spent before the dispatches working out where each block's packets start
    /// ([`super::entry`]); not in `gpu_ms`, and `bench` adds it to each frame's time.
    pub entry_ms: f64,
}

/// The most resume dispatches one frame may take (each continues every spilled walk by
/// [`super::kernel::KernelSpec::budgets`]' walk budget, about 32,000 steps); walks still
/// unfinished after them finish as they stand and are counted in [`FrameTiming::unfinished`].
pub const MAX_RESUME_PASSES: u32 = 256;

/// The spill buffers' first size, grown when a frame asks for more records (then recast).
const SPILL_START_BYTES: u64 = 256 << 10;

/// The smallest tile edge a cast uses: one 8×8 workgroup.
pub const MIN_TILE: u32 = 8;

/// The tile edge a `width`×`height` frame is cast in when `requested` is asked for: at least
/// [`MIN_TILE`], and with timestamp queries (two per tile and two for the clear, one query set)
/// large enough that they fit wgpu's [`wgpu::QUERY_SET_MAX_QUERIES`].
pub fn tile_edge(requested: u32, width: u32, height: u32, timestamps: bool) -> u32 {
    let mut edge = requested.max(MIN_TILE);
    let tiles = |e: u32| width.div_ceil(e) as u64 * height.div_ceil(e) as u64;
    while timestamps && 2 * tiles(edge) + 2 > wgpu::QUERY_SET_MAX_QUERIES as u64 {
        edge += 1;
    }
    edge
}

/// A frame brought back to the CPU.
pub struct Readback {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// rgba8, row-major, top row first.
    pub rgba: Vec<u8>,
    /// Per pixel normal and t, if the frame had AOVs.
    pub aov: Option<Vec<GpuAov>>,
    /// Per pixel scene primitive index (u32::MAX for a miss), if the frame had AOVs.
    pub prim_ids: Option<Vec<u32>>,
    /// Per pixel: traversal steps, primitive tests, deepest stack, refused pushes (stack
    /// overflows), shadow rays cast, shadow rays blocked, 0, 0; if the target had counters.
    pub counters: Option<Vec<[u32; 8]>>,
}

struct Timestamps {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    read: wgpu::Buffer,
    capacity: u32,
}

/// Compiled kernels and per-frame buffers for one device.
pub struct Renderer {
    kernels: HashMap<KernelSpec, Arc<Kernel>>,
    frame: wgpu::Buffer,
    tiles: wgpu::Buffer,
    tile_capacity: u32,
    timestamps: Option<Timestamps>,
    period_ns: f64,
    /// Four atomic words the kernels count into (shaders/cast.wgsl): unfinished rays, spill
    /// records asked for.
    status: wgpu::Buffer,
    status_read: wgpu::Buffer,
    /// Ping-pong spill buffers of the resumable BVH walk: a dispatch writes one and reads the
    /// other.
    spill: [wgpu::Buffer; 2],
    /// Unfinished rays of the last probe.
    probe_unfinished: u64,
    /// Packet kernels' cast-block list: each workgroup's block, `x | y << 16` (entry.rs
    /// `EntryTree::fill_record`), each dispatch's from its record's `blocks_at`.
    blocks: wgpu::Buffer,
}

fn wait(device: &wgpu::Device, what: &str) -> Result<(), GpuError> {
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map(|_| ())
        .map_err(|e| match e {
            wgpu::PollError::Timeout => GpuError::Poll(format!("timed out while {what}")),
            other => GpuError::DeviceLost(format!("while {what}: {other}")),
        })
}

/// Map `buffer` for reading, wait, and copy its contents out.
fn read_buffer(
    device: &wgpu::Device,
    buffer: &wgpu::Buffer,
    what: &str,
) -> Result<Vec<u8>, GpuError> {
    let slice = buffer.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    wait(device, what)?;
    rx.recv()
        .map_err(|_| GpuError::DeviceLost(format!("mapping was abandoned while {what}")))?
        .map_err(|e| GpuError::DeviceLost(format!("while {what}: {e}")))?;
    let data = slice
        .get_mapped_range()
        .map_err(|e| GpuError::Validation(format!("while {what}: {e}")))?
        .to_vec();
    buffer.unmap();
    Ok(data)
}

fn readback_buffer(device: &wgpu::Device, label: &str, size: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

impl Renderer {
    /// A renderer for `device`.
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Renderer {
        let frame = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame"),
            size: size_of::<GpuFrame>() as u64,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut r = Renderer {
            kernels: HashMap::new(),
            frame,
            tiles: Self::tile_buffer(device, 1),
            tile_capacity: 1,
            timestamps: None,
            period_ns: queue.get_timestamp_period() as f64,
            status: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("status"),
                size: 16,
                usage: wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_SRC
                    | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            status_read: readback_buffer(device, "status readback", 16),
            spill: [
                Self::spill_buffer(device, SPILL_START_BYTES),
                Self::spill_buffer(device, SPILL_START_BYTES),
            ],
            probe_unfinished: 0,
            blocks: Self::blocks_buffer(device, 4 * 4096),
        };
        if device.features().contains(wgpu::Features::TIMESTAMP_QUERY) {
            r.timestamps = Some(Self::timestamp_buffers(device, 2));
        }
        r
    }

    fn blocks_buffer(device: &wgpu::Device, bytes: u64) -> wgpu::Buffer {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("cast blocks"),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    fn spill_buffer(device: &wgpu::Device, bytes: u64) -> wgpu::Buffer {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("spill"),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        })
    }

    /// Zero the status words, then (after `work`) read them back: (unfinished, spilled).
    fn read_status(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
    ) -> Result<(u64, u64), GpuError> {
        let mut enc = device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&self.status, 0, &self.status_read, 0, 16);
        queue.submit([enc.finish()]);
        let raw = read_buffer(device, &self.status_read, "reading the ray status")?;
        let w: &[u32] = bytemuck::cast_slice(&raw);
        Ok((w[0] as u64, w[1] as u64))
    }

    /// Rays of the last [`Renderer::probe`] that did not finish (their results may be wrong).
    pub fn probe_unfinished(&self) -> u64 {
        self.probe_unfinished
    }

    fn tile_buffer(device: &wgpu::Device, n: u32) -> wgpu::Buffer {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("tiles"),
            size: TILE_STRIDE * n as u64,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    fn timestamp_buffers(device: &wgpu::Device, queries: u32) -> Timestamps {
        Timestamps {
            set: device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("dispatch timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: queries,
            }),
            resolve: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamp resolve"),
                size: 8 * queries as u64,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
            read: readback_buffer(device, "timestamp readback", 8 * queries as u64),
            capacity: queries,
        }
    }

    /// Whether GPU times come from timestamp queries.
    pub fn time_source(&self) -> TimeSource {
        if self.timestamps.is_some() {
            TimeSource::Timestamps
        } else {
            TimeSource::CpuWall
        }
    }

    /// The kernel for `spec`, compiled on first use.
    pub fn kernel(
        &mut self,
        device: &wgpu::Device,
        spec: &KernelSpec,
    ) -> Result<Arc<Kernel>, GpuError> {
        if let Some(k) = self.kernels.get(spec) {
            return Ok(k.clone());
        }
        let name = spec.name();
        let source = spec.source().map_err(|message| GpuError::Shader {
            kernel: name.clone(),
            message,
        })?;
        let bindings = spec.bindings();
        let storage = bindings
            .iter()
            .filter(|b| matches!(b.ty, BindingType::StorageRead | BindingType::StorageWrite))
            .count() as u32;
        let allowed = device.limits().max_storage_buffers_per_shader_stage;
        if storage > allowed {
            return Err(GpuError::Shader {
                kernel: name,
                message: format!(
                    "needs {storage} storage buffers, more than this adapter's max_storage_buffers_per_shader_stage ({allowed})"
                ),
            });
        }
        let start = Instant::now();
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        // SAFETY: KERNEL_CHECKS turns off only the loop bounding, whose one requirement is that
        // the kernel has no infinite loop; its comment says why every kernel's loops end.
        let module = unsafe {
            device.create_shader_module_trusted(
                wgpu::ShaderModuleDescriptor {
                    label: Some(&name),
                    source: wgpu::ShaderSource::Wgsl(source.as_str().into()),
                },
                KERNEL_CHECKS,
            )
        };
        let entries: Vec<wgpu::BindGroupLayoutEntry> = bindings
            .iter()
            .map(|b| wgpu::BindGroupLayoutEntry {
                binding: b.binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: match b.ty {
                    BindingType::Params { dynamic } => wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: true },
                        has_dynamic_offset: dynamic,
                        min_binding_size: None,
                    },
                    BindingType::StorageRead | BindingType::StorageWrite => {
                        wgpu::BindingType::Buffer {
                            ty: wgpu::BufferBindingType::Storage {
                                read_only: b.ty == BindingType::StorageRead,
                            },
                            has_dynamic_offset: false,
                            min_binding_size: None,
                        }
                    }
                    BindingType::ColorTexture => wgpu::BindingType::StorageTexture {
                        access: wgpu::StorageTextureAccess::WriteOnly,
                        format: wgpu::TextureFormat::Rgba8Unorm,
                        view_dimension: wgpu::TextureViewDimension::D2,
                    },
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
        let entry_pipeline = |label: &str, entry: &str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(label),
                layout: Some(&pipeline_layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let pipeline = entry_pipeline(&name, spec.entry.name());
        // Resume dispatches run their own entry point (cast.wgsl says why); llvmpipe compiles it
        // on its first dispatch, so a scene that never spills never pays for it.
        let resume_pipeline = (spec.entry == Entry::Cast && spec.flags().contains("RESUME"))
            .then(|| entry_pipeline(&format!("{name} (resume)"), RESUME_ENTRY));
        let fill_pipeline = (spec.entry == Entry::Cast)
            .then(|| entry_pipeline(&format!("{name} (fill)"), FILL_ENTRY));
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Shader {
                kernel: name,
                message: e.to_string(),
            });
        }
        let kernel = Arc::new(Kernel {
            spec: spec.clone(),
            name,
            compile_ms: std::sync::Mutex::new(start.elapsed().as_secs_f64() * 1e3),
            warmed: false.into(),
            fill_warmed: false.into(),
            bindings,
            layout,
            pipeline,
            resume_pipeline,
            fill_pipeline,
        });
        self.kernels.insert(spec.clone(), kernel.clone());
        Ok(kernel)
    }

    fn bind_group(
        &self,
        device: &wgpu::Device,
        kernel: &Kernel,
        scene: &GpuScene,
        target: Option<&Target>,
        rays: Option<ProbeBuffers<'_>>,
        swap: bool,
    ) -> Result<wgpu::BindGroup, GpuError> {
        let mut entries = Vec::new();
        for b in &kernel.bindings {
            let missing = || {
                GpuError::Validation(format!(
                    "kernel `{}` binds {:?}, which this frame lacks",
                    kernel.name, b.resource
                ))
            };
            let resource = match b.resource {
                Resource::Frame => self.frame.as_entire_binding(),
                Resource::Tile => wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &self.tiles,
                    offset: 0,
                    size: wgpu::BufferSize::new(size_of::<GpuTileRecord>() as u64),
                }),
                Resource::Color => {
                    wgpu::BindingResource::TextureView(&target.ok_or_else(missing)?.color_view)
                }
                Resource::Aov => match (&rays, target.and_then(|t| t.aov.as_ref())) {
                    (Some(p), _) => p.aov.as_entire_binding(),
                    (None, Some((aov, _))) => aov.as_entire_binding(),
                    _ => return Err(missing()),
                },
                Resource::PrimIds => match (&rays, target.and_then(|t| t.aov.as_ref())) {
                    (Some(p), _) => p.ids.as_entire_binding(),
                    (None, Some((_, ids))) => ids.as_entire_binding(),
                    _ => return Err(missing()),
                },
                Resource::Rays => rays.as_ref().ok_or_else(missing)?.rays.as_entire_binding(),
                Resource::Status => self.status.as_entire_binding(),
                Resource::CastBlocks => self.blocks.as_entire_binding(),
                Resource::SpillOut => self.spill[swap as usize].as_entire_binding(),
                Resource::SpillIn => self.spill[!swap as usize].as_entire_binding(),
                Resource::Counters => match (&rays, target.and_then(|t| t.counters.as_ref())) {
                    (
                        Some(ProbeBuffers {
                            counters: Some(c), ..
                        }),
                        _,
                    ) => c.as_entire_binding(),
                    (None, Some(c)) => c.as_entire_binding(),
                    _ => return Err(missing()),
                },
                r => scene
                    .buffers
                    .get(&r.data())
                    .ok_or_else(missing)?
                    .as_entire_binding(),
            };
            entries.push(wgpu::BindGroupEntry {
                binding: b.binding,
                resource,
            });
        }
        Ok(device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(&kernel.name),
            layout: &kernel.layout,
            entries: &entries,
        }))
    }

    /// The kernel [`Renderer::cast`] runs for a frame of `params` into `target` (created on
    /// first use): the one place that derives a cast's kernel spec, so that callers who report
    /// the kernel's name or compile time get the kernel that was cast.
    pub fn cast_kernel(
        &mut self,
        device: &wgpu::Device,
        scene: &GpuScene,
        target: &Target,
        params: &FrameParams,
    ) -> Result<Arc<Kernel>, GpuError> {
        let mut spec =
            scene
                .prepared
                .kernel_spec(Entry::Cast, params.shade, target.has_aov(), params.methods);
        spec.counters = target.has_counters();
        spec.shadows = params.shadows;
        spec.packet = crate::gpu::packet_walk(
            device,
            target.width as u64 * target.height as u64,
            scene.prepared.bounded as u64,
            params.walk,
        );
        spec.packet_words = crate::gpu::packet_words(device);
        spec.packet_pair = spec.packet
            && crate::gpu::packet_pair(
                device,
                target.width as u64 * target.height as u64,
                scene.prepared.bounded as u64,
                params.walk,
            );
        self.kernel(device, &spec)
    }

    /// Cast one frame into `target` and wait for it; returns its timing.
    ///
    /// The image is split into `params.tile`-sized tiles, each dispatched and submitted on its
    /// own. Casts AOVs exactly when `target` has AOV buffers.
    pub fn cast(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &GpuScene,
        target: &Target,
        params: &FrameParams,
    ) -> Result<FrameTiming, GpuError> {
        let kernel = self.cast_kernel(device, scene, target, params)?;
        let cam = &params.camera;
        // The eye in the frame the scene was packed in, subtracted in f64 before rounding.
        let accel = &scene.prepared.accel;
        let eye = accel.to_frame(cam.eye);
        let (near, far) = depth_range(&scene.prepared, eye);
        let f = |v: DVec3| v.as_vec3().to_array();
        let frame = GpuFrame {
            eye: f(eye),
            width: target.width,
            towards: f(cam.towards),
            height: target.height,
            up: f(cam.up),
            depth_near: near as f32,
            right: f(cam.right),
            depth_far: far as f32,
            background: f(params.background),
            cost_scale: params.cost_scale.max(1.0),
            near: (cam.near * accel.scale) as f32,
            _pad: [0; 3],
        };
        queue.write_buffer(&self.frame, 0, bytemuck::bytes_of(&frame));

        let edge = tile_edge(
            params.tile,
            target.width,
            target.height,
            self.timestamps.is_some(),
        );
        let flags = kernel.spec.flags();
        // Counted traversal (the cost view, per-pixel counters) is left whole: the tests check
        // its counts against the CPU walk's, ray for ray.
        let cull = params.cull
            && std::env::var("PINHOLE_CULL").map_or(true, |v| v != "0")
            && scene.prepared.planes == 0
            && !scene.prepared.bounds.is_empty()
            && !flags.contains("COST");
        let rect = cull
            .then(|| {
                cull_rect(
                    &scene.prepared.bounds,
                    eye,
                    cam,
                    target.width,
                    target.height,
                )
            })
            .flatten();
        // Record 0 is an empty tile: the first dispatch of a new kernel runs on it, untimed, so
        // that a driver's compile-on-first-use does not count as casting time.
        let mut records = vec![GpuTileRecord::new(GpuTile::default())];
        // Packet kernels start each block of a cast dispatch's camera rays at its entry
        // (super::entry), which the dispatch's record carries, and take their workgroups' blocks
        // from a list (cast.wgsl cast_rays).
        let packet = flags.contains("PACKET");
        let tree = scene.entry_tree.as_ref().filter(|_| packet);
        // Where the target has no AOVs, every pixel a cast skips gets the same colour (the miss
        // colour: cast.wgsl finish_pixel), so the frame clears the whole image to it first, a
        // memory fill, and dispatches only the casts. With AOVs, fill_rays writes the misses'
        // AOVs too. callgrind, the bunny at 1920x1080 without shadows (71 % of its pixels
        // culled): README, *Culled pixels cleared, not filled*. The cleared image also lets
        // packet kernels leave out the workgroups whose rays all miss (entry.rs EntryTree::fill_record):
        // README, *Workgroups whose rays all miss, left out*.
        let skip_empty = cull && !target.has_aov() && tree.is_some();
        let clear = (!target.has_aov() && (rect.is_some() || skip_empty))
            .then(|| miss_color(&flags, frame.background));
        let cast_block = kernel.spec.cast_block();
        let max_groups = device.limits().max_compute_workgroups_per_dimension.max(1) as usize;
        let mut blocks = Vec::new();
        let mut entry_ms = 0.0;
        let mut jobs = Vec::new();
        let mut culled = 0;
        for y in (0..target.height).step_by(edge as usize) {
            for x in (0..target.width).step_by(edge as usize) {
                let tile = [
                    x,
                    y,
                    (x + edge).min(target.width),
                    (y + edge).min(target.height),
                ];
                let mut job = Vec::new();
                let cast = match rect {
                    None => tile,
                    Some(r) => [
                        tile[0].max(r[0]),
                        tile[1].max(r[1]),
                        tile[2].min(r[2]),
                        tile[3].min(r[3]),
                    ],
                };
                let mut push = |r: [u32; 4], fill: bool, job: &mut Vec<Dispatch>| {
                    if r[0] < r[2] && r[1] < r[3] {
                        if fill {
                            culled += (r[2] - r[0]) as u64 * (r[3] - r[1]) as u64;
                            if clear.is_some() {
                                return;
                            }
                        }
                        let size = [r[2] - r[0], r[3] - r[1]];
                        let mut record = GpuTileRecord::new(GpuTile {
                            origin: [r[0], r[1]],
                            size,
                        });
                        if fill || !packet {
                            job.push(Dispatch {
                                record: records.len() as u32,
                                fill,
                                size,
                                listed: None,
                            });
                            records.push(record);
                            return;
                        }
                        let start = Instant::now();
                        let first = blocks.len();
                        match tree {
                            Some(tree) => {
                                culled += tree.fill_record(
                                    &mut record,
                                    cam,
                                    eye,
                                    cast_block,
                                    skip_empty,
                                    &mut blocks,
                                );
                            }
                            None => super::entry::all_blocks(r, cast_block, &mut blocks),
                        }
                        entry_ms += start.elapsed().as_secs_f64() * 1e3;
                        // A dispatch holds at most max_groups workgroups: more take records of
                        // their own, the same but for where their blocks start.
                        for at in (first..blocks.len()).step_by(max_groups) {
                            record.blocks_at = at as u32;
                            job.push(Dispatch {
                                record: records.len() as u32,
                                fill,
                                size,
                                listed: Some((blocks.len() - at).min(max_groups) as u32),
                            });
                            records.push(record);
                        }
                    }
                };
                if cast[0] < cast[2] && cast[1] < cast[3] {
                    push(cast, false, &mut job);
                    // The rest of the tile: the bands above and below the cast, then left and
                    // right of it.
                    push([tile[0], tile[1], tile[2], cast[1]], true, &mut job);
                    push([tile[0], cast[3], tile[2], tile[3]], true, &mut job);
                    push([tile[0], cast[1], cast[0], cast[3]], true, &mut job);
                    push([cast[2], cast[1], tile[2], cast[3]], true, &mut job);
                } else {
                    push(tile, true, &mut job);
                }
                jobs.push(job);
            }
        }
        // The last record is the resume dispatches': width = their spill records.
        let resume_record = records.len() as u32;
        if resume_record + 1 > self.tile_capacity {
            self.tiles = Self::tile_buffer(device, resume_record + 1);
            self.tile_capacity = resume_record + 1;
        }
        let tiles = Tiles {
            jobs: &jobs,
            resume_record,
            edge,
            culled,
            clear,
        };
        let queries = tiles.queries();
        if let Some(ts) = &self.timestamps
            && ts.capacity < queries
        {
            self.timestamps = Some(Self::timestamp_buffers(device, queries));
        }
        let mut bytes = vec![0u8; (TILE_STRIDE * resume_record as u64) as usize];
        for (i, record) in records.iter().enumerate() {
            let at = i * TILE_STRIDE as usize;
            bytes[at..at + size_of::<GpuTileRecord>()].copy_from_slice(bytemuck::bytes_of(record));
        }
        queue.write_buffer(&self.tiles, 0, &bytes);
        if !blocks.is_empty() {
            let need = 4 * blocks.len() as u64;
            if self.blocks.size() < need {
                self.blocks = Self::blocks_buffer(device, need.next_power_of_two());
            }
            queue.write_buffer(&self.blocks, 0, bytemuck::cast_slice(&blocks));
        }
        let resumable = kernel.spec.flags().contains("RESUME");
        let stride = kernel.spec.spill_record_bytes();
        let mut timing = self.cast_tiles(device, queue, &kernel, scene, target, &tiles)?;
        timing.entry_ms = entry_ms;
        if resumable {
            let capacity = self.spill[0].size() / stride;
            // More walks ran out of budget than the spill buffers hold: those finished as
            // unfinished. Grow the buffers to what was asked for (within the binding limit) and
            // cast the frame again.
            let asked = timing.resumed;
            let limit = (device.limits().max_storage_buffer_binding_size / stride).max(1);
            if asked > capacity && capacity < limit {
                let bytes = asked.min(limit) * stride;
                self.spill = [
                    Self::spill_buffer(device, bytes),
                    Self::spill_buffer(device, bytes),
                ];
                timing = self.cast_tiles(device, queue, &kernel, scene, target, &tiles)?;
                timing.entry_ms = entry_ms;
            }
        }
        Ok(timing)
    }

    /// The tile dispatches of one frame, then the resume dispatches its spilled walks need.
    fn cast_tiles(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        kernel: &Kernel,
        scene: &GpuScene,
        target: &Target,
        tiles: &Tiles<'_>,
    ) -> Result<FrameTiming, GpuError> {
        let n = tiles.jobs.len() as u32;
        let fill_pipeline = kernel.fill_pipeline.as_ref().ok_or_else(|| {
            GpuError::Validation(format!("kernel `{}` has no fill entry", kernel.name))
        })?;
        queue.write_buffer(&self.status, 0, &[0u8; 16]);
        let bind_group = self.bind_group(device, kernel, scene, Some(target), None, false)?;

        let (wx, wy) = Entry::Cast.workgroup();
        let (bx, by) = kernel.spec.cast_block();
        // Each pipeline's first dispatch (llvmpipe's compile) runs untimed on the empty record;
        // the fill pipeline's only once a frame fills pixels, so that frames that fill none (no
        // culling, planes, counted kernels) never compile it.
        use std::sync::atomic::Ordering::Relaxed;
        let fills = tiles.jobs.iter().flatten().any(|d| d.fill);
        let cold: Vec<&wgpu::ComputePipeline> = [
            (!kernel.warmed.swap(true, Relaxed)).then_some(&kernel.pipeline),
            (fills && !kernel.fill_warmed.swap(true, Relaxed)).then_some(fill_pipeline),
        ]
        .into_iter()
        .flatten()
        .collect();
        if !cold.is_empty() {
            let start = Instant::now();
            let mut enc = device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_bind_group(0, &bind_group, &[0]);
                for pipeline in cold {
                    pass.set_pipeline(pipeline);
                    pass.dispatch_workgroups(1, 1, 1);
                }
            }
            queue.submit([enc.finish()]);
            wait(device, "compiling the kernel")?;
            *kernel.compile_ms.lock().unwrap_or_else(|p| p.into_inner()) +=
                start.elapsed().as_secs_f64() * 1e3;
        }
        let start = Instant::now();
        let queries = tiles.queries();
        if let Some(color) = tiles.clear {
            let mut enc = device.create_command_encoder(&Default::default());
            enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("clear"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &target.color_view,
                    resolve_target: None,
                    depth_slice: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(color),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: self.timestamps.as_ref().map(|ts| {
                    wgpu::RenderPassTimestampWrites {
                        query_set: &ts.set,
                        beginning_of_pass_write_index: Some(2 * n),
                        end_of_pass_write_index: Some(2 * n + 1),
                    }
                }),
                occlusion_query_set: None,
                multiview_mask: None,
            });
            queue.submit([enc.finish()]);
        }
        for (i, job) in tiles.jobs.iter().enumerate() {
            let mut enc = device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("cast"),
                    timestamp_writes: self.timestamps.as_ref().map(|ts| {
                        wgpu::ComputePassTimestampWrites {
                            query_set: &ts.set,
                            beginning_of_pass_write_index: Some(2 * i as u32),
                            end_of_pass_write_index: Some(2 * i as u32 + 1),
                        }
                    }),
                });
                for d in job {
                    pass.set_pipeline(if d.fill {
                        fill_pipeline
                    } else {
                        &kernel.pipeline
                    });
                    pass.set_bind_group(0, &bind_group, &[(d.record as u64 * TILE_STRIDE) as u32]);
                    match d.listed {
                        Some(groups) => pass.dispatch_workgroups(groups, 1, 1),
                        None => {
                            let (x, y) = if d.fill { (wx, wy) } else { (bx, by) };
                            pass.dispatch_workgroups(
                                d.size[0].div_ceil(x),
                                d.size[1].div_ceil(y),
                                1,
                            );
                        }
                    }
                }
            }
            if i as u32 + 1 == n
                && let Some(ts) = &self.timestamps
            {
                enc.resolve_query_set(&ts.set, 0..queries, &ts.resolve, 0);
                enc.copy_buffer_to_buffer(&ts.resolve, 0, &ts.read, 0, 8 * queries as u64);
            }
            queue.submit([enc.finish()]);
        }
        wait(device, "casting rays")?;
        let wall_ms = start.elapsed().as_secs_f64() * 1e3;
        let gpu_ms = match &self.timestamps {
            Some(ts) => {
                let raw = read_buffer(device, &ts.read, "reading timestamps")?;
                let stamps: &[u64] = bytemuck::cast_slice(&raw[..8 * queries as usize]);
                let ticks: u64 = stamps.chunks(2).map(|p| p[1].saturating_sub(p[0])).sum();
                ticks as f64 * self.period_ns * 1e-6
            }
            None => wall_ms,
        };
        // Walks that ran out of budget were spilled; each resume dispatch continues them with a
        // fresh loop count, and spills again those that still have work left.
        let (mut unfinished, mut pending) = self.read_status(device, queue)?;
        let resumed = pending;
        let mut passes = 0;
        let mut extra_ms = 0.0;
        let capacity = self.spill[0].size() / kernel.spec.spill_record_bytes();
        while pending > 0 && kernel.spec.flags().contains("RESUME") {
            let start = Instant::now();
            let count = pending.min(capacity) as u32;
            passes += 1;
            // The last pass finishes its walks as they stand (origin.x = 1: no spilling).
            let last = passes == MAX_RESUME_PASSES;
            let record = GpuTile {
                origin: [last as u32, 0],
                size: [count, 0],
            };
            queue.write_buffer(
                &self.tiles,
                tiles.resume_record as u64 * TILE_STRIDE,
                bytemuck::bytes_of(&record),
            );
            queue.write_buffer(&self.status, 4, &[0u8; 4]);
            // Pass k reads the buffer pass k - 1 wrote.
            let bind_group =
                self.bind_group(device, kernel, scene, Some(target), None, passes % 2 == 1)?;
            let mut enc = device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(kernel.resume_pipeline.as_ref().ok_or_else(|| {
                    GpuError::Validation(format!("kernel `{}` has no resume entry", kernel.name))
                })?);
                pass.set_bind_group(
                    0,
                    &bind_group,
                    &[(tiles.resume_record as u64 * TILE_STRIDE) as u32],
                );
                pass.dispatch_workgroups(count.div_ceil(64), 1, 1);
            }
            queue.submit([enc.finish()]);
            (unfinished, pending) = self.read_status(device, queue)?;
            extra_ms += start.elapsed().as_secs_f64() * 1e3;
        }
        Ok(FrameTiming {
            gpu_ms: gpu_ms + extra_ms,
            source: self.time_source(),
            wall_ms: wall_ms + extra_ms,
            tiles: n,
            tile: tiles.edge,
            unfinished,
            resumed,
            resume_passes: passes,
            culled: tiles.culled,
            entry_ms: 0.0,
        })
    }

    /// Copy `target`'s colour (and AOVs, if it has them) back to the CPU.
    pub fn read_back(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        target: &Target,
    ) -> Result<Readback, GpuError> {
        let row = target.width * 4;
        let padded = row.div_ceil(256) * 256;
        let color_buf = readback_buffer(
            device,
            "colour readback",
            padded as u64 * target.height as u64,
        );
        let mut enc = device.create_command_encoder(&Default::default());
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &target.color,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &color_buf,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded),
                    rows_per_image: Some(target.height),
                },
            },
            wgpu::Extent3d {
                width: target.width,
                height: target.height,
                depth_or_array_layers: 1,
            },
        );
        let aov_bufs = target.aov.as_ref().map(|(aov, ids)| {
            let a = readback_buffer(device, "aov readback", aov.size());
            let i = readback_buffer(device, "id readback", ids.size());
            enc.copy_buffer_to_buffer(aov, 0, &a, 0, aov.size());
            enc.copy_buffer_to_buffer(ids, 0, &i, 0, ids.size());
            (a, i)
        });
        let counter_buf = target.counters.as_ref().map(|c| {
            let r = readback_buffer(device, "counter readback", c.size());
            enc.copy_buffer_to_buffer(c, 0, &r, 0, c.size());
            r
        });
        queue.submit([enc.finish()]);
        let raw = read_buffer(device, &color_buf, "reading the image back")?;
        let mut rgba = Vec::with_capacity((row * target.height) as usize);
        for y in 0..target.height as usize {
            rgba.extend_from_slice(&raw[y * padded as usize..][..row as usize]);
        }
        let (aov, prim_ids) = match aov_bufs {
            Some((a, i)) => (
                Some(bytemuck::cast_slice(&read_buffer(device, &a, "reading AOVs back")?).to_vec()),
                Some(bytemuck::cast_slice(&read_buffer(device, &i, "reading AOVs back")?).to_vec()),
            ),
            None => (None, None),
        };
        let counters = match counter_buf {
            Some(c) => Some(bytemuck::pod_collect_to_vec(&read_buffer(
                device,
                &c,
                "reading counters back",
            )?)),
            None => None,
        };
        Ok(Readback {
            width: target.width,
            height: target.height,
            rgba,
            aov,
            prim_ids,
            counters,
        })
    }

    /// Cast arbitrary rays with the probe kernel: per ray, the normal and t (+∞ for a miss) and
    /// the scene primitive index (u32::MAX for a miss).
    pub fn probe(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &GpuScene,
        rays: &[GpuRay],
        methods: Methods,
    ) -> Result<(Vec<GpuAov>, Vec<u32>), GpuError> {
        let (aovs, ids, _) = self.probe_inner(device, queue, scene, rays, methods, false)?;
        Ok((aovs, ids))
    }

    /// [`Renderer::probe`], and each ray's traversal cost as the render kernel's counters give
    /// it per pixel: traversal steps, primitive tests, deepest stack, refused pushes.
    pub fn probe_with_cost(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &GpuScene,
        rays: &[GpuRay],
        methods: Methods,
    ) -> Result<ProbeOutput, GpuError> {
        self.probe_inner(device, queue, scene, rays, methods, true)
    }

    fn probe_inner(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &GpuScene,
        rays: &[GpuRay],
        methods: Methods,
        cost: bool,
    ) -> Result<ProbeOutput, GpuError> {
        let mut spec = scene
            .prepared
            .kernel_spec(Entry::Probe, ShadeMode::Shaded, true, methods);
        spec.counters = cost;
        let kernel = self.kernel(device, &spec)?;
        let (wx, _) = Entry::Probe.workgroup();
        let max_rays = device.limits().max_compute_workgroups_per_dimension as usize * wx as usize;
        let mut aovs: Vec<GpuAov> = Vec::with_capacity(rays.len());
        let mut ids = Vec::with_capacity(rays.len());
        let mut costs: Vec<[u32; 4]> = Vec::new();
        self.probe_unfinished = 0;
        for chunk in rays.chunks(max_rays.max(1)) {
            let n = chunk.len() as u64;
            let ray_buf = storage_buffer(device, "probe rays", chunk)?;
            let mk = |label: &str, size: u64| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size,
                    usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                })
            };
            let aov = mk("probe aov", n * 16);
            let id = mk("probe ids", n * 4);
            let counters = cost.then(|| mk("probe counters", n * 32));
            let bind_group = self.bind_group(
                device,
                &kernel,
                scene,
                None,
                Some(ProbeBuffers {
                    rays: &ray_buf,
                    aov: &aov,
                    ids: &id,
                    counters: counters.as_ref(),
                }),
                false,
            )?;
            let counters_read = counters
                .as_ref()
                .map(|_| readback_buffer(device, "probe counters readback", n * 32));
            let aov_read = readback_buffer(device, "probe aov readback", n * 16);
            let id_read = readback_buffer(device, "probe id readback", n * 4);
            let mut enc = device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(&kernel.pipeline);
                pass.set_bind_group(0, &bind_group, &[]);
                pass.dispatch_workgroups((n as u32).div_ceil(wx), 1, 1);
            }
            queue.write_buffer(&self.status, 0, &[0u8; 16]);
            enc.copy_buffer_to_buffer(&aov, 0, &aov_read, 0, n * 16);
            enc.copy_buffer_to_buffer(&id, 0, &id_read, 0, n * 4);
            if let (Some(c), Some(r)) = (&counters, &counters_read) {
                enc.copy_buffer_to_buffer(c, 0, r, 0, n * 32);
            }
            queue.submit([enc.finish()]);
            aovs.extend_from_slice(bytemuck::cast_slice(&read_buffer(
                device,
                &aov_read,
                "reading probe hits",
            )?));
            ids.extend_from_slice(bytemuck::cast_slice(&read_buffer(
                device,
                &id_read,
                "reading probe hits",
            )?));
            if let Some(r) = &counters_read {
                let raw = read_buffer(device, r, "reading probe counters")?;
                let words: &[[u32; 4]] = bytemuck::cast_slice(&raw);
                costs.extend(words.iter().step_by(2));
            }
            self.probe_unfinished += self.read_status(device, queue)?.0;
        }
        let scale = scene.prepared.accel.scale;
        if scale != 1.0 {
            for a in &mut aovs {
                a.t = (a.t as f64 / scale) as f32;
            }
        }
        Ok((aovs, ids, costs))
    }
}

/// Per probe ray: normal and t, primitive index, and (when asked for) the traversal counters
/// (steps, primitive tests, deepest stack, refused pushes).
pub type ProbeOutput = (Vec<GpuAov>, Vec<u32>, Vec<[u32; 4]>);

/// The buffers of one probe dispatch.
struct ProbeBuffers<'a> {
    rays: &'a wgpu::Buffer,
    aov: &'a wgpu::Buffer,
    ids: &'a wgpu::Buffer,
    /// Two `vec4<u32>` of counters per ray, when the traversal cost is asked for.
    counters: Option<&'a wgpu::Buffer>,
}

/// One dispatch of a frame: a record of the tile buffer, cast or filled.
struct Dispatch {
    record: u32,
    fill: bool,
    size: [u32; 2],
    /// Packet kernels' casts: the workgroups listed for it in the cast-block buffer, from its
    /// record's `blocks_at` (dispatched as a row of that many).
    listed: Option<u32>,
}

/// A frame's dispatches, a list per tile (each tile one timed pass).
struct Tiles<'a> {
    jobs: &'a [Vec<Dispatch>],
    resume_record: u32,
    edge: u32,
    /// Pixels outside the cast rectangle, filled or cleared, and those of workgroups left out.
    culled: u64,
    /// The colour the whole image is cleared to before the casts, where the culled pixels are
    /// cleared rather than filled by `fill_rays`.
    clear: Option<wgpu::Color>,
}

impl Tiles<'_> {
    /// The frame's timestamp queries: two a tile, and two for the clear.
    fn queries(&self) -> u32 {
        2 * self.jobs.len() as u32 + 2 * self.clear.is_some() as u32
    }
}

/// The colour `fill_rays` writes (cast.wgsl finish_pixel for a miss; kept in sync with it): the
/// background in shaded kernels, black otherwise, clamped as the kernel clamps it, alpha 1. Not
/// for the cost view, whose misses are coloured by their counts (its frames cull nothing).
fn miss_color(
    flags: &std::collections::BTreeSet<&'static str>,
    background: [f32; 3],
) -> wgpu::Color {
    let c = if flags.contains("SHADED") {
        background.map(|v| f64::from(v.clamp(0.0, 1.0)))
    } else {
        [0.0; 3]
    };
    wgpu::Color {
        r: c[0],
        g: c[1],
        b: c[2],
        a: 1.0,
    }
}

/// The pixels `[x0, y0, x1, y1)` whose camera rays may meet the box `bounds` (in the frame of
/// `eye`), or `None` where that cannot be told (the box reaches behind the eye's plane, or the
/// camera is degenerate). Every other pixel's ray misses the box, and so the structure inside
/// it: the renderer fills those pixels as misses without casting them (`fill_rays` where the
/// target has AOVs, a clear of the image to the miss colour where it has none), which on
/// llvmpipe saves a whole step of the walk per ray (README, Benchmarks).
///
/// The ray through pixel (x, y) has the direction `towards + u·right + v·up` with
/// u = 2(x + ½)/w − 1 and v = 1 − 2(y + ½)/h (shaders/cast.wgsl camera_dir). Each corner of the
/// box, written as s·(towards + u·right + v·up) from the eye, gives its (u, v); with every corner
/// in front of the eye (s > 0) the box's picture lies inside the rectangle of theirs, which is
/// widened by 2 pixels each way so that no rounding of the f32 rays or boxes can lose a pixel.
/// A box wholly behind the eye's plane gives the empty rectangle.
pub fn cull_rect(
    bounds: &Aabb,
    eye: DVec3,
    cam: &CameraFrame,
    width: u32,
    height: u32,
) -> Option<[u32; 4]> {
    let m = glam::DMat3::from_cols(cam.towards, cam.right, cam.up);
    let det = m.determinant();
    let scale = cam.towards.length() * cam.right.length() * cam.up.length();
    if !det.is_finite() || det.abs() <= 1e-12 * scale {
        return None;
    }
    let inv = m.inverse();
    // Outward by a millionth of the box's size and position, for the f32 rounding of the
    // primitives packed inside it.
    let pad = 1e-6 * (bounds.max - bounds.min + bounds.min.abs().max(bounds.max.abs()));
    let (lo, hi) = (bounds.min - pad, bounds.max + pad);
    let (mut u0, mut u1, mut v0, mut v1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let (mut front, mut behind) = (0, 0);
    for i in 0..8 {
        let c = DVec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        );
        let rel = c - eye;
        let q = inv * rel;
        let eps = 1e-9 * rel.length();
        if q.x > eps {
            front += 1;
            u0 = u0.min(q.y / q.x);
            u1 = u1.max(q.y / q.x);
            v0 = v0.min(q.z / q.x);
            v1 = v1.max(q.z / q.x);
        } else if q.x < -eps {
            behind += 1;
        }
    }
    if behind == 8 {
        return Some([0, 0, 0, 0]);
    }
    if front < 8 || !(u0.is_finite() && u1.is_finite() && v0.is_finite() && v1.is_finite()) {
        return None;
    }
    let (w, h) = (width as f64, height as f64);
    // Pixel coordinates of (u, v): x = (u + 1)·w/2 − ½, y = (1 − v)·h/2 − ½.
    let clamp = |p: f64, n: f64| p.clamp(0.0, n) as u32;
    let x0 = clamp(((u0 + 1.0) * w / 2.0 - 0.5).floor() - 2.0, w);
    let x1 = clamp(((u1 + 1.0) * w / 2.0 - 0.5).ceil() + 3.0, w);
    let y0 = clamp(((1.0 - v1) * h / 2.0 - 0.5).floor() - 2.0, h);
    let y1 = clamp(((1.0 - v0) * h / 2.0 - 0.5).ceil() + 3.0, h);
    Some([x0, y0, x1, y1])
}

/// Distances from `eye` to the nearest and farthest points of the scene's bounds, for the depth
/// view.
pub fn depth_range(p: &Prepared, eye: DVec3) -> (f64, f64) {
    let b = p.bounds;
    if b.is_empty() {
        // Planes only: no scale to go by.
        return (0.0, 100.0);
    }
    let nearest = eye.clamp(b.min, b.max);
    let near = (nearest - eye).length();
    let mut far: f64 = 0.0;
    for i in 0..8 {
        let c = DVec3::new(
            if i & 1 == 0 { b.min.x } else { b.max.x },
            if i & 2 == 0 { b.min.y } else { b.max.y },
            if i & 4 == 0 { b.min.z } else { b.max.z },
        );
        far = far.max((c - eye).length());
    }
    (near, far.max(near * 1.0001 + 1e-12))
}
