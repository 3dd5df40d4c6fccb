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

mod app;
pub mod camera;
mod cast;
mod panels;
pub mod path;
mod script;

pub use app::run;
use app::*;
use cast::*;
use script::*;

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

/// A scene on the device.
struct Loaded {
    scene: Scene,
    caster: Caster,
    /// Changes with every scene, so that a new scene recasts even from the same camera.
    generation: u64,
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
