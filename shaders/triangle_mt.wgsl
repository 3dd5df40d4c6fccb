// Möller–Trumbore: the lecture's parametric inside test (α, β ≥ 0, α + β ≤ 1) solved with
// Cramer's rule, without computing the plane first. f64 twin: src/geom/triangle.rs.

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
    let e1 = tri.p1 - tri.p0;
    let e2 = tri.p2 - tri.p0;
    let pv = cross(d, e2);
    let det = dot(e1, pv);
    if det == 0.0 {
        return MISS;
    }
    let inv = 1.0 / det;
    let s = o - tri.p0;
    let u = dot(s, pv) * inv;
    if u < 0.0 || u > 1.0 {
        return MISS;
    }
    let q = cross(s, e1);
    let v = dot(d, q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return MISS;
    }
    let t = dot(e2, q) * inv;
    return select(MISS, t, t > 0.0 && t < t_max);
}
