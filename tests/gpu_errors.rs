//! GPU faults become clear errors, never panics: buffers beyond the adapter's limits are refused
//! up front, and a lost device is reported.

mod common;

use common::*;
use pinhole::gpu::{Gpu, GpuError};
use pinhole::render::{Caster, RenderOptions};

#[test]
fn images_beyond_the_limits_are_refused_up_front() {
    let g = gpu();
    let max = g.device.limits().max_texture_dimension_2d;
    let err = pinhole::gpu::renderer::Target::new(&g.device, max + 1, 8, false)
        .err()
        .expect("too wide");
    assert!(matches!(err, GpuError::TooLarge { .. }), "{err}");
    assert!(
        err.to_string().contains("max_texture_dimension_2d"),
        "{err}"
    );
    // An AOV image bigger than one storage binding may be.
    let limit = g.device.limits().max_storage_buffer_binding_size;
    let side = ((limit / 16) as f64).sqrt() as u32 + 64;
    if side <= max {
        let err = pinhole::gpu::renderer::Target::new(&g.device, side, side, true)
            .err()
            .expect("too big");
        let msg = err.to_string();
        assert!(
            msg.contains("max_storage_buffer_binding_size") && msg.contains("AOV"),
            "{msg}"
        );
    }
}

#[test]
fn a_lost_device_is_an_error_not_a_crash() {
    // A device of its own: this test destroys it.
    let g = Gpu::new().unwrap_or_else(|e| panic!("{e}"));
    let scene = load(&scene_file("ray/snowman.ray"));
    let mut caster = Caster::new(&g.device, &g.queue, &scene).unwrap();
    let opts = RenderOptions {
        width: 32,
        height: 24,
        ..Default::default()
    };
    caster.render(&g.device, &g.queue, &scene, &opts).unwrap();
    g.device.destroy();
    let result = caster
        .render(&g.device, &g.queue, &scene, &opts)
        .map(|_| ())
        .and_then(|_| g.errors.check("rendering"));
    let err = result.expect_err("rendering on a destroyed device must fail");
    eprintln!("{err}");
    assert!(
        matches!(err, GpuError::DeviceLost(_) | GpuError::Validation(_)),
        "{err}"
    );
}

/// A scene whose arrays exceed the device's storage-binding limit is refused before anything is
/// allocated, naming the buffer, the scene's need and the limit (here a device asked for a
/// 1 MiB limit, so that a small mesh hits it).
#[test]
fn scenes_beyond_the_binding_limit_are_refused_naming_the_limit() {
    let g = gpu();
    let mut desc = Gpu::device_descriptor(&g.adapter);
    desc.required_limits.max_storage_buffer_binding_size = 1 << 20;
    let (device, queue) = pollster::block_on(g.adapter.request_device(&desc)).unwrap();
    let scene = load(&scene_file("meshes/odedstein-torus.obj"));
    // 4,608 triangles × 48 bytes fit; make the mesh bigger than 1 MiB by repeating it.
    let mut big = scene.clone();
    while big.shapes.len() * 48 <= 1 << 20 {
        big.shapes.extend(scene.shapes.iter().cloned());
    }
    let err = Caster::new(&device, &queue, &big)
        .err()
        .expect("over the limit");
    let msg = err.to_string();
    eprintln!("{msg}");
    assert!(matches!(err, GpuError::TooLarge { .. }), "{msg}");
    assert!(
        msg.contains("triangle array")
            && msg.contains("max_storage_buffer_binding_size")
            && msg.contains("1048576"),
        "{msg}"
    );
}
