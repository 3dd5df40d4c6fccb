//! The fly-through window, `pinhole view`: an eframe app whose 3D area is cast by the very
//! [`Caster`] and [`Renderer::cast`](crate::gpu::renderer::Renderer::cast) that `pinhole render`
//! uses, into a [`Target`] that egui shows as a texture.
//!
//! The device comes from [`Gpu::new`] and is handed to eframe as an existing wgpu setup, so the
//! window, the command line and the tests all create their device in one place. Nothing is cast
//! while nothing changes: a frame is cast only when the camera, the image size, the shading, the
//! intersection methods or the scene differ from the last cast, and repaints are requested only
//! while keys are held or the mouse drags.
//!
//! The kernel writes display-referred (sRGB-encoded) bytes into an `Rgba8Unorm` texture. egui
//! 0.37 expects exactly that of a user texture: its shader treats sampled values as gamma-space
//! and prefers a non-sRGB framebuffer (or decodes to linear before an sRGB one encodes back), so
//! the texture is sampled through its plain `Rgba8Unorm` view. Sampling through the sRGB view
//! would decode the bytes to linear and show the picture too dark. Dithering is turned off: the
//! picture is already 8-bit, and egui's dither noise is the only thing that could move a byte.

pub mod camera;
pub mod path;

use crate::Methods;
use crate::accel::{AccelChoice, AccelKind, BuildParams};
use crate::bench::median;
use crate::geom::{SphereMethod, TriangleMethod};
use crate::gpu::kernel::ShadeMode;
use crate::gpu::pack::Prepared;
use crate::gpu::renderer::{DEFAULT_TILE, FrameTiming, Target};
use crate::gpu::{Gpu, GpuError};
use crate::precision::Precision;
use crate::render::{Caster, RenderOptions};
use crate::scene::{Camera, Kind, Scene};
use anyhow::{Context as _, anyhow, bail};
use camera::{FlyCamera, FlyInput};
use eframe::egui_wgpu::{RenderState, WgpuSetup, WgpuSetupExisting, wgpu};
use egui::{Color32, Key, PointerButton, Rect, Sense, pos2};
use path::CameraPath;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Casts kept for the frame-time plot.
const HISTORY: usize = 240;

/// Frames the scripted mode lets pass with nothing changing before its screenshot: they must
/// cast nothing, which is how the scripted mode checks that idle means no GPU work.
const IDLE_FRAMES: u32 = 3;

/// Frames the scripted mode waits for the window to settle (or reach `--view-size`).
const SETTLE_LIMIT: u32 = 600;

/// Frames the scripted mode waits for the screenshot to come back.
const SCREENSHOT_LIMIT: u32 = 120;

/// How to open the viewer.
#[derive(Clone, Debug)]
pub struct ViewOptions {
    /// A camera to start at (and return to with Home) instead of the scene's.
    pub camera: Option<Camera>,
    /// Inner window size in points.
    pub window: (u32, u32),
    /// Size the window so that the 3D area is exactly this many physical pixels.
    pub view_size: Option<(u32, u32)>,
    /// Colouring to start with.
    pub shade: ShadeMode,
    /// Intersection routines to start with.
    pub methods: Methods,
    /// Whether the shaded view casts shadow rays.
    pub shadows: bool,
    /// Acceleration structure to start with (the panel switches it).
    pub accel: AccelChoice,
    /// Build parameters of every structure the window builds.
    pub accel_params: BuildParams,
    /// Precision strategy to start with (the panel switches it); with `local` the scene is
    /// rebuilt around the eye whenever it has flown away from where the build put it.
    pub precision: Precision,
    /// How far the scene was moved after loading (`--offset`), for the `pinhole render`
    /// command the window copies.
    pub offset: Option<glam::DVec3>,
    /// Resolution scale: the image is cast at this fraction of the 3D area and scaled up.
    pub scale: f32,
    /// Print every cast's GPU and wall time (and the medians when a script ends) on stdout.
    pub print_frame_times: bool,
    /// Scripted mode, for tests, CI and measurements.
    pub script: Option<Script>,
}

impl Default for ViewOptions {
    fn default() -> Self {
        ViewOptions {
            camera: None,
            window: (1280, 800),
            view_size: None,
            shade: ShadeMode::Shaded,
            accel: AccelChoice::default(),
            accel_params: BuildParams::default(),
            precision: Precision::default(),
            offset: None,
            methods: Methods::default(),
            shadows: true,
            scale: 1.0,
            print_frame_times: false,
            script: None,
        }
    }
}

/// Scripted mode: cast `frames` frames (along `path`, if any), wait a few idle frames, save a
/// screenshot of the whole window, and close.
#[derive(Clone, Debug, Default)]
pub struct Script {
    /// Frames to cast; each scripted frame casts, whether or not the camera moved.
    pub frames: u32,
    /// Where to save the screenshot of the window (PNG).
    pub screenshot: Option<PathBuf>,
    /// Where to write where the 3D area sits in the screenshot and what it shows (JSON).
    pub layout: Option<PathBuf>,
    /// The camera of each frame.
    pub path: Option<CameraPath>,
    /// After the frames, open this scene as if it had been typed into the path field, so that
    /// the screenshot shows how loading it went (the new scene, or the error over the old one).
    pub open: Option<PathBuf>,
}

/// How far (as a fraction of its distance to the scene) the eye may fly from the origin of a
/// `local` build before the scene is rebuilt around it.
pub const LOCAL_REBUILD_FRACTION: f64 = 0.25;

/// How many times a lost device is replaced before the viewer gives up.
const MAX_DEVICE_LOSSES: u32 = 2;

/// Fault injection for the test of device loss: destroy the device before this many casts
/// (in the first window only, so that the replacement device survives).
const LOSE_DEVICE_ENV: &str = "PINHOLE_VIEWER_LOSE_DEVICE_AFTER";

/// Open the window on `scene` and run until it is closed (or the script ends).
///
/// Fails before any window opens if the GPU or the scene's upload fails; in scripted mode, fails
/// when the script cannot finish. A lost device closes the window; the viewer then creates a new
/// device and reopens it where it was (a script starts over), twice at most.
pub fn run(mut scene: Scene, mut opts: ViewOptions) -> anyhow::Result<()> {
    let scripted = opts.script.is_some();
    let mut restart = Restart::default();
    loop {
        let gpu = Gpu::new()?;
        log::info!("viewer on {}", gpu.adapter_name());
        let eye = restart
            .fly
            .as_ref()
            .map_or(opts.camera.unwrap_or(scene.camera).eye, |f| f.camera().eye);
        let caster = Caster::from_prepared(
            &gpu.device,
            &gpu.queue,
            Prepared::with_precision(&scene, opts.accel, &opts.accel_params, opts.precision, eye),
        )?;
        gpu.errors.check("uploading the scene")?;
        let outcome: Outcome = Arc::default();

        let mut native = eframe::NativeOptions {
            viewport: egui::ViewportBuilder::default()
                .with_inner_size([opts.window.0 as f32, opts.window.1 as f32])
                .with_title(title(&scene.path)),
            persist_window: false,
            dithering: false,
            ..Default::default()
        };
        native.wgpu_options.wgpu_setup = WgpuSetup::Existing(WgpuSetupExisting {
            instance: gpu.instance.clone(),
            adapter: gpu.adapter.clone(),
            device: gpu.device.clone(),
            queue: gpu.queue.clone(),
        });

        let app_outcome = outcome.clone();
        let app_opts = opts.clone();
        let app_restart = std::mem::take(&mut restart);
        // The fallback for a device lost mid-frame when egui could not discard the frame:
        // egui-wgpu then panics filling its buffers. The panic is reported, not a crash.
        let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            eframe::run_native(
                "pinhole",
                native,
                Box::new(move |cc| {
                    let rs = cc
                        .wgpu_render_state
                        .clone()
                        .ok_or("eframe started without its wgpu renderer")?;
                    let loaded = Loaded {
                        scene,
                        caster,
                        generation: 0,
                    };
                    let viewer =
                        Viewer::new(cc, rs, gpu, loaded, app_opts, app_restart, app_outcome);
                    Ok(Box::new(viewer))
                }),
            )
        }));
        let exit = outcome.lock().unwrap_or_else(|p| p.into_inner()).take();
        match ran {
            Ok(r) => r.map_err(|e| anyhow!("could not open the viewer window: {e}"))?,
            Err(_) => match exit {
                Some(Exit::DeviceLost(r)) => bail!("{}; the window could not go on", r.message),
                _ => bail!("the viewer window failed (see the message above)"),
            },
        }
        match exit {
            Some(Exit::Done(Ok(()))) => return Ok(()),
            Some(Exit::Done(Err(message))) => bail!("{message}"),
            Some(Exit::DeviceLost(r)) => {
                let losses = r.losses + 1;
                if losses > MAX_DEVICE_LOSSES {
                    bail!(
                        "{} (a new device was lost {MAX_DEVICE_LOSSES} times; giving up)",
                        r.message
                    );
                }
                eprintln!(
                    "{}; creating a new device and reopening the window",
                    r.message
                );
                scene = r.scene;
                opts.shade = r.shade;
                opts.methods = r.methods;
                opts.accel = r.accel;
                opts.scale = r.scale;
                restart = Restart {
                    fly: Some(r.fly),
                    cost_scale: Some(r.cost_scale),
                    notice: Some(format!("recovered from a lost device: {}", r.message)),
                    losses,
                };
            }
            None if scripted => bail!("the window was closed before the scripted frames were done"),
            None => return Ok(()),
        }
    }
}

/// What carries over into a window reopened on a new device.
#[derive(Default)]
struct Restart {
    fly: Option<FlyCamera>,
    cost_scale: Option<f32>,
    notice: Option<String>,
    losses: u32,
}

/// Where the window was when its device was lost.
struct Resume {
    message: String,
    scene: Scene,
    fly: FlyCamera,
    shade: ShadeMode,
    methods: Methods,
    accel: AccelChoice,
    scale: f32,
    cost_scale: f32,
    losses: u32,
}

/// Why a window closed.
enum Exit {
    /// The user closed it, or the script ended.
    Done(Result<(), String>),
    /// The device was lost; reopen on a new one.
    DeviceLost(Box<Resume>),
}

fn title(path: &Path) -> String {
    format!("pinhole view — {}", path.display())
}

type Outcome = Arc<Mutex<Option<Exit>>>;

/// A scene on the device.
struct Loaded {
    scene: Scene,
    caster: Caster,
    /// Changes with every scene, so that a new scene recasts even from the same camera.
    generation: u64,
}

/// Everything a cast depends on: when none of it changed, nothing is cast.
#[derive(Clone, Copy, Debug, PartialEq)]
struct CastKey {
    camera: Camera,
    width: u32,
    height: u32,
    shade: ShadeMode,
    methods: Methods,
    cost_scale: f32,
    generation: u64,
}

/// A finished cast.
#[derive(Clone, Copy, Debug)]
struct CastRecord {
    index: u64,
    key: CastKey,
    timing: FrameTiming,
    /// Wall time since the previous cast began: the frame interval while flying (cast, egui's
    /// own painting and presenting), unless the window sat idle in between.
    interval_ms: Option<f64>,
}

impl CastRecord {
    fn mrays_per_s(&self) -> f64 {
        let rays = self.key.width as f64 * self.key.height as f64;
        rays / (self.timing.gpu_ms * 1e-3) / 1e6
    }
}

/// The image egui shows, and its texture id.
struct View {
    target: Target,
    texture: egui::TextureId,
    filter: wgpu::FilterMode,
}

/// A rectangle of whole physical pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct PixelRect {
    x: u32,
    y: u32,
    width: u32,
    height: u32,
}

impl PixelRect {
    /// The whole pixels inside `rect` (in points).
    fn inside(rect: Rect, ppp: f32) -> PixelRect {
        // A hair of slack so that a rect on a pixel edge is not lost to rounding.
        let x0 = (rect.min.x * ppp - 1e-3).ceil().max(0.0);
        let y0 = (rect.min.y * ppp - 1e-3).ceil().max(0.0);
        let x1 = (rect.max.x * ppp + 1e-3).floor().max(x0);
        let y1 = (rect.max.y * ppp + 1e-3).floor().max(y0);
        PixelRect {
            x: x0 as u32,
            y: y0 as u32,
            width: (x1 - x0) as u32,
            height: (y1 - y0) as u32,
        }
    }

    fn to_points(self, ppp: f32) -> Rect {
        Rect::from_min_size(
            pos2(self.x as f32 / ppp, self.y as f32 / ppp),
            egui::vec2(self.width as f32 / ppp, self.height as f32 / ppp),
        )
    }
}

/// The cast size for a 3D area at a resolution scale.
fn render_size(area: PixelRect, scale: f32) -> (u32, u32) {
    let s = scale.clamp(0.01, 1.0) as f64;
    let f = |n: u32| ((n as f64 * s).round() as u32).max(1);
    (f(area.width), f(area.height))
}

/// What the last frame showed, for the screenshot layout.
#[derive(Clone, Copy, Debug)]
struct FrameLayout {
    ppp: f32,
    area: PixelRect,
    shown: Option<CastKey>,
}

/// A scene being read and prepared on another thread.
struct Loading {
    path: PathBuf,
    rx: mpsc::Receiver<Result<(Scene, Prepared), String>>,
    /// A rebuild of the scene on screen with another structure: the view stays where it is.
    rebuild: bool,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// Waiting for the window to reach its size and the layout to stop moving.
    Settling { frames: u32, stable: u32 },
    /// Casting scripted frames.
    Casting { done: u32 },
    /// Opening [`Script::open`]; `started` once the loader runs.
    Opening { started: bool, frames: u32 },
    /// The opened scene has arrived (and is cast this frame, if it loaded).
    Opened,
    /// Letting frames pass with nothing changing; `casts` is the cast count when idling began.
    Idle { left: u32, casts: u64 },
    /// The screenshot was asked for.
    Screenshot { waited: u32 },
    /// Done (or failed): the window is closing.
    Finished,
}

struct ScriptState {
    script: Script,
    phase: Phase,
    /// The casts of the scripted frames.
    log: Vec<CastRecord>,
    idle_casts: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ShotPurpose {
    Script,
    Button,
}

struct Viewer {
    gpu: Gpu,
    rs: RenderState,
    loaded: Loaded,
    fly: FlyCamera,
    shade: ShadeMode,
    methods: Methods,
    /// The structure selected in the panel; the scene on screen is rebuilt when it changes.
    accel: AccelChoice,
    accel_params: BuildParams,
    /// The precision strategy selected in the panel (a change rebuilds, as `accel` does).
    precision: Precision,
    offset: Option<glam::DVec3>,
    shadows: bool,
    cost_scale: f32,
    scale: f32,
    smooth_upscale: bool,
    view: Option<View>,
    /// The key of the last cast attempt, good or bad: a failed cast is not retried until
    /// something changes.
    last_key: Option<CastKey>,
    /// The key of the image on screen.
    shown: Option<CastKey>,
    history: VecDeque<CastRecord>,
    casts: u64,
    last_cast_at: Option<Instant>,
    last_move: Option<Instant>,
    cast_error: Option<String>,
    device_lost: Option<String>,
    /// Devices lost before this window (it runs on a replacement when non-zero).
    losses: u32,
    load_error: Option<String>,
    loading: Option<Loading>,
    path_field: String,
    status: Option<String>,
    shot: Arc<Mutex<Option<Arc<egui::ColorImage>>>>,
    shot_purpose: Option<ShotPurpose>,
    layout: Option<FrameLayout>,
    view_size: Option<(u32, u32)>,
    print_frame_times: bool,
    script: Option<ScriptState>,
    outcome: Outcome,
}

impl Viewer {
    fn new(
        cc: &eframe::CreationContext<'_>,
        rs: RenderState,
        gpu: Gpu,
        loaded: Loaded,
        opts: ViewOptions,
        restart: Restart,
        outcome: Outcome,
    ) -> Viewer {
        cc.egui_ctx.set_visuals(egui::Visuals::dark());
        // Room for one more pass than egui needs for itself, so that a frame in which the device
        // is found lost can always be discarded before egui paints it.
        cc.egui_ctx.options_mut(|o| {
            o.max_passes = o.max_passes.saturating_add(1);
        });
        let home = opts.camera.unwrap_or(loaded.scene.camera);
        let fly = restart
            .fly
            .unwrap_or_else(|| FlyCamera::new(home, &loaded.scene.bounds()));
        let path_field = loaded.scene.path.display().to_string();
        Viewer {
            gpu,
            rs,
            fly,
            shade: opts.shade,
            methods: opts.methods,
            accel: opts.accel,
            accel_params: opts.accel_params,
            precision: opts.precision,
            offset: opts.offset,
            shadows: opts.shadows,
            cost_scale: restart
                .cost_scale
                .unwrap_or(RenderOptions::default().cost_scale),
            scale: opts.scale.clamp(0.05, 1.0),
            smooth_upscale: true,
            view: None,
            last_key: None,
            shown: None,
            history: VecDeque::new(),
            casts: 0,
            last_cast_at: None,
            last_move: None,
            cast_error: None,
            device_lost: None,
            load_error: None,
            loading: None,
            path_field,
            status: restart.notice,
            losses: restart.losses,
            shot: Arc::default(),
            shot_purpose: None,
            layout: None,
            view_size: opts.view_size,
            print_frame_times: opts.print_frame_times,
            script: opts.script.map(|script| ScriptState {
                script,
                phase: Phase::Settling {
                    frames: 0,
                    stable: 0,
                },
                log: Vec::new(),
                idle_casts: 0,
            }),
            outcome: outcome.clone(),
            loaded,
        }
    }

    fn finish(&mut self, ctx: &egui::Context, result: Result<(), String>) {
        if let Err(e) = &result {
            log::error!("{e}");
        }
        let mut slot = self.outcome.lock().unwrap_or_else(|p| p.into_inner());
        if slot.is_none() {
            *slot = Some(Exit::Done(result));
        }
        drop(slot);
        if let Some(s) = &mut self.script {
            s.phase = Phase::Finished;
        }
        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
    }

    fn fail_script(&mut self, ctx: &egui::Context, message: String) {
        if self.script.is_some() {
            self.finish(ctx, Err(message));
        }
    }

    /// The device is gone: egui cannot paint with it either. Throw this frame away (its shapes
    /// would make egui-wgpu panic), paint nothing from now on, and close for a new device.
    fn device_lost(&mut self, ctx: &egui::Context, message: String) {
        log::error!("{message}");
        if self.device_lost.is_some() {
            return;
        }
        self.device_lost = Some(message.clone());
        ctx.request_discard("the GPU device was lost");
        let resume = Resume {
            message,
            scene: self.loaded.scene.clone(),
            fly: self.fly.clone(),
            shade: self.shade,
            methods: self.methods,
            accel: self.accel,
            scale: self.scale,
            cost_scale: self.cost_scale,
            losses: self.losses,
        };
        let mut slot = self.outcome.lock().unwrap_or_else(|p| p.into_inner());
        *slot = Some(Exit::DeviceLost(Box::new(resume)));
        drop(slot);
        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
    }

    fn filter(&self) -> wgpu::FilterMode {
        if self.scale < 1.0 && self.smooth_upscale {
            wgpu::FilterMode::Linear
        } else {
            // At scale 1 every cast pixel is one screen pixel.
            wgpu::FilterMode::Nearest
        }
    }

    /// Point egui's texture at `target` (registering it the first time).
    fn attach(&mut self, target: Target) {
        let filter = self.filter();
        let mut renderer = self.rs.renderer.write();
        let texture = match &self.view {
            Some(v) => {
                renderer.update_egui_texture_from_wgpu_texture(
                    &self.rs.device,
                    &target.color_view,
                    filter,
                    v.texture,
                );
                v.texture
            }
            None => renderer.register_native_texture(&self.rs.device, &target.color_view, filter),
        };
        drop(renderer);
        self.view = Some(View {
            target,
            texture,
            filter,
        });
    }

    fn update_filter(&mut self) {
        let filter = self.filter();
        if let Some(v) = &mut self.view
            && v.filter != filter
        {
            self.rs
                .renderer
                .write()
                .update_egui_texture_from_wgpu_texture(
                    &self.rs.device,
                    &v.target.color_view,
                    filter,
                    v.texture,
                );
            v.filter = filter;
        }
    }

    /// Cast `key` into the view's target, resizing it first if needed.
    fn cast(&mut self, key: CastKey) -> Result<FrameTiming, GpuError> {
        let resize = self
            .view
            .as_ref()
            .is_none_or(|v| v.target.width != key.width || v.target.height != key.height);
        if resize {
            let target = Target::new(&self.rs.device, key.width, key.height, false)?;
            self.attach(target);
        }
        let Some(view) = &self.view else {
            return Err(GpuError::Validation("the viewer has no target".into()));
        };
        let opts = RenderOptions {
            width: key.width,
            height: key.height,
            camera: Some(key.camera),
            shade: key.shade,
            methods: key.methods,
            aov: false,
            counters: false,
            tile: DEFAULT_TILE,
            cost_scale: key.cost_scale,
            shadows: self.shadows,
        };
        let loaded = &mut self.loaded;
        let params = loaded.caster.params(&loaded.scene, &opts);
        let timing = loaded.caster.renderer.cast(
            &self.rs.device,
            &self.rs.queue,
            &loaded.caster.scene,
            &view.target,
            &params,
        )?;
        self.gpu.errors.check("casting a frame")?;
        Ok(timing)
    }

    /// Cast if anything changed since the last cast (or `forced`); record the outcome.
    fn maybe_cast(&mut self, ctx: &egui::Context, key: CastKey, forced: bool) {
        if !forced && self.last_key == Some(key) {
            return;
        }
        self.last_key = Some(key);
        if self.losses == 0
            && std::env::var(LOSE_DEVICE_ENV)
                .ok()
                .and_then(|v| v.parse().ok())
                == Some(self.casts)
        {
            log::warn!("{LOSE_DEVICE_ENV}: destroying the device");
            self.rs.device.destroy();
        }
        let began = Instant::now();
        let interval_ms = self
            .last_cast_at
            .replace(began)
            .map(|t| began.duration_since(t).as_secs_f64() * 1e3);
        match self.cast(key) {
            Ok(timing) => {
                self.casts += 1;
                let record = CastRecord {
                    index: self.casts,
                    key,
                    timing,
                    interval_ms,
                };
                if self.print_frame_times {
                    println!(
                        "cast {:>4}: {}x{} gpu {:8.3} ms  wall {:8.3} ms  {:8.2} Mrays/s  since last cast {}",
                        record.index,
                        key.width,
                        key.height,
                        timing.gpu_ms,
                        timing.wall_ms,
                        record.mrays_per_s(),
                        interval_ms.map_or("-".into(), |t| format!("{t:.1} ms"))
                    );
                }
                self.history.push_back(record);
                while self.history.len() > HISTORY {
                    self.history.pop_front();
                }
                if let Some(s) = &mut self.script
                    && matches!(s.phase, Phase::Casting { .. })
                {
                    s.log.push(record);
                }
                self.shown = Some(key);
                self.cast_error = None;
                // The side panel was drawn before this cast; one more (cast-free) frame shows
                // its figures.
                ctx.request_repaint();
            }
            Err(e @ GpuError::DeviceLost(_)) => self.device_lost(ctx, e.to_string()),
            Err(e) => {
                let message = e.to_string();
                log::error!("{message}");
                self.cast_error = Some(message.clone());
                self.fail_script(ctx, message);
            }
        }
    }

    fn start_loading(&mut self, ctx: &egui::Context, path: PathBuf) {
        let p = path.clone();
        self.spawn_loader(ctx, path, false, move || {
            Scene::load(&p).map_err(|e| e.to_string())
        });
    }

    /// With `local` precision, rebuild around the eye once it has moved more than
    /// [`LOCAL_REBUILD_FRACTION`] of its distance to the scene away from where the build put
    /// the origin (errors grow with that distance, so they stay within a factor 1.25 of the
    /// eye-local bound); the old build stays on screen meanwhile.
    fn follow_eye(&mut self, ctx: &egui::Context) {
        if self.loading.is_some() || self.precision != Precision::Local {
            return;
        }
        let prepared = &self.loaded.caster.scene.prepared;
        let eye = self.fly.camera().eye;
        let b = prepared.bounds;
        let local = eye - prepared.origin();
        let reach = (local.clamp(b.min, b.max) - local)
            .length()
            .max(b.diagonal().length() * 1e-3);
        if !self
            .precision
            .still_serves(prepared.origin(), eye, reach, LOCAL_REBUILD_FRACTION)
        {
            self.start_rebuild(ctx);
        }
    }

    /// Rebuild the scene on screen with the selected structure, in the background.
    fn start_rebuild(&mut self, ctx: &egui::Context) {
        let scene = self.loaded.scene.clone();
        let path = scene.path.clone();
        self.spawn_loader(ctx, path, true, move || Ok(scene));
    }

    fn spawn_loader(
        &mut self,
        ctx: &egui::Context,
        path: PathBuf,
        rebuild: bool,
        scene: impl FnOnce() -> Result<Scene, String> + Send + 'static,
    ) {
        let (tx, rx) = mpsc::channel();
        let ctx = ctx.clone();
        let accel = self.accel;
        let params = self.accel_params;
        let precision = self.precision;
        let eye = self.fly.camera().eye;
        // Reading and building the structure take a while for big meshes; the window stays
        // responsive and the old scene stays on screen meanwhile.
        let spawned = std::thread::Builder::new()
            .name("scene loader".into())
            .spawn(move || {
                let result = scene().map(|scene| {
                    let prepared = Prepared::with_precision(&scene, accel, &params, precision, eye);
                    (scene, prepared)
                });
                let _ = tx.send(result);
                ctx.request_repaint();
            });
        match spawned {
            Ok(_) => {
                self.load_error = None;
                self.loading = Some(Loading { path, rx, rebuild });
            }
            Err(e) => self.load_error = Some(format!("could not start loading: {e}")),
        }
    }

    fn poll_loading(&mut self, ctx: &egui::Context) {
        let Some(loading) = &self.loading else {
            return;
        };
        let result = match loading.rx.try_recv() {
            Ok(r) => r,
            Err(mpsc::TryRecvError::Empty) => return,
            Err(mpsc::TryRecvError::Disconnected) => Err(format!(
                "{}: the loader stopped without an answer (a bug in pinhole)",
                loading.path.display()
            )),
        };
        let rebuild = loading.rebuild;
        self.loading = None;
        let (scene, prepared) = match result {
            Ok(x) => x,
            Err(e) => {
                log::warn!("not loaded: {e}");
                self.load_error = Some(e);
                return;
            }
        };
        let caster = match Caster::from_prepared(&self.rs.device, &self.rs.queue, prepared)
            .and_then(|c| self.gpu.errors.check("uploading the scene").map(|()| c))
        {
            Ok(c) => c,
            Err(e @ GpuError::DeviceLost(_)) => {
                self.device_lost(ctx, e.to_string());
                return;
            }
            Err(e) => {
                let e = format!("{}: {e}", scene.path.display());
                log::warn!("not loaded: {e}");
                self.load_error = Some(e);
                return;
            }
        };
        if rebuild {
            self.status = Some(format!(
                "rebuilt with the {} in {:.1} ms",
                caster.scene.prepared.accel.kind().describe(),
                caster.scene.prepared.accel.build_ms
            ));
        } else {
            ctx.send_viewport_cmd(egui::ViewportCommand::Title(title(&scene.path)));
            self.fly = FlyCamera::new(scene.camera, &scene.bounds());
            self.path_field = scene.path.display().to_string();
            self.history.clear();
            self.status = (!scene.warnings.is_empty())
                .then(|| format!("{} warnings while reading the scene", scene.warnings.len()));
        }
        let generation = self.loaded.generation + 1;
        self.loaded = Loaded {
            scene,
            caster,
            generation,
        };
        self.load_error = None;
    }

    fn handle_drops(&mut self, ctx: &egui::Context) {
        let dropped = ctx.input(|i| i.raw.dropped_files.first().map(|f| f.path().to_path_buf()));
        if let Some(path) = dropped
            && self.script.is_none()
        {
            self.start_loading(ctx, path);
        }
    }

    fn take_screenshot(&mut self, ctx: &egui::Context) {
        let Some(image) = self.shot.lock().unwrap_or_else(|p| p.into_inner()).take() else {
            return;
        };
        let purpose = self.shot_purpose.take();
        let [w, h] = image.size;
        let rgba: Vec<u8> = image
            .pixels
            .iter()
            // A window has no meaningful alpha; the clear colour's is not the picture's.
            .flat_map(|c| {
                let [r, g, b, _] = c.to_array();
                [r, g, b, 255]
            })
            .collect();
        match purpose {
            Some(ShotPurpose::Script) => {
                let result = self.save_script_outputs(w as u32, h as u32, &rgba);
                self.finish(ctx, result.map_err(|e| format!("{e:#}")));
            }
            Some(ShotPurpose::Button) | None => {
                // Milliseconds, so that two clicks within a second do not overwrite each other.
                let ms = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_millis())
                    .unwrap_or(0);
                let path = PathBuf::from(format!("pinhole-screenshot-{ms}.png"));
                let status = match crate::output::write_png(&path, w as u32, h as u32, &rgba) {
                    Ok(()) => format!("saved {}", path.display()),
                    Err(e) => format!("screenshot failed: {e}"),
                };
                log::info!("{status}");
                self.status = Some(status);
            }
        }
    }

    fn save_script_outputs(&self, w: u32, h: u32, rgba: &[u8]) -> anyhow::Result<()> {
        let Some(s) = &self.script else {
            return Ok(());
        };
        if let Some(path) = &s.script.screenshot {
            crate::output::write_png(path, w, h, rgba)?;
            eprintln!("screenshot {} ({w}×{h})", path.display());
        }
        if let Some(path) = &s.script.layout {
            let json = self.layout_json(w, h)?;
            std::fs::write(path, serde_json::to_string_pretty(&json)? + "\n")
                .with_context(|| format!("writing {}", path.display()))?;
        }
        Ok(())
    }

    /// Where the 3D area sits in the screenshot (physical pixels, origin top left) and what it
    /// shows: the camera as `pinhole render` arguments, the cast size, the frame times.
    fn layout_json(&self, w: u32, h: u32) -> anyhow::Result<serde_json::Value> {
        let layout = self
            .layout
            .ok_or_else(|| anyhow!("no frame was laid out before the screenshot"))?;
        let shown = layout
            .shown
            .ok_or_else(|| anyhow!("no image was on screen when the screenshot was taken"))?;
        let c = shown.camera;
        let a = layout.area;
        let log = self.script.as_ref().map_or(&[][..], |s| &s.log[..]);
        let summary = summarize(log);
        Ok(serde_json::json!({
            "screenshot_size": [w, h],
            "pixels_per_point": layout.ppp,
            "image_rect": {"x": a.x, "y": a.y, "width": a.width, "height": a.height},
            "render_size": [shown.width, shown.height],
            "scale": self.scale,
            "scene": self.loaded.scene.path,
            "load_error": self.load_error,
            "camera": {
                "eye": c.eye.to_array(),
                "towards": c.towards.to_array(),
                "up": c.up.to_array(),
                "fov": c.edge_fov_y(shown.height).to_degrees(),
            },
            "shade": shown.shade.name(),
            "triangle": shown.methods.triangle.name(),
            "sphere": shown.methods.sphere.name(),
            "render_args": self.render_args(&shown),
            "casts": self.casts,
            "device_losses": self.losses,
            "idle_casts": self.script.as_ref().map_or(0, |s| s.idle_casts),
            "frames": summary.map(|s| serde_json::json!({
                "width": s.width, "height": s.height, "count": s.count, "median_gpu_ms": s.gpu_ms, "median_wall_ms": s.wall_ms,
                "median_mrays_per_s": s.mrays_per_s,
                "median_interval_ms": if s.interval_ms.is_finite() { Some(s.interval_ms) } else { None },
            })),
            "time_source": self.loaded.caster.renderer.time_source(),
            "adapter": self.gpu.adapter_name(),
        }))
    }

    /// `pinhole render` arguments (after the scene) for what `key` shows.
    fn render_args(&self, key: &CastKey) -> Vec<String> {
        let mut a = camera::render_args(&key.camera, key.width, key.height);
        let kinds = &self.loaded.caster.scene.prepared.kinds;
        a.extend(["--shade".into(), key.shade.name().into()]);
        if kinds.contains(&Kind::Triangle) {
            a.extend(["--triangle".into(), key.methods.triangle.name().into()]);
        }
        if kinds.contains(&Kind::Sphere) {
            a.extend(["--sphere".into(), key.methods.sphere.name().into()]);
        }
        a.extend(["--precision".into(), self.precision.name().into()]);
        if !self.shadows {
            a.extend(["--shadows".into(), "off".into()]);
        }
        if let Some(o) = self.offset {
            a.push(format!("--offset={},{},{}", o.x, o.y, o.z));
        }
        a
    }

    fn render_command(&self, key: &CastKey) -> String {
        let mut words = vec![
            "pinhole".to_string(),
            "render".into(),
            camera::shell_quote(&self.loaded.scene.path.display().to_string()),
        ];
        words.extend(self.render_args(key).iter().map(|w| camera::shell_quote(w)));
        words.join(" ")
    }

    /// Keys, drag and wheel. Returns whether the camera is being moved (so repaint).
    fn handle_input(&mut self, ctx: &egui::Context, response: &egui::Response, area: Rect) -> bool {
        let mut animating = false;
        if !ctx.egui_wants_keyboard_input() {
            let (input, home) = ctx.input(|i| {
                let axis = |pos: Key, neg: Key| {
                    f64::from(i8::from(i.key_down(pos)) - i8::from(i.key_down(neg)))
                };
                (
                    FlyInput {
                        forward: axis(Key::W, Key::S),
                        right: axis(Key::D, Key::A),
                        up: axis(Key::E, Key::Q),
                        fast: i.modifiers.shift,
                    },
                    i.key_pressed(Key::Home),
                )
            });
            if home {
                self.fly.home();
            }
            if input.is_moving() {
                let now = Instant::now();
                // Time since the last moving frame; the first frame of a key press moves by
                // one nominal frame rather than by however long the window sat idle.
                let dt = self
                    .last_move
                    .map_or(1.0 / 60.0, |t| now.duration_since(t).as_secs_f64())
                    .min(0.1);
                self.last_move = Some(now);
                self.fly.fly(input, dt);
                animating = true;
            } else {
                self.last_move = None;
            }
        }
        if response.dragged_by(PointerButton::Secondary) {
            let d = response.drag_delta();
            // One view height of drag turns by one field of view: the scene follows the mouse.
            let h = self
                .shown
                .map_or(area.height().max(1.0) as u32, |k| k.height);
            let per_point = self.fly.camera().edge_fov_y(h) / f64::from(area.height().max(1.0));
            self.fly
                .look(f64::from(d.x) * per_point, -f64::from(d.y) * per_point);
            animating = true;
        }
        if response.hovered() {
            let scroll = ctx.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.fly.scroll(f64::from(scroll) / 50.0);
            }
        }
        animating
    }

    /// One step of the scripted mode. Returns whether this frame must cast.
    fn script_step(&mut self, ctx: &egui::Context, area: PixelRect) -> bool {
        let Some(s) = &self.script else {
            return false;
        };
        ctx.request_repaint();
        let frames = s.script.frames;
        let wants_shot = s.script.screenshot.is_some() || s.script.layout.is_some();
        let (mut cast, mut shot, mut done, mut open) = (false, false, false, None);
        let mut failure = None;
        let mut idle_casts = None;
        let next = match s.phase {
            Phase::Settling { frames: n, stable } => {
                let next = match self.view_size {
                    Some((w, h)) if (area.width, area.height) != (w, h) => {
                        // Without a window manager (Xvfb) the request is granted as asked; with
                        // one it may take a few frames, or be refused.
                        if n % 4 == 0 {
                            let ppp = ctx.pixels_per_point();
                            let want = ctx.content_rect().size()
                                + egui::vec2(
                                    (w as f32 - area.width as f32) / ppp,
                                    (h as f32 - area.height as f32) / ppp,
                                );
                            ctx.send_viewport_cmd(egui::ViewportCommand::InnerSize(want));
                        }
                        Phase::Settling {
                            frames: n + 1,
                            stable: 0,
                        }
                    }
                    _ => {
                        let same = self.layout.is_some_and(|l| l.area == area);
                        let stable = if same { stable + 1 } else { 0 };
                        if stable >= 2 {
                            Phase::Casting { done: 0 }
                        } else {
                            Phase::Settling {
                                frames: n + 1,
                                stable,
                            }
                        }
                    }
                };
                if n > SETTLE_LIMIT {
                    failure = Some(match self.view_size {
                        Some((w, h)) => format!(
                            "the window did not settle with a {w}×{h} 3D area (it is {}×{})",
                            area.width, area.height
                        ),
                        None => "the window layout did not settle".to_string(),
                    });
                }
                next
            }
            Phase::Casting { done: i } if i < frames => {
                if let Some(p) = &s.script.path {
                    match p.frame(i, frames) {
                        Ok(c) => self.fly.set_camera(c),
                        Err(e) => failure = Some(e),
                    }
                }
                cast = true;
                Phase::Casting { done: i + 1 }
            }
            Phase::Casting { .. } => match &s.script.open {
                Some(_) => Phase::Opening {
                    started: false,
                    frames: 0,
                },
                None => Phase::Idle {
                    left: IDLE_FRAMES,
                    casts: self.casts,
                },
            },
            Phase::Opening { started: false, .. } => {
                open = s.script.open.clone();
                Phase::Opening {
                    started: true,
                    frames: 0,
                }
            }
            Phase::Opening { frames: n, .. } if self.loading.is_some() => {
                if n > SETTLE_LIMIT {
                    failure = Some("opening the scene took too long".into());
                }
                Phase::Opening {
                    started: true,
                    frames: n + 1,
                }
            }
            Phase::Opening { .. } => Phase::Opened,
            Phase::Opened => Phase::Idle {
                left: IDLE_FRAMES,
                casts: self.casts,
            },
            Phase::Idle { left, casts } if left > 0 => Phase::Idle {
                left: left - 1,
                casts,
            },
            Phase::Idle { casts, .. } => {
                idle_casts = Some(self.casts - casts);
                if wants_shot {
                    shot = true;
                    Phase::Screenshot { waited: 0 }
                } else {
                    done = true;
                    Phase::Finished
                }
            }
            Phase::Screenshot { waited } => {
                if waited > SCREENSHOT_LIMIT {
                    failure = Some("the screenshot never came back".into());
                }
                Phase::Screenshot { waited: waited + 1 }
            }
            Phase::Finished => Phase::Finished,
        };
        if let Some(s) = &mut self.script {
            s.phase = next;
            if let Some(n) = idle_casts {
                s.idle_casts = n;
            }
        }
        if idle_casts.is_some() {
            self.print_summary();
        }
        if let Some(f) = failure {
            self.finish(ctx, Err(f));
            return false;
        }
        if let Some(path) = open {
            self.start_loading(ctx, path);
        }
        if shot {
            self.request_screenshot(ctx, ShotPurpose::Script);
        }
        if done {
            self.finish(ctx, Ok(()));
        }
        cast
    }

    fn print_summary(&self) {
        let Some(m) = self.script.as_ref().and_then(|s| summarize(&s.log)) else {
            return;
        };
        println!(
            "median of {} frames at {}x{}: gpu {:.3} ms, wall {:.3} ms, {:.2} Mrays/s, \
             frame interval {:.1} ms ({:?} on {})",
            m.count,
            m.width,
            m.height,
            m.gpu_ms,
            m.wall_ms,
            m.mrays_per_s,
            m.interval_ms,
            self.loaded.caster.renderer.time_source(),
            self.gpu.adapter_name()
        );
    }

    fn request_screenshot(&mut self, ctx: &egui::Context, purpose: ShotPurpose) {
        let slot = self.shot.clone();
        let c = ctx.clone();
        self.shot_purpose = Some(purpose);
        // egui captures the frame after this one; with nothing changing it shows the same.
        ctx.request_screenshot(move |image| {
            *slot.lock().unwrap_or_else(|p| p.into_inner()) = Some(image);
            c.request_repaint();
        });
    }

    fn view_panel(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        let rect = ui.max_rect();
        let response = ui.allocate_rect(rect, Sense::click_and_drag());
        let ppp = ctx.pixels_per_point();
        let area = PixelRect::inside(rect, ppp);

        let animating = if self.script.is_some() {
            false
        } else {
            self.handle_input(ctx, &response, rect)
        };
        let forced = self.script_step(ctx, area);
        if area.width > 0 && area.height > 0 {
            let (width, height) = render_size(area, self.scale);
            let key = CastKey {
                camera: self.fly.camera(),
                width,
                height,
                shade: self.shade,
                methods: self.methods,
                cost_scale: self.cost_scale,
                generation: self.loaded.generation,
            };
            self.update_filter();
            self.maybe_cast(ctx, key, forced);
        }

        let painter = ui.painter_at(rect);
        if let Some(view) = &self.view
            && self.shown.is_some()
        {
            let mut mesh = egui::Mesh::with_texture(view.texture);
            mesh.add_rect_with_uv(
                area.to_points(ppp),
                Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0)),
                Color32::WHITE,
            );
            painter.add(egui::Shape::mesh(mesh));
        }
        let problem = self.cast_error.clone().or_else(|| self.load_error.clone());
        let mut y = rect.min.y + 8.0;
        if let Some(l) = &self.loading {
            painter.text(
                pos2(rect.min.x + 8.0, y),
                egui::Align2::LEFT_TOP,
                format!("loading {} …", l.path.display()),
                egui::FontId::proportional(16.0),
                Color32::WHITE,
            );
            y += 24.0;
        }
        if let Some(p) = problem {
            let galley = painter.layout(
                p,
                egui::FontId::proportional(15.0),
                Color32::from_rgb(255, 110, 110),
                (rect.width() - 16.0).max(50.0),
            );
            let at = pos2(rect.min.x + 8.0, y);
            painter.rect_filled(
                Rect::from_min_size(at, galley.size()).expand(4.0),
                4.0,
                Color32::from_black_alpha(200),
            );
            painter.galley(at, galley, Color32::WHITE);
        }

        self.layout = Some(FrameLayout {
            ppp,
            area,
            shown: self.shown,
        });
        if animating {
            ctx.request_repaint();
        }
    }

    fn side_panel(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        ui.heading("pinhole");
        self.scene_section(ui, ctx);
        ui.separator();
        self.timing_section(ui);
        ui.separator();
        self.view_section(ui, ctx);
        ui.separator();
        self.structure_section(ui);
        ui.separator();
        ui.collapsing("Controls", |ui| {
            ui.label(
                "W/S forward/back, A/D left/right, Q/E down/up\n\
                 right mouse drag: look around\n\
                 scroll wheel: speed, Shift: ×4 faster\n\
                 Home: back to the scene's camera\n\
                 drop a scene file on the window to open it",
            );
        });
    }

    fn scene_section(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        let scene = &self.loaded.scene;
        ui.label(format!("scene: {}", scene.path.display()));
        let kinds: Vec<String> = scene
            .kind_counts()
            .iter()
            .map(|(k, n)| format!("{n} {}s", k.name()))
            .collect();
        ui.label(kinds.join(", "));
        // Button first, right to left, so the field takes exactly what is left: a field sized
        // from `available_width` beside a button would widen the panel every frame.
        let row = egui::vec2(ui.available_width(), ui.spacing().interact_size.y);
        let (open, enter) = ui
            .allocate_ui_with_layout(
                row,
                egui::Layout::right_to_left(egui::Align::Center),
                |ui| {
                    let open = ui.button("Open").clicked();
                    let edit = ui.add(
                        egui::TextEdit::singleline(&mut self.path_field)
                            .desired_width(ui.available_width())
                            .hint_text("scene file path"),
                    );
                    let enter = edit.lost_focus() && ui.input(|i| i.key_pressed(Key::Enter));
                    (open, enter)
                },
            )
            .inner;
        if (open || enter) && self.script.is_none() {
            let path = PathBuf::from(self.path_field.trim());
            self.start_loading(ctx, path);
        }
        if let Some(l) = &self.loading {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label(format!("loading {}", l.path.display()));
            });
        }
        if let Some(e) = &self.load_error {
            ui.colored_label(Color32::from_rgb(255, 110, 110), format!("not loaded: {e}"));
            ui.weak("the previous scene stays open");
        }
        if let Some(e) = &self.cast_error {
            ui.colored_label(Color32::from_rgb(255, 110, 110), e);
        }
    }

    fn timing_section(&mut self, ui: &mut egui::Ui) {
        match self.history.back() {
            Some(r) => {
                ui.label(format!(
                    "{}×{}: {:.2} ms GPU, {:.2} ms wall, {:.1} Mrays/s",
                    r.key.width,
                    r.key.height,
                    r.timing.gpu_ms,
                    r.timing.wall_ms,
                    r.mrays_per_s()
                ));
            }
            None => {
                ui.label("no frame cast yet");
            }
        }
        ui.weak(format!(
            "{} casts so far; none while nothing changes (GPU time from {:?})",
            self.casts,
            self.loaded.caster.renderer.time_source()
        ));
        let gpu: egui_plot::PlotPoints = self
            .history
            .iter()
            .map(|r| [r.index as f64, r.timing.gpu_ms])
            .collect();
        let wall: egui_plot::PlotPoints = self
            .history
            .iter()
            .map(|r| [r.index as f64, r.timing.wall_ms])
            .collect();
        egui_plot::Plot::new("frame times")
            .height(110.0)
            .allow_drag(false)
            .allow_zoom(false)
            .allow_scroll(false)
            .allow_boxed_zoom(false)
            .include_y(0.0)
            .y_axis_label("ms")
            .legend(egui_plot::Legend::default())
            .show(ui, |p| {
                // GPU time last, on top: it is the figure that matters, and wall time hugs it.
                p.line(egui_plot::Line::new("wall", wall));
                p.line(egui_plot::Line::new("GPU", gpu));
            });
    }

    fn view_section(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        let height = self.shown.map_or(720, |k| k.height);
        ui.add(
            egui::Slider::new(&mut self.scale, 0.1..=1.0)
                .step_by(0.05)
                .text("resolution scale"),
        );
        if self.scale < 1.0 {
            ui.checkbox(&mut self.smooth_upscale, "smooth upscaling");
        }
        let mut fov = self.fly.camera().edge_fov_y(height).to_degrees();
        if ui
            .add(
                egui::Slider::new(&mut fov, 5.0..=150.0)
                    .suffix("°")
                    .text("field of view"),
            )
            .changed()
        {
            self.fly.set_fov(fov.to_radians());
        }
        egui::ComboBox::from_label("shading")
            .selected_text(shade_label(self.shade))
            .show_ui(ui, |ui| {
                for m in ShadeMode::ALL {
                    ui.selectable_value(&mut self.shade, m, shade_label(m));
                }
            });
        if self.shade == ShadeMode::Cost {
            ui.add(
                egui::Slider::new(&mut self.cost_scale, 1.0..=1000.0)
                    .logarithmic(true)
                    .text("cost shown as red"),
            );
        }
        let c = self.fly.camera();
        ui.label(format!(
            "eye ({:.3}, {:.3}, {:.3})\nlooking ({:.3}, {:.3}, {:.3})\nspeed {:.3} units/s",
            c.eye.x,
            c.eye.y,
            c.eye.z,
            c.towards.x,
            c.towards.y,
            c.towards.z,
            self.fly.speed()
        ));
        ui.horizontal_wrapped(|ui| {
            if ui.button("Home").clicked() {
                self.fly.home();
            }
            if ui
                .button("Copy camera")
                .on_hover_text("the pinhole render command for this view")
                .clicked()
                && let Some(key) = self.shown
            {
                let command = self.render_command(&key);
                ctx.copy_text(command.clone());
                self.status = Some(format!("copied: {command}"));
            }
            if ui
                .button("Screenshot")
                .on_hover_text("save the whole window as a PNG in the current folder")
                .clicked()
                && self.script.is_none()
            {
                self.request_screenshot(ctx, ShotPurpose::Button);
            }
        });
        if let Some(s) = &self.status {
            ui.add(egui::Label::new(egui::RichText::new(s).small()).wrap());
        }
    }

    fn accel_label(&self) -> String {
        match self.accel.kind() {
            Some(k) => k.describe().to_string(),
            None => format!(
                "auto: {}",
                self.loaded.caster.scene.prepared.accel.kind().describe()
            ),
        }
    }

    fn structure_section(&mut self, ui: &mut egui::Ui) {
        let before = self.accel;
        egui::ComboBox::from_label("structure")
            .selected_text(self.accel_label())
            .show_ui(ui, |ui| {
                for k in AccelKind::ALL {
                    ui.selectable_value(&mut self.accel, k.into(), k.describe());
                }
                ui.selectable_value(
                    &mut self.accel,
                    AccelChoice::Auto,
                    "auto (lowest estimated cost)",
                );
            });
        let precision_before = self.precision;
        egui::ComboBox::from_label("precision")
            .selected_text(self.precision.name())
            .show_ui(ui, |ui| {
                for (p, what) in [
                    (Precision::World, "world: the file's coordinates"),
                    (Precision::Scene, "scene: from the scene's centre"),
                    (
                        Precision::Local,
                        "local: from the eye (rebuilt as it flies)",
                    ),
                ] {
                    ui.selectable_value(&mut self.precision, p, what);
                }
            });
        if self.accel != before || self.precision != precision_before {
            self.start_rebuild(ui.ctx());
        }
        let prepared = &self.loaded.caster.scene.prepared;
        if let Some(auto) = &prepared.accel.auto {
            ui.add(egui::Label::new(egui::RichText::new(auto.reason()).small()).wrap());
        }
        if prepared.kinds.contains(&Kind::Triangle) {
            egui::ComboBox::from_label("ray–triangle")
                .selected_text(self.methods.triangle.name())
                .show_ui(ui, |ui| {
                    for m in [
                        TriangleMethod::Lecture,
                        TriangleMethod::Mt,
                        TriangleMethod::Watertight,
                    ] {
                        ui.selectable_value(&mut self.methods.triangle, m, m.name());
                    }
                });
        }
        if prepared.kinds.contains(&Kind::Sphere) {
            egui::ComboBox::from_label("ray–sphere")
                .selected_text(self.methods.sphere.name())
                .show_ui(ui, |ui| {
                    for m in [
                        SphereMethod::Algebraic,
                        SphereMethod::Geometric,
                        SphereMethod::Stable,
                    ] {
                        ui.selectable_value(&mut self.methods.sphere, m, m.name());
                    }
                });
        }
        let s = prepared.accel.accel.stats();
        let build_ms = prepared.accel.build_ms;
        egui::Grid::new("accel stats")
            .num_columns(2)
            .show(ui, |ui| {
                let mut row = |k: &str, v: String| {
                    ui.label(k);
                    ui.label(v);
                    ui.end_row();
                };
                row("nodes", s.nodes.to_string());
                row("leaves", s.leaves.to_string());
                row("depth", s.depth.to_string());
                row("largest leaf", s.max_leaf_size.to_string());
                row("refs / primitive", format!("{:.2}", s.refs_per_prim));
                row("build", format!("{build_ms:.1} ms"));
                row(
                    "GPU memory",
                    format!(
                        "{:.2} MiB",
                        self.loaded.caster.scene.bytes as f64 / 1048576.0
                    ),
                );
            });
        ui.weak(format!("adapter: {}", self.gpu.adapter_name()));
    }
}

fn shade_label(m: ShadeMode) -> &'static str {
    match m {
        ShadeMode::Shaded => "shaded",
        ShadeMode::Lambert => "lambert (no highlights or shadows)",
        ShadeMode::Normal => "normal",
        ShadeMode::Depth => "depth",
        ShadeMode::Id => "primitive id",
        ShadeMode::Cost => "traversal cost",
    }
}

/// Medians of a script's casts.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Summary {
    width: u32,
    height: u32,
    count: usize,
    gpu_ms: f64,
    wall_ms: f64,
    mrays_per_s: f64,
    /// Median interval between consecutive scripted casts (NaN for one frame).
    interval_ms: f64,
}

fn summarize(log: &[CastRecord]) -> Option<Summary> {
    let last = log.last()?;
    // Only casts of the final size: a window still settling casts other sizes first.
    let same: Vec<&CastRecord> = log
        .iter()
        .filter(|r| (r.key.width, r.key.height) == (last.key.width, last.key.height))
        .collect();
    Some(Summary {
        width: last.key.width,
        height: last.key.height,
        count: same.len(),
        gpu_ms: median(&same.iter().map(|r| r.timing.gpu_ms).collect::<Vec<_>>()),
        wall_ms: median(&same.iter().map(|r| r.timing.wall_ms).collect::<Vec<_>>()),
        mrays_per_s: median(&same.iter().map(|r| r.mrays_per_s()).collect::<Vec<_>>()),
        // The first scripted cast's interval reaches back into the settling frames.
        interval_ms: median(
            &same
                .iter()
                .skip(1)
                .filter_map(|r| r.interval_ms)
                .collect::<Vec<_>>(),
        ),
    })
}

impl eframe::App for Viewer {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        if self.device_lost.is_none() {
            match self.gpu.errors.check("drawing the window") {
                Ok(()) => {}
                Err(e @ GpuError::DeviceLost(_)) => self.device_lost(&ctx, e.to_string()),
                Err(e) => self.cast_error = Some(e.to_string()),
            }
        }
        if self.device_lost.is_some() {
            // Not one shape: egui-wgpu cannot upload them to a lost device.
            return;
        }
        self.take_screenshot(&ctx);
        self.poll_loading(&ctx);
        self.follow_eye(&ctx);
        self.handle_drops(&ctx);
        egui::Panel::left("controls")
            .resizable(true)
            .default_size(330.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.side_panel(ui, &ctx));
            });
        egui::CentralPanel::no_frame().show(ui, |ui| self.view_panel(ui, &ctx));
    }

    fn clear_color(&self, _visuals: &egui::Visuals) -> [f32; 4] {
        [0.0, 0.0, 0.0, 1.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_rects_are_whole_pixels_inside() {
        let r = Rect::from_min_max(pos2(330.5, 0.0), pos2(1280.0, 720.0));
        let p = PixelRect::inside(r, 1.0);
        assert_eq!(
            p,
            PixelRect {
                x: 331,
                y: 0,
                width: 949,
                height: 720
            }
        );
        let p = PixelRect::inside(r, 1.5);
        assert_eq!((p.x, p.width, p.height), (496, 1424, 1080));
        let back = p.to_points(1.5);
        assert!(back.min.x >= r.min.x && back.max.x <= r.max.x);
    }

    #[test]
    fn render_size_follows_the_scale() {
        let a = PixelRect {
            x: 0,
            y: 0,
            width: 1280,
            height: 720,
        };
        assert_eq!(render_size(a, 1.0), (1280, 720));
        assert_eq!(render_size(a, 0.5), (640, 360));
        assert_eq!(render_size(a, 0.0), (13, 7), "never zero");
    }
}
