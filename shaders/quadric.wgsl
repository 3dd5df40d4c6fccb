// Root finding shared by the quadric surfaces (spheres, ellipsoids, cylinders, cones).
// f64 twin: src/geom/quadric.rs `roots`.

// Both roots of a·t² + 2h·t + c = 0, ascending, given disc = h² − ac ≥ 0, computed as
// q = −(h + sign(h)√disc), roots q/a and c/q, so neither root suffers cancellation.
fn quadric_roots(a: f32, h: f32, c: f32, disc: f32) -> vec2<f32> {
    let q = -(h + select(-1.0, 1.0, h >= 0.0) * sqrt(disc));
    let t0 = q / a;
    let t1 = select(t0, c / q, q != 0.0);
    return vec2<f32>(min(t0, t1), max(t0, t1));
}

// The nearer of the two roots in (0, t_max), or MISS.
fn nearest_root(a: f32, h: f32, c: f32, disc: f32, t_max: f32) -> f32 {
    let r = quadric_roots(a, h, c, disc);
    let t = select(r.y, r.x, r.x > 0.0);
    return select(MISS, t, t > 0.0 && t < t_max);
}
