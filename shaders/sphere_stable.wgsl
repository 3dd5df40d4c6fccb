// Haines, Günther, Akenine-Möller, "Precision Improvements for Ray/Sphere Intersection"
// (Ray Tracing Gems, ch. 7): the discriminant from the squared distance |f − (f·d/d·d) d|² of
// the centre to the ray's line, and the roots as c/q and q/a. Accurate for small spheres far
// away and for huge ones. f64 twin: src/geom/sphere.rs `stable`.

fn sphere_intersect(i: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    let s = spheres[i];
    let f = o - s.center;
    let a = dot(d, d);
    let h = dot(f, d);
    let r2 = s.radius * s.radius;
    let perp = f - d * (h / a);
    let disc = a * (r2 - dot(perp, perp));
    if disc < 0.0 {
        return MISS;
    }
    return nearest_root(a, h, dot(f, f) - r2, disc, t_max);
}
