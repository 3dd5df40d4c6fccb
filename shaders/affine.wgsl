// Affine maps for shapes stored in object space (ellipsoids, cylinders, cones, boxes).
//
// World-to-object rows of a 3×4 matrix: linear part in xyz, translation in w. A ray maps to
// object space with its direction unnormalised, so the parameter t is the same in both spaces.
// Kept in sync with src/gpu/layout.rs GpuAffine.
struct Affine {
    row0: vec4<f32>,
    row1: vec4<f32>,
    row2: vec4<f32>,
}

fn affine_point(m: Affine, p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(m.row0.xyz, p) + m.row0.w, dot(m.row1.xyz, p) + m.row1.w, dot(m.row2.xyz, p) + m.row2.w);
}

fn affine_vector(m: Affine, v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(m.row0.xyz, v), dot(m.row1.xyz, v), dot(m.row2.xyz, v));
}

// An object-space normal in world space: (M⁻¹)ᵀ n, where the rows are M⁻¹'s.
fn affine_normal(m: Affine, n: vec3<f32>) -> vec3<f32> {
    return normalize(m.row0.xyz * n.x + m.row1.xyz * n.y + m.row2.xyz * n.z);
}
