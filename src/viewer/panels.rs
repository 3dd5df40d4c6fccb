//! The side panel: scene, timing, view and structure sections.

use super::*;

/// Warnings the panel lists; a broken file can have hundreds of thousands.
const MAX_WARNINGS_LISTED: usize = 200;

/// The side panel's width range: wide enough for its sliders, and bounded so that nothing long
/// (a path, an error) widens it beyond that.
pub(super) const PANEL_WIDTH: (f32, f32) = (240.0, 460.0);

/// What the panel shows of the casts and the camera: a copy taken every frame while the camera is
/// still, and every [`panel_cache::LIVE_REFRESH`] while it moves, since each new copy redraws the
/// panel (`panel_cache.rs`).
#[derive(Clone)]
pub(super) struct PanelLive {
    history: VecDeque<CastRecord>,
    casts: u64,
    cast_scale: f32,
    camera: Camera,
    fov_deg: f64,
    speed: f64,
    /// When it was taken (`None`: never).
    taken: Option<Instant>,
}

impl PanelLive {
    pub(super) fn empty(camera: Camera) -> PanelLive {
        PanelLive {
            history: VecDeque::new(),
            casts: 0,
            cast_scale: 1.0,
            camera,
            fov_deg: 0.0,
            speed: 0.0,
            taken: None,
        }
    }
}

impl Viewer {
    /// Takes a new copy of the panel's live figures if one is due at `now`.
    pub(super) fn refresh_panel_live(&mut self, now: Instant) {
        let moving = self.history.back().is_some_and(|r| r.moving);
        if !panel_cache::live_due(self.panel_live.taken, now, moving) {
            return;
        }
        let height = self.shown.map_or(720, |k| k.height);
        let camera = self.fly.camera();
        self.panel_live = PanelLive {
            history: self.history.clone(),
            casts: self.casts,
            cast_scale: self.cast_scale,
            fov_deg: camera.edge_fov_y(height).to_degrees(),
            camera,
            speed: self.fly.speed(),
            taken: Some(now),
        };
    }

    /// When the panel's copy is behind the casts, the frame at which the next copy is due (the
    /// last cast of a flight would otherwise reach the panel only with the next input).
    pub(super) fn panel_live_behind(&self, now: Instant) -> Option<std::time::Duration> {
        (self.panel_shown && self.panel_live.casts != self.casts).then(|| {
            self.panel_live.taken.map_or(Default::default(), |t| {
                panel_cache::LIVE_REFRESH.saturating_sub(now.saturating_duration_since(t))
            })
        })
    }

    pub(super) fn side_panel(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        ui.horizontal(|ui| {
            ui.heading("pinhole");
            if ui.small_button("help (F1)").clicked() {
                self.help_shown = !self.help_shown;
            }
            if ui
                .small_button("hide (Tab)")
                .on_hover_text("Tab shows it again")
                .clicked()
            {
                self.panel_shown = false;
            }
        });
        self.scene_section(ui, ctx);
        ui.separator();
        self.timing_section(ui);
        ui.separator();
        self.view_section(ui, ctx);
        ui.separator();
        self.structure_section(ui);
    }

    pub(super) fn scene_section(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        let scene = &self.loaded.scene;
        // Wrapped, and the panel's width bounded, so that a long path cannot widen the panel.
        long_label(ui, format!("scene: {}", scene.path.display()));
        ui.label(&self.loaded.info.kinds);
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
                            .clip_text(true)
                            .hint_text("scene file path"),
                    );
                    let enter = edit.lost_focus() && ui.input(|i| i.key_pressed(Key::Enter));
                    (open, enter)
                },
            )
            .inner;
        if ctx.text_edit_focused() {
            ui.weak("typing: keys go to the field (Esc or a click in the view to fly)");
        }
        if (open || enter) && self.script.is_none() {
            let path = PathBuf::from(self.path_field.trim());
            self.start_loading(ctx, path);
        }
        if let Some(l) = &self.loading {
            ui.horizontal(|ui| {
                ui.spinner();
                long_label(ui, format!("loading {}", l.path.display()));
            });
        }
        let red = Color32::from_rgb(255, 110, 110);
        if let Some(e) = &self.load_error {
            let mut dismissed = false;
            ui.horizontal(|ui| {
                dismissed = ui.small_button("×").on_hover_text("dismiss").clicked();
                long_label(
                    ui,
                    egui::RichText::new(format!("not loaded: {e}")).color(red),
                );
            });
            ui.weak("the previous scene stays open");
            if dismissed {
                self.load_error = None;
            }
        }
        if let Some(e) = &self.cast_error {
            let mut dismissed = false;
            ui.horizontal(|ui| {
                dismissed = ui.small_button("×").on_hover_text("dismiss").clicked();
                long_label(ui, egui::RichText::new(e).color(red));
            });
            if dismissed {
                self.cast_error = None;
            }
        }
        let warnings = &self.loaded.info.warnings;
        if !warnings.is_empty() {
            egui::CollapsingHeader::new(stats::plural(
                warnings.len(),
                "warning while reading the scene",
                "warnings while reading the scene",
            ))
            .id_salt(("warnings", self.loaded.generation))
            .show(ui, |ui| {
                egui::ScrollArea::vertical()
                    .id_salt("warning list")
                    .max_height(160.0)
                    .show(ui, |ui| {
                        for w in warnings.iter().take(MAX_WARNINGS_LISTED) {
                            long_label(ui, egui::RichText::new(w).small());
                        }
                        if warnings.len() > MAX_WARNINGS_LISTED {
                            ui.weak(format!(
                                "… and {} more (pinhole info lists them all)",
                                warnings.len() - MAX_WARNINGS_LISTED
                            ));
                        }
                    });
            });
        }
    }

    pub(super) fn timing_section(&mut self, ui: &mut egui::Ui) {
        let live = &self.panel_live;
        match live.history.back() {
            Some(r) => {
                ui.label(format!(
                    "{}×{}: {:.2} ms GPU, {:.2} ms wall, {:.1} Mrays/s",
                    r.key.width,
                    r.key.height,
                    r.timing.gpu_ms,
                    r.timing.wall_ms,
                    r.mrays_per_s()
                ));
                if r.timing.resumed > 0 {
                    ui.weak(format!(
                        "{} rays resumed in {} more dispatches",
                        r.timing.resumed, r.timing.resume_passes
                    ));
                }
                // The picture is not to be trusted there; `pinhole render` would exit 1.
                if r.timing.unfinished > 0 {
                    ui.colored_label(
                        Color32::from_rgb(230, 150, 60),
                        format!(
                            "{} rays did not finish: those pixels may be wrong",
                            r.timing.unfinished
                        ),
                    );
                }
            }
            None => {
                ui.label("no frame cast yet");
            }
        }
        ui.weak(format!(
            "{} casts so far; none while nothing changes (GPU time from {:?})",
            live.casts,
            self.loaded.caster.renderer.time_source()
        ));
        let gpu: egui_plot::PlotPoints = live
            .history
            .iter()
            .map(|r| [r.index as f64, r.timing.gpu_ms])
            .collect();
        let wall: egui_plot::PlotPoints = live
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
            // Room for four digits from the start: the axis otherwise widens only after a frame
            // whose labels did not fit, and drops them (from about 500 ms) meanwhile.
            .y_axis_min_width(34.0)
            .legend(egui_plot::Legend::default())
            .show(ui, |p| {
                // GPU time last, on top: it is the figure that matters, and wall time hugs it.
                p.line(egui_plot::Line::new("wall", wall));
                p.line(egui_plot::Line::new("GPU", gpu));
            });
    }

    pub(super) fn view_section(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        ui.add(
            egui::Slider::new(&mut self.scale, adapt::MIN_SCALE..=1.0)
                .step_by(0.05)
                .text("resolution scale"),
        )
        .on_hover_text("of still frames; moving frames get at most this");
        let mut adaptive = self.target_ms > 0.0;
        ui.horizontal(|ui| {
            if ui
                .checkbox(&mut adaptive, "adapt while moving")
                .on_hover_text(
                    "cast moving frames at the resolution that holds the target interval",
                )
                .changed()
            {
                self.target_ms = if adaptive { DEFAULT_TARGET_MS } else { 0.0 };
            }
            if adaptive {
                ui.add(
                    egui::DragValue::new(&mut self.target_ms)
                        .range(5.0..=500.0)
                        .speed(1.0)
                        .suffix(" ms"),
                );
            }
        });
        ui.label(format!(
            "casting at scale {:.3}{}",
            self.panel_live.cast_scale,
            if self.panel_live.history.back().is_some_and(|r| r.moving) {
                " (moving)"
            } else {
                " (still)"
            }
        ));
        if self.scale < 1.0 || adaptive {
            ui.checkbox(&mut self.smooth_upscale, "smooth upscaling");
        }
        let mut fov = self.panel_live.fov_deg;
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
        let c = &self.panel_live.camera;
        ui.label(format!(
            "eye ({:.3}, {:.3}, {:.3})\nlooking ({:.3}, {:.3}, {:.3})\nspeed {:.3} units/s",
            c.eye.x, c.eye.y, c.eye.z, c.towards.x, c.towards.y, c.towards.z, self.panel_live.speed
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
        ui.horizontal(|ui| {
            ui.label("mouse:");
            ui.selectable_value(&mut self.orbit_mode, false, "fly")
                .on_hover_text("right drag looks around, the wheel sets the speed");
            ui.selectable_value(&mut self.orbit_mode, true, "orbit (O)")
                .on_hover_text("left drag orbits the pick (else the scene's centre), middle drag pans, the wheel dollies");
        });
        let saved: Vec<String> = (1..=9)
            .filter(|&n| self.bookmarks[n - 1].is_some())
            .map(|n| n.to_string())
            .collect();
        if !saved.is_empty() {
            ui.weak(format!("bookmarks: {} (number keys)", saved.join(" ")));
        }
        if let Some(p) = &self.picked {
            let mut dismissed = false;
            ui.horizontal(|ui| {
                dismissed = ui
                    .small_button("×")
                    .on_hover_text("forget the pick")
                    .clicked();
                ui.add(egui::Label::new(egui::RichText::new(p.describe()).monospace()).wrap());
            });
            if dismissed {
                self.picked = None;
            }
        } else {
            ui.weak("left click in the view: pick");
        }
        if let Some(s) = &self.status {
            long_label(ui, egui::RichText::new(s).small());
        }
    }

    pub(super) fn accel_label(&self) -> String {
        match self.accel.kind() {
            Some(k) => k.describe().to_string(),
            None => format!("auto: {}", self.loaded.info.accel),
        }
    }

    pub(super) fn structure_section(&mut self, ui: &mut egui::Ui) {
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
        if let Some(reason) = &self.loaded.info.auto_reason {
            ui.add(egui::Label::new(egui::RichText::new(reason).small()).wrap());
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
        let s = &self.loaded.info.stats;
        let build_ms = self.loaded.info.build_ms;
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
        long_label(
            ui,
            egui::RichText::new(format!("adapter: {}", self.gpu.adapter_name())).weak(),
        );
    }
}

pub(super) fn shade_label(m: ShadeMode) -> &'static str {
    match m {
        ShadeMode::Shaded => "shaded",
        ShadeMode::Lambert => "lambert (no highlights or shadows)",
        ShadeMode::Normal => "normal",
        ShadeMode::Depth => "depth",
        ShadeMode::Id => "primitive id",
        ShadeMode::Cost => "traversal cost",
    }
}

/// A label that wraps anywhere, not only between words: paths and some errors are one long
/// word, which a plain label lets stick out and the panel then widens to fit.
pub(super) fn long_label(ui: &mut egui::Ui, text: impl Into<egui::RichText>) {
    let job = egui::WidgetText::from(text.into()).into_layout_job(
        ui.style(),
        egui::FontSelection::Default,
        egui::Align::LEFT,
    );
    let mut job = Arc::unwrap_or_clone(job);
    job.wrap.break_anywhere = true;
    ui.add(egui::Label::new(job).wrap());
}
