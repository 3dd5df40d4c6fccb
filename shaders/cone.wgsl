// Cones and cone frustums: x² + y² = (1 + (ratio − 1) z)², 0 ≤ z ≤ 1 under an affine map (base
// of radius 1 at z = 0, top of radius `ratio` at z = 1), optionally closed by disks. Needs
// affine.wgsl, quadric.wgsl, disk.wgsl. f64 twin: src/geom/quadric.rs `unit_cone`, `cone_normal`.

// Kept in sync with src/gpu/layout.rs GpuCone.
struct Cone {
    m: Affine,
    ratio: f32,
    caps: u32,
    _pad0: u32,
    _pad1: u32,
}

fn cone_setup(o: vec3<f32>, d: vec3<f32>) {}

fn cone_intersect(i: u32, o_world: vec3<f32>, d_world: vec3<f32>, t_max: f32) -> f32 {
    let c = cones[i];
    let o_far = affine_point(c.m, o_world);
    let d = affine_vector(c.m, d_world);
    // Solve from the ray's closest approach to the cone's centre, then add that distance back:
    // from far away the quadratic's terms are huge and its discriminant cancels in f32.
    let shift = -dot(o_far - vec3<f32>(0.0, 0.0, 0.5), d) / dot(d, d);
    let o = o_far + d * shift;
    let k = c.ratio - 1.0;
    let r0 = 1.0 + k * o.z;
    let a = dot(d.xy, d.xy) - k * k * d.z * d.z;
    let h = dot(o.xy, d.xy) - k * d.z * r0;
    let cc = dot(o.xy, o.xy) - r0 * r0;
    let disc = h * h - a * cc;
    // Compare absolute distances: (t_max − shift) + shift need not round back to t_max, and
    // a relative comparison would turn that rounding into a phantom hit at t_max.
    var t = t_max;
    if disc >= 0.0 {
        var r: vec2<f32>;
        if a == 0.0 {
            // A ray parallel to the slant: one root.
            r = vec2<f32>(-cc / (2.0 * h));
        } else {
            r = quadric_roots(a, h, cc, disc);
        }
        let z0 = o.z + r.x * d.z;
        let z1 = o.z + r.y * d.z;
        let t0 = r.x + shift;
        let t1 = r.y + shift;
        if t1 > 0.0 && t1 < t && z1 >= 0.0 && z1 <= 1.0 {
            t = t1;
        }
        if t0 > 0.0 && t0 < t && z0 >= 0.0 && z0 <= 1.0 {
            t = t0;
        }
    }
    if c.caps != 0u {
        // The caps from the true origin: their plane test needs no shift.
        t = min(t, unit_disk(o_far, d, 0.0, 1.0, t));
        if c.ratio > 0.0 {
            t = min(t, unit_disk(o_far, d, 1.0, c.ratio, t));
        }
    }
    return select(MISS, t, t < t_max);
}

fn cone_normal(i: u32, p_world: vec3<f32>) -> vec3<f32> {
    let c = cones[i];
    let p = affine_point(c.m, p_world);
    let k = c.ratio - 1.0;
    let r = 1.0 + k * p.z;
    let side = abs(length(p.xy) - r);
    // The gradient of x² + y² − r(z)², unless a cap is closer.
    var n = vec3<f32>(p.xy, -k * r);
    if c.caps != 0u && abs(p.z) < side && abs(p.z) <= abs(p.z - 1.0) {
        n = vec3<f32>(0.0, 0.0, -1.0);
    } else if c.caps != 0u && c.ratio > 0.0 && abs(p.z - 1.0) < side {
        n = vec3<f32>(0.0, 0.0, 1.0);
    }
    return affine_normal(c.m, n);
}
