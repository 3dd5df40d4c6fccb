// Boxes: the unit cube [0, 1]³ under an affine map (a diagonal one for axis-aligned boxes),
// intersected by slabs in object space. Needs affine.wgsl and ray.wgsl's `safe_inverse`.
// f64 twin: src/geom/quadric.rs `unit_box`, `box_normal`.

// Kept in sync with src/gpu/layout.rs GpuAffine (a box is just its map).
struct Box {
    m: Affine,
}

fn box_setup(o: vec3<f32>, d: vec3<f32>) {}

fn box_intersect(i: u32, o_world: vec3<f32>, d_world: vec3<f32>, t_max: f32) -> f32 {
    let m = boxes[i].m;
    let o = affine_point(m, o_world);
    let d = affine_vector(m, d_world);
    // A component exactly parallel to a slab constrains nothing if the origin lies in the slab
    // (boundary included, as in the f64 twin) and misses otherwise.
    let parallel = d == vec3<f32>(0.0);
    let in_slab = (o >= vec3<f32>(0.0)) & (o <= vec3<f32>(1.0));
    if any(parallel & !in_slab) {
        return MISS;
    }
    let inv = safe_inverse(d);
    let t0 = -o * inv;
    let t1 = (vec3<f32>(1.0) - o) * inv;
    let near = select(min(t0, t1), vec3<f32>(-MISS), parallel);
    let far = select(max(t0, t1), vec3<f32>(MISS), parallel);
    let enter = max(max(near.x, near.y), near.z);
    let exit = min(min(far.x, far.y), far.z);
    // From outside the entry, from inside the exit.
    let t = select(exit, enter, enter > 0.0);
    return select(MISS, t, enter <= exit && t > 0.0 && t < t_max);
}

fn box_normal(i: u32, p_world: vec3<f32>) -> vec3<f32> {
    let m = boxes[i].m;
    let q = affine_point(m, p_world) - vec3<f32>(0.5);
    let a = abs(q);
    // The face the point is closest to.
    var n = vec3<f32>(sign(q.x), 0.0, 0.0);
    if a.y > a.x && a.y >= a.z {
        n = vec3<f32>(0.0, sign(q.y), 0.0);
    } else if a.z > a.x && a.z > a.y {
        n = vec3<f32>(0.0, 0.0, sign(q.z));
    }
    return affine_normal(m, n);
}
