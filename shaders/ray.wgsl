// Ray helpers shared by every acceleration structure's traversal (shaders/accel/*.wgsl) and by the
// primitives that clip against slabs (box.wgsl).

// 1 + 2γ(3): widens an exit distance so that rounding in the slab test never loses a box the ray
// touches (Ize, "Robust BVH Ray Traversal", JCGT 2013).
const SLAB_ROBUST: f32 = 1.0000004;

// 1/d, with zero components replaced by a tiny value of either sign so that no 0·∞ NaN reaches
// the slab test (a ray parallel to a slab plane then reads as lying inside or outside it). A −0
// component counts as positive (−0 ≥ 0), as in every traversal's sign tests.
fn safe_inverse(d: vec3<f32>) -> vec3<f32> {
    let tiny = vec3<f32>(1e-20);
    let guarded = select(d, select(-tiny, tiny, d >= vec3<f32>(0.0)), abs(d) < tiny);
    return 1.0 / guarded;
}

// min and max for operands that are never NaN. WGSL's min and max return the other operand
// where one is NaN, which llvmpipe (Mesa 22.3) builds as a compare and a blend around every
// vminps/vmaxps; these are a compare and a select (README, Benchmarks). NIR's optimiser turns
// select(b, a, a < b) back into fmin, so the comparison is written a >= b.
fn min_num(a: f32, b: f32) -> f32 {
    return select(a, b, a >= b);
}

fn max_num(a: f32, b: f32) -> f32 {
    return select(a, b, b >= a);
}

fn min3_num(a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    return select(a, b, a >= b);
}

fn max3_num(a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    return select(a, b, b >= a);
}

// The parametric interval [enter, exit] of the ray inside the box [lo, hi], clipped to
// [0, t_max]; the exit is widened by SLAB_ROBUST. The box is missed where enter > exit.
//
// A component that safe_inverse replaced (|inv_d| ≥ 1e19: the ray is parallel to that slab)
// constrains nothing where the origin lies in the slab, boundary planes included: otherwise a
// ray lying in the box's face would get an exit of exactly 0 there and lose the box (the f64
// twin, src/geom/mod.rs Aabb::hit, decides such components apart in the same way).
fn slab_interval(lo: vec3<f32>, hi: vec3<f32>, o: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> vec2<f32> {
    let t0 = (lo - o) * inv_d;
    let t1 = (hi - o) * inv_d;
    let free = parallel_components(inv_d) & (o >= lo) & (o <= hi);
    let near = select(min3_num(t0, t1), vec3<f32>(-MISS), free);
    let far = select(max3_num(t0, t1), vec3<f32>(MISS), free);
    return slab_clip(near, far, t_max);
}

// The components safe_inverse replaced (|inv_d| ≥ 1e19): the ray is parallel to those slabs.
fn parallel_components(inv_d: vec3<f32>) -> vec3<bool> {
    return abs(inv_d) >= vec3<f32>(1e19);
}

// [enter, exit] from each axis's near and far distances, clipped to [0, t_max], the exit
// widened by SLAB_ROBUST (slab_interval and slab_enter_fast share it).
fn slab_clip(near: vec3<f32>, far: vec3<f32>, t_max: f32) -> vec2<f32> {
    let enter = max_num(max_num(near.x, near.y), max_num(near.z, 0.0));
    let exit = min_num(min_num(far.x, far.y), min_num(far.z, t_max)) * SLAB_ROBUST;
    return vec2<f32>(enter, exit);
}

// Entry distance into the box [lo, hi], or MISS if the ray misses it or enters beyond t_max.
fn slab_enter(lo: vec3<f32>, hi: vec3<f32>, o: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> f32 {
    let span = slab_interval(lo, hi, o, inv_d, t_max);
    return select(MISS, span.x, span.x <= span.y);
}

// slab_enter for a ray none of whose components safe_inverse replaced (has_parallel false):
// slab_interval's `free` is then false in every component, so this is the same test, bit for
// bit, without the 9 comparisons and 6 selects that decide it. The packet walks take it for
// their node visits and send a ray that has such a component to the per-ray walk (bvh.wgsl
// bvh_packet, bvh_packet_pair).
fn slab_enter_fast(lo: vec3<f32>, hi: vec3<f32>, o: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> f32 {
    let t0 = (lo - o) * inv_d;
    let t1 = (hi - o) * inv_d;
    let span = slab_clip(min3_num(t0, t1), max3_num(t0, t1), t_max);
    return select(MISS, span.x, span.x <= span.y);
}

// Whether safe_inverse replaced a component of this inverse (slab_interval's `free` may hold).
fn has_parallel(inv_d: vec3<f32>) -> bool {
    return any(parallel_components(inv_d));
}
