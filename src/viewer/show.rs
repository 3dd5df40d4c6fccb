//! Showing the cast image: an egui paint callback that draws the [`Target`] into the 3D area with
//! a pipeline of its own (`shaders/viewer/show.wgsl`).
//!
//! Why not an egui image (a textured mesh): egui's mesh shader blends, multiplies by a vertex
//! colour and branches at run time on its filtering and dithering settings, for every pixel. On a
//! GPU that is free; on lavapipe the fragment work runs on the CPU, and the 3D area is most of the
//! window. Measured with callgrind (README, *Viewer*), the window's per-frame instructions were
//! dominated by that shader. Here each fragment loads its texel (or samples it bilinearly when
//! the cast is upscaled) and writes it without blending; the bytes that reach the framebuffer
//! are the cast's, as before.

use eframe::egui_wgpu::{self, CallbackTrait};
use eframe::wgpu;

use crate::gpu::renderer::Target;

/// The shader's source.
pub(super) const SHOW_WGSL: &str = include_str!("../../shaders/viewer/show.wgsl");

/// The two pipelines (nearest and bilinear) for one framebuffer format, and their layout.
/// Cloned for the panel cache (`panel_cache.rs`), which shows its texture with them too.
#[derive(Clone)]
pub(super) struct ShowPipelines {
    layout: wgpu::BindGroupLayout,
    nearest: wgpu::RenderPipeline,
    linear: wgpu::RenderPipeline,
    sampler: wgpu::Sampler,
}

impl ShowPipelines {
    /// Pipelines that draw into `format` (the window's framebuffer format).
    pub(super) fn new(device: &wgpu::Device, format: wgpu::TextureFormat) -> ShowPipelines {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("show"),
            source: wgpu::ShaderSource::Wgsl(SHOW_WGSL.into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("show"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("show"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        // An sRGB framebuffer encodes what the shader writes, so those entry points decode first.
        let srgb = if format.is_srgb() { "_srgb" } else { "" };
        let pipeline = |entry: &str| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("show"),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some("vs_main"),
                    compilation_options: Default::default(),
                    buffers: &[],
                },
                primitive: wgpu::PrimitiveState::default(),
                depth_stencil: None,
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some(&format!("{entry}{srgb}")),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("show"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        ShowPipelines {
            nearest: pipeline("fs_nearest"),
            linear: pipeline("fs_linear"),
            layout,
            sampler,
        }
    }

    /// What the callback needs to show `target`, nearest or bilinear.
    pub(super) fn bind(
        &self,
        device: &wgpu::Device,
        target: &Target,
        filter: wgpu::FilterMode,
    ) -> ShowImage {
        self.bind_view(device, &target.color_view, filter)
    }

    /// What a callback needs to show the texture behind `view`, nearest or bilinear.
    pub(super) fn bind_view(
        &self,
        device: &wgpu::Device,
        view: &wgpu::TextureView,
        filter: wgpu::FilterMode,
    ) -> ShowImage {
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("show"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(view),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::Sampler(&self.sampler),
                },
            ],
        });
        let pipeline = match filter {
            wgpu::FilterMode::Nearest => self.nearest.clone(),
            wgpu::FilterMode::Linear => self.linear.clone(),
        };
        ShowImage {
            pipeline,
            bind_group,
        }
    }
}

/// The paint callback: one draw of three vertices over the callback's viewport, which egui sets
/// to the 3D area's rectangle.
#[derive(Clone)]
pub(super) struct ShowImage {
    pipeline: wgpu::RenderPipeline,
    bind_group: wgpu::BindGroup,
}

impl ShowImage {
    /// The shape that shows the image in `rect` (points).
    pub(super) fn shape(&self, rect: egui::Rect) -> egui::Shape {
        egui::Shape::Callback(egui_wgpu::Callback::new_paint_callback(rect, self.clone()))
    }

    /// The draw itself: the texture over the pass's current viewport.
    pub(super) fn draw(&self, render_pass: &mut wgpu::RenderPass<'_>) {
        render_pass.set_pipeline(&self.pipeline);
        render_pass.set_bind_group(0, &self.bind_group, &[]);
        render_pass.draw(0..3, 0..1);
    }
}

impl CallbackTrait for ShowImage {
    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        render_pass: &mut wgpu::RenderPass<'static>,
        _resources: &egui_wgpu::CallbackResources,
    ) {
        self.draw(render_pass);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shader parses and validates, with every entry point the pipelines name.
    #[test]
    fn show_shader_validates() {
        let module = naga::front::wgsl::parse_str(SHOW_WGSL).expect("show.wgsl parses");
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&module)
        .expect("show.wgsl validates");
        for entry in [
            "vs_main",
            "fs_nearest",
            "fs_linear",
            "fs_nearest_srgb",
            "fs_linear_srgb",
        ] {
            assert!(
                module.entry_points.iter().any(|e| e.name == entry),
                "no entry point {entry}"
            );
        }
    }
}
