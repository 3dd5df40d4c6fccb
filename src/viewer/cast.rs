//! Casting the 3D area: what a cast depends on, the image the 3D area shows, and the cast itself.

use super::*;

/// Everything a cast depends on: when none of it changed, nothing is cast.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct CastKey {
    pub(super) camera: Camera,
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) shade: ShadeMode,
    pub(super) methods: Methods,
    pub(super) cost_scale: f32,
    pub(super) generation: u64,
}

/// A finished cast.
#[derive(Clone, Copy, Debug)]
pub(super) struct CastRecord {
    pub(super) index: u64,
    pub(super) key: CastKey,
    pub(super) timing: FrameTiming,
    /// Wall time since the previous cast began: the frame interval while flying (cast, egui's
    /// own painting and presenting), unless the window sat idle in between.
    pub(super) interval_ms: Option<f64>,
    /// The resolution scale it was cast at.
    pub(super) scale: f32,
    /// Whether the camera was moving (so the scale was the adaptive one).
    pub(super) moving: bool,
}

impl CastRecord {
    pub(super) fn mrays_per_s(&self) -> f64 {
        let rays = self.key.width as f64 * self.key.height as f64;
        rays / (self.timing.gpu_ms * 1e-3) / 1e6
    }
}

/// The image the 3D area shows, and the paint callback that shows it.
pub(super) struct View {
    pub(super) target: Target,
    pub(super) show: ShowImage,
    pub(super) filter: wgpu::FilterMode,
}

/// A rectangle of whole physical pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct PixelRect {
    pub(super) x: u32,
    pub(super) y: u32,
    pub(super) width: u32,
    pub(super) height: u32,
}

impl PixelRect {
    /// The whole pixels inside `rect` (in points).
    pub(super) fn inside(rect: Rect, ppp: f32) -> PixelRect {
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

    pub(super) fn to_points(self, ppp: f32) -> Rect {
        Rect::from_min_size(
            pos2(self.x as f32 / ppp, self.y as f32 / ppp),
            egui::vec2(self.width as f32 / ppp, self.height as f32 / ppp),
        )
    }
}

/// The cast size for a 3D area at a resolution scale.
pub(super) fn render_size(area: PixelRect, scale: f32) -> (u32, u32) {
    let s = scale.clamp(0.01, 1.0) as f64;
    let f = |n: u32| ((n as f64 * s).round() as u32).max(1);
    (f(area.width), f(area.height))
}

impl Viewer {
    pub(super) fn filter(&self) -> wgpu::FilterMode {
        if self.cast_scale < 1.0 && self.smooth_upscale {
            wgpu::FilterMode::Linear
        } else {
            // At scale 1 every cast pixel is one screen pixel.
            wgpu::FilterMode::Nearest
        }
    }

    /// Show `target` from now on.
    pub(super) fn attach(&mut self, target: Target) {
        let filter = self.filter();
        let show = self.show.bind(&self.rs.device, &target, filter);
        self.view = Some(View {
            target,
            show,
            filter,
        });
    }

    pub(super) fn update_filter(&mut self) {
        let filter = self.filter();
        if let Some(v) = &mut self.view
            && v.filter != filter
        {
            v.show = self.show.bind(&self.rs.device, &v.target, filter);
            v.filter = filter;
        }
    }

    /// Cast `key` into the view's target, resizing it first if needed.
    pub(super) fn cast(&mut self, key: CastKey) -> Result<FrameTiming, GpuError> {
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
            // The packet walk where the cast has at least one pixel for every 64 primitives
            // (`gpu::packet_pays`): only tiny moving casts of big meshes walk per ray.
            walk: crate::gpu::Walk::Auto,
            // Pixels that cannot see the scene's bounds are filled without a cast.
            cull: true,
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

    /// Cast if anything changed since the last cast (or `forced`); record the outcome, and
    /// when the camera is `moving`, tell the resolution controller how long it took.
    pub(super) fn maybe_cast(
        &mut self,
        ctx: &egui::Context,
        key: CastKey,
        forced: bool,
        moving: bool,
    ) {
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
        // The frame interval the controller learns from: only between two moving casts, and
        // not across a pause.
        let moving_interval_ms = if moving {
            self.moving_cast_at
                .replace(began)
                .map(|t| began.duration_since(t).as_secs_f64() * 1e3)
                .filter(|&ms| ms <= camera::PAUSE_S * 1e3)
        } else {
            self.moving_cast_at = None;
            None
        };
        match self.cast(key) {
            Ok(timing) => {
                self.casts += 1;
                let record = CastRecord {
                    index: self.casts,
                    key,
                    timing,
                    interval_ms,
                    scale: self.cast_scale,
                    moving,
                };
                // Still casts too: their time seeds the scale of the next movement's first frame.
                self.adapt
                    .observe(self.cast_scale, timing.wall_ms, moving_interval_ms);
                if self.print_frame_times {
                    println!(
                        "cast {:>4}: {}x{} (scale {:.3}{}) gpu {:8.3} ms  wall {:8.3} ms  {:8.2} Mrays/s  since last cast {}",
                        record.index,
                        key.width,
                        key.height,
                        record.scale,
                        if moving { ", moving" } else { "" },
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
