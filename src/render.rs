//! Rendering a loaded scene end to end: build the structure and pack, upload, cast, read back. The command line, the
//! benchmarks and the tests all go through [`Caster`].

use crate::Methods;
use crate::accel::{AccelChoice, BuildParams};
use crate::error::Error;
use crate::gpu::GpuError;
use crate::gpu::kernel::ShadeMode;
use crate::gpu::pack::Prepared;
use crate::gpu::renderer::{
    DEFAULT_TILE, FrameParams, FrameTiming, GpuScene, Readback, Renderer, Target,
};
use crate::scene::{Camera, Scene};

/// How to render.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// A camera to use instead of the scene's.
    pub camera: Option<Camera>,
    /// Colouring.
    pub shade: ShadeMode,
    /// Intersection routines.
    pub methods: Methods,
    /// Whether to produce t, normal and primitive index per pixel.
    pub aov: bool,
    /// Whether to count traversal steps and primitive tests per pixel (a counting kernel).
    pub counters: bool,
    /// Tile edge in pixels.
    pub tile: u32,
    /// Traversal cost shown as full red in the cost view.
    pub cost_scale: f32,
    /// Whether the shaded mode casts shadow rays (`--shadows`).
    pub shadows: bool,
    /// How camera rays walk the BVH (`--walk`): the same image either way.
    pub walk: crate::gpu::Walk,
    /// Whether pixels that cannot see the structure's bounds are filled without a cast
    /// ([`crate::gpu::renderer::cull_rect`]; `--no-cull` turns it off): the same image either way.
    pub cull: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            width: 800,
            height: 600,
            camera: None,
            shade: ShadeMode::Shaded,
            methods: Methods::default(),
            aov: false,
            counters: false,
            tile: DEFAULT_TILE,
            cost_scale: 100.0,
            shadows: true,
            walk: crate::gpu::Walk::Auto,
            cull: true,
        }
    }
}

/// A rendered frame and what it took.
pub struct Rendered {
    /// The pixels.
    pub readback: Readback,
    /// GPU time and how it was measured.
    pub timing: FrameTiming,
    /// Name of the kernel that cast it.
    pub kernel: String,
    /// Compile time of that kernel, including its first (empty) dispatch.
    pub compile_ms: f64,
}

/// A scene uploaded to a device, ready to be cast as often as needed.
pub struct Caster {
    /// The scene's buffers (and the prepared CPU side).
    pub scene: GpuScene,
    /// Kernels and per-frame buffers.
    pub renderer: Renderer,
}

impl Caster {
    /// Build a BVH, pack and upload the scene.
    pub fn new(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &Scene,
    ) -> Result<Caster, GpuError> {
        let prepared = Prepared::new(scene);
        Self::from_prepared(device, queue, prepared)
    }

    /// Build the chosen acceleration structure, pack and upload the scene.
    pub fn with_accel(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &Scene,
        choice: AccelChoice,
        params: &BuildParams,
    ) -> Result<Caster, GpuError> {
        let prepared = Prepared::with_accel(scene, choice, params);
        Self::from_prepared(device, queue, prepared)
    }

    /// Upload an already prepared scene.
    pub fn from_prepared(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        prepared: Prepared,
    ) -> Result<Caster, GpuError> {
        Ok(Caster {
            scene: GpuScene::upload(device, prepared)?,
            renderer: Renderer::new(device, queue),
        })
    }

    /// The frame parameters for `opts`.
    pub fn params(&self, scene: &Scene, opts: &RenderOptions) -> FrameParams {
        let camera = opts.camera.unwrap_or(scene.camera);
        FrameParams {
            camera: camera.frame(opts.width, opts.height),
            shade: opts.shade,
            methods: opts.methods,
            background: scene.background,
            cost_scale: opts.cost_scale,
            tile: opts.tile,
            shadows: opts.shadows,
            walk: opts.walk,
            cull: opts.cull,
        }
    }

    /// Cast into a new target of the options' size and read it back.
    pub fn render(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &Scene,
        opts: &RenderOptions,
    ) -> Result<Rendered, GpuError> {
        let mut target = Target::new(device, opts.width, opts.height, opts.aov)?;
        if opts.counters {
            target = target.with_counters(device)?;
        }
        let params = self.params(scene, opts);
        let kernel = self
            .renderer
            .cast_kernel(device, &self.scene, &target, &params)?;
        let timing = self
            .renderer
            .cast(device, queue, &self.scene, &target, &params)?;
        let mut readback = self.renderer.read_back(device, queue, &target)?;
        // Distances come back in the structure's frame; a scaled frame's t is t · scale.
        let scale = self.scene.prepared.accel.scale;
        if scale != 1.0
            && let Some(aov) = readback.aov.as_mut()
        {
            for a in aov {
                a.t = (a.t as f64 / scale) as f32;
            }
        }
        Ok(Rendered {
            readback,
            timing,
            kernel: kernel.name.clone(),
            compile_ms: *kernel.compile_ms.lock().unwrap_or_else(|p| p.into_inner()),
        })
    }
}

/// Load-free convenience: prepare, upload and render `scene` once.
pub fn render_scene(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    scene: &Scene,
    opts: &RenderOptions,
) -> Result<Rendered, Error> {
    let mut caster = Caster::new(device, queue, scene)?;
    Ok(caster.render(device, queue, scene, opts)?)
}
