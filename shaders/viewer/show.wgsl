// Shows the cast image in the viewer's 3D area (src/viewer/show.rs): one triangle that covers the
// viewport egui gives the paint callback, each fragment taking its texel, written without
// blending. egui's own mesh shader would do the same picture with alpha blending, per-vertex
// colour and runtime branches for filtering and dithering, which llvmpipe pays for on every
// pixel of the window's largest rectangle.

@group(0) @binding(0) var image: texture_2d<f32>;
@group(0) @binding(1) var image_sampler: sampler;

struct Varyings {
    @builtin(position) position: vec4<f32>,
    // 0..1 across the viewport, left to right and top to bottom.
    @location(0) uv: vec2<f32>,
}

@vertex
fn vs_main(@builtin(vertex_index) i: u32) -> Varyings {
    // (0,0), (2,0), (0,2): a triangle whose inside covers the unit square.
    let uv = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    return Varyings(vec4<f32>(uv.x * 2.0 - 1.0, 1.0 - uv.y * 2.0, 0.0, 1.0), uv);
}

// The texel under the fragment: at resolution scale 1 each texel is one framebuffer pixel, and
// its bytes reach the (non-sRGB) framebuffer unchanged.
fn nearest(uv: vec2<f32>) -> vec4<f32> {
    let size = textureDimensions(image, 0);
    let texel = min(vec2<u32>(uv * vec2<f32>(size)), size - 1u);
    return textureLoad(image, texel, 0);
}

@fragment
fn fs_nearest(in: Varyings) -> @location(0) vec4<f32> {
    return nearest(in.uv);
}

// Bilinear upscaling of a cast at a lower resolution scale.
fn linear(uv: vec2<f32>) -> vec4<f32> {
    return textureSampleLevel(image, image_sampler, uv, 0.0);
}

@fragment
fn fs_linear(in: Varyings) -> @location(0) vec4<f32> {
    return linear(in.uv);
}

// The same for an sRGB framebuffer, which encodes what it is given: the texture's bytes are
// already sRGB-encoded, so they are decoded here for the framebuffer to encode them back.
fn linear_from_srgb(c: vec3<f32>) -> vec3<f32> {
    let low = c / 12.92;
    let high = pow((c + 0.055) / 1.055, vec3<f32>(2.4));
    return select(high, low, c <= vec3<f32>(0.04045));
}

@fragment
fn fs_nearest_srgb(in: Varyings) -> @location(0) vec4<f32> {
    let c = nearest(in.uv);
    return vec4<f32>(linear_from_srgb(c.rgb), c.a);
}

@fragment
fn fs_linear_srgb(in: Varyings) -> @location(0) vec4<f32> {
    let c = linear(in.uv);
    return vec4<f32>(linear_from_srgb(c.rgb), c.a);
}
