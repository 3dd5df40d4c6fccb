// Ellipsoids: the unit sphere under an affine map (a `.ray` sphere inside a non-uniformly scaled
// group). The ray is taken to object space, where the test is the stable unit-sphere test; the
// parameter t is the same in both spaces. Normals go back through the inverse transpose.
// Needs quadric.wgsl. f64 twin: src/geom/mod.rs (Geometry::Ellipsoid).

// World-to-object rows of a 3×4 affine matrix. Kept in sync with src/gpu/layout.rs GpuEllipsoid.
struct Ellipsoid {
    row0: vec4<f32>,
    row1: vec4<f32>,
    row2: vec4<f32>,
}

fn ellipsoid_setup(o: vec3<f32>, d: vec3<f32>) {}

fn to_object_point(e: Ellipsoid, p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(e.row0.xyz, p) + e.row0.w, dot(e.row1.xyz, p) + e.row1.w, dot(e.row2.xyz, p) + e.row2.w);
}

fn to_object_vector(e: Ellipsoid, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(e.row0.xyz, v), dot(e.row1.xyz, v), dot(e.row2.xyz, v));
}

fn ellipsoid_intersect(i: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    let e = ellipsoids[i];
    let f = to_object_point(e, o);
    let dd = to_object_vector(e, d);
    let a = dot(dd, dd);
    let h = dot(f, dd);
    let perp = f - dd * (h / a);
    let disc = a * (1.0 - dot(perp, perp));
    if disc < 0.0 {
        return MISS;
    }
    return nearest_root(a, h, dot(f, f) - 1.0, disc, t_max);
}

fn ellipsoid_normal(i: u32, p: vec3<f32>) -> vec3<f32> {
    let e = ellipsoids[i];
    // The object-space normal of the unit sphere is the point itself; (M⁻¹)ᵀ n brings it back.
    let n = to_object_point(e, p);
    return normalize(e.row0.xyz * n.x + e.row1.xyz * n.y + e.row2.xyz * n.z);
}
