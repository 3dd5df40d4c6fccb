//! The side panel drawn into a texture of its own, and shown from that texture on every frame in
//! which it has not changed.
//!
//! Why: on lavapipe egui's mesh shader runs on the CPU, once per 4×4 block of every glyph and
//! widget triangle, re-encoding the font atlas's sRGB texels with three `pow`s per fragment.
//! Callgrind put the panel at about 58 M instructions a frame (bunny, 1280×720 3D area at scale
//! 0.1: as much as the cast), and perf at about 10 ms of CPU a frame on the dragon at
//! `--scale 0.1`. Yet the panel changes only when the user touches it or when its figures
//! refresh, not with every move of the camera.
//!
//! How: once egui has laid the panel out, its shapes are taken out of their layer (so that eframe
//! neither tessellates nor draws them) and one paint callback takes their place. When the shapes
//! differ from those last drawn, the callback's `prepare` draws them into the panel texture with a
//! second `egui_wgpu::Renderer` (egui's own pipeline and options, bound to eframe's font atlas),
//! cleared to the window's clear colour; its `paint` copies the texture into the window with the
//! show pipeline's nearest entry point, one texel to one pixel. The bytes are those eframe would
//! have drawn (the test below compares them). Popups, tooltips and the help window are other
//! layers, which eframe draws as before. While the camera moves, the panel's live figures refresh
//! every [`LIVE_REFRESH`] only (`PanelLive`); the overlay in the 3D area has them every frame.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use eframe::egui_wgpu::{self, CallbackTrait, RenderState, ScreenDescriptor};
use eframe::wgpu;
use egui::epaint::{ClippedPrimitive, ClippedShape, Primitive, TextureId};
use egui::layers::ShapeIdx;
use egui::{LayerId, PaintCallbackInfo, Rect};

use super::show::{ShowImage, ShowPipelines};

/// How often the panel's live figures (the last cast, the plot, the camera) refresh while the
/// camera moves: each refresh redraws the panel.
pub(super) const LIVE_REFRESH: Duration = Duration::from_millis(250);

/// Whether the panel's live figures are due for a refresh at `now`, last taken at `taken`. While
/// nothing moves they follow every frame (such frames come only from input or a finished cast).
pub(super) fn live_due(taken: Option<Instant>, now: Instant, moving: bool) -> bool {
    !moving || taken.is_none_or(|t| now.saturating_duration_since(t) >= LIVE_REFRESH)
}

/// The panel's side of the cache, kept in the viewer: what was drawn last, and whether to draw.
pub(super) struct PanelCache {
    /// Off: the panel's shapes stay egui's, drawn every frame (`--no-panel-cache`).
    enabled: bool,
    /// The shapes last drawn into the texture (in its coordinates), and the texture's size.
    drawn: Option<(Vec<ClippedShape>, [u32; 2])>,
    /// Draw again next frame whatever the shapes: the font atlas was being replaced.
    again: bool,
    /// Times the panel was drawn into the texture.
    draws: u64,
}

impl PanelCache {
    /// A cache, or (`enabled` false) the panel drawn by egui every frame.
    pub(super) fn new(enabled: bool) -> PanelCache {
        PanelCache {
            enabled,
            drawn: None,
            again: false,
            draws: 0,
        }
    }

    /// Times the panel has been drawn into its texture.
    pub(super) fn draws(&self) -> u64 {
        self.draws
    }

    /// Whether `shapes` at `size` must be drawn: they are not those last drawn.
    fn needs_draw(&self, shapes: &[ClippedShape], size: [u32; 2]) -> bool {
        self.again
            || !self
                .drawn
                .as_ref()
                .is_some_and(|(s, sz)| *sz == size && s.as_slice() == shapes)
    }

    /// Takes the shapes that the panel (drawn in `rect`) added to `layer` from index `start`,
    /// and puts the callback that shows the panel texture in their place, drawing the texture
    /// first if they changed. Leaves them to egui when the cache is off or the font atlas is not
    /// there yet (the first frame).
    pub(super) fn capture(
        &mut self,
        ctx: &egui::Context,
        rs: &RenderState,
        layer: LayerId,
        start: usize,
        rect: Rect,
        clear: [f32; 4],
    ) {
        if !self.enabled {
            return;
        }
        let ppp = ctx.pixels_per_point();
        let screen = ctx.viewport_rect().size() * ppp;
        let info = PaintCallbackInfo {
            viewport: rect,
            clip_rect: rect,
            pixels_per_point: ppp,
            screen_size_px: [screen.x.round() as u32, screen.y.round() as u32],
        };
        let px = info.viewport_in_pixels();
        if px.width_px <= 0 || px.height_px <= 0 {
            return;
        }
        let size = [px.width_px as u32, px.height_px as u32];
        let Some((font, font_options)) = rs
            .renderer
            .read()
            .texture(&TextureId::default())
            .and_then(|t| Some((t.texture.clone()?, t.options.unwrap_or_default())))
        else {
            return;
        };
        let mut shapes: Vec<ClippedShape> = ctx.graphics(|g| {
            g.get(layer)
                .map(|l| l.all_entries().skip(start).cloned().collect())
                .unwrap_or_default()
        });
        if shapes.is_empty() {
            return;
        }
        // Into the texture's coordinates: its top left corner is the panel's.
        let origin = egui::vec2(px.left_px as f32, px.top_px as f32) / ppp;
        if origin != egui::Vec2::ZERO {
            let to_texture = egui::emath::TSTransform::from_translation(-origin);
            for s in &mut shapes {
                s.transform(to_texture);
            }
        }
        let job = if self.needs_draw(&shapes, size) {
            let primitives = ctx.tessellate(shapes.clone(), ppp);
            // A font atlas that has outgrown eframe's texture is replaced after this frame's
            // callbacks are prepared: the glyphs new this frame are drawn right only next frame.
            let atlas = ctx.fonts(|f| f.font_image_size());
            self.again = atlas != [font.width() as usize, font.height() as usize];
            if self.again {
                ctx.request_repaint();
            }
            self.drawn = Some((shapes, size));
            self.draws += 1;
            Some(PanelJob {
                primitives,
                size,
                ppp,
                font,
                font_options,
                clear,
            })
        } else {
            None
        };
        let callback = PanelImage {
            job: Mutex::new(job),
        };
        let end = start + self.drawn.as_ref().map_or(0, |(s, _)| s.len());
        ctx.graphics_mut(|g| {
            let list = g.entry(layer);
            for i in start..end {
                list.reset_shape(ShapeIdx(i));
            }
            list.set(
                ShapeIdx(start),
                rect,
                egui::Shape::Callback(egui_wgpu::Callback::new_paint_callback(rect, callback)),
            );
        });
    }
}

/// One drawing of the panel into its texture: egui's primitives for it, in its coordinates.
pub(super) struct PanelJob {
    primitives: Vec<ClippedPrimitive>,
    size: [u32; 2],
    ppp: f32,
    /// eframe's font atlas, and how eframe samples it.
    font: wgpu::Texture,
    font_options: egui::TextureOptions,
    /// The window's clear colour, which the panel has for background.
    clear: [f32; 4],
}

/// A render pass into `view`, cleared to `clear` (egui's gamma-space colour, as eframe clears the
/// window with it), in the form egui's renderer draws into.
fn cleared_pass(
    encoder: &mut wgpu::CommandEncoder,
    view: &wgpu::TextureView,
    clear: [f32; 4],
) -> wgpu::RenderPass<'static> {
    let [r, g, b, a] = clear.map(f64::from);
    encoder
        .begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("panel"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view,
                resolve_target: None,
                depth_slice: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        })
        .forget_lifetime()
}

/// The paint callback in the panel's place: draws the texture if there is a job, then shows it.
struct PanelImage {
    /// Taken by `prepare`, which egui calls once a frame.
    job: Mutex<Option<PanelJob>>,
}

impl CallbackTrait for PanelImage {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen_descriptor: &ScreenDescriptor,
        egui_encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        let job = self.job.lock().unwrap_or_else(|p| p.into_inner()).take();
        if let (Some(job), Some(painter)) = (job, resources.get_mut::<PanelPainter>()) {
            painter.draw(device, queue, egui_encoder, job);
        }
        Vec::new()
    }

    fn paint(
        &self,
        info: PaintCallbackInfo,
        render_pass: &mut wgpu::RenderPass<'static>,
        resources: &egui_wgpu::CallbackResources,
    ) {
        if let Some(painter) = resources.get::<PanelPainter>() {
            painter.show(&info, render_pass);
        }
    }
}

/// The GPU side of the cache, kept in eframe's callback resources: the texture, the renderer
/// that draws into it, and the show pipelines that copy it to the window.
pub(super) struct PanelPainter {
    renderer: egui_wgpu::Renderer,
    format: wgpu::TextureFormat,
    show: ShowPipelines,
    texture: Option<PanelTexture>,
    /// eframe's font atlas as registered with `renderer`, and under which id.
    font: Option<(wgpu::Texture, TextureId)>,
}

/// Two textures: egui draws into `drawn`, which is then copied into `shown`, the one the window
/// samples. On lavapipe, sampling in the window's pass a texture that had just been rendered into
/// made llvmpipe write the next cast's timestamp queries only after its dispatches (GPU times of
/// about 0.05 ms for 5 ms casts, for one to three casts after each panel draw); a texture that is
/// only ever copied into, as the cast's image is only ever written by the kernel, does not.
struct PanelTexture {
    drawn: wgpu::Texture,
    drawn_view: wgpu::TextureView,
    shown: wgpu::Texture,
    size: [u32; 2],
    show: ShowImage,
}

impl PanelPainter {
    /// A painter for a window of `format`, with the options eframe's renderer has (pinhole's
    /// window turns dithering off and has no multisampling or depth).
    pub(super) fn new(
        device: &wgpu::Device,
        format: wgpu::TextureFormat,
        show: ShowPipelines,
    ) -> PanelPainter {
        let options = egui_wgpu::RendererOptions {
            dithering: false,
            ..Default::default()
        };
        PanelPainter {
            renderer: egui_wgpu::Renderer::new(device, format, options),
            format,
            show,
            texture: None,
            font: None,
        }
    }

    /// Draws `job` into the panel texture (made or remade at its size).
    pub(super) fn draw(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        mut job: PanelJob,
    ) {
        if self.texture.as_ref().is_none_or(|t| t.size != job.size) {
            let texture = |label, usage| {
                device.create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d {
                        width: job.size[0],
                        height: job.size[1],
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format: self.format,
                    usage,
                    view_formats: &[],
                })
            };
            let drawn = texture(
                "panel (drawn)",
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            );
            let shown = texture(
                "panel (shown)",
                wgpu::TextureUsages::COPY_DST | wgpu::TextureUsages::TEXTURE_BINDING,
            );
            let show = self.show.bind_view(
                device,
                &shown.create_view(&Default::default()),
                wgpu::FilterMode::Nearest,
            );
            self.texture = Some(PanelTexture {
                drawn_view: drawn.create_view(&Default::default()),
                drawn,
                shown,
                size: job.size,
                show,
            });
        }
        let font_id = self.bind_font(device, &job.font, job.font_options);
        for p in &mut job.primitives {
            if let Primitive::Mesh(mesh) = &mut p.primitive
                && mesh.texture_id == TextureId::default()
            {
                mesh.texture_id = font_id;
            }
        }
        let screen = ScreenDescriptor {
            size_in_pixels: job.size,
            pixels_per_point: job.ppp,
        };
        self.renderer
            .update_buffers(device, queue, encoder, &job.primitives, &screen);
        let Some(target) = &self.texture else { return };
        let mut pass = cleared_pass(encoder, &target.drawn_view, job.clear);
        self.renderer.render(&mut pass, &job.primitives, &screen);
        drop(pass);
        encoder.copy_texture_to_texture(
            target.drawn.as_image_copy(),
            target.shown.as_image_copy(),
            wgpu::Extent3d {
                width: target.size[0],
                height: target.size[1],
                depth_or_array_layers: 1,
            },
        );
    }

    /// eframe's font atlas as a texture of `renderer`, registered again when eframe replaced it.
    fn bind_font(
        &mut self,
        device: &wgpu::Device,
        font: &wgpu::Texture,
        options: egui::TextureOptions,
    ) -> TextureId {
        if let Some((bound, id)) = &self.font
            && bound == font
        {
            return *id;
        }
        let filter = |f: egui::TextureFilter| match f {
            egui::TextureFilter::Nearest => wgpu::FilterMode::Nearest,
            egui::TextureFilter::Linear => wgpu::FilterMode::Linear,
        };
        let address = match options.wrap_mode {
            egui::TextureWrapMode::ClampToEdge => wgpu::AddressMode::ClampToEdge,
            egui::TextureWrapMode::Repeat => wgpu::AddressMode::Repeat,
            egui::TextureWrapMode::MirroredRepeat => wgpu::AddressMode::MirrorRepeat,
        };
        let sampler = wgpu::SamplerDescriptor {
            label: Some("panel font"),
            mag_filter: filter(options.magnification),
            min_filter: filter(options.minification),
            mipmap_filter: match options.mipmap_mode {
                Some(egui::TextureFilter::Linear) => wgpu::MipmapFilterMode::Linear,
                _ => wgpu::MipmapFilterMode::Nearest,
            },
            address_mode_u: address,
            address_mode_v: address,
            ..Default::default()
        };
        let view = font.create_view(&Default::default());
        let id = match &self.font {
            Some((_, id)) => {
                self.renderer
                    .update_egui_texture_from_wgpu_texture_with_sampler_options(
                        device, &view, sampler, *id,
                    );
                *id
            }
            None => self
                .renderer
                .register_native_texture_with_sampler_options(device, &view, sampler),
        };
        self.font = Some((font.clone(), id));
        id
    }

    /// Copies the texture into the window at the callback's top left corner, texel for pixel.
    fn show(&self, info: &PaintCallbackInfo, render_pass: &mut wgpu::RenderPass<'static>) {
        let Some(t) = &self.texture else { return };
        let px = info.viewport_in_pixels();
        render_pass.set_viewport(
            px.left_px as f32,
            px.top_px as f32,
            t.size[0] as f32,
            t.size[1] as f32,
            0.0,
            1.0,
        );
        t.show.draw(render_pass);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn live_figures_refresh_every_quarter_second_while_moving_and_always_when_still() {
        let t0 = Instant::now();
        assert!(live_due(None, t0, true), "the first refresh is due at once");
        assert!(!live_due(Some(t0), t0 + Duration::from_millis(100), true));
        assert!(live_due(Some(t0), t0 + LIVE_REFRESH, true));
        assert!(live_due(Some(t0), t0 + Duration::from_millis(1), false));
    }

    fn label_shapes(ctx: &egui::Context, text: &str) -> Vec<ClippedShape> {
        let mut out = ctx.run_ui(egui::RawInput::default(), |ui| {
            ui.label(text);
        });
        out.textures_delta.clear();
        out.shapes
    }

    /// A panel-like UI: text, buttons, a slider, a frame-time plot.
    fn sample_ui(ui: &mut egui::Ui) {
        ui.heading("pinhole");
        ui.label("640×360: 12.34 ms GPU, 12.90 ms wall, 18.7 Mrays/s");
        let _ = ui.button("Copy camera");
        let mut v = 0.5f32;
        ui.add(egui::Slider::new(&mut v, 0.0..=1.0).text("resolution scale"));
        let points: egui_plot::PlotPoints = (0..40).map(|i| [i as f64, (i % 7) as f64]).collect();
        egui_plot::Plot::new("plot")
            .height(80.0)
            .show(ui, |p| p.line(egui_plot::Line::new("wall", points)));
    }

    /// Reads an `Rgba8Unorm` texture of `size` back.
    fn read(gpu: &crate::gpu::Gpu, texture: &wgpu::Texture, size: [u32; 2]) -> Vec<u8> {
        let padded = (size[0] * 4).div_ceil(256) * 256;
        let buffer = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: (padded * size[1]) as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        enc.copy_texture_to_buffer(
            texture.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded),
                    rows_per_image: None,
                },
            },
            wgpu::Extent3d {
                width: size[0],
                height: size[1],
                depth_or_array_layers: 1,
            },
        );
        gpu.queue.submit([enc.finish()]);
        let slice = buffer.slice(..);
        slice.map_async(wgpu::MapMode::Read, |r| r.expect("mapping"));
        gpu.device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("poll");
        let data = slice.get_mapped_range().expect("mapped");
        (0..size[1] as usize)
            .flat_map(|y| data[y * padded as usize..][..size[0] as usize * 4].to_vec())
            .collect()
    }

    /// The cached panel shows exactly the bytes egui would have drawn in its place: the same
    /// primitives through a renderer of egui's, cleared to the same colour, then copied to the
    /// window texel for pixel. Needs an adapter (lavapipe in CI).
    #[test]
    fn the_panel_texture_shows_the_pixels_egui_would_draw() {
        let gpu = match crate::gpu::Gpu::new() {
            Ok(g) => g,
            Err(e) => {
                eprintln!("SKIPPED: no GPU adapter ({e})");
                return;
            }
        };
        let (device, queue) = (&gpu.device, &gpu.queue);
        let format = wgpu::TextureFormat::Rgba8Unorm;
        let size = [300u32, 220];
        let ctx = egui::Context::default();
        ctx.set_visuals(egui::Visuals::dark());
        let input = || egui::RawInput {
            screen_rect: Some(Rect::from_min_size(
                egui::Pos2::ZERO,
                egui::vec2(size[0] as f32, size[1] as f32),
            )),
            ..Default::default()
        };
        // Two passes: the second lays the plot out with the sizes the first measured.
        let mut first = ctx.run_ui(input(), sample_ui);
        let mut out = ctx.run_ui(input(), sample_ui);
        let ppp = out.pixels_per_point;
        let clear = egui::Visuals::dark().panel_fill.to_normalized_gamma_f32();
        let target = |usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: None,
                size: wgpu::Extent3d {
                    width: size[0],
                    height: size[1],
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: usage | wgpu::TextureUsages::COPY_SRC,
                view_formats: &[],
            })
        };
        let screen = ScreenDescriptor {
            size_in_pixels: size,
            pixels_per_point: ppp,
        };
        let pass = |enc: &mut wgpu::CommandEncoder, view: &wgpu::TextureView| {
            cleared_pass(enc, view, clear)
        };

        // What eframe does: egui's renderer straight into the window.
        let options = egui_wgpu::RendererOptions {
            dithering: false,
            ..Default::default()
        };
        let mut direct = egui_wgpu::Renderer::new(device, format, options);
        for frame in [&mut first, &mut out] {
            for (id, deltas) in &frame.textures_delta.set {
                for delta in deltas {
                    direct.update_texture(device, queue, *id, delta);
                }
            }
            frame.textures_delta.clear();
        }
        let window_a = target(wgpu::TextureUsages::RENDER_ATTACHMENT);
        let primitives = ctx.tessellate(out.shapes.clone(), ppp);
        let mut enc = device.create_command_encoder(&Default::default());
        direct.update_buffers(device, queue, &mut enc, &primitives, &screen);
        {
            let mut p = pass(&mut enc, &window_a.create_view(&Default::default()));
            direct.render(&mut p, &primitives, &screen);
        }
        queue.submit([enc.finish()]);

        // The cache: drawn into the panel texture, then shown in a window of its own.
        let font = direct
            .texture(&TextureId::default())
            .and_then(|t| t.texture.clone())
            .expect("the font atlas was uploaded");
        let mut painter = PanelPainter::new(device, format, ShowPipelines::new(device, format));
        let job = PanelJob {
            primitives: ctx.tessellate(out.shapes.clone(), ppp),
            size,
            ppp,
            font,
            font_options: egui::TextureOptions::default(),
            clear,
        };
        let window_b = target(wgpu::TextureUsages::RENDER_ATTACHMENT);
        let mut enc = device.create_command_encoder(&Default::default());
        painter.draw(device, queue, &mut enc, job);
        {
            let mut p = pass(&mut enc, &window_b.create_view(&Default::default()));
            let rect = Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(300.0, 220.0) / ppp);
            let info = PaintCallbackInfo {
                viewport: rect,
                clip_rect: rect,
                pixels_per_point: ppp,
                screen_size_px: size,
            };
            painter.show(&info, &mut p);
        }
        queue.submit([enc.finish()]);

        let a = read(&gpu, &window_a, size);
        let b = read(&gpu, &window_b, size);
        let background = a.chunks(4).filter(|p| p[..3] != a[..3]).count();
        assert!(
            background > 2000,
            "the sample UI drew something ({background} pixels off the background)"
        );
        let differ = a.chunks(4).zip(b.chunks(4)).filter(|(x, y)| x != y).count();
        assert_eq!(
            differ, 0,
            "pixels that differ between egui's drawing and the cache's"
        );
    }

    #[test]
    fn unchanged_shapes_are_not_drawn_again() {
        let ctx = egui::Context::default();
        let a = label_shapes(&ctx, "12.3 ms");
        let b = label_shapes(&ctx, "12.3 ms");
        let c = label_shapes(&ctx, "12.4 ms");
        let mut cache = PanelCache::new(true);
        assert!(cache.needs_draw(&a, [100, 50]), "nothing drawn yet");
        cache.drawn = Some((a.clone(), [100, 50]));
        assert!(!cache.needs_draw(&b, [100, 50]), "the same shapes again");
        assert!(cache.needs_draw(&c, [100, 50]), "one digit changed");
        assert!(cache.needs_draw(&b, [101, 50]), "the panel was resized");
        cache.again = true;
        assert!(
            cache.needs_draw(&b, [100, 50]),
            "the font atlas was replaced"
        );
    }
}
