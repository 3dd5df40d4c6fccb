// General (concave) polygons, filled by the even-odd rule: the hit is inside when a ray from
// it along +x crosses an odd number of edges. Each edge counts its lower end and not its upper
// one, so a corner exactly at the hit's height is crossed once. Needs polygon.wgsl.
// f64 twin: src/geom/polygon.rs `inside_even_odd`.

fn polygon_setup(o: vec3<f32>, d: vec3<f32>) {}

fn polygon_intersect(i: u32, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> f32 {
    let poly = polygons[i];
    let hit = polygon_plane(poly, o, d, t_max);
    if hit.x == MISS {
        return MISS;
    }
    let q = hit.yz;
    let n = poly.count_axis & 0x3fffffffu;
    var inside = false;
    var b = polygon_points[poly.first + n - 1u];
    for (var k = 0u; k < n; k++) {
        let a = polygon_points[poly.first + k];
        if (a.y > q.y) != (b.y > q.y) {
            let x = a.x + (q.y - a.y) * (b.x - a.x) / (b.y - a.y);
            if q.x < x {
                inside = !inside;
            }
        }
        b = a;
    }
    return select(MISS, hit.x, inside);
}

fn polygon_normal(i: u32, p: vec3<f32>) -> vec3<f32> {
    return polygons[i].normal;
}
