// Triangles: the buffer layout and the surface normal, shared by the three intersection
// methods (triangle_lecture.wgsl, triangle_mt.wgsl, triangle_watertight.wgsl).

// Kept in sync with src/gpu/layout.rs GpuTriangle.
struct Triangle {
    p0: vec3<f32>,
    _pad0: u32,
    p1: vec3<f32>,
    _pad1: u32,
    p2: vec3<f32>,
    _pad2: u32,
}

// Unit vertex normals of a smooth triangle (src/gpu/layout.rs GpuTriangleNormals);
// w is 1 where the triangle is smooth, 0 where it is shaded flat.
struct TriangleNormals {
    n0: vec4<f32>,
    n1: vec4<f32>,
    n2: vec4<f32>,
}

// The shading normal at `p` on triangle i: the vertex normals interpolated with the
// barycentrics of p where the triangle has them, else the geometric normal (p1−p0)×(p2−p0).
fn triangle_normal(i: u32, p: vec3<f32>) -> vec3<f32> {
    return triangle_normal_tri(triangles[i], i, p);
}

// The same for triangle i already read (the packet walk keeps its closest hit's, bvh.wgsl).
fn triangle_normal_tri(tri: Triangle, i: u32, p: vec3<f32>) -> vec3<f32> {
    let e1 = tri.p1 - tri.p0;
    let e2 = tri.p2 - tri.p0;
    let ng = cross(e1, e2);
    // #if SMOOTH
    let ns = triangle_normals[i];
    if ns.n0.w > 0.0 {
        // Barycentrics from sub-triangle areas, projected on the geometric normal.
        let q = p - tri.p0;
        let inv = 1.0 / dot(ng, ng);
        let v = dot(cross(e1, q), ng) * inv;
        let u = dot(cross(q, e2), ng) * inv;
        let n = ns.n0.xyz * (1.0 - u - v) + ns.n1.xyz * u + ns.n2.xyz * v;
        return normalize(n);
    }
    // #endif
    return normalize(ng);
}
