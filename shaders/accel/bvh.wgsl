// Traversal of the flattened binary BVH (src/accel/bvh.rs), one ray per invocation.
//
// Stack-based, nearer child first: at an interior node both children's boxes are tested, the
// traversal descends into the nearer and pushes the farther with its entry distance; a popped
// node whose entry lies beyond the closest hit so far is dropped. Resumable: see bvh_walk. At most one node is pushed per
// level below the root, and STACK_SIZE is the depth of this scene's tree (the builder keeps every
// tree within src/accel/bvh.rs MAX_DEPTH), so the stack cannot overflow.
//
// Needs ray.wgsl, `closer` from trace.wgsl, and from the prelude `nodes` and STACK_SIZE.

// One node of the flattened BVH, kept in sync with src/accel/bvh.rs FlatNode.
// Interior: `index` is the second child (the first is the next node), `count` is 0.
// Leaf: `index` is the first slot, `count` the number of primitives (slots index..index+count).
struct BvhNode {
    min: vec3<f32>,
    index: u32,
    max: vec3<f32>,
    count: u32,
}

alias AccelNode = BvhNode;

fn bvh_enter(i: u32, o: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> f32 {
    return slab_enter(nodes[i].min, nodes[i].max, o, inv_d, t_max);
}

// ANY_HIT turns the closest-hit walk into an any-hit one: it returns at the first primitive
// nearer than t_max. The two queries share this one walk so that they cannot drift apart.
//
// The walk is one flat loop whose every iteration does one unit of work (test one primitive of
// the current leaf, visit one node, or pop one stack entry), and it stops after `budget` units.
// Why: llvmpipe (lavapipe) ends every loop of an invocation once its SIMD group has run 65,535
// loop iterations in all (Mesa's LP_MAX_TGSI_LOOP_ITERATIONS, a counter shared by every loop of
// the shader and decremented on each back-edge, gallivm/lp_bld_ir_common.c lp_exec_endloop),
// silently: a ray that needs more simply stops with what it has. With one flat loop, a group's
// iterations are the most any of its lanes needs, so a per-lane budget bounds the group's too.
// A walk that runs out of budget leaves its state below (walk_unfinished is set), for the cast
// kernel to spill and a later dispatch, with a fresh count, to resume (cast.wgsl).
const BVH_NO_NODE: u32 = 0xffffffffu;
var<private> bvh_stack_node: array<u32, STACK_SIZE>;
var<private> bvh_stack_t: array<f32, STACK_SIZE>;
var<private> bvh_sp: u32;
// The next node to visit, or BVH_NO_NODE when the next step pops the stack.
var<private> bvh_index: u32;
// The current leaf's slots not yet tested: bvh_leaf..bvh_leaf_end.
var<private> bvh_leaf: u32;
var<private> bvh_leaf_end: u32;

fn bvh_walk(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, any_hit: bool, budget: u32) -> Hit {
    bvh_sp = 0u;
    bvh_leaf = 0u;
    bvh_leaf_end = 0u;
    bvh_index = select(BVH_NO_NODE, 0u, bvh_enter(0u, o, inv_d, hit_in.t) < MISS);
    return bvh_continue(o, d, inv_d, hit_in, any_hit, budget);
}

fn bvh_continue(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, any_hit: bool, budget: u32) -> Hit {
    var hit = hit_in;
    var left = budget;
    walk_unfinished = false;
    loop {
        if bvh_leaf < bvh_leaf_end {
            let slot = bvh_leaf;
            bvh_leaf += 1u;
            if closer(slot, o, d, &hit) && any_hit {
                bvh_leaf_end = bvh_leaf;
                bvh_index = BVH_NO_NODE;
                bvh_sp = 0u;
                break;
            }
        } else if bvh_index != BVH_NO_NODE {
            let node = nodes[bvh_index];
            // #if COST
            cost_steps += 1u;
            // #endif
            if node.count > 0u {
                bvh_leaf = node.index;
                bvh_leaf_end = node.index + node.count;
                bvh_index = BVH_NO_NODE;
            } else {
                let a = bvh_index + 1u;
                let b = node.index;
                let ta = bvh_enter(a, o, inv_d, hit.t);
                let tb = bvh_enter(b, o, inv_d, hit.t);
                let a_first = ta <= tb;
                let t_near = min(ta, tb);
                let t_far = max(ta, tb);
                bvh_index = BVH_NO_NODE;
                if t_near < MISS {
                    if t_far < MISS {
                        if bvh_sp < STACK_SIZE {
                            bvh_stack_node[bvh_sp] = select(a, b, a_first);
                            bvh_stack_t[bvh_sp] = t_far;
                            bvh_sp += 1u;
                            stack_pushed(bvh_sp);
                        } else {
                            stack_overflowed();
                        }
                    }
                    bvh_index = select(b, a, a_first);
                }
            }
        } else {
            if bvh_sp == 0u {
                break;
            }
            // Pop the nearest pending node; it is visited only if it can still hold a closer hit.
            bvh_sp -= 1u;
            if bvh_stack_t[bvh_sp] < hit.t {
                bvh_index = bvh_stack_node[bvh_sp];
            }
        }
        left -= 1u;
        if left == 0u {
            walk_unfinished = bvh_leaf < bvh_leaf_end || bvh_index != BVH_NO_NODE || bvh_sp > 0u;
            break;
        }
    }
    return hit;
}

fn accel_trace(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit: Hit) -> Hit {
    return bvh_walk(o, d, inv_d, hit, false, WALK_BUDGET);
}

fn accel_occluded(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> bool {
    return bvh_walk(o, d, inv_d, Hit(t_max, NO_HIT), true, SHADOW_BUDGET).slot != NO_HIT;
}

// #if RESUME
// The walk's state as words of a spill record (cast.wgsl), ACCEL_SPILL_WORDS of them.
fn accel_spill(base: u32) {
    spill_out[base] = bvh_sp;
    spill_out[base + 1u] = bvh_index;
    spill_out[base + 2u] = bvh_leaf;
    spill_out[base + 3u] = bvh_leaf_end;
    for (var i = 0u; i < bvh_sp; i++) {
        spill_out[base + 4u + 2u * i] = bvh_stack_node[i];
        spill_out[base + 5u + 2u * i] = bitcast<u32>(bvh_stack_t[i]);
    }
}

fn accel_resume(base: u32, o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit: Hit) -> Hit {
    bvh_sp = min(spill_in[base], STACK_SIZE);
    bvh_index = spill_in[base + 1u];
    bvh_leaf = spill_in[base + 2u];
    bvh_leaf_end = spill_in[base + 3u];
    for (var i = 0u; i < bvh_sp; i++) {
        bvh_stack_node[i] = spill_in[base + 4u + 2u * i];
        bvh_stack_t[i] = bitcast<f32>(spill_in[base + 5u + 2u * i]);
    }
    return bvh_continue(o, d, inv_d, hit, false, WALK_BUDGET);
}
// #endif
