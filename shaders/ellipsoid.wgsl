// Ellipsoids: the unit sphere under an affine map (a sphere inside a non-uniformly scaled
// group). Stable unit-sphere test in object space; normals back through the inverse transpose.
// Needs affine.wgsl and quadric.wgsl. f64 twin: src/geom/quadric.rs `unit_sphere`.

// Kept in sync with src/gpu/layout.rs GpuAffine (an ellipsoid is just its map).
struct Ellipsoid {
    m: Affine,
}

fn ellipsoid_setup(o: vec3<f32>, d: vec3<f32>) {}

fn ellipsoid_intersect(i: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    let m = ellipsoids[i].m;
    let f = affine_point(m, o);
    let dd = affine_vector(m, d);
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
    let m = ellipsoids[i].m;
    // On the unit sphere the object-space normal is the point itself.
    return affine_normal(m, affine_point(m, p));
}
