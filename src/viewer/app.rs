//! Opening the window, and reopening it on a new device when the old one is lost.

use super::*;

/// How many times a lost device is replaced before the viewer gives up.
pub(super) const MAX_DEVICE_LOSSES: u32 = 2;

/// Fault injection for the test of device loss: destroy the device before this many casts
/// (in the first window only, so that the replacement device survives).
pub(super) const LOSE_DEVICE_ENV: &str = "PINHOLE_VIEWER_LOSE_DEVICE_AFTER";

/// How the window presents its frames: without waiting for the display's refresh on a CPU device
/// (lavapipe), with it elsewhere.
///
/// Why: on a CPU device every frame is far slower than any refresh, and a FIFO present makes
/// the next frame wait for the next one on top. Under Xvfb (bunny, 1280×720 3D area, panel
/// hidden, adaptive resolution, two runs each, the binaries alternating) the frame interval was
/// 50.2 and 44.2 ms with FIFO, 34.1 and 30.2 ms without. Tearing is no concern at those rates,
/// and the window repaints only when something changes.
pub(super) fn present_mode(info: &wgpu::AdapterInfo) -> wgpu::PresentMode {
    if info.device_type == wgpu::DeviceType::Cpu {
        wgpu::PresentMode::AutoNoVsync
    } else {
        wgpu::PresentMode::AutoVsync
    }
}

/// Open the window on `scene` and run until it is closed (or the script ends).
///
/// Fails before any window opens if the GPU or the scene's upload fails; in scripted mode, fails
/// when the script cannot finish. A lost device closes the window; the viewer then creates a new
/// device and reopens it where it was (a script starts over), twice at most.
pub fn run(mut scene: Scene, mut opts: ViewOptions) -> anyhow::Result<()> {
    let scripted = opts.script.is_some();
    let mut restart = Restart::default();
    exit::install_panic_hook();
    exit::install_signal_handlers();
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
        native.wgpu_options.surface.present_mode = present_mode(&gpu.adapter.get_info());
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
                    let loaded = Loaded::new(scene, caster, 0);
                    let viewer =
                        Viewer::new(cc, rs, gpu, loaded, app_opts, app_restart, app_outcome);
                    Ok(Box::new(viewer))
                }),
            )
        }));
        let exit = outcome.lock().unwrap_or_else(|p| p.into_inner()).take();
        let gone = exit::take_window_gone();
        match ran {
            Ok(r) => r.map_err(|e| anyhow!("could not open the viewer window: {e}"))?,
            // Destroyed from outside: a close, as far as the user is concerned.
            Err(_) if gone && scripted => {
                bail!("the window was destroyed before the scripted frames were done")
            }
            Err(_) if gone => {
                eprintln!("the window was closed from outside");
                return Ok(());
            }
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
                opts.target_ms = r.target_ms;
                restart = Restart {
                    fly: Some(r.fly),
                    cost_scale: Some(r.cost_scale),
                    notice: Some(format!("recovered from a lost device: {}", r.message)),
                    losses,
                };
            }
            None if scripted && exit::interrupted() => {
                bail!("interrupted before the scripted frames were done")
            }
            None if scripted => bail!("the window was closed before the scripted frames were done"),
            None => return Ok(()),
        }
    }
}

/// What carries over into a window reopened on a new device.
#[derive(Default)]
pub(super) struct Restart {
    pub(super) fly: Option<FlyCamera>,
    pub(super) cost_scale: Option<f32>,
    pub(super) notice: Option<String>,
    pub(super) losses: u32,
}

/// Where the window was when its device was lost.
pub(super) struct Resume {
    pub(super) message: String,
    pub(super) scene: Scene,
    pub(super) fly: FlyCamera,
    pub(super) shade: ShadeMode,
    pub(super) methods: Methods,
    pub(super) accel: AccelChoice,
    pub(super) scale: f32,
    pub(super) target_ms: f64,
    pub(super) cost_scale: f32,
    pub(super) losses: u32,
}

/// Why a window closed.
pub(super) enum Exit {
    /// The user closed it, or the script ended.
    Done(Result<(), String>),
    /// The device was lost; reopen on a new one.
    DeviceLost(Box<Resume>),
}

pub(super) fn title(path: &Path) -> String {
    format!("pinhole view — {}", path.display())
}

pub(super) type Outcome = Arc<Mutex<Option<Exit>>>;

impl Viewer {
    pub(super) fn new(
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
        let alive = exit::Alive::default();
        exit::watch_interrupts(cc.egui_ctx.clone(), Arc::downgrade(&alive));
        let show = ShowPipelines::new(&rs.device, rs.target_format);
        rs.renderer
            .write()
            .callback_resources
            .insert(panel_cache::PanelPainter::new(
                &rs.device,
                rs.target_format,
                show.clone(),
            ));
        let panel_live = PanelLive::empty(fly.camera());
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
            scale: opts.scale.clamp(adapt::MIN_SCALE, 1.0),
            target_ms: opts.target_ms,
            adapt: adapt::ScaleController::new(opts.target_ms, opts.scale),
            cast_scale: opts.scale.clamp(adapt::MIN_SCALE, 1.0),
            smooth_upscale: true,
            show,
            view: None,
            last_key: None,
            shown: None,
            history: VecDeque::new(),
            casts: 0,
            last_cast_at: None,
            flight: camera::FlightClock::default(),
            epoch: Instant::now(),
            moving_cast_at: None,
            panel_shown: !opts.hide_panel,
            panel_cache: panel_cache::PanelCache::new(opts.panel_cache),
            panel_live,
            help_shown: false,
            tab_pressed: false,
            picked: None,
            bookmarks: [None; 9],
            orbit_mode: false,
            overlay_shown: opts.script.is_none() || opts.overlay,
            _alive: alive,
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
                idle_panel_draws: 0,
            }),
            outcome: outcome.clone(),
            loaded,
        }
    }

    pub(super) fn finish(&mut self, ctx: &egui::Context, result: Result<(), String>) {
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

    pub(super) fn fail_script(&mut self, ctx: &egui::Context, message: String) {
        if self.script.is_some() {
            self.finish(ctx, Err(message));
        }
    }

    /// The device is gone: egui cannot paint with it either. Throw this frame away (its shapes
    /// would make egui-wgpu panic), paint nothing from now on, and close for a new device.
    pub(super) fn device_lost(&mut self, ctx: &egui::Context, message: String) {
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
            target_ms: self.target_ms,
            cost_scale: self.cost_scale,
            losses: self.losses,
        };
        let mut slot = self.outcome.lock().unwrap_or_else(|p| p.into_inner());
        *slot = Some(Exit::DeviceLost(Box::new(resume)));
        drop(slot);
        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
    }
}
