// The two ray queries every entry point uses, whatever the acceleration structure:
//   trace(o, d, t_max) -> Hit       the closest hit with 0 < t < t_max (slot NO_HIT if none);
//   occluded(o, d, t_max) -> bool   whether anything is hit with 0 < t < t_max (any hit).
//
// Unbounded primitives (planes) lie outside every structure and are tested first; the bounded
// ones are found through the structure's module (shaders/accel/<name>.wgsl), which defines
//   accel_trace(o, d, inv_d, hit: Hit) -> Hit      closest hit nearer than hit.t, else `hit`;
//   accel_occluded(o, d, inv_d, t_max) -> bool      stops at the first hit nearer than t_max;
// and reads its buffers (`nodes`, `refs`, `accel`) and STACK_SIZE from the generated prelude;
// it guards every push with `sp < STACK_SIZE` and reports through stack_pushed /
// stack_overflowed below.
// Both test primitives through `closer` below, which calls `intersect_slot(slot, o, d, t_max)`
// from the generated dispatch, so primitive code is shared by every structure. Needs ray.wgsl.

// Whether the last walk stopped at its budget with work left (only the BVH has a budget; a
// camera ray's walk then spills its state for the cast kernel to resume).
var<private> walk_unfinished: bool;
// Whether a walk may spill its state when it runs out of budget (set by the cast entry point for
// its camera and shadow rays, except in the renderer's last resume pass; probe rays never
// spill), and the spill record the last walk took (all ones: none, or the buffer was full).
var<private> walk_may_spill: bool;
var<private> walk_spill_record: u32;
// Whether anything this invocation computed is known to be incomplete: a walk out of budget
// that could not be spilled, or llvmpipe's loop limit (loops_intact). The
// entry point counts such rays in `status[0]`; the renderer reports them and the command line
// exits non-zero.
var<private> ray_unfinished: bool;

// Whether llvmpipe's shared loop counter (bvh.wgsl explains it) ran out in this invocation.
// Once it has, every loop still to run stops after its first iteration, this one included: a
// loop that must iterate twice then stops at k = 1. `two` must be 2 at run time but unknown to
// the compiler (say 2u + (frame.width >> 31u)), so that the loop is not unrolled away. A group
// that exhausts the counter exactly as its last loop ends is reported too (conservative); on
// every other driver this is a loop of two iterations.
// The test comes first in the loop's body. Written test last (k += 1, then the break), it
// stopped telling: without naga's loop bounding (src/gpu/renderer.rs KERNEL_CHECKS) it returned
// true where the counter had run out (tests/cli.rs unfinished_rays_fail_the_render_unless_allowed,
// the grid's rays through 40,000 stacked triangles, failed).
fn loops_intact(two: u32) -> bool {
    var k = 0u;
    loop {
        if k >= two {
            break;
        }
        k += 1u;
    }
    return k == 2u;
}

// #if COST
// Traversal steps (nodes or cells visited) and primitive tests of the current ray, for the cost
// heat map and the per-ray counters.
var<private> cost_steps: u32;
var<private> cost_tests: u32;
// The deepest the traversal stack got, and the pushes refused because it was full. Every
// structure's builder derives STACK_SIZE from its tree, so the second must stay 0: the tests
// assert it, and `--stats` reports it. A refused push drops a pending node (a ray may then
// miss), but never writes outside the array.
var<private> cost_stack: u32;
var<private> cost_overflows: u32;
// #endif

// Called after every push with the new stack depth.
fn stack_pushed(sp: u32) {
    // #if COST
    cost_stack = max(cost_stack, sp);
    // #endif
}

// Called instead of a push when the stack is full.
fn stack_overflowed() {
    // #if COST
    cost_overflows += 1u;
    // #endif
}

// Test the primitive in `slot` against the closest hit so far: where it is nearer, `hit` takes
// it and the answer is true. Every structure's walk tests its primitives through this, so the
// test, its count and the update are written once.
fn closer(slot: u32, o: vec3<f32>, d: vec3<f32>, hit: ptr<function, Hit>) -> bool {
    let t = intersect_slot(slot, o, d, (*hit).t);
    // #if COST
    cost_tests += 1u;
    // #endif
    if t < (*hit).t {
        *hit = Hit(t, slot);
        return true;
    }
    return false;
}

// The planes (unbounded, outside every structure), each tested against the closest hit so far.
fn trace_planes(o: vec3<f32>, d: vec3<f32>, hit_in: Hit) -> Hit {
    var hit = hit_in;
    // #if PLANE
    for (var i = 0u; i < PLANE_COUNT; i++) {
        let t = plane_intersect(i, o, d, hit.t);
        // #if COST
        cost_tests += 1u;
        // #endif
        if t < hit.t {
            hit = Hit(t, PLANE_FIRST_SLOT + i);
        }
    }
    // #endif
    return hit;
}

fn trace(o: vec3<f32>, d: vec3<f32>, t_max: f32) -> Hit {
    setup_ray(o, d);
    var hit = trace_planes(o, d, Hit(t_max, NO_HIT));
    walk_unfinished = false;
    walk_spill_record = 0xffffffffu;
    // #if ACCEL
    hit = accel_trace(o, d, safe_inverse(d), hit);
    // #endif
    return hit;
}

// #if RESUME
// trace(o, d, MISS) when `record` is all ones; else the continuation, with the hit so far, of
// the walk spilled in spill_in's record `record` (cast.wgsl).
fn trace_from(o: vec3<f32>, d: vec3<f32>, hit_in: Hit, record: u32) -> Hit {
    setup_ray(o, d);
    var hit = hit_in;
    if record == 0xffffffffu {
        hit = trace_planes(o, d, hit);
    }
    walk_unfinished = false;
    walk_spill_record = 0xffffffffu;
    return accel_trace_from(o, d, safe_inverse(d), hit, record);
}
// #endif

// #if RESUME
// occluded(), continuing the any-hit walk spilled in spill_in's record `record` (the planes
// were tested before that walk began).
fn occluded_from(o: vec3<f32>, d: vec3<f32>, t_max: f32, record: u32) -> bool {
    setup_ray(o, d);
    let blocked = accel_occluded_from(o, d, safe_inverse(d), t_max, record);
    if walk_unfinished && walk_spill_record == 0xffffffffu {
        ray_unfinished = true;
    }
    return blocked;
}
// #endif

fn occluded(o: vec3<f32>, d: vec3<f32>, t_max: f32) -> bool {
    setup_ray(o, d);
    walk_spill_record = 0xffffffffu;
    // #if PLANE
    for (var i = 0u; i < PLANE_COUNT; i++) {
        // #if COST
        cost_tests += 1u;
        // #endif
        if plane_intersect(i, o, d, t_max) < t_max {
            return true;
        }
    }
    // #endif
    walk_unfinished = false;
    // #if ACCEL
    let blocked = accel_occluded(o, d, safe_inverse(d), t_max);
    // A walk out of budget that could not be spilled (a probe ray, the last resume pass, a full
    // spill buffer) leaves its pixel unfinished; a spilled one is resumed (shade.wgsl).
    if walk_unfinished && walk_spill_record == 0xffffffffu {
        ray_unfinished = true;
    }
    return blocked;
    // #else
    return false;
    // #endif
}
