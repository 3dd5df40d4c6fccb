// The lecture's ray–triangle test: intersect the plane P·N + d = 0, then the inside test by
// edge normals N_i = (T_{i+1} − P0) × (T_i − P0): the hit is inside when (P − P0)·N_i has one
// sign for all three sides. (P − P0) = tV, so only the sign of V·N_i matters.
// f64 twin: src/geom/triangle.rs `lecture`.

fn triangle_setup(o: vec3<f32>, d: vec3<f32>) {}

// No per-ray state (triangle_watertight.wgsl has some).
struct TriRay {
    unused: u32,
}

fn triangle_ray() -> TriRay {
    return TriRay(0u);
}

fn triangle_use_ray(r: TriRay) {}

fn triangle_intersect(i: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    return triangle_intersect_tri(triangles[i], o, d, t_max);
}

// The same test for a triangle already read (the packet walk reads it a word per lane).
fn triangle_intersect_tri(tri: Triangle, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    let n = cross(tri.p1 - tri.p0, tri.p2 - tri.p0);
    let denom = dot(d, n);
    if denom == 0.0 {
        return MISS;
    }
    let t = dot(tri.p0 - o, n) / denom;
    if !(t > 0.0 && t < t_max) {
        return MISS;
    }
    let v0 = tri.p0 - o;
    let v1 = tri.p1 - o;
    let v2 = tri.p2 - o;
    let s0 = dot(d, cross(v1, v0));
    let s1 = dot(d, cross(v2, v1));
    let s2 = dot(d, cross(v0, v2));
    let all_pos = s0 >= 0.0 && s1 >= 0.0 && s2 >= 0.0;
    let all_neg = s0 <= 0.0 && s1 <= 0.0 && s2 <= 0.0;
    return select(MISS, t, all_pos || all_neg);
}
