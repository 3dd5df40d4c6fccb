//! Scripted mode (`--frames`): the phases of a script, its screenshot and layout file, and the
//! medians it prints.

use super::*;

/// Frames the scripted mode lets pass with nothing changing before its screenshot: they must
/// cast nothing, which is how the scripted mode checks that idle means no GPU work.
pub(super) const IDLE_FRAMES: u32 = 3;

/// Frames the scripted mode waits for the window to settle (or reach `--view-size`).
pub(super) const SETTLE_LIMIT: u32 = 600;

/// Frames the scripted mode waits for the screenshot to come back.
pub(super) const SCREENSHOT_LIMIT: u32 = 120;

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Phase {
    /// Waiting for the window to reach its size and the layout to stop moving.
    Settling { frames: u32, stable: u32 },
    /// Casting scripted frames.
    Casting { done: u32 },
    /// Opening [`Script::open`]; `started` once the loader runs.
    Opening { started: bool, frames: u32 },
    /// The opened scene has arrived (and is cast this frame, if it loaded).
    Opened,
    /// Letting frames pass with nothing changing; `casts` and `panel_draws` are the counts when
    /// idling began.
    Idle {
        left: u32,
        casts: u64,
        panel_draws: u64,
    },
    /// The screenshot was asked for.
    Screenshot { waited: u32 },
    /// Done (or failed): the window is closing.
    Finished,
}

pub(super) struct ScriptState {
    pub(super) script: Script,
    pub(super) phase: Phase,
    /// The casts of the scripted frames.
    pub(super) log: Vec<CastRecord>,
    pub(super) idle_casts: u64,
    /// Times the panel was drawn into its texture while idling: at most once, for the figures of
    /// the last cast, which reach the panel a frame after it.
    pub(super) idle_panel_draws: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum ShotPurpose {
    Script,
    Button,
}

/// What a scripted frame asks of the cast.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct ScriptStep {
    /// Cast this frame, whether or not anything changed.
    pub(super) cast: bool,
    /// The camera is on its way along the path (cast at the adaptive scale).
    pub(super) moving: bool,
}

impl Viewer {
    pub(super) fn take_screenshot(&mut self, ctx: &egui::Context) {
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

    pub(super) fn save_script_outputs(&self, w: u32, h: u32, rgba: &[u8]) -> anyhow::Result<()> {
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
    pub(super) fn layout_json(&self, w: u32, h: u32) -> anyhow::Result<serde_json::Value> {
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
            "target_ms": self.target_ms,
            "cast_scales": self.script.as_ref().map_or(vec![], |s| s.log.iter().map(|r| r.scale).collect()),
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
            "panel_draws": self.panel_cache.draws(),
            "idle_panel_draws": self.script.as_ref().map_or(0, |s| s.idle_panel_draws),
            "device_losses": self.losses,
            "idle_casts": self.script.as_ref().map_or(0, |s| s.idle_casts),
            "pick": self.picked,
            "frames": summary.map(|s| serde_json::json!({
                "width": s.width, "height": s.height, "count": s.count, "median_gpu_ms": s.gpu_ms, "median_wall_ms": s.wall_ms,
                "median_mrays_per_s": s.mrays_per_s,
                "median_interval_ms": if s.interval_ms.is_finite() { Some(s.interval_ms) } else { None },
                "median_moving_scale": if s.moving_scale.is_finite() { Some(s.moving_scale) } else { None },
            })),
            "time_source": self.loaded.caster.renderer.time_source(),
            "adapter": self.gpu.adapter_name(),
        }))
    }

    /// `pinhole render` arguments (after the scene) for what `key` shows.
    pub(super) fn render_args(&self, key: &CastKey) -> Vec<String> {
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

    pub(super) fn render_command(&self, key: &CastKey) -> String {
        let mut words = vec![
            "pinhole".to_string(),
            "render".into(),
            camera::shell_quote(&self.loaded.scene.path.display().to_string()),
        ];
        words.extend(self.render_args(key).iter().map(|w| camera::shell_quote(w)));
        words.join(" ")
    }

    /// One step of the scripted mode: whether this frame must cast, and whether the camera is
    /// moving (a path's frames before its last), so casts at the adaptive scale.
    pub(super) fn script_step(&mut self, ctx: &egui::Context, area: PixelRect) -> ScriptStep {
        let Some(s) = &self.script else {
            return ScriptStep::default();
        };
        ctx.request_repaint();
        let frames = s.script.frames;
        let wants_shot = s.script.screenshot.is_some() || s.script.layout.is_some();
        let (mut cast, mut shot, mut done, mut open) = (false, false, false, None);
        let mut moving = false;
        let mut pick = None;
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
                // The last frame of a path is where the camera comes to rest.
                moving = s.script.path.is_some() && i + 1 < frames;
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
                    panel_draws: self.panel_cache.draws(),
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
                panel_draws: self.panel_cache.draws(),
            },
            Phase::Idle {
                left,
                casts,
                panel_draws,
            } if left > 0 => Phase::Idle {
                left: left - 1,
                casts,
                panel_draws,
            },
            Phase::Idle {
                casts, panel_draws, ..
            } => {
                idle_casts = Some((self.casts - casts, self.panel_cache.draws() - panel_draws));
                pick = s.script.pick;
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
            if let Some((casts, draws)) = idle_casts {
                s.idle_casts = casts;
                s.idle_panel_draws = draws;
            }
        }
        if idle_casts.is_some() {
            self.print_summary();
        }
        if let Some(f) = failure {
            self.finish(ctx, Err(f));
            return ScriptStep::default();
        }
        if let Some(path) = open {
            self.start_loading(ctx, path);
        }
        if let Some((x, y)) = pick {
            // A probe, not a cast: the idle frames stay cast-free.
            self.pick_shown(ctx, x, y);
        }
        if shot {
            self.request_screenshot(ctx, ShotPurpose::Script);
        }
        if done {
            self.finish(ctx, Ok(()));
        }
        ScriptStep { cast, moving }
    }

    pub(super) fn print_summary(&self) {
        let Some(m) = self.script.as_ref().and_then(|s| summarize(&s.log)) else {
            return;
        };
        println!(
            "median of {} frames (the last at {}x{}): gpu {:.3} ms, wall {:.3} ms, \
             {:.2} Mrays/s, frame interval {:.1} ms, scale while moving {:.3} \
             (target {} ms; {:?} on {}); the panel drawn {} times",
            m.count,
            m.width,
            m.height,
            m.gpu_ms,
            m.wall_ms,
            m.mrays_per_s,
            m.interval_ms,
            m.moving_scale,
            self.target_ms,
            self.loaded.caster.renderer.time_source(),
            self.gpu.adapter_name(),
            self.panel_cache.draws()
        );
    }

    pub(super) fn request_screenshot(&mut self, ctx: &egui::Context, purpose: ShotPurpose) {
        let slot = self.shot.clone();
        let c = ctx.clone();
        self.shot_purpose = Some(purpose);
        // egui captures the frame after this one; with nothing changing it shows the same.
        ctx.request_screenshot(move |image| {
            *slot.lock().unwrap_or_else(|p| p.into_inner()) = Some(image);
            c.request_repaint();
        });
    }
}

/// Medians of a script's casts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Summary {
    /// The last cast's size (the still, full-scale one at a path's end).
    pub(super) width: u32,
    pub(super) height: u32,
    /// Scripted casts, whatever their scale.
    pub(super) count: usize,
    pub(super) gpu_ms: f64,
    pub(super) wall_ms: f64,
    pub(super) mrays_per_s: f64,
    /// Median interval between consecutive scripted casts (NaN for one frame).
    pub(super) interval_ms: f64,
    /// Median resolution scale of the moving casts (NaN when none moved).
    pub(super) moving_scale: f64,
}

pub(super) fn summarize(log: &[CastRecord]) -> Option<Summary> {
    let last = log.last()?;
    let of = |f: &dyn Fn(&CastRecord) -> f64| median(&log.iter().map(f).collect::<Vec<_>>());
    let moving: Vec<f64> = log
        .iter()
        .filter(|r| r.moving)
        .map(|r| f64::from(r.scale))
        .collect();
    Some(Summary {
        width: last.key.width,
        height: last.key.height,
        count: log.len(),
        gpu_ms: of(&|r| r.timing.gpu_ms),
        wall_ms: of(&|r| r.timing.wall_ms),
        mrays_per_s: of(&|r| r.mrays_per_s()),
        // The first scripted cast's interval reaches back into the settling frames.
        interval_ms: median(
            &log.iter()
                .skip(1)
                .filter_map(|r| r.interval_ms)
                .collect::<Vec<_>>(),
        ),
        moving_scale: median(&moving),
    })
}
