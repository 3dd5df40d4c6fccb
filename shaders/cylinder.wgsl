// Cylinders: the unit cylinder x² + y² = 1, 0 ≤ z ≤ 1 under an affine map, optionally closed
// by two disks. Needs affine.wgsl, quadric.wgsl, disk.wgsl. f64 twin: src/geom/quadric.rs
// `unit_cylinder`, `cylinder_normal`.

// Kept in sync with src/gpu/layout.rs GpuCylinder.
struct Cylinder {
    m: Affine,
    caps: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

fn cylinder_setup(o: vec3<f32>, d: vec3<f32>) {}

fn cylinder_intersect(i: u32, o_world: vec3<f32>, d_world: vec3<f32>, t_max: f32) -> f32 {
    let c = cylinders[i];
    let o = affine_point(c.m, o_world);
    let d = affine_vector(c.m, d_world);
    var best = t_max;
    let a = dot(d.xy, d.xy);
    if a > 0.0 {
        let h = dot(o.xy, d.xy);
        // The axis' distance from the ray's line, as a vector difference (no cancellation).
        let perp = o.xy - d.xy * (h / a);
        let disc = a * (1.0 - dot(perp, perp));
        if disc >= 0.0 {
            let r = quadric_roots(a, h, dot(o.xy, o.xy) - 1.0, disc);
            let z0 = o.z + r.x * d.z;
            let z1 = o.z + r.y * d.z;
            if r.y > 0.0 && r.y < best && z1 >= 0.0 && z1 <= 1.0 {
                best = r.y;
            }
            if r.x > 0.0 && r.x < best && z0 >= 0.0 && z0 <= 1.0 {
                best = r.x;
            }
        }
    }
    if c.caps != 0u {
        best = min(best, unit_disk(o, d, 0.0, 1.0, best));
        best = min(best, unit_disk(o, d, 1.0, 1.0, best));
    }
    return select(MISS, best, best < t_max);
}

fn cylinder_normal(i: u32, p_world: vec3<f32>) -> vec3<f32> {
    let c = cylinders[i];
    let p = affine_point(c.m, p_world);
    // Whichever surface the point is closest to; at the rim either normal is right.
    let side = abs(length(p.xy) - 1.0);
    var n = vec3<f32>(p.xy, 0.0);
    if c.caps != 0u && abs(p.z) < side && abs(p.z) <= abs(p.z - 1.0) {
        n = vec3<f32>(0.0, 0.0, -1.0);
    } else if c.caps != 0u && abs(p.z - 1.0) < side {
        n = vec3<f32>(0.0, 0.0, 1.0);
    }
    return affine_normal(c.m, n);
}
