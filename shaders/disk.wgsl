// The end caps of cylinders and cones: a disk of radius r in the object-space plane z = z0.

fn unit_disk(o: vec3<f32>, d: vec3<f32>, z0: f32, r: f32, t_max: f32) -> f32 {
    let t = (z0 - o.z) / d.z;
    let p = o.xy + d.xy * t;
    return select(MISS, t, d.z != 0.0 && t > 0.0 && t < t_max && dot(p, p) <= r * r);
}
