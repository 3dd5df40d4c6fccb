//! The GPU side: device creation (in one place), buffers, kernels and the renderer.
//!
//! [`Gpu::new`] is the only place that picks an adapter and creates a device. Everything else
//! takes `&wgpu::Device` and `&wgpu::Queue`, so the command line, the viewer and the tests run
//! the very same render path.

pub mod entry;
pub mod kernel;
pub mod layout;
pub mod pack;
pub mod renderer;

use std::sync::{Arc, Mutex};

/// What can go wrong on the GPU side.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No adapter at all.
    #[error(
        "no GPU adapter found{detail}. Install a Vulkan driver: on Debian/Ubuntu \
         `apt-get install mesa-vulkan-drivers` gives lavapipe, Mesa's software Vulkan; \
         with a real GPU, install its vendor driver"
    )]
    NoAdapter {
        /// More about what was tried.
        detail: String,
    },
    /// The adapter refused the device.
    #[error("the GPU adapter `{adapter}` refused to create a device: {message}")]
    RequestDevice {
        /// Adapter name.
        adapter: String,
        /// wgpu's message.
        message: String,
    },
    /// A buffer larger than the adapter allows.
    #[error(
        "the scene's {what} needs {need} bytes, more than this adapter's {limit_name} ({limit} bytes)"
    )]
    TooLarge {
        /// Which buffer.
        what: String,
        /// Its size.
        need: u64,
        /// Which limit it breaks.
        limit_name: &'static str,
        /// The limit.
        limit: u64,
    },
    /// A BVH beyond what the GPU walk addresses: it carries a pending node or leaf as one word,
    /// 24 bits of node or slot index and 8 of leaf size (shaders/accel/bvh.wgsl `bvh_item`).
    #[error("the scene's BVH has {need} {what}, more than the {limit} its GPU walk can address")]
    BvhTooLarge {
        /// What there are too many of.
        what: &'static str,
        /// How many.
        need: u64,
        /// The most the walk takes.
        limit: u64,
    },
    /// The device ran out of memory.
    #[error("the GPU ran out of memory while {during}: {message}")]
    OutOfMemory {
        /// What was being done.
        during: String,
        /// wgpu's message.
        message: String,
    },
    /// The device was lost (driver reset, watchdog, unplugged).
    #[error("the GPU device was lost: {0}")]
    DeviceLost(String),
    /// wgpu rejected something pinhole did: a bug in pinhole.
    #[error("GPU validation error (a bug in pinhole, please report it): {0}")]
    Validation(String),
    /// A kernel failed to assemble or compile.
    #[error("kernel `{kernel}`: {message}")]
    Shader {
        /// The kernel's name.
        kernel: String,
        /// The compiler's message.
        message: String,
    },
    /// Waiting for the GPU failed or timed out.
    #[error("waiting for the GPU failed: {0}")]
    Poll(String),
}

/// Errors wgpu reports outside error scopes, collected instead of panicking (wgpu's default).
#[derive(Clone, Default)]
pub struct ErrorSink {
    errors: Arc<Mutex<Vec<wgpu::Error>>>,
    lost: Arc<Mutex<Option<String>>>,
}

impl ErrorSink {
    /// Route `device`'s uncaptured errors and device loss here.
    pub fn install(device: &wgpu::Device) -> ErrorSink {
        let sink = ErrorSink::default();
        let errors = sink.errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            log::error!("wgpu: {e}");
            errors.lock().unwrap_or_else(|p| p.into_inner()).push(e);
        }));
        let lost = sink.lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            // Dropping the device on exit reports `Destroyed`; that is no loss.
            if reason != wgpu::DeviceLostReason::Destroyed {
                *lost.lock().unwrap_or_else(|p| p.into_inner()) =
                    Some(format!("{reason:?}: {message}"));
            }
        });
        sink
    }

    /// The first error reported since the last check, as a [`GpuError`].
    pub fn check(&self, during: &str) -> Result<(), GpuError> {
        if let Some(lost) = self.lost.lock().unwrap_or_else(|p| p.into_inner()).clone() {
            return Err(GpuError::DeviceLost(lost));
        }
        let mut errors = self.errors.lock().unwrap_or_else(|p| p.into_inner());
        match errors.drain(..).next() {
            None => Ok(()),
            Some(e) => Err(classify(e, during)),
        }
    }
}

/// A wgpu error as a [`GpuError`].
pub fn classify(e: wgpu::Error, during: &str) -> GpuError {
    match e {
        wgpu::Error::OutOfMemory { .. } => GpuError::OutOfMemory {
            during: during.into(),
            message: e.to_string(),
        },
        other => GpuError::Validation(format!("while {during}: {other}")),
    }
}

/// A device, its queue and what pinhole knows about them.
pub struct Gpu {
    /// The instance the adapter came from.
    pub instance: wgpu::Instance,
    /// The adapter.
    pub adapter: wgpu::Adapter,
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's description.
    pub info: wgpu::AdapterInfo,
    /// Errors reported outside scopes.
    pub errors: ErrorSink,
}

fn rank(info: &wgpu::AdapterInfo) -> (u8, u8) {
    let device = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    };
    let backend = match info.backend {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        _ => 1,
    };
    (device, backend)
}

impl Gpu {
    /// Pick the best adapter (a discrete GPU over an integrated one over a software one, native
    /// APIs over GL) and create a device with every limit it offers and timestamp queries where it
    /// has them. `PINHOLE_ADAPTER` (a substring of the adapter name) picks one by name;
    /// `WGPU_BACKEND` restricts the backends.
    pub fn new() -> Result<Gpu, GpuError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        let names: Vec<String> = adapters
            .iter()
            .map(|a| {
                let i = a.get_info();
                format!("{} ({:?}, {:?})", i.name, i.backend, i.device_type)
            })
            .collect();
        adapters.sort_by_key(|a| rank(&a.get_info()));
        let adapter = match std::env::var("PINHOLE_ADAPTER") {
            Ok(want) => {
                let want = want.to_lowercase();
                adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&want))
                    .ok_or_else(|| GpuError::NoAdapter {
                        detail: format!(
                            " matching PINHOLE_ADAPTER={want} (adapters: {})",
                            if names.is_empty() {
                                "none".into()
                            } else {
                                names.join("; ")
                            }
                        ),
                    })?
            }
            Err(_) => adapters
                .into_iter()
                .next()
                .ok_or_else(|| GpuError::NoAdapter {
                    detail: String::new(),
                })?,
        };
        Self::from_adapter(instance, adapter)
    }

    /// Create the device on a chosen adapter.
    pub fn from_adapter(instance: wgpu::Instance, adapter: wgpu::Adapter) -> Result<Gpu, GpuError> {
        let info = adapter.get_info();
        let (device, queue) =
            pollster::block_on(adapter.request_device(&Self::device_descriptor(&adapter)))
                .map_err(|e| GpuError::RequestDevice {
                    adapter: info.name.clone(),
                    message: e.to_string(),
                })?;
        let errors = ErrorSink::install(&device);
        Ok(Gpu {
            instance,
            adapter,
            device,
            queue,
            info,
            errors,
        })
    }

    /// What pinhole asks of a device: the adapter's own limits (big scenes need big storage
    /// buffers, mixed scenes many of them) and timestamps where available.
    pub fn device_descriptor(adapter: &wgpu::Adapter) -> wgpu::DeviceDescriptor<'static> {
        // Subgroups for the BVH's packet walk (kernel.rs `KernelSpec::packet`).
        let wanted = wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SUBGROUP;
        wgpu::DeviceDescriptor {
            label: Some("pinhole"),
            required_features: adapter.features() & wanted,
            required_limits: adapter.limits(),
            ..Default::default()
        }
    }

    /// A one-line description of the adapter.
    pub fn adapter_name(&self) -> String {
        describe(&self.info)
    }
}

/// Whether the packet walk pays for a cast of `pixels` rays into a structure of `primitives`:
/// where the image has at least one pixel for every 64 primitives. The packet visits the union
/// of its 8 rays' nodes, which pays where neighbouring rays meet the same nodes, that is where
/// primitives are not much smaller than pixels; the ratio of pixels to primitives is the proxy
/// for that. Since the packet walk's loops are while-while (shaders/accel/bvh.wgsl
/// `bvh_packet`), it wins down to very small images: callgrind, kernel instructions packet
/// against per ray (`--shadows off`; README, *Benchmarks*, *While-while*): bunny (69,451
/// triangles) −5 % at 64×64 (0.059 pixels a primitive), −15 % at 96×96, −20 % at 128×128;
/// dragon (871,414) −8 % at 128×128 (one pixel for 53 primitives), and +7 % at 64×64 (one for
/// 213), where the rays of a packet share too few nodes.
pub fn packet_pays(pixels: u64, primitives: u64) -> bool {
    64 * pixels >= primitives
}

/// How a cast walks the BVH: a ray per invocation, or the rays of a subgroup together
/// ([`kernel::KernelSpec::packet`]), one or two a lane ([`kernel::KernelSpec::packet_pair`]).
/// All give the same image, bit for bit, with the watertight triangle test; with the lecture's
/// (not watertight), a ray through an edge two triangles share may take either, in the order
/// the walk meets them (one pixel of the bunny's 400×300, per-ray against packets).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Walk {
    /// The packet walk where the image has at least one pixel for every 64 primitives
    /// ([`packet_pays`]) and the device has subgroups, two rays a lane where [`packet_pair`]
    /// says so; the environment's `PINHOLE_PACKET=0` or `=1` forces the packet walk off or on,
    /// and `=single` one ray a lane (for A/B runs of commands that do not take `--walk`).
    #[default]
    Auto,
    /// One ray per invocation.
    PerRay,
    /// A subgroup's rays together, one a lane, at any image size (where the device has
    /// subgroups).
    Packet,
    /// A subgroup's rays together, two a lane, at any image size (where the device has
    /// subgroups of at most 32 lanes; triangle-only scenes; else as `Packet`).
    Pair,
}

/// Whether a cast of `pixels` rays into a structure of `primitives` walks the BVH a subgroup at
/// a time on this device.
pub fn packet_walk(device: &wgpu::Device, pixels: u64, primitives: u64, walk: Walk) -> bool {
    if !device.features().contains(wgpu::Features::SUBGROUP) {
        return false;
    }
    match walk {
        Walk::PerRay => false,
        Walk::Packet | Walk::Pair => true,
        Walk::Auto => match std::env::var("PINHOLE_PACKET").as_deref() {
            Ok("0") => false,
            Ok("1" | "lanes") => true,
            _ => packet_pays(pixels, primitives),
        },
    }
}

/// Whether a packet walk casts two rays a lane ([`kernel::KernelSpec::packet_pair`]), so that
/// a subgroup of 8 walks 16: [`Walk::Pair`] where the subgroups have at most 32 lanes, or with
/// [`Walk::Auto`] where they have exactly 8 (llvmpipe's, [`packet_words`], which
/// `PINHOLE_PACKET=lanes` turns off), the image has at least a pixel a primitive
/// ([`pair_pays`]), and the environment does not say `PINHOLE_PACKET=single` (one ray a lane,
/// for A/B runs).
///
/// The pair's workgroup covers 8×16 pixels, and every subgroup must lie in one 8×8 block of
/// the block entries (`shaders/cast.wgsl` `cast_pair`), which a subgroup of 64 lanes (the
/// whole workgroup) would not; there a forced pair walks one ray a lane.
pub fn packet_pair(device: &wgpu::Device, pixels: u64, primitives: u64, walk: Walk) -> bool {
    match walk {
        Walk::Pair => device.adapter_info().subgroup_max_size <= 32,
        Walk::Auto => {
            packet_words(device)
                && pair_pays(pixels, primitives)
                && std::env::var("PINHOLE_PACKET").map_or(true, |v| v != "single")
        }
        Walk::PerRay | Walk::Packet => false,
    }
}

/// Whether two rays a lane pay on llvmpipe: on its 8-lane SIMD the packet walk's fetches,
/// votes and stack cost more than its box tests, and a pair pays them once for 16 rays, but it
/// visits the union of both halves' nodes, which grows as rays meet fewer of the same nodes.
/// callgrind, kernel instructions two rays a lane against one (`--shadows off`; README, *Two
/// rays a lane*): bunny (69,451 triangles) +5.5 % at 128×128 (0.24 pixels a primitive), +0.3 %
/// at 192×192 (0.53), −5.4 % at 256×256 (0.94), −23 % at 1920×1080; dragon (871,414) +6 % at
/// 256×256, +0.8 % at 640×360 (0.26), −11 % at 1280×720 (1.06), −17 % at 1920×1080. The pair's
/// kernel also takes about 0.6 G more of LLVM's instructions to compile (2.3 G with shadows),
/// so it starts at one pixel a primitive, past the break-even.
pub fn pair_pays(pixels: u64, primitives: u64) -> bool {
    pixels >= primitives
}

/// Whether the packet walk shares its work between the lanes as llvmpipe wants it
/// ([`kernel::KernelSpec::packet_words`]): each lane reads a pair of the words of each
/// iteration's fetch (a pair of nodes, or a triangle), and the votes are summed from the 8
/// lanes by broadcasts. Both need subgroups of exactly 8 lanes (llvmpipe's, on 256-bit SIMD);
/// `PINHOLE_PACKET=lanes` turns it off (each lane reads the whole fetch, and the votes are one
/// `subgroupAdd`, as on any other device), for comparison.
pub fn packet_words(device: &wgpu::Device) -> bool {
    let info = device.adapter_info();
    info.subgroup_min_size == 8
        && info.subgroup_max_size == 8
        && std::env::var("PINHOLE_PACKET").map_or(true, |v| v != "lanes")
}

/// "name (backend, driver info)".
pub fn describe(info: &wgpu::AdapterInfo) -> String {
    let driver = [info.driver.as_str(), info.driver_info.as_str()]
        .iter()
        .filter(|s| !s.is_empty())
        .copied()
        .collect::<Vec<_>>()
        .join(" ");
    if driver.is_empty() {
        format!("{} ({:?})", info.name, info.backend)
    } else {
        format!("{} ({:?}, {driver})", info.name, info.backend)
    }
}
