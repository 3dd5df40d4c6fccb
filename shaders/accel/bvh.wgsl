// Traversal of the flattened binary BVH (src/accel/bvh.rs), one ray per invocation.
//
// Stack-based, nearer child first: a node holds both children's boxes (Aila & Laine 2009), so
// one fetch tests both, the traversal descends into the nearer and pushes the farther with its
// entry distance; a popped child whose entry lies beyond the closest hit so far is dropped. A
// child that is a leaf is entered without a step of its own: its slots come with its box.
// Resumable: see bvh_walk. At most one child is pushed per level below the root, and STACK_SIZE
// is the depth of this scene's tree (the builder keeps every tree within src/accel/bvh.rs
// MAX_DEPTH), so the stack cannot overflow.
//
// Needs ray.wgsl, `closer` from trace.wgsl, and from the prelude `nodes` and STACK_SIZE.

// One child of a node: its box and what it is. Kept in sync with src/accel/bvh.rs FlatChild.
// Interior: `index` is its node, `count` is 0.
// Leaf: `index` is the first slot, `count` the number of primitives (slots index..index+count).
struct BvhChild {
    min: vec3<f32>,
    index: u32,
    max: vec3<f32>,
    count: u32,
}

// One interior node of the flattened BVH: both children, 64 bytes. Kept in sync with
// src/accel/bvh.rs FlatNode. Node 0 is a header whose first child is the root (its box and what
// it is); every other node is an interior node of the tree.
struct BvhNode {
    child: array<BvhChild, 2>,
}

alias AccelNode = BvhNode;

// A child reference (the stack's entries, and the root's): child r % 2 of node r / 2.
const BVH_ROOT: u32 = 0u;

fn bvh_root_enter(o: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> f32 {
    return slab_enter(nodes[0].child[0].min, nodes[0].child[0].max, o, inv_d, t_max);
}

// The referenced child's index and count.
fn bvh_child(r: u32) -> vec2<u32> {
    let c = &nodes[r >> 1u].child[r & 1u];
    return vec2<u32>((*c).index, (*c).count);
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
// A walk (camera or shadow ray) that runs out of budget writes its state into a spill record
// (walk_spill_record) for a later dispatch, with a fresh count, to resume (cast.wgsl). The state
// stays in function variables: module-scope (private) arrays made the walk several times slower
// on llvmpipe.
const BVH_NO_NODE: u32 = 0xffffffffu;
// No spill record: the walk took none (it finished, may not spill, or the buffer was full).
const BVH_NO_RECORD: u32 = 0xffffffffu;

fn bvh_walk(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, any_hit: bool, budget: u32, may_spill: bool) -> Hit {
    let root = select(BVH_NO_NODE, BVH_ROOT, bvh_root_enter(o, inv_d, hit_in.t) < MISS);
    return bvh_continue(o, d, inv_d, hit_in, any_hit, budget, may_spill, root, BVH_NO_RECORD);
}

// Walk from the child reference `root` (a fresh walk; BVH_NO_NODE: nothing to walk) or from the
// state in spill_in at `resume` (a resumed one).
fn bvh_continue(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, any_hit: bool, budget: u32, may_spill: bool, root: u32, resume: u32) -> Hit {
    var hit = hit_in;
    var left = budget;
    // Pending children: their references and entry distances.
    var stack_node: array<u32, STACK_SIZE>;
    var stack_t: array<f32, STACK_SIZE>;
    var sp = 0u;
    // The next node to visit, or BVH_NO_NODE when the next step pops the stack.
    var index = BVH_NO_NODE;
    // The current leaf's slots not yet tested: leaf..leaf_end.
    var leaf = 0u;
    var leaf_end = 0u;
    if root != BVH_NO_NODE {
        let c = bvh_child(root);
        if c.y > 0u {
            leaf = c.x;
            leaf_end = c.x + c.y;
        } else {
            index = c.x;
        }
    }
    // #if RESUME
    if resume != BVH_NO_RECORD {
        sp = min(spill_in[resume], STACK_SIZE);
        index = spill_in[resume + 1u];
        leaf = spill_in[resume + 2u];
        leaf_end = spill_in[resume + 3u];
        for (var i = 0u; i < sp; i++) {
            stack_node[i] = spill_in[resume + 4u + 2u * i];
            stack_t[i] = bitcast<f32>(spill_in[resume + 5u + 2u * i]);
        }
    }
    // #endif
    walk_unfinished = false;
    walk_spill_record = BVH_NO_RECORD;
    loop {
        if leaf < leaf_end {
            let slot = leaf;
            leaf += 1u;
            if closer(slot, o, d, &hit) && any_hit {
                break;
            }
        } else {
            // The child to enter next: (index, count), count 0 for an interior node; none
            // where count is 0 and index BVH_NO_NODE.
            var next = vec2<u32>(BVH_NO_NODE, 0u);
            if index != BVH_NO_NODE {
                let node = nodes[index];
                // #if COST
                cost_steps += 1u;
                // #endif
                let ta = slab_enter(node.child[0].min, node.child[0].max, o, inv_d, hit.t);
                let tb = slab_enter(node.child[1].min, node.child[1].max, o, inv_d, hit.t);
                let a_first = ta <= tb;
                let t_near = min(ta, tb);
                let t_far = max(ta, tb);
                if t_near < MISS {
                    if t_far < MISS {
                        if sp < STACK_SIZE {
                            stack_node[sp] = 2u * index + select(0u, 1u, a_first);
                            stack_t[sp] = t_far;
                            sp += 1u;
                            stack_pushed(sp);
                        } else {
                            stack_overflowed();
                        }
                    }
                    let ca = vec2<u32>(node.child[0].index, node.child[0].count);
                    let cb = vec2<u32>(node.child[1].index, node.child[1].count);
                    next = select(cb, ca, a_first);
                }
            } else {
                if sp == 0u {
                    break;
                }
                // Pop the nearest pending child; it is entered only if it can still hold a
                // closer hit.
                sp -= 1u;
                if stack_t[sp] < hit.t {
                    next = bvh_child(stack_node[sp]);
                }
            }
            let is_leaf = next.y > 0u;
            leaf = select(leaf, next.x, is_leaf);
            leaf_end = select(leaf_end, next.x + next.y, is_leaf);
            index = select(next.x, BVH_NO_NODE, is_leaf);
        }
        left -= 1u;
        if left == 0u {
            walk_unfinished = leaf < leaf_end || index != BVH_NO_NODE || sp > 0u;
            break;
        }
    }
    // #if RESUME
    if walk_unfinished && may_spill {
        let record = atomicAdd(&status[1], 1u);
        if record < arrayLength(&spill_out) / SPILL_STRIDE {
            walk_spill_record = record;
            let base = record * SPILL_STRIDE + SPILL_HEAD;
            spill_out[base] = sp;
            spill_out[base + 1u] = index;
            spill_out[base + 2u] = leaf;
            spill_out[base + 3u] = leaf_end;
            for (var i = 0u; i < sp; i++) {
                spill_out[base + 4u + 2u * i] = stack_node[i];
                spill_out[base + 5u + 2u * i] = bitcast<u32>(stack_t[i]);
            }
        }
    }
    // #endif
    return hit;
}

fn accel_trace(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit: Hit) -> Hit {
    return bvh_walk(o, d, inv_d, hit, false, WALK_BUDGET, walk_may_spill);
}

fn accel_occluded(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> bool {
    return bvh_walk(o, d, inv_d, Hit(t_max, NO_HIT), true, SHADOW_BUDGET, walk_may_spill).slot != NO_HIT;
}

// #if RESUME
// A fresh walk (record all ones), or the continuation of the one in spill_in's record `record`:
// one call of the walk for both (cast.wgsl says why).
fn accel_trace_from(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit: Hit, record: u32) -> Hit {
    var root = BVH_NO_NODE;
    var at = BVH_NO_RECORD;
    if record == BVH_NO_RECORD {
        root = select(BVH_NO_NODE, BVH_ROOT, bvh_root_enter(o, inv_d, hit.t) < MISS);
    } else {
        at = record * SPILL_STRIDE + SPILL_HEAD;
    }
    return bvh_continue(o, d, inv_d, hit, false, WALK_BUDGET, walk_may_spill, root, at);
}

// The continuation of the shadow walk spilled in spill_in's record `record`.
fn accel_occluded_from(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, t_max: f32, record: u32) -> bool {
    let at = record * SPILL_STRIDE + SPILL_HEAD;
    return bvh_continue(o, d, inv_d, Hit(t_max, NO_HIT), true, SHADOW_BUDGET, walk_may_spill, BVH_NO_NODE, at).slot != NO_HIT;
}
// #endif
