//! The fly-through window, `pinhole view`: an eframe app whose 3D area is cast by the very
//! [`Caster`] and [`Renderer::cast`](crate::gpu::renderer::Renderer::cast) that `pinhole render`
//! uses, into a [`Target`] that a paint callback of egui's draws into the window (`show.rs`).
//!
//! The device comes from [`Gpu::new`] and is handed to eframe as an existing wgpu setup, so the
//! window, the command line and the tests all create their device in one place. Nothing is cast
//! while nothing changes: a frame is cast only when the camera, the image size, the shading, the
//! intersection methods or the scene differ from the last cast, and repaints are requested only
//! while keys are held or the mouse drags.
//!
//! The kernel writes display-referred (sRGB-encoded) bytes into an `Rgba8Unorm` texture, and
//! egui 0.37 prefers a non-sRGB framebuffer: the show pipeline loads the texture through its plain
//! `Rgba8Unorm` view and writes the values unchanged (on an sRGB framebuffer it decodes them first,
//! for the framebuffer to encode them back). Decoding them on a non-sRGB framebuffer would show
//! the picture too dark. Dithering is turned off for egui's own shapes.

mod adapt;
mod app;
pub mod camera;
mod cast;
pub mod exit;
mod panel_cache;
mod panels;
pub mod path;
pub mod pick;
mod script;
mod show;
pub mod stats;

pub use adapt::DEFAULT_TARGET_MS;
pub use app::run;
use app::*;
use cast::*;
use panels::PanelLive;
use script::*;
use show::*;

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

/// Every control the window has, as the help window (F1) lists them.
const CONTROLS: &[(&str, &str)] = &[
    ("W / S", "fly forward / back"),
    ("A / D", "fly left / right"),
    ("Q / E", "fly down / up"),
    ("Shift", "fly ×4 faster"),
    ("right drag", "look around"),
    (
        "O",
        "orbit mode on / off: left drag orbits the picked point (else the scene's centre), middle drag pans, the wheel dollies",
    ),
    ("scroll wheel", "flying speed, ×1.2 a notch"),
    ("Home", "back to the start camera and speed"),
    ("Tab", "hide / show the side panel"),
    ("F1", "this help (Esc closes it)"),
    ("F3", "hide / show the frame-rate overlay"),
    (
        "F12",
        "screenshot of the window (PNG in the current folder), as the panel's button",
    ),
    ("1 … 9", "back to a bookmarked camera"),
    ("Ctrl+1 … Ctrl+9", "bookmark the camera"),
    (
        "Ctrl+V",
        "paste a camera from a pinhole render command (outside a text field)",
    ),
    (
        "left click",
        "pick: what the pixel shows (primitive, t, point, normal)",
    ),
    ("Ctrl+Q", "quit"),
    ("drop a file", "open that scene"),
    (
        "path field",
        "takes every key while focused (W/A/S/D type); Enter opens, Esc or a click in the view flies again",
    ),
];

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
    /// Resolution scale of still frames (and the most moving ones get): the image is cast at
    /// this fraction of the 3D area and scaled up.
    pub scale: f32,
    /// Target frame interval while the camera moves, in milliseconds: moving frames are cast at
    /// the scale that holds it. 0 turns adaptation off.
    pub target_ms: f64,
    /// Print every cast's GPU and wall time (and the medians when a script ends) on stdout.
    pub print_frame_times: bool,
    /// Start with the side panel hidden (Tab shows it).
    pub hide_panel: bool,
    /// Draw the frame-rate overlay in scripted mode too (it is always drawn otherwise, until F3);
    /// off by default so that scripted screenshots compare with `pinhole render`.
    pub overlay: bool,
    /// Draw the side panel into a texture of its own and show it from there while it does not
    /// change (`panel_cache.rs`); off, egui draws it every frame, for comparison.
    pub panel_cache: bool,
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
            target_ms: DEFAULT_TARGET_MS,
            print_frame_times: false,
            hide_panel: false,
            overlay: false,
            panel_cache: true,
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
    /// After the frames, pick this pixel (column, row) of the image on screen, as a click
    /// would; the layout file reports what it hit.
    pub pick: Option<(u32, u32)>,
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
    /// The panel's figures, counted once here rather than every frame.
    info: stats::SceneInfo,
}

impl Loaded {
    fn new(scene: Scene, caster: Caster, generation: u64) -> Loaded {
        let info = stats::SceneInfo::new(&scene, &caster.scene.prepared);
        Loaded {
            scene,
            caster,
            generation,
            info,
        }
    }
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
    /// The user's resolution scale: that of still frames, and the most moving ones get.
    scale: f32,
    /// The target frame interval while moving (0: no adaptation), as the panel sets it.
    target_ms: f64,
    /// Picks the scale of moving frames.
    adapt: adapt::ScaleController,
    /// The scale of the frame being cast (or last cast).
    cast_scale: f32,
    smooth_upscale: bool,
    /// The pipelines that draw the cast image into the window.
    show: ShowPipelines,
    view: Option<View>,
    /// The key of the last cast attempt, good or bad: a failed cast is not retried until
    /// something changes.
    last_key: Option<CastKey>,
    /// The key of the image on screen.
    shown: Option<CastKey>,
    history: VecDeque<CastRecord>,
    casts: u64,
    last_cast_at: Option<Instant>,
    /// Frame timestamps to flight time steps.
    flight: camera::FlightClock,
    /// What the flight clock's timestamps count from.
    epoch: Instant,
    /// When the last moving cast began, for the controller's frame interval.
    moving_cast_at: Option<Instant>,
    /// Whether the side panel is shown (Tab or F1).
    panel_shown: bool,
    /// The panel's texture: drawn when the panel changes, shown every frame.
    panel_cache: panel_cache::PanelCache,
    /// The casts and camera as the panel shows them (refreshed four times a second in flight).
    panel_live: PanelLive,
    /// Orbit mode (O): left drag orbits the pivot, middle drag pans, the wheel dollies.
    orbit_mode: bool,
    /// Cameras saved with Ctrl+1 … Ctrl+9.
    bookmarks: [Option<Camera>; 9],
    /// The last pick (left click in the 3D area, or the script's `--pick`).
    picked: Option<pick::Pick>,
    /// Tab was pressed (outside a text field) since the last frame.
    tab_pressed: bool,
    /// Whether the help window is shown (F1).
    help_shown: bool,
    /// Whether the frame-rate overlay is drawn over the 3D area (F3; off in scripted mode, whose
    /// screenshots are compared with `pinhole render`).
    overlay_shown: bool,
    /// Keeps this window's Ctrl+C watcher running; dropped with the window.
    _alive: exit::Alive,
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
        self.loaded = Loaded::new(scene, caster, generation);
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

    /// Keys, drag and wheel over the 3D area. Returns whether the camera is being moved (so
    /// repaint, and cast at the adaptive scale).
    fn handle_input(&mut self, ctx: &egui::Context, response: &egui::Response, area: Rect) -> bool {
        let mut animating = false;
        if response.is_pointer_button_down_on()
            && let Some(id) = ctx.memory(|m| m.focused())
        {
            // A press in the 3D area takes the keys back from the path field.
            ctx.memory_mut(|m| m.surrender_focus(id));
        }
        // Only a text field keeps the keys; a focused button or slider does not stop flight.
        let typing = ctx.text_edit_focused();
        let (input, home) = ctx.input(|i| {
            let axis = |pos: Key, neg: Key| {
                f64::from(i8::from(i.key_down(pos)) - i8::from(i.key_down(neg)))
            };
            let keys = !typing && !i.modifiers.command;
            (
                FlyInput {
                    forward: if keys { axis(Key::W, Key::S) } else { 0.0 },
                    right: if keys { axis(Key::D, Key::A) } else { 0.0 },
                    up: if keys { axis(Key::E, Key::Q) } else { 0.0 },
                    fast: i.modifiers.shift,
                },
                keys && i.key_pressed(Key::Home),
            )
        });
        if home {
            self.fly.home();
        }
        self.bookmarks_and_paste(ctx, typing);
        let now = self.epoch.elapsed().as_secs_f64();
        let dt = self.flight.step(now, input.is_moving());
        if input.is_moving() {
            self.fly.fly(input, dt);
            animating = true;
        }
        if ctx.input(|i| !typing && !i.modifiers.command && i.key_pressed(Key::O)) {
            self.orbit_mode = !self.orbit_mode;
        }
        let pivot = self.pivot();
        // Radians per point of drag: one view height turns by one field of view.
        let h = self
            .shown
            .map_or(area.height().max(1.0) as u32, |k| k.height);
        let fov = self.fly.camera().edge_fov_y(h);
        let per_point = fov / f64::from(area.height().max(1.0));
        if self.orbit_mode && response.dragged_by(PointerButton::Primary) {
            let d = response.drag_delta();
            // Grab and turn: dragging right shows the pivot's left side.
            self.fly.orbit(
                pivot,
                f64::from(d.x) * per_point,
                f64::from(d.y) * per_point,
            );
            animating = true;
        }
        if self.orbit_mode && response.dragged_by(PointerButton::Middle) {
            let d = response.drag_delta();
            // The plane through the pivot follows the mouse.
            let dist = (pivot - self.fly.camera().eye).length();
            let per_unit = 2.0 * dist * (fov * 0.5).tan() / f64::from(area.height().max(1.0));
            self.fly
                .pan(-f64::from(d.x) * per_unit, f64::from(d.y) * per_unit);
            animating = true;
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
            let per_line = ctx.options(|o| o.input_options.line_scroll_speed);
            let notches = ctx.input(|i| camera::wheel_notches(&i.raw.events, per_line));
            if notches != 0.0 && self.orbit_mode {
                self.fly.dolly(pivot, notches);
                animating = true;
            } else if notches != 0.0 {
                self.fly.scroll(notches);
            }
        }
        animating
    }

    /// What orbit mode turns about: the picked point, else the scene's centre.
    fn pivot(&self) -> glam::DVec3 {
        match self.picked.as_ref().and_then(|p| p.hit.as_ref()) {
            Some(h) => glam::DVec3::from_array(h.point),
            None => self.loaded.info.centre,
        }
    }

    /// Number keys recall bookmarks and Ctrl+number saves them; Ctrl+V outside a text field
    /// pastes a camera from a `pinhole render` command (Copy camera's, say).
    fn bookmarks_and_paste(&mut self, ctx: &egui::Context, typing: bool) {
        if typing {
            return;
        }
        const DIGITS: [Key; 9] = [
            Key::Num1,
            Key::Num2,
            Key::Num3,
            Key::Num4,
            Key::Num5,
            Key::Num6,
            Key::Num7,
            Key::Num8,
            Key::Num9,
        ];
        let (pressed, save, pasted) = ctx.input(|i| {
            let pressed = DIGITS.iter().position(|&k| i.key_pressed(k));
            let pasted = i.events.iter().find_map(|e| match e {
                egui::Event::Paste(t) => Some(t.clone()),
                _ => None,
            });
            (pressed, i.modifiers.command, pasted)
        });
        if let Some(n) = pressed {
            if save {
                self.bookmarks[n] = Some(self.fly.camera());
                self.status = Some(format!(
                    "bookmark {} saved (press {} to return)",
                    n + 1,
                    n + 1
                ));
            } else if let Some(c) = self.bookmarks[n] {
                self.fly.set_camera(c);
                self.status = Some(format!("bookmark {}", n + 1));
            } else {
                self.status = Some(format!(
                    "no bookmark {} yet (Ctrl+{} saves one)",
                    n + 1,
                    n + 1
                ));
            }
        }
        if let Some(text) = pasted {
            let c = self.fly.camera();
            let height = self.shown.map_or(720, |k| k.height);
            match camera::camera_from_command(&text, self.fly.world_up(), c.edge_fov_y(height)) {
                Ok(c) => {
                    self.fly.set_camera(c);
                    self.status = Some("camera pasted".into());
                }
                Err(e) => self.status = Some(format!("not a camera to paste: {e}")),
            }
        }
    }

    /// The 3D area: input, the script's step, the cast (at the adaptive scale while moving, at
    /// full scale once still), the picture and what is drawn over it.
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
        if self.script.is_none()
            && response.clicked_by(PointerButton::Primary)
            && let Some(pos) = response.interact_pointer_pos()
            && let Some(key) = self.shown
            && let Some((x, y)) = pick::pixel_under(pos, ppp, area, key.width, key.height)
        {
            self.pick_shown(ctx, x, y);
        }
        let step = self.script_step(ctx, area);
        let moving = animating || step.moving;
        if area.width > 0 && area.height > 0 {
            self.adapt.set_max(self.scale);
            self.adapt.set_target_ms(self.target_ms);
            let scale = if moving {
                self.adapt.scale()
            } else {
                self.adapt.max()
            };
            let (width, height) = render_size(area, scale);
            let key = CastKey {
                camera: self.fly.camera(),
                width,
                height,
                shade: self.shade,
                methods: self.methods,
                cost_scale: self.cost_scale,
                generation: self.loaded.generation,
            };
            self.cast_scale = scale;
            self.update_filter();
            self.maybe_cast(ctx, key, step.cast, moving);
        }
        if !moving {
            // The next moving frame's interval would reach back over the still spell.
            self.moving_cast_at = None;
        }

        let painter = ui.painter_at(rect);
        if let Some(view) = &self.view
            && self.shown.is_some()
        {
            painter.add(view.show.shape(area.to_points(ppp)));
        } else {
            painter.rect_filled(rect, 0.0, Color32::BLACK);
        }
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
        let problem = match (&self.cast_error, &self.load_error) {
            (Some(e), _) => Some((e.clone(), true)),
            (None, Some(e)) => Some((format!("not loaded: {e}"), false)),
            (None, None) => None,
        };
        if let Some((p, is_cast)) = problem {
            // Room on the right for the dismiss button.
            let galley = painter.layout(
                p,
                egui::FontId::proportional(15.0),
                Color32::from_rgb(255, 110, 110),
                (rect.width() - 48.0).max(50.0),
            );
            let at = pos2(rect.min.x + 8.0, y);
            let frame = Rect::from_min_size(at, galley.size() + egui::vec2(28.0, 0.0)).expand(4.0);
            painter.rect_filled(frame, 4.0, Color32::from_black_alpha(200));
            painter.galley(at, galley, Color32::WHITE);
            let button = Rect::from_min_size(
                pos2(frame.max.x - 24.0, frame.min.y + 2.0),
                egui::vec2(20.0, 20.0),
            );
            if ui
                .put(button, egui::Button::new("×").small())
                .on_hover_text("dismiss")
                .clicked()
            {
                if is_cast {
                    self.cast_error = None;
                } else {
                    self.load_error = None;
                }
            }
        }
        if self.overlay_shown {
            self.stats_overlay(&painter, rect);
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

    /// Frame rate, cast time and scale in the 3D area's top right corner (F3 hides it), and the
    /// keys that bring the panel and the help back while the panel is hidden.
    fn stats_overlay(&self, painter: &egui::Painter, rect: Rect) {
        let mut lines = Vec::new();
        if let Some(r) = self.history.back() {
            let rate = match r.interval_ms {
                Some(ms) if r.moving && ms > 0.0 && ms <= camera::PAUSE_S * 1e3 => {
                    format!("{:.1} fps", 1e3 / ms)
                }
                _ => "still".to_string(),
            };
            lines.push(format!("{rate} · cast {:.1} ms", r.timing.wall_ms));
            lines.push(format!(
                "scale {:.3}: {}×{}",
                r.scale, r.key.width, r.key.height
            ));
        }
        if !self.panel_shown {
            lines.push("Tab: panel · F1: help".to_string());
        }
        if lines.is_empty() {
            return;
        }
        let galley = painter.layout_no_wrap(
            lines.join("\n"),
            egui::FontId::monospace(13.0),
            Color32::from_gray(230),
        );
        let at = pos2(rect.max.x - galley.size().x - 10.0, rect.min.y + 8.0);
        painter.rect_filled(
            Rect::from_min_size(at, galley.size()).expand(4.0),
            4.0,
            Color32::from_black_alpha(170),
        );
        painter.galley(at, galley, Color32::WHITE);
    }

    /// Tab (panel, taken out of egui's input by `raw_input_hook`), F1 (help), F3 (overlay), F12
    /// (screenshot) and Ctrl+Q (quit), before the panels are drawn.
    fn shortcuts(&mut self, ctx: &egui::Context) {
        let typing = ctx.text_edit_focused();
        let tab = std::mem::take(&mut self.tab_pressed);
        let (f1, f3, f12, quit, esc) = ctx.input_mut(|i| {
            (
                i.consume_key(egui::Modifiers::NONE, Key::F1),
                i.consume_key(egui::Modifiers::NONE, Key::F3),
                i.consume_key(egui::Modifiers::NONE, Key::F12),
                i.consume_key(egui::Modifiers::COMMAND, Key::Q),
                !typing && i.key_pressed(Key::Escape),
            )
        });
        if tab {
            self.panel_shown = !self.panel_shown;
        }
        if f1 {
            self.help_shown = !self.help_shown;
        } else if esc {
            self.help_shown = false;
        }
        if f3 {
            self.overlay_shown = !self.overlay_shown;
        }
        if f12 && self.script.is_none() {
            self.request_screenshot(ctx, ShotPurpose::Button);
        }
        if quit {
            // The same as closing the window: a script that is cut short still fails.
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
    }

    /// Every control, in a window over the 3D area (F1).
    fn help_window(&mut self, ctx: &egui::Context) {
        let mut open = self.help_shown;
        egui::Window::new("Controls")
            .open(&mut open)
            .collapsible(false)
            .resizable(false)
            .anchor(egui::Align2::CENTER_CENTER, egui::Vec2::ZERO)
            .show(ctx, |ui| {
                egui::Grid::new("help grid").num_columns(2).show(ui, |ui| {
                    for (keys, what) in CONTROLS {
                        ui.strong(*keys);
                        ui.label(*what);
                        ui.end_row();
                    }
                });
            });
        self.help_shown = open;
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
        self.shortcuts(&ctx);
        if self.panel_shown {
            let now = Instant::now();
            self.refresh_panel_live(now);
            let layer = ui.layer_id();
            let start = ctx.graphics(|g| g.get(layer).map_or(0, |l| l.next_idx().0));
            // The panel's background is the window's clear colour (`clear_color`), not a filled
            // rectangle: on lavapipe every pixel egui fills costs its shader on the CPU.
            let panel = egui::Panel::left("controls")
                .frame(egui::Frame::side_top_panel(ui.style()).fill(Color32::TRANSPARENT))
                .resizable(true)
                .default_size(330.0)
                .size_range(panels::PANEL_WIDTH.0..=panels::PANEL_WIDTH.1)
                .show(ui, |ui| {
                    egui::ScrollArea::vertical().show(ui, |ui| self.side_panel(ui, &ctx));
                });
            let clear = eframe::App::clear_color(self, &ctx.global_style().visuals);
            self.panel_cache
                .capture(&ctx, &self.rs, layer, start, panel.response.rect, clear);
            if let Some(after) = self.panel_live_behind(now) {
                ctx.request_repaint_after(after);
            }
        }
        egui::CentralPanel::no_frame().show(ui, |ui| self.view_panel(ui, &ctx));
        if self.help_shown {
            self.help_window(&ctx);
        }
    }

    /// Tab toggles the panel. Taken out of the input before egui sees it, because egui would
    /// also move its keyboard focus, and sooner or later into the path field, which then keeps
    /// the keys. Inside a text field Tab stays egui's.
    fn raw_input_hook(&mut self, ctx: &egui::Context, raw_input: &mut egui::RawInput) {
        if ctx.text_edit_focused() {
            return;
        }
        raw_input.events.retain(|e| match e {
            egui::Event::Key {
                key: Key::Tab,
                pressed,
                modifiers,
                ..
            } if modifiers.is_none() => {
                if *pressed {
                    self.tab_pressed = true;
                }
                false
            }
            _ => true,
        });
    }

    /// The panel's colour: the panel is drawn without a fill of its own, and the 3D area is
    /// covered by the image (or painted black until there is one).
    fn clear_color(&self, visuals: &egui::Visuals) -> [f32; 4] {
        visuals.panel_fill.to_normalized_gamma_f32()
    }
}
