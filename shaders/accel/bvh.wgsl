// Traversal of the flattened binary BVH (src/accel/bvh.rs), one ray per invocation.
//
// Stack-based, nearer child first: at an interior node both children's boxes are tested (they lie
// side by side, one fetch), the traversal descends into the nearer and pushes the farther; a
// popped node's children are tested against the closest hit so far. Resumable: see bvh_walk. At
// most one node is pushed per level below the root, and STACK_SIZE is the depth of this scene's tree (the builder keeps every
// tree within src/accel/bvh.rs MAX_DEPTH), so the stack cannot overflow.
//
// Needs ray.wgsl, `closer` from trace.wgsl, and from the prelude `nodes`, `node_quads` (the same
// buffer as vec4 words; with PACKET_WORDS `node_words`, as pairs of words) and STACK_SIZE; with
// WALK_TRIANGLES, BVH_TRIANGLES_AT.

// One node of the flattened BVH, kept in sync with src/accel/bvh.rs FlatNode. The root is node
// 0, and every interior node's two children lie side by side.
// Interior: `index` is the first child (the second is index + 1), `count` is 0.
// Leaf: `index` is the first slot, `count` the number of primitives (slots index..index+count),
// 1 to 255.
struct BvhNode {
    min: vec3<f32>,
    index: u32,
    max: vec3<f32>,
    count: u32,
}

alias AccelNode = BvhNode;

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

// What a walk has still to do with a node whose box a ray entered, as one word (an "item"): a
// leaf's slots as count << 24 | first slot, an interior node's children as the index of the
// first (its top byte 0). The renderer refuses trees whose slots or nodes need more than 24 bits
// (src/gpu/renderer.rs), and the builder makes no leaf of more than 255 primitives.
fn bvh_item(index: u32, count: u32) -> u32 {
    return (count << 24u) | index;
}

// No item: the root's box is not entered. (As an item it would read as a leaf of 255, so it is
// tested for before bvh_take, never taken.)
const BVH_NO_ITEM: u32 = 0xffffffffu;

// Take up an item: a leaf's slots become the ones to test (leaf..leaf_end), an interior node's
// children the pair to visit next (index). Each item taken is one traversal step, as each node
// visited was before the children were laid side by side: the counts stay comparable.
fn bvh_take(item: u32, leaf: ptr<function, u32>, leaf_end: ptr<function, u32>, index: ptr<function, u32>) {
    // #if COST
    cost_steps += 1u;
    // #endif
    let count = item >> 24u;
    if count > 0u {
        *leaf = item & 0xffffffu;
        *leaf_end = *leaf + count;
    } else {
        *index = item;
    }
}

// Push a pending item; where the stack is full (the builder's depth bound makes that
// impossible, trace.wgsl says so), drop it and report it.
fn bvh_push(item: u32, stack: ptr<function, array<u32, STACK_SIZE>>, sp: ptr<function, u32>) {
    if *sp < STACK_SIZE {
        (*stack)[*sp] = item;
        *sp += 1u;
        stack_pushed(*sp);
    } else {
        stack_overflowed();
    }
}

// bvh_push with the item's entry distance in `stack_t` beside it (bvh_continue without a packet
// walk, packet_visit), for the pop to drop an item no ray can still reach (POP_MARGIN).
fn bvh_push_entered(item: u32, enter: f32, stack: ptr<function, array<u32, STACK_SIZE>>, stack_t: ptr<function, array<f32, STACK_SIZE>>, sp: ptr<function, u32>) {
    if *sp < STACK_SIZE {
        (*stack_t)[*sp] = enter;
    }
    bvh_push(item, stack, sp);
}

// The item of the root, if the ray enters its box.
fn bvh_root_item(o: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> u32 {
    return select(BVH_NO_ITEM, bvh_item(bvh_root.index, bvh_root.count), bvh_enter_root(o, inv_d, t_max) < MISS);
}

// The 16 words a walk's iteration fetches (each lane its own), as four vec4: the pair of
// children at `index` (a node is two vec4: min and index, max and count), or with WALK_TRIANGLES
// where the lane is in a leaf, its next triangle (three vec4: p0, p1, p2, each with an unused w;
// the fourth is the next triangle's and unused). The triangles follow the nodes in the same
// buffer (src/gpu/pack.rs fetch_triangles_with_nodes), so that every iteration, node visit or
// triangle test, costs one fetch: on llvmpipe each vec4 the lanes read at their own offsets is a
// loop over the lanes, and an iteration runs both the node and the triangle code whatever its
// lanes do.
struct BvhFetch {
    q0: vec4<u32>,
    q1: vec4<u32>,
    q2: vec4<u32>,
    q3: vec4<u32>,
}

fn bvh_fetch(at: u32) -> BvhFetch {
    return BvhFetch(node_quads[at], node_quads[at + 1u], node_quads[at + 2u], node_quads[at + 3u]);
}

// ANY_HIT turns the closest-hit walk into an any-hit one: it returns at the first primitive
// nearer than t_max. The two queries share this one walk so that they cannot drift apart.
//
// The walk is one flat loop whose every iteration does one unit of work (test one primitive of
// the current leaf, or visit one node: test its two children) and then, if that left it with nothing in hand, pops one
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
    let root = bvh_root_item(o, inv_d, hit_in.t);
    return bvh_continue(o, d, inv_d, hit_in, any_hit, budget, may_spill, root, BVH_NO_RECORD);
}

// #if WALK_TRIANGLES
// The triangle in a fetch's first three vec4.
fn bvh_fetched_triangle(f: BvhFetch) -> Triangle {
    return Triangle(bitcast<vec3<f32>>(f.q0.xyz), 0u, bitcast<vec3<f32>>(f.q1.xyz), 0u, bitcast<vec3<f32>>(f.q2.xyz), 0u);
}
// #endif

// How far beyond a ray's closest hit a pending item's entry may lie and the item still be taken
// at its pop (bvh_continue, packet_pop): more than SLAB_ROBUST, so that a popped interior node
// is dropped exactly where its children's slab tests would all fail (their boxes lie in its box,
// and so are entered no nearer, in f32 as in reals), and wide enough that a popped leaf is
// dropped only where none of its triangles can come nearer than the hit (a triangle's computed
// t lies within a few ulps of its exact t, and the box's entry at or before it).
const POP_MARGIN: f32 = 1.00002;

// Walk from the item `root` (a fresh walk) or from the state in spill_in at `resume` (a resumed
// one).
fn bvh_continue(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, any_hit: bool, budget: u32, may_spill: bool, root: u32, resume: u32) -> Hit {
    var hit = hit_in;
    var left = budget;
    // Pending items, and in kernels without a packet walk the entry distance of each: a popped
    // item entered beyond the closest hit (POP_MARGIN) is dropped, which saves its visit or its
    // leaf's tests. That is where this walk is the kernel's only walk: the bunny at 1920x1080
    // one ray a lane takes a fifth less time (README, Pops that no ray needs). Where it is a
    // packet walk's fallback (resumed rays, shadow rays the packets left unknown), the same
    // distances made the whole frame slower, so those kernels keep items only: a popped node
    // entered beyond the hit is visited, and its children, whose boxes lie in its box, fail
    // their slab tests against it (a popped leaf's primitives are tested, and cannot be
    // closer). A resumed walk's items come back without distances (0: taken).
    var stack_node: array<u32, STACK_SIZE>;
    // #if !PACKET
    var stack_t: array<f32, STACK_SIZE>;
    // #endif
    var sp = 0u;
    // The pair of children to visit next, or BVH_NO_NODE.
    var index = BVH_NO_NODE;
    // The current leaf's slots not yet tested: leaf..leaf_end.
    var leaf = 0u;
    var leaf_end = 0u;
    if root != BVH_NO_ITEM {
        bvh_take(root, &leaf, &leaf_end, &index);
    }
    // #if RESUME
    if resume != BVH_NO_RECORD {
        let at = spill_in[resume];
        sp = min(at.x, STACK_SIZE);
        index = at.y;
        leaf = at.z;
        leaf_end = at.w;
        for (var i = 0u; i < sp; i++) {
            stack_node[i] = spill_in[resume + 1u + (i >> 2u)][i & 3u];
            // #if !PACKET
            stack_t[i] = 0.0;
            // #endif
        }
    }
    // #endif
    walk_unfinished = false;
    walk_spill_record = BVH_NO_RECORD;
    loop {
        let in_leaf = leaf < leaf_end;
        // #if WALK_TRIANGLES
        let f = bvh_fetch(select(select(index, 0u, index == BVH_NO_NODE) * 2u, BVH_TRIANGLES_AT + leaf * 3u, in_leaf));
        // #endif
        if in_leaf {
            let slot = leaf;
            leaf += 1u;
            // #if WALK_TRIANGLES
            // #if COST
            cost_tests += 1u;
            // #endif
            let t = triangle_intersect_tri(bvh_fetched_triangle(f), o, d, hit.t);
            if t < hit.t {
                hit = Hit(t, slot);
                if any_hit {
                    break;
                }
            }
            // #else
            if closer(slot, o, d, &hit) && any_hit {
                break;
            }
            // #endif
        } else if index != BVH_NO_NODE {
            // #if !WALK_TRIANGLES
            let f = bvh_fetch(index * 2u);
            // #endif
            let ta = slab_enter(bitcast<vec3<f32>>(f.q0.xyz), bitcast<vec3<f32>>(f.q1.xyz), o, inv_d, hit.t);
            let tb = slab_enter(bitcast<vec3<f32>>(f.q2.xyz), bitcast<vec3<f32>>(f.q3.xyz), o, inv_d, hit.t);
            let item_a = bvh_item(f.q0.w, f.q1.w);
            let item_b = bvh_item(f.q2.w, f.q3.w);
            let a_first = ta <= tb;
            let t_near = min(ta, tb);
            let t_far = max(ta, tb);
            index = BVH_NO_NODE;
            if t_near < MISS {
                if t_far < MISS {
                    // #if PACKET
                    bvh_push(select(item_a, item_b, a_first), &stack_node, &sp);
                    // #else
                    bvh_push_entered(select(item_a, item_b, a_first), t_far, &stack_node, &stack_t, &sp);
                    // #endif
                }
                bvh_take(select(item_b, item_a, a_first), &leaf, &leaf_end, &index);
            }
        }
        // A lane left with nothing in hand pops its next pending item in the same iteration,
        // with the hit as this iteration's test left it, so that no iteration is a pop alone: on
        // llvmpipe a SIMD group's iteration costs about as much whatever its lanes do (pinhole
        // render of the bunny at 128x128 under callgrind: 5.6 % fewer kernel instructions).
        if leaf >= leaf_end && index == BVH_NO_NODE {
            if sp == 0u {
                break;
            }
            // Pop the nearest pending item; without a packet walk, one entered beyond the hit
            // is dropped, and the next iteration pops again.
            sp -= 1u;
            // #if PACKET
            bvh_take(stack_node[sp], &leaf, &leaf_end, &index);
            // #else
            if stack_t[sp] <= hit.t * POP_MARGIN {
                bvh_take(stack_node[sp], &leaf, &leaf_end, &index);
            }
            // #endif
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
// Writes a walk's state (its pending items, the next pair of children, the current leaf's
// untested slots) into a spill record for a resume dispatch, if the buffer has one left;
// walk_spill_record says which. The per-ray walk and the packet walk (each live lane its own
// record) share it, and so the record's layout, which bvh_continue reads back: after the ray's
// SPILL_HEAD rows (cast.wgsl), a row (sp, index, leaf, leaf_end), then the stack four entries a
// row (cast.wgsl says why rows). A last row's words past sp repeat an entry; they are not read.
fn bvh_spill(sp: u32, index: u32, leaf: u32, leaf_end: u32, stack_node: ptr<function, array<u32, STACK_SIZE>>) {
    let record = atomicAdd(&status[1], 1u);
    if record < arrayLength(&spill_out) / SPILL_STRIDE {
        walk_spill_record = record;
        let base = record * SPILL_STRIDE + SPILL_HEAD;
        spill_out[base] = vec4<u32>(sp, index, leaf, leaf_end);
        for (var i = 0u; i < sp; i++) {
            spill_out[base + 1u + (i >> 2u)][i & 3u] = (*stack_node)[i];
        }
    }
}

// #if PACKET_SHADOWS
// A spill record for a walk from the root's item with an empty stack, where the buffer has one
// left (walk_spill_record says which): a shadow ray the cast pass's packets left unknown, which
// the resume pass casts (shade.wgsl shade_surface).
fn bvh_spill_fresh() {
    // No stack entry is written (sp is 0), so the compiler drops the array and the loop.
    var empty: array<u32, STACK_SIZE>;
    bvh_spill_packet(true, 0u, 0u, 0u, 0u, &empty);
}
// #endif

// bvh_spill for a packet walk's ray: the walk's state, or where `fresh` (the ray took no part,
// bvh_packet) a walk from the root's item with an empty stack.
fn bvh_spill_packet(fresh: bool, sp: u32, index: u32, leaf: u32, leaf_end: u32, stack_node: ptr<function, array<u32, STACK_SIZE>>) {
    var root_index = BVH_NO_NODE;
    var root_leaf = 0u;
    var root_end = 0u;
    bvh_take(bvh_item(bvh_root.index, bvh_root.count), &root_leaf, &root_end, &root_index);
    bvh_spill(select(sp, 0u, fresh), select(index, root_index, fresh), select(leaf, root_leaf, fresh), select(leaf_end, root_end, fresh), stack_node);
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
        return bvh_packet(o, d, inv_d, hit, packet_lane_active, false, WALK_BUDGET, walk_may_spill, packet_entry);
    }
    // #endif
    var root = BVH_NO_ITEM;
    var at = BVH_NO_RECORD;
    if record == BVH_NO_RECORD {
        root = bvh_root_item(o, inv_d, hit.t);
    } else {
        at = record * SPILL_STRIDE + SPILL_HEAD;
    }
    return bvh_continue(o, d, inv_d, hit, false, WALK_BUDGET, walk_may_spill, root, at);
}

// The continuation of the shadow walk spilled in spill_in's record `record`.
fn accel_occluded_from(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, t_max: f32, record: u32) -> bool {
    let at = record * SPILL_STRIDE + SPILL_HEAD;
    return bvh_continue(o, d, inv_d, Hit(t_max, NO_HIT), true, SHADOW_BUDGET, walk_may_spill, BVH_NO_ITEM, at).slot != NO_HIT;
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
// loops and never vote. A walk out of budget spills the subgroup's state as each active lane's
// own (the shared stack holds every node that lane still needs), for the per-ray resume pass.
// naga 30 takes the subgroup builtins without `enable subgroups;` (it rejects the directive as not
// yet implemented); wgpu needs the device's SUBGROUP feature (src/gpu/mod.rs).
var<private> packet_lane_active: bool;
// Where the camera rays' walk starts (cast.wgsl): an item, or BVH_NO_ITEM for the root; and the
// tile record's block shift and columns, copied before any control flow.
var<private> packet_entry: u32;
var<private> packet_blocks: vec2<u32>;
// #if PACKET_WORDS
// The pair of words of a fetch this lane reads (its lane in the subgroup, mod 8).
var<private> packet_word: u32;
// #endif
// #if PACKET_HIT
// The closest hit's triangle as the closest-hit packet walk fetched it from the node buffer:
// p0, p1, p2 in xyz, and in the w of the first two its primitive index and material (its
// hit_info, src/gpu/pack.rs fetch_triangles_with_nodes). The cast kernel shades from these,
// so that it reads neither the triangle array nor hit_info at the lanes' own slots: on
// llvmpipe each such read is a loop over the lanes, and a leaf test's three selects cost less.
// Valid where the lane's hit came from that walk (cast.wgsl finish_pixel's `walked`).
var<private> packet_hit_q0: vec4<u32>;
var<private> packet_hit_q1: vec4<u32>;
var<private> packet_hit_q2: vec4<u32>;

// The kept hit's triangle.
fn packet_hit_triangle() -> Triangle {
    return Triangle(bitcast<vec3<f32>>(packet_hit_q0.xyz), 0u, bitcast<vec3<f32>>(packet_hit_q1.xyz), 0u, bitcast<vec3<f32>>(packet_hit_q2.xyz), 0u);
}
// #endif

// The 16 words at `at` (bvh_fetch's), as the packet walk reads them.
fn bvh_packet_fetch(at: u32) -> BvhFetch {
    // #if PACKET_WORDS
    // Each lane reads two of the 16 words, as one vec2, and the lanes share them with
    // subgroupBroadcast. On llvmpipe a read at the lanes' own offsets is a loop over the lanes
    // with a load per word inside, so one vec2 read is one loop where two words were two
    // (pinhole render of the bunny at 256x256, packet walk, under callgrind: 6.8 % fewer kernel
    // instructions); a vec4 a lane (lanes 0-3, 4-7 again) costs 4.6 % more.
    let w = node_words[at * 2u + packet_word];
    return BvhFetch(
        vec4<u32>(subgroupBroadcast(w.x, 0u), subgroupBroadcast(w.y, 0u), subgroupBroadcast(w.x, 1u), subgroupBroadcast(w.y, 1u)),
        vec4<u32>(subgroupBroadcast(w.x, 2u), subgroupBroadcast(w.y, 2u), subgroupBroadcast(w.x, 3u), subgroupBroadcast(w.y, 3u)),
        vec4<u32>(subgroupBroadcast(w.x, 4u), subgroupBroadcast(w.y, 4u), subgroupBroadcast(w.x, 5u), subgroupBroadcast(w.y, 5u)),
        vec4<u32>(subgroupBroadcast(w.x, 6u), subgroupBroadcast(w.y, 6u), subgroupBroadcast(w.x, 7u), subgroupBroadcast(w.y, 7u)),
    );
    // #else
    return bvh_fetch(at);
    // #endif
}

// The sum of `v` over the subgroup's lanes; every lane must be here. On llvmpipe a subgroupAdd is
// a loop over the lanes; with PACKET_WORDS (the subgroup's 8 lanes, all here: the packet walk's
// control flow is uniform) eight broadcasts from constant lanes add the same (bunny at 256x256
// under callgrind, for the votes: 5.4 % fewer kernel instructions).
fn packet_sum(v: u32) -> u32 {
    // #if PACKET_WORDS
    return subgroupBroadcast(v, 0u) + subgroupBroadcast(v, 1u) + subgroupBroadcast(v, 2u) + subgroupBroadcast(v, 3u) + subgroupBroadcast(v, 4u) + subgroupBroadcast(v, 5u) + subgroupBroadcast(v, 6u) + subgroupBroadcast(v, 7u);
    // #else
    return subgroupAdd(v);
    // #endif
}

// Whether `b` holds in some lane of the subgroup; every lane must be here.
fn packet_any(b: bool) -> bool {
    return packet_sum(select(0u, 1u, b)) != 0u;
}

// What a packet does with a node's two children, from the subgroup's `votes` (four byte
// counts: rays entering a, entering b, taking a first, taking b first): each child some ray
// enters is visited, the one more rays take first (a on a tie) now and the other pushed, with
// this lane's entry distance into it (`enter_a`, `enter_b`: the nearest of its rays that take
// part, MISS where none enters) in `stack_t`, for packet_pop.
// The same for one ray a lane and for two (bvh_packet, bvh_packet_pair).
fn packet_visit(votes: u32, item_a: u32, item_b: u32, enter_a: f32, enter_b: f32, stack: ptr<function, array<u32, STACK_SIZE>>, stack_t: ptr<function, array<f32, STACK_SIZE>>, sp: ptr<function, u32>, leaf: ptr<function, u32>, leaf_end: ptr<function, u32>, index: ptr<function, u32>) {
    let go_a = (votes & 0xffu) != 0u;
    let go_b = (votes & 0xff00u) != 0u;
    let a_first = ((votes >> 16u) & 0xffu) >= (votes >> 24u);
    if go_a && go_b {
        bvh_push_entered(select(item_a, item_b, a_first), select(enter_a, enter_b, a_first), stack, stack_t, sp);
        bvh_take(select(item_b, item_a, a_first), leaf, leaf_end, index);
    } else if go_a || go_b {
        bvh_take(select(item_b, item_a, go_a), leaf, leaf_end, index);
    }
}

// A lane's reach for packet_pop: its rays' closest hits that still take part, the farthest of
// them, widened by POP_MARGIN; -1 where none takes part (it then needs no item).
fn packet_reach(t: f32, live: bool) -> f32 {
    return select(-1.0, t * POP_MARGIN, live);
}

// Pop the next pending item that some lane still needs (its entry distance there within the
// lane's `reach`), and take it up; items no lane needs are dropped, since closest hits only come
// nearer. Every item dropped is a pass of this loop, and costs one of the walk's `left` (as
// every pass of a loop costs llvmpipe's loop counter, bvh_walk); the loop stops with the stack
// as it is where `left` would fall below 1.
fn packet_pop(reach: f32, stack: ptr<function, array<u32, STACK_SIZE>>, stack_t: ptr<function, array<f32, STACK_SIZE>>, sp: ptr<function, u32>, leaf: ptr<function, u32>, leaf_end: ptr<function, u32>, index: ptr<function, u32>, left: ptr<function, u32>) {
    loop {
        if *sp == 0u {
            break;
        }
        *sp -= 1u;
        let enter = (*stack_t)[*sp];
        if packet_any(enter < MISS && enter <= reach) {
            bvh_take((*stack)[*sp], leaf, leaf_end, index);
            break;
        }
        if *left <= 1u {
            break;
        }
        *left -= 1u;
    }
}

// The walk's loops are while-while (Aila & Laine 2009), not the per-ray walk's one flat loop:
// a loop of node visits, then a loop of the leaf's primitive tests, as long as there is work.
// On llvmpipe every pass of a loop runs all of its body, under a mask where lanes differ, so
// the flat loop pays a node visit and a primitive test on every iteration whichever it does;
// here the walk's control flow is uniform, and each loop's body holds only its own work. Only
// the leaf loop pops: where a visit leaves the walk nothing in hand (no ray enters either
// child), the node loop ends, and the leaf loop's first pass tests nothing and pops. It carries
// on while the item it took is a leaf, so that only a pop that takes a node costs a pass of the
// outer loop. Why there alone: on llvmpipe a loop's pass runs the pop's code whether it pops or
// not (its `if` is a mask), and the node loop's passes needed it after one visit in eighteen
// (the dragon's frame at 1920x1080, two rays a lane: 68,822 of 1,235,237 visits); without it
// there, callgrind counts 6.0 % fewer kernel instructions for the bunny's frame without shadows,
// 6.7 % for the dragon's (README, *Pops in the leaf loop only*).
// Visits, tests and pops come in the flat loop's order, less the pending
// items that no lane needs any more (packet_pop drops them: a pop is uniform here, so one that
// no ray needs saves the whole fetch, visit or leaf's tests), so the hits are the same, bit for
// bit. (Kernels that count steps and tests take the per-ray walk: src/gpu/kernel.rs.)
//
// llvmpipe's loop counter (bvh_walk) falls by one on every pass of any of the loops; so
// does `left`, except on at most two passes a walk (the leaf loop's pass that finds the budget
// spent, and the outer loop's last), which the budget's spare (src/gpu/kernel.rs budgets: 1,024
// passes for all else) covers.
// `live_in`: whether this lane's ray takes part (a lane that does not still walks, and never
// votes). With `any_hit` (shadow rays, shade.wgsl packet_shadows) a lane leaves the vote at its
// first hit nearer than hit_in.t, and the walk ends when no lane is left. A walk out of budget
// spills where `may_spill`; else it leaves walk_unfinished set in its live lanes. A live ray
// with a component parallel to the slabs (ray.wgsl has_parallel) walks as a lane that takes no
// part and is left unfinished, with a fresh spill record where `may_spill` (the camera rays'
// resume pass, or the shadow ray's own walk in shade_surface, casts it), so that the node
// visits take slab_enter_fast.
// `entry`: the item to start at, where the walk enters the root's box; BVH_NO_ITEM for the root
// itself (src/gpu/entry.rs says why the walk is the same).
fn bvh_packet(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, live_in: bool, any_hit: bool, budget: u32, may_spill: bool, entry: u32) -> Hit {
    var hit = hit_in;
    // A ray with a component parallel to the slabs takes no part (bvh_packet_pair says why).
    let parallel = live_in && has_parallel(inv_d);
    var live = live_in && !parallel;
    var left = budget;
    var stack_node: array<u32, STACK_SIZE>;
    // Each pending item's entry distance in this lane (packet_visit).
    var stack_t: array<f32, STACK_SIZE>;
    var sp = 0u;
    var index = BVH_NO_NODE;
    var leaf = 0u;
    var leaf_end = 0u;
    let enters = live && bvh_enter_root(o, inv_d, hit.t) < MISS;
    if subgroupAny(enters) {
        bvh_take(select(entry, bvh_item(bvh_root.index, bvh_root.count), entry == BVH_NO_ITEM), &leaf, &leaf_end, &index);
    }
    walk_unfinished = false;
    walk_spill_record = BVH_NO_RECORD;
    loop {
        // Visit nodes until the walk holds a leaf, or nothing at all (then the leaf loop pops).
        // `left` is at least 1 here.
        loop {
            if index != BVH_NO_NODE {
                let f = bvh_packet_fetch(index * 2u);
                let a_lo = bitcast<vec3<f32>>(f.q0.xyz);
                let a_hi = bitcast<vec3<f32>>(f.q1.xyz);
                let b_lo = bitcast<vec3<f32>>(f.q2.xyz);
                let b_hi = bitcast<vec3<f32>>(f.q3.xyz);
                let item_a = bvh_item(f.q0.w, f.q1.w);
                let item_b = bvh_item(f.q2.w, f.q3.w);
                let ta = slab_enter_fast(a_lo, a_hi, o, inv_d, hit.t);
                let tb = slab_enter_fast(b_lo, b_hi, o, inv_d, hit.t);
                let in_a = live && ta < MISS;
                let in_b = live && tb < MISS;
                // One vote counts, in four bytes, the lanes entering a, entering b, taking a
                // first (it alone is entered, or it is the nearer) and taking b first.
                let near_a = in_a && (!in_b || ta <= tb);
                let near_b = in_b && !near_a;
                let vote = select(0u, 1u, in_a) | select(0u, 0x100u, in_b) | select(0u, 0x10000u, near_a) | select(0u, 0x1000000u, near_b);
                index = BVH_NO_NODE;
                packet_visit(packet_sum(vote), item_a, item_b, select(MISS, ta, in_a), select(MISS, tb, in_b), &stack_node, &stack_t, &sp, &leaf, &leaf_end, &index);
            }
            left -= 1u;
            if index == BVH_NO_NODE || left == 0u {
                break;
            }
        }
        // Test the leaf's primitives, and those of every leaf popped after it; where the node
        // loop left nothing in hand, pop first.
        loop {
            if left == 0u {
                break;
            }
            if leaf < leaf_end {
                let slot = leaf;
                leaf += 1u;
                // #if WALK_TRIANGLES
                let f = bvh_packet_fetch(BVH_TRIANGLES_AT + slot * 3u);
                let t = triangle_intersect_tri(bvh_fetched_triangle(f), o, d, hit.t);
                let nearer = t < hit.t;
                if nearer {
                    hit = Hit(t, slot);
                    // #if PACKET_HIT
                    if !any_hit {
                        packet_hit_q0 = f.q0;
                        packet_hit_q1 = f.q1;
                        packet_hit_q2 = f.q2;
                    }
                    // #endif
                }
                // #else
                let nearer = closer(slot, o, d, &hit);
                // #endif
                if any_hit {
                    live = live && !nearer;
                    if !packet_any(live) {
                        // Every lane has its answer: nothing left to do.
                        leaf = leaf_end;
                        sp = 0u;
                    }
                }
            }
            if leaf >= leaf_end {
                packet_pop(packet_reach(hit.t, live), &stack_node, &stack_t, &sp, &leaf, &leaf_end, &index, &left);
            }
            left -= 1u;
            if leaf >= leaf_end {
                break;
            }
        }
        if leaf >= leaf_end && index == BVH_NO_NODE && sp == 0u {
            break;
        }
        // Work is left: a node the last leaf's pop took, or what the budget cut off.
        if left <= 1u {
            walk_unfinished = live;
            break;
        }
        left -= 1u;
    }
    walk_unfinished = walk_unfinished || parallel;
    if walk_unfinished && may_spill {
        bvh_spill_packet(parallel, sp, index, leaf, leaf_end, &stack_node);
    }
    return hit;
}
// #if PACKET_PAIR
// Two rays a lane (issue 11): the subgroup's 8 lanes walk 16 camera rays, a 4x4 block of
// pixels, together. It is bvh_packet's closest-hit walk with every lane's test made for both of
// its rays: each fetch, vote, push and pop (on llvmpipe, loops over the lanes and per-lane
// scatters and gathers, which cost more than the box tests they serve) is paid once for 16 rays
// instead of 8, while the walk visits the union of the two halves' nodes. A child is visited
// when some ray enters it, the nearer first as most rays see it; each ray keeps its own closest
// hit, so every ray's answer is its own walk's, as in bvh_packet. Ray A's hit is returned and
// its triangle kept in packet_hit_q0..q2; ray B's hit, triangle and walk outcome are kept below.
// `live_a`, `live_b`: whether each ray takes part. A walk out of budget spills each live ray's
// state where `may_spill` (the shared stack holds every node each ray still needs), A's record
// in walk_spill_record and B's in pair_spill_record_b, and leaves walk_unfinished and
// pair_unfinished_b set for the live rays. A live ray with a component parallel to the slabs
// (ray.wgsl has_parallel; camera rays of an axis-aligned view have them) is left out of the
// walk and left unfinished with a fresh spill record, so that the resume dispatch's per-ray
// walk, with slab_interval's case for it, casts it; the pair's node visits then take
// slab_enter_fast, the same test without that case (callgrind, the bunny at 1920x1080 without
// shadows: 6.7 % fewer kernel instructions). Its one caller, cast_pair, lets it spill.
// Needs WALK_TRIANGLES and PACKET_HIT.
var<private> pair_hit_b: Hit;
var<private> pair_q0_b: vec4<u32>;
var<private> pair_q1_b: vec4<u32>;
var<private> pair_q2_b: vec4<u32>;
var<private> pair_unfinished_b: bool;
var<private> pair_spill_record_b: u32;

fn bvh_packet_pair(oa: vec3<f32>, da: vec3<f32>, ob: vec3<f32>, db: vec3<f32>, live_a: bool, live_b: bool, budget: u32, may_spill: bool, entry: u32, ta_max: f32, tb_max: f32, any_hit: bool) -> Hit {
    let inv_a = safe_inverse(da);
    let inv_b = safe_inverse(db);
    // A ray with a component parallel to the slabs takes no part: the walk's box tests leave
    // out slab_interval's case for it (ray.wgsl slab_enter_fast), and it is spilled as a fresh
    // walk from the root, for the per-ray walk of the resume dispatch.
    let par_a = live_a && has_parallel(inv_a);
    let par_b = live_b && has_parallel(inv_b);
    var walk_a = live_a && !par_a;
    var walk_b = live_b && !par_b;
    triangle_setup(ob, db);
    let ray_b = triangle_ray();
    triangle_setup(oa, da);
    let ray_a = triangle_ray();
    var hit_a = Hit(ta_max, NO_HIT);
    var hit_b = Hit(tb_max, NO_HIT);
    var left = budget;
    var stack_node: array<u32, STACK_SIZE>;
    // Each pending item's entry distance in this lane (packet_visit).
    var stack_t: array<f32, STACK_SIZE>;
    var sp = 0u;
    var index = BVH_NO_NODE;
    var leaf = 0u;
    var leaf_end = 0u;
    let enters = (walk_a && bvh_enter_root(oa, inv_a, MISS) < MISS) || (walk_b && bvh_enter_root(ob, inv_b, MISS) < MISS);
    if subgroupAny(enters) {
        bvh_take(select(entry, bvh_item(bvh_root.index, bvh_root.count), entry == BVH_NO_ITEM), &leaf, &leaf_end, &index);
    }
    walk_unfinished = false;
    walk_spill_record = BVH_NO_RECORD;
    pair_unfinished_b = false;
    pair_spill_record_b = BVH_NO_RECORD;
    loop {
        // Visit nodes until the walk holds a leaf, or nothing at all (bvh_packet's loops).
        loop {
            if index != BVH_NO_NODE {
                let f = bvh_packet_fetch(index * 2u);
                let a_lo = bitcast<vec3<f32>>(f.q0.xyz);
                let a_hi = bitcast<vec3<f32>>(f.q1.xyz);
                let b_lo = bitcast<vec3<f32>>(f.q2.xyz);
                let b_hi = bitcast<vec3<f32>>(f.q3.xyz);
                let item_a = bvh_item(f.q0.w, f.q1.w);
                let item_b = bvh_item(f.q2.w, f.q3.w);
                // Child a and child b, against ray A (ta) and ray B (ua).
                let ta = slab_enter_fast(a_lo, a_hi, oa, inv_a, hit_a.t);
                let tb = slab_enter_fast(b_lo, b_hi, oa, inv_a, hit_a.t);
                let ua = slab_enter_fast(a_lo, a_hi, ob, inv_b, hit_b.t);
                let ub = slab_enter_fast(b_lo, b_hi, ob, inv_b, hit_b.t);
                let in_a = walk_a && ta < MISS;
                let in_b = walk_a && tb < MISS;
                let in_a2 = walk_b && ua < MISS;
                let in_b2 = walk_b && ub < MISS;
                let near_a = in_a && (!in_b || ta <= tb);
                let near_b = in_b && !near_a;
                let near_a2 = in_a2 && (!in_b2 || ua <= ub);
                let near_b2 = in_b2 && !near_a2;
                // One vote counts, in four bytes (at most 16 rays each), the rays entering a,
                // entering b, taking a first and taking b first.
                let vote = select(0u, 1u, in_a) + select(0u, 1u, in_a2) + select(0u, 0x100u, in_b) + select(0u, 0x100u, in_b2) + select(0u, 0x10000u, near_a) + select(0u, 0x10000u, near_a2) + select(0u, 0x1000000u, near_b) + select(0u, 0x1000000u, near_b2);
                index = BVH_NO_NODE;
                packet_visit(packet_sum(vote), item_a, item_b, min(select(MISS, ta, in_a), select(MISS, ua, in_a2)), min(select(MISS, tb, in_b), select(MISS, ub, in_b2)), &stack_node, &stack_t, &sp, &leaf, &leaf_end, &index);
            }
            left -= 1u;
            if index == BVH_NO_NODE || left == 0u {
                break;
            }
        }
        // Test the leaf's triangles against both rays, and those of every leaf popped after it;
        // where the node loop left nothing in hand, pop first (bvh_packet's loops).
        loop {
            if left == 0u {
                break;
            }
            if leaf < leaf_end {
                let slot = leaf;
                leaf += 1u;
                let f = bvh_packet_fetch(BVH_TRIANGLES_AT + slot * 3u);
                let tri = bvh_fetched_triangle(f);
                triangle_use_ray(ray_a);
                let t = triangle_intersect_tri(tri, oa, da, hit_a.t);
                if t < hit_a.t {
                    hit_a = Hit(t, slot);
                    if !any_hit {
                        packet_hit_q0 = f.q0;
                        packet_hit_q1 = f.q1;
                        packet_hit_q2 = f.q2;
                    }
                }
                triangle_use_ray(ray_b);
                let u = triangle_intersect_tri(tri, ob, db, hit_b.t);
                if u < hit_b.t {
                    hit_b = Hit(u, slot);
                    if !any_hit {
                        pair_q0_b = f.q0;
                        pair_q1_b = f.q1;
                        pair_q2_b = f.q2;
                    }
                }
                if any_hit {
                    // A ray with a hit before its limit has its answer and leaves the walk.
                    walk_a = walk_a && hit_a.slot == NO_HIT;
                    walk_b = walk_b && hit_b.slot == NO_HIT;
                    if !packet_any(walk_a || walk_b) {
                        leaf = leaf_end;
                        sp = 0u;
                    }
                }
            }
            if leaf >= leaf_end {
                packet_pop(max(packet_reach(hit_a.t, walk_a), packet_reach(hit_b.t, walk_b)), &stack_node, &stack_t, &sp, &leaf, &leaf_end, &index, &left);
            }
            left -= 1u;
            if leaf >= leaf_end {
                break;
            }
        }
        if leaf >= leaf_end && index == BVH_NO_NODE && sp == 0u {
            break;
        }
        // Work is left: a node the last leaf's pop took, or what the budget cut off.
        if left <= 1u {
            walk_unfinished = walk_a;
            pair_unfinished_b = walk_b;
            break;
        }
        left -= 1u;
    }
    walk_unfinished = walk_unfinished || par_a;
    pair_unfinished_b = pair_unfinished_b || par_b;
    if may_spill {
        // Each unfinished ray takes a record of its own; bvh_spill reports it in
        // walk_spill_record. A ray that took no part spills a fresh walk.
        if pair_unfinished_b {
            bvh_spill_packet(par_b, sp, index, leaf, leaf_end, &stack_node);
            pair_spill_record_b = walk_spill_record;
            walk_spill_record = BVH_NO_RECORD;
        }
        if walk_unfinished {
            bvh_spill_packet(par_a, sp, index, leaf, leaf_end, &stack_node);
        }
    }
    pair_hit_b = hit_b;
    return hit_a;
}
// #endif
// #endif
