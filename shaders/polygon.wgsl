// Polygons: the plane, the 2D projection and the buffers shared by convex polygons
// (polygon_convex.wgsl) and general ones (polygon_evenodd.wgsl).
//
// The corners are stored projected along the normal's dominant axis and relative to the first
// corner, as 2D points in `polygon_points`; the hit point is projected the same way.
// f64 twin: src/geom/polygon.rs.

// Kept in sync with src/gpu/layout.rs GpuPolygon.
struct Polygon {
    // The first corner; the 2D points are relative to its projection.
    p0: vec3<f32>,
    // Index of the first 2D point in polygon_points.
    first: u32,
    // Unit normal.
    normal: vec3<f32>,
    // Number of corners in the low 30 bits, the dropped (dominant) axis in the top 2.
    count_axis: u32,
}

// v projected along `axis`, keeping the other two axes in cyclic order
// (src/scene/geometry.rs `project`).
fn polygon_project(v: vec3<f32>, axis: u32) -> vec2<f32> {
    switch axis {
        case 0u: {
            return v.yz;
        }
        case 1u: {
            return v.zx;
        }
        default: {
            return v.xy;
        }
    }
}

// The plane hit: t, and the projected hit point relative to p0 (t is MISS for no hit).
fn polygon_plane(poly: Polygon, o: vec3<f32>, d: vec3<f32>, t_max: f32) -> vec3<f32> {
    let denom = dot(poly.normal, d);
    let rel = o - poly.p0;
    let t = -dot(poly.normal, rel) / denom;
    if !(denom != 0.0 && t > 0.0 && t < t_max) {
        return vec3<f32>(MISS, 0.0, 0.0);
    }
    // (o − p0) + t·d: the hit relative to p0 without first forming a large absolute point.
    return vec3<f32>(t, polygon_project(rel + d * t, poly.count_axis >> 30u));
}
