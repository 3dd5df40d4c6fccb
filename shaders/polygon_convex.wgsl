// Convex polygons: the lecture's triangle test, generalised. The hit is inside when the signs
// of (p[i+1] − p[i]) × (q − p[i]) never disagree (edges count as inside).
// Needs polygon.wgsl. f64 twin: src/geom/polygon.rs `inside_convex`.

fn convex_polygon_setup(o: vec3<f32>, d: vec3<f32>) {}

fn convex_polygon_intersect(i: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    let poly = convex_polygons[i];
    let hit = polygon_plane(poly, o, d, t_max);
    if hit.x == MISS {
        return MISS;
    }
    let q = hit.yz;
    let n = poly.count_axis & 0x3fffffffu;
    var pos = false;
    var neg = false;
    var a = polygon_points[poly.first + n - 1u];
    for (var k = 0u; k < n; k++) {
        let b = polygon_points[poly.first + k];
        let e = b - a;
        let w = q - a;
        let c = e.x * w.y - e.y * w.x;
        pos = pos || c > 0.0;
        neg = neg || c < 0.0;
        a = b;
    }
    return select(hit.x, MISS, pos && neg);
}

fn convex_polygon_normal(i: u32, p: vec3<f32>) -> vec3<f32> {
    return convex_polygons[i].normal;
}
