// The lecture's algebraic method: |P0 + tV − O|² − r² = 0 as a t² + b t + c = 0, solved with
// the textbook formula (−b ± √(b² − 4ac)) / 2a. f64 twin: src/geom/sphere.rs `algebraic`.

fn sphere_intersect(i: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    let s = spheres[i];
    let oc = o - s.center;
    let a = dot(d, d);
    let b = 2.0 * dot(d, oc);
    let c = dot(oc, oc) - s.radius * s.radius;
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return MISS;
    }
    let r = sqrt(disc);
    let t0 = (-b - r) / (2.0 * a);
    let t1 = (-b + r) / (2.0 * a);
    let t = select(t1, t0, t0 > 0.0);
    return select(MISS, t, t > 0.0 && t < t_max);
}
