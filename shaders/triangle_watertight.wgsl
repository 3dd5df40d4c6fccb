// Woop, Benthin, Wald, "Watertight Ray/Triangle Intersection" (JCGT 2013): translate to the
// ray origin, shear so the ray runs along +z, and test the signs of the three 2D edge functions.
// Edges shared by two triangles are computed identically for both, so no ray slips through.
// Zero edge functions count as inside (the paper's f64 fallback has no WGSL equivalent; the
// inclusive test keeps the mesh closed). f64 twin: src/geom/triangle.rs `watertight`.

// Per-ray shear: the axes (kx, ky, kz) and (Sx, Sy, Sz).
struct TriRay {
    k: vec3<u32>,
    s: vec3<f32>,
}
var<private> wt_ray: TriRay;

// The current ray's state, and setting it back: a walk that keeps two rays (bvh.wgsl
// bvh_packet_pair) sets each ray's in turn before testing it.
fn triangle_ray() -> TriRay {
    return wt_ray;
}

fn triangle_use_ray(r: TriRay) {
    wt_ray = r;
}

fn triangle_setup(o: vec3<f32>, d: vec3<f32>) {
    let ad = abs(d);
    var kz = 0u;
    if ad.y > ad.x {
        kz = 1u;
    }
    if ad.z > max(ad.x, ad.y) {
        kz = 2u;
    }
    var kx = (kz + 1u) % 3u;
    var ky = (kx + 1u) % 3u;
    if d[kz] < 0.0 {
        let tmp = kx;
        kx = ky;
        ky = tmp;
    }
    wt_ray = TriRay(vec3<u32>(kx, ky, kz), vec3<f32>(d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]));
}

fn triangle_intersect(i: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    return triangle_intersect_tri(triangles[i], o, d, t_max);
}

// The same test for a triangle already read (the packet walk reads it a word per lane).
fn triangle_intersect_tri(tri: Triangle, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    let a = tri.p0 - o;
    let b = tri.p1 - o;
    let c = tri.p2 - o;
    let kx = wt_ray.k.x;
    let ky = wt_ray.k.y;
    let kz = wt_ray.k.z;
    let ax = a[kx] - wt_ray.s.x * a[kz];
    let ay = a[ky] - wt_ray.s.y * a[kz];
    let bx = b[kx] - wt_ray.s.x * b[kz];
    let by = b[ky] - wt_ray.s.y * b[kz];
    let cx = c[kx] - wt_ray.s.x * c[kz];
    let cy = c[ky] - wt_ray.s.y * c[kz];
    let u = cx * by - cy * bx;
    let v = ax * cy - ay * cx;
    let w = bx * ay - by * ax;
    if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
        return MISS;
    }
    let det = u + v + w;
    if det == 0.0 {
        return MISS;
    }
    let t = (u * a[kz] + v * b[kz] + w * c[kz]) * wt_ray.s.z / det;
    if !(t > 0.0 && t < t_max) {
        return MISS;
    }
    // A triangle that spans only a few ulps seen from o has edge functions below their own
    // rounding, whose signs are noise: it would be "hit" by rays passing far from it (found by
    // pinhole fuzz-diff, tests/fuzz_diff.rs tiny_triangle_is_not_hit_from_far_off). So the hit
    // point must lie in the triangle's box, padded by 10⁻⁵ of the coordinates' size, about a
    // hundred times the rounding of the point itself, so that hits on shared edges all stay.
    let p = o + d * t;
    let lo = min3_num(min3_num(tri.p0, tri.p1), tri.p2);
    let hi = max3_num(max3_num(tri.p0, tri.p1), tri.p2);
    let size = max3_num(max3_num(abs(lo), abs(hi)), abs(o));
    let pad = 1e-5 * (max_num(size.x, max_num(size.y, size.z)) + t);
    if any(p < lo - vec3<f32>(pad)) || any(p > hi + vec3<f32>(pad)) {
        return MISS;
    }
    return t;
}
