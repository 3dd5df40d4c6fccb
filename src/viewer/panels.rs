//! The side panel: scene, timing, view and structure sections.

use super::*;

impl Viewer {
    pub(super) fn side_panel(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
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

    pub(super) fn scene_section(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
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

    pub(super) fn timing_section(&mut self, ui: &mut egui::Ui) {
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

    pub(super) fn view_section(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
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

    pub(super) fn accel_label(&self) -> String {
        match self.accel.kind() {
            Some(k) => k.describe().to_string(),
            None => format!(
                "auto: {}",
                self.loaded.caster.scene.prepared.accel.kind().describe()
            ),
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
