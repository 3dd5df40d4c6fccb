// Infinite planes n·p = offset. They have no bounds, so they live outside the BVH and trace()
// tests every one of them for every ray. f64 twin: src/geom/polygon.rs `plane`.

// Kept in sync with src/gpu/layout.rs GpuPlane.
struct Plane {
    normal: vec3<f32>,
    offset: f32,
}

fn plane_setup(o: vec3<f32>, d: vec3<f32>) {}

fn plane_intersect(i: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    let pl = planes[i];
    let denom = dot(pl.normal, d);
    let t = (pl.offset - dot(pl.normal, o)) / denom;
    return select(MISS, t, denom != 0.0 && t > 0.0 && t < t_max);
}

fn plane_normal(i: u32, p: vec3<f32>) -> vec3<f32> {
    return planes[i].normal;
}
