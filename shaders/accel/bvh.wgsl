// Traversal of the flattened binary BVH (src/accel/bvh.rs), one ray per invocation.
//
// Stack-based, nearer child first: at an interior node both children's boxes are tested, the
// traversal descends into the nearer and pushes the farther; a popped node's children are tested
// against the closest hit so far. Resumable: see bvh_walk. At most one node is pushed per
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

// The root node, copied by accel_prologue, which every entry point calls before any control
// flow: on llvmpipe a read of one address for all lanes is a single load only there, and a loop
// over the lanes anywhere else (cast.wgsl says more).
var<private> bvh_root: BvhNode;

fn accel_prologue() {
    bvh_root = nodes[0];
}

// Entry distance into the root's box, or MISS.
fn bvh_enter_root(o: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> f32 {
    return slab_enter(bvh_root.min, bvh_root.max, o, inv_d, t_max);
}

// ANY_HIT turns the closest-hit walk into an any-hit one: it returns at the first primitive
// nearer than t_max. The two queries share this one walk so that they cannot drift apart.
//
// The walk is one flat loop whose every iteration does one unit of work (test one primitive of
// the current leaf, or visit one node) and then, if that left it with nothing in hand, pops one
// stack entry; it stops after `budget` iterations.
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
    let root = select(BVH_NO_NODE, 0u, bvh_enter_root(o, inv_d, hit_in.t) < MISS);
    return bvh_continue(o, d, inv_d, hit_in, any_hit, budget, may_spill, root, BVH_NO_RECORD);
}

// Walk from `root` (a fresh walk) or from the state in spill_in at `resume` (a resumed one).
fn bvh_continue(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, any_hit: bool, budget: u32, may_spill: bool, root: u32, resume: u32) -> Hit {
    var hit = hit_in;
    var left = budget;
    // Pending nodes. Their entry distances are not kept: a popped node entered beyond the
    // closest hit is visited, and its children, whose boxes lie in its box and so are entered no
    // earlier, are dropped by their slab tests against that hit (a popped leaf's primitives are
    // tested, and cannot be closer). On llvmpipe this costs no kernel time (the extra visits
    // balance the saved stores and loads) and saves a fifth of the compile (README, Benchmarks).
    var stack_node: array<u32, STACK_SIZE>;
    var sp = 0u;
    // The next node to visit, or BVH_NO_NODE when the next step pops the stack.
    var index = root;
    // The current leaf's slots not yet tested: leaf..leaf_end.
    var leaf = 0u;
    var leaf_end = 0u;
    // #if RESUME
    if resume != BVH_NO_RECORD {
        sp = min(spill_in[resume], STACK_SIZE);
        index = spill_in[resume + 1u];
        leaf = spill_in[resume + 2u];
        leaf_end = spill_in[resume + 3u];
        for (var i = 0u; i < sp; i++) {
            stack_node[i] = spill_in[resume + 4u + i];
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
            if node.count > 0u {
                leaf = node.index;
                leaf_end = node.index + node.count;
                index = BVH_NO_NODE;
            } else {
                let a = index + 1u;
                let b = node.index;
                let ta = bvh_enter(a, o, inv_d, hit.t);
                let tb = bvh_enter(b, o, inv_d, hit.t);
                let a_first = ta <= tb;
                let t_near = min(ta, tb);
                let t_far = max(ta, tb);
                index = BVH_NO_NODE;
                if t_near < MISS {
                    if t_far < MISS {
                        if sp < STACK_SIZE {
                            stack_node[sp] = select(a, b, a_first);
                            sp += 1u;
                            stack_pushed(sp);
                        } else {
                            stack_overflowed();
                        }
                    }
                    index = select(b, a, a_first);
                }
            }
        }
        // A lane left with nothing in hand pops its next pending node in the same iteration,
        // with the hit as this iteration's test left it, so that no iteration is a pop alone: on
        // llvmpipe a SIMD group's iteration costs about as much whatever its lanes do (pinhole
        // render of the bunny at 128x128 under callgrind: 5.6 % fewer kernel instructions).
        if leaf >= leaf_end && index == BVH_NO_NODE {
            if sp == 0u {
                break;
            }
            // Pop the nearest pending node.
            sp -= 1u;
            index = stack_node[sp];
        }
        left -= 1u;
        if left == 0u {
            walk_unfinished = leaf < leaf_end || index != BVH_NO_NODE || sp > 0u;
            break;
        }
    }
    // #if RESUME
    if walk_unfinished && may_spill {
        bvh_spill(sp, index, leaf, leaf_end, &stack_node);
    }
    // #endif
    return hit;
}

// #if RESUME
// Writes a walk's state (its pending nodes, the next node, the current leaf's untested slots)
// into a spill record for a resume dispatch, if the buffer has one left; walk_spill_record says
// which. The per-ray walk and the packet walk (each live lane its own record) share it, and so
// the record's layout, which accel_trace_from reads back.
fn bvh_spill(sp: u32, index: u32, leaf: u32, leaf_end: u32, stack_node: ptr<function, array<u32, STACK_SIZE>>) {
    let record = atomicAdd(&status[1], 1u);
    if record < arrayLength(&spill_out) / SPILL_STRIDE {
        walk_spill_record = record;
        let base = record * SPILL_STRIDE + SPILL_HEAD;
        spill_out[base] = sp;
        spill_out[base + 1u] = index;
        spill_out[base + 2u] = leaf;
        spill_out[base + 3u] = leaf_end;
        for (var i = 0u; i < sp; i++) {
            spill_out[base + 4u + i] = (*stack_node)[i];
        }
    }
}
// #endif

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
    // #if PACKET
    // A camera ray's fresh walk goes with its subgroup's (the cast entry point's `record` is the
    // constant all ones, so its pipeline holds only this walk; the resume pipeline's is per ray).
    if record == BVH_NO_RECORD {
        return bvh_packet(o, d, inv_d, hit, packet_lane_active);
    }
    // #endif
    var root = BVH_NO_NODE;
    var at = BVH_NO_RECORD;
    if record == BVH_NO_RECORD {
        root = select(BVH_NO_NODE, 0u, bvh_enter_root(o, inv_d, hit.t) < MISS);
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

// #if PACKET
// The packet walk (issue 11): the lanes of a subgroup walk the tree together, as Embree's ray
// packets do. The node, the leaf range, the stack and the budget are the subgroup's: every value
// they are made of is a vote (subgroupBallot) over the lanes or a constant, so every lane holds
// the same and every branch on them is uniform. Each lane tests its own ray against both child
// boxes and against every primitive of a visited leaf; a child is visited when some active lane
// enters it (nearer than that lane's closest hit), the nearer first as most lanes see it. Each
// lane sees a superset of the nodes its own walk visits, and keeps its own closest hit, so the
// answer is its own walk's. Lanes whose pixel lies outside the tile (`live` false) stay in the
// loop and never vote. A walk out of budget spills the subgroup's state as each active lane's
// own (the shared stack holds every node that lane still needs), for the per-ray resume pass.
// naga 30 takes the subgroup builtins without `enable subgroups;` (it rejects the directive as not
// yet implemented); wgpu needs the device's SUBGROUP feature (src/gpu/mod.rs).
var<private> packet_lane_active: bool;
// #if PACKET_WORDS
// The word of a node this lane reads (its lane in the subgroup, mod 8).
var<private> packet_word: u32;
// #endif

fn bvh_packet(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, live: bool) -> Hit {
    var hit = hit_in;
    var left = WALK_BUDGET;
    var stack_node: array<u32, STACK_SIZE>;
    var sp = 0u;
    let enters = live && bvh_enter_root(o, inv_d, hit.t) < MISS;
    var index = select(BVH_NO_NODE, 0u, subgroupAny(enters));
    var leaf = 0u;
    var leaf_end = 0u;
    walk_unfinished = false;
    walk_spill_record = BVH_NO_RECORD;
    loop {
        if leaf < leaf_end {
            let slot = leaf;
            leaf += 1u;
            // #if PACKET_TRIANGLES
            // The triangle's 12 words (three points, each padded to four) in two reads of a word
            // per lane (lanes 4-7 of the second read words of the next triangle, unused).
            let w0 = bitcast<f32>(triangle_words[slot * 12u + packet_word]);
            let w1 = bitcast<f32>(triangle_words[slot * 12u + 8u + packet_word]);
            let tri = Triangle(
                vec3<f32>(subgroupBroadcast(w0, 0u), subgroupBroadcast(w0, 1u), subgroupBroadcast(w0, 2u)), 0u,
                vec3<f32>(subgroupBroadcast(w0, 4u), subgroupBroadcast(w0, 5u), subgroupBroadcast(w0, 6u)), 0u,
                vec3<f32>(subgroupBroadcast(w1, 0u), subgroupBroadcast(w1, 1u), subgroupBroadcast(w1, 2u)), 0u,
            );
            let t = triangle_intersect_tri(tri, o, d, hit.t);
            if t < hit.t {
                hit = Hit(t, slot);
            }
            // #else
            _ = closer(slot, o, d, &hit);
            // #endif
        } else if index != BVH_NO_NODE {
            // #if PACKET_WORDS
            // Each lane reads one word of the node (on llvmpipe a read at the lanes' own offsets
            // is a loop over the lanes, one load per lane and word), and the lanes share them.
            let w = node_words[index * 8u + packet_word];
            let count = subgroupBroadcast(w, 7u);
            let second = subgroupBroadcast(w, 3u);
            // #else
            let node = nodes[index];
            let count = node.count;
            let second = node.index;
            // #endif
            // #if COST
            cost_steps += 1u;
            // #endif
            if count > 0u {
                leaf = second;
                leaf_end = second + count;
                index = BVH_NO_NODE;
            } else {
                let a = index + 1u;
                let b = second;
                // #if PACKET_WORDS
                let wa = bitcast<f32>(node_words[a * 8u + packet_word]);
                let wb = bitcast<f32>(node_words[b * 8u + packet_word]);
                let a_lo = vec3<f32>(subgroupBroadcast(wa, 0u), subgroupBroadcast(wa, 1u), subgroupBroadcast(wa, 2u));
                let a_hi = vec3<f32>(subgroupBroadcast(wa, 4u), subgroupBroadcast(wa, 5u), subgroupBroadcast(wa, 6u));
                let b_lo = vec3<f32>(subgroupBroadcast(wb, 0u), subgroupBroadcast(wb, 1u), subgroupBroadcast(wb, 2u));
                let b_hi = vec3<f32>(subgroupBroadcast(wb, 4u), subgroupBroadcast(wb, 5u), subgroupBroadcast(wb, 6u));
                let ta = slab_enter(a_lo, a_hi, o, inv_d, hit.t);
                let tb = slab_enter(b_lo, b_hi, o, inv_d, hit.t);
                // #else
                let ta = bvh_enter(a, o, inv_d, hit.t);
                let tb = bvh_enter(b, o, inv_d, hit.t);
                // #endif
                let in_a = live && ta < MISS;
                let in_b = live && tb < MISS;
                // One vote (on llvmpipe each is a loop over the lanes) counts, in four bytes, the
                // lanes entering a, entering b, taking a first (it alone is entered, or it is the
                // nearer) and taking b first.
                let near_a = in_a && (!in_b || ta <= tb);
                let near_b = in_b && !near_a;
                let votes = subgroupAdd(select(0u, 1u, in_a) | select(0u, 0x100u, in_b) | select(0u, 0x10000u, near_a) | select(0u, 0x1000000u, near_b));
                let go_a = (votes & 0xffu) != 0u;
                let go_b = (votes & 0xff00u) != 0u;
                let a_first = ((votes >> 16u) & 0xffu) >= (votes >> 24u);
                index = BVH_NO_NODE;
                if go_a && go_b {
                    if sp < STACK_SIZE {
                        stack_node[sp] = select(a, b, a_first);
                        sp += 1u;
                        stack_pushed(sp);
                    } else {
                        stack_overflowed();
                    }
                    index = select(b, a, a_first);
                } else if go_a {
                    index = a;
                } else if go_b {
                    index = b;
                }
            }
        }
        if leaf >= leaf_end && index == BVH_NO_NODE {
            if sp == 0u {
                break;
            }
            sp -= 1u;
            index = stack_node[sp];
        }
        left -= 1u;
        if left == 0u {
            walk_unfinished = live && (leaf < leaf_end || index != BVH_NO_NODE || sp > 0u);
            break;
        }
    }
    if walk_unfinished && walk_may_spill {
        bvh_spill(sp, index, leaf, leaf_end, &stack_node);
    }
    return hit;
}
// #endif
