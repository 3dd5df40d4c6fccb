// Helpers shared by the quadric surfaces (spheres, ellipsoids).

// The nearer root of a·t² + 2h·t + c = 0 in (0, t_max), given disc = h² − ac ≥ 0, computed as
// q = −(h + sign(h)√disc), roots q/a and c/q, so neither root suffers cancellation.
fn nearest_root(a: f32, h: f32, c: f32, disc: f32, t_max: f32) -> f32 {
    let q = -(h + select(-1.0, 1.0, h >= 0.0) * sqrt(disc));
    var t0 = q / a;
    var t1 = select(t0, c / q, q != 0.0);
    if t0 > t1 {
        let tmp = t0;
        t0 = t1;
        t1 = tmp;
    }
    let t = select(t1, t0, t0 > 0.0);
    return select(MISS, t, t > 0.0 && t < t_max);
}
