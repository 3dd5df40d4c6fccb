// Spheres: the buffer layout and the lecture's normal N = (P − O)/|P − O|, shared by the three
// intersection methods (sphere_algebraic.wgsl, sphere_geometric.wgsl, sphere_stable.wgsl).
// The stable method needs quadric.wgsl.

// Kept in sync with src/gpu/layout.rs GpuSphere.
struct Sphere {
    center: vec3<f32>,
    radius: f32,
}

fn sphere_setup(o: vec3<f32>, d: vec3<f32>) {}

fn sphere_normal(i: u32, p: vec3<f32>) -> vec3<f32> {
    return normalize(p - spheres[i].center);
}
