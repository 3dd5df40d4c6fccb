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

// One interior node of the flattened BVH: both children's boxes and what each child is, 64
// bytes. Kept in sync with src/accel/bvh.rs FlatNode. Per child (a: the first, b: the second):
// interior, `index` is its node and `count` 0; leaf, `index` is the first slot and `count` the
// number of primitives (slots index..index+count). Node 0 is a header whose child a is the root
// (its box and what it is); every other node is an interior node of the tree.
struct BvhNode {
    min_a: vec3<f32>,
    index_a: u32,
    max_a: vec3<f32>,
    count_a: u32,
    min_b: vec3<f32>,
    index_b: u32,
    max_b: vec3<f32>,
    count_b: u32,
}

alias AccelNode = BvhNode;

fn bvh_root_enter(o: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> f32 {
    return slab_enter(nodes[0].min_a, nodes[0].max_a, o, inv_d, t_max);
}

// The walk's stack holds pending children as one word each: an interior child as its node
// index, a leaf child as BVH_LEAF_BIT | 2·(the node that holds it) + (0 for a, 1 for b), whose
// slots are read from that node when it is popped.
const BVH_LEAF_BIT: u32 = 0x80000000u;
// The root as a stack entry: child a of the header.
const BVH_ROOT: u32 = 0x80000000u;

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

// What a leaf's stack entry (or BVH_ROOT) refers to: (index, count) as its node stores them.
fn bvh_leaf(e: u32) -> vec2<u32> {
    let r = e & ~BVH_LEAF_BIT;
    let n = r >> 1u;
    if (r & 1u) == 0u {
        return vec2<u32>(nodes[n].index_a, nodes[n].count_a);
    }
    return vec2<u32>(nodes[n].index_b, nodes[n].count_b);
}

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
        let c = bvh_leaf(root);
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
        } else if index != BVH_NO_NODE {
            let node = nodes[index];
            // #if COST
            cost_steps += 1u;
            // #endif
            let ta = slab_enter(node.min_a, node.max_a, o, inv_d, hit.t);
            let tb = slab_enter(node.min_b, node.max_b, o, inv_d, hit.t);
            let a_first = ta <= tb;
            let t_near = min(ta, tb);
            let t_far = max(ta, tb);
            // The nearer child, then the farther: (index, count).
            let ca = vec2<u32>(node.index_a, node.count_a);
            let cb = vec2<u32>(node.index_b, node.count_b);
            let near = select(cb, ca, a_first);
            let far = select(ca, cb, a_first);
            if t_far < MISS {
                if sp < STACK_SIZE {
                    let far_ref = BVH_LEAF_BIT | (2u * index + select(0u, 1u, a_first));
                    stack_node[sp] = select(far.x, far_ref, far.y > 0u);
                    stack_t[sp] = t_far;
                    sp += 1u;
                    stack_pushed(sp);
                } else {
                    stack_overflowed();
                }
            }
            let enter = t_near < MISS;
            let near_leaf = enter && near.y > 0u;
            leaf = select(leaf, near.x, near_leaf);
            leaf_end = select(leaf_end, near.x + near.y, near_leaf);
            index = select(BVH_NO_NODE, near.x, enter && near.y == 0u);
        } else {
            if sp == 0u {
                break;
            }
            // Pop the nearest pending child; it is entered only if it can still hold a closer hit.
            sp -= 1u;
            if stack_t[sp] < hit.t {
                let e = stack_node[sp];
                if (e & BVH_LEAF_BIT) != 0u {
                    let c = bvh_leaf(e);
                    leaf = c.x;
                    leaf_end = c.x + c.y;
                } else {
                    index = e;
                }
            }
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
