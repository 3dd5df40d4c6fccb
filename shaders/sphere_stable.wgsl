// Haines, Günther, Akenine-Möller, "Precision Improvements for Ray/Sphere Intersection"
// (Ray Tracing Gems, ch. 7): the discriminant from the squared distance |f − (f·d/d·d) d|² of
// the centre to the ray's line, and the roots as c/q and q/a. Accurate for small spheres far
// away and for huge ones seen from near their surface, where c = |f|² − r² is computed without
// cancellation (sphere_c below) and the discriminant as h² − ac.
// f64 twin: src/geom/sphere.rs `stable`.

// a + b = s + e exactly (Knuth's two-sum).
fn two_sum(a: f32, b: f32) -> vec2<f32> {
    let s = a + b;
    let bb = s - a;
    return vec2<f32>(s, (a - (s - bb)) + (b - bb));
}

// a · a = p + e exactly (Dekker's product, with Veltkamp's split into 12-bit halves; no fma,
// which SPIR-V does not promise to fuse).
fn two_square(a: f32) -> vec2<f32> {
    let p = a * a;
    let c = 4097.0 * a;
    let hi = c - (c - a);
    let lo = a - hi;
    return vec2<f32>(p, ((hi * hi - p) + 2.0 * hi * lo) + lo * lo);
}

// c = |o − centre|² − r². Where the ray starts near the surface of a sphere much larger than
// that distance (a planet used as a ground plane), |f|² and r² agree in most of their digits
// and the plain difference keeps none: in f32 a sphere of radius 10⁶ seen from one unit above
// would be hit ~3 % off. There f = o − centre is kept as the exact sum hi + lo (two-sum per
// component) and the squares as exact sums (two_square), so c has its full f32 precision.
fn sphere_c(o: vec3<f32>, center: vec3<f32>, r: f32) -> f32 {
    let f = o - center;
    let ff = dot(f, f);
    let r2 = r * r;
    let c = ff - r2;
    if abs(c) >= 0.125 * ff {
        return c;
    }
    var hi = 0.0;
    var lo = 0.0;
    for (var k = 0u; k < 3u; k++) {
        let fk = two_sum(o[k], -center[k]);
        let sq = two_square(fk.x);
        let s = two_sum(hi, sq.x);
        hi = s.x;
        lo += s.y + sq.y + 2.0 * fk.x * fk.y;
    }
    let rr = two_square(r);
    let s = two_sum(hi, -rr.x);
    return s.x + (s.y + (lo - rr.y));
}

fn sphere_intersect(i: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    let s = spheres[i];
    let f = o - s.center;
    let a = dot(d, d);
    let h = dot(f, d);
    let r2 = s.radius * s.radius;
    let c = sphere_c(o, s.center, s.radius);
    // The discriminant h² − ac as a(r² − |perp|²) where h² ≈ ac (a small sphere far away:
    // h² − ac cancels), but as h² − ac itself where ac is small against h² (a huge sphere seen
    // from near its surface: r² − |perp|² would cancel instead, and c is exact enough).
    let perp = f - d * (h / a);
    let disc = select(a * (r2 - dot(perp, perp)), h * h - a * c, abs(a * c) < 0.5 * h * h);
    if disc < 0.0 {
        return MISS;
    }
    return nearest_root(a, h, c, disc, t_max);
}
