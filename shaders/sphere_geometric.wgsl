// The lecture's geometric method: L = O − P0, t_ca = L·V, d² = L·L − t_ca², miss if d² > r²,
// t_hc = √(r² − d²), hits at t_ca ∓ t_hc. f64 twin: src/geom/sphere.rs `geometric`.

fn sphere_intersect(i: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    let s = spheres[i];
    let len = length(d);
    let v = d / len;
    let l = s.center - o;
    let t_ca = dot(l, v);
    let d2 = dot(l, l) - t_ca * t_ca;
    let r2 = s.radius * s.radius;
    if d2 > r2 {
        return MISS;
    }
    let t_hc = sqrt(r2 - d2);
    let t0 = (t_ca - t_hc) / len;
    let t1 = (t_ca + t_hc) / len;
    let t = select(t1, t0, t0 > 0.0);
    return select(MISS, t, t > 0.0 && t < t_max);
}
