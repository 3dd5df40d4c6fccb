// Traversal of the adaptive octree (src/accel/octree.rs), one ray per invocation.
//
// Front to back with an ordered stack: at an interior node with ray interval [t0, t1], the
// ray's crossings of the three mid-planes inside (t0, t1), sorted, and the octant holding the
// ray at t0 give the <= 4 octants it passes, in order, each with its interval. Skipping empty
// octants (child mask) and those entered beyond the closest hit, the walk enters the nearest at
// once and pushes the others farthest first; at a leaf it pops the next node. A spatial
// partition references a primitive from every leaf it overlaps, so a hit found in a leaf may
// lie beyond it: the walk keeps the closest hit and ends only once it lies within the current
// leaf (t <= the leaf's exit, widened by SLAB_ROBUST). Entry distances on the stack do not
// decrease from the top down, so a popped entry starting beyond the closest hit ends the walk.
//
// The stack never holds more than 3 * depth entries (<= 3 per level below the root; proof in
// src/accel/octree.rs), which is STACK_SIZE for this scene's tree. Node cubes are exact f32
// numbers (the builder puts the root on an f32-exact grid), so the mid-planes lo + size / 2 are
// the builder's own.
//
// Needs ray.wgsl, `closer` from trace.wgsl, and from the prelude `nodes`, `refs`, `accel` and
// STACK_SIZE.

// One node of the flattened octree, kept in sync with src/accel/octree.rs FlatNode.
// Interior: `mask` has bit c set where octant c (bit 0: upper x half, 1: y, 2: z) is stored;
// octant c is node first + countOneBits(mask & ((1 << c) - 1)); `count` is 0.
// Leaf: `mask` is 0, slots refs[first .. first + count].
struct OctreeNode {
    lo: vec3<f32>,
    size: f32,
    first: u32,
    count: u32,
    mask: u32,
    pad: u32,
}

alias AccelNode = OctreeNode;

// The root cube, kept in sync with src/accel/octree.rs Header.
struct OctreeHeader {
    lo: vec3<f32>,
    size: f32,
}

alias AccelHeader = OctreeHeader;

// No child to enter (node indices are below it).
const NO_CHILD: u32 = 0xffffffffu;

// `any_hit` turns the closest-hit walk into an any-hit one: it returns at the first primitive
// nearer than t_max. The two queries share this one walk so that they cannot drift apart. The
// loop visits each node at most once per ray (a ray's octant intervals never overlap), which
// bounds it by the node count and in practice by a few hundred.
fn octree_walk(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, any_hit: bool) -> Hit {
    var hit = hit_in;
    var span = slab_interval(accel.lo, accel.lo + vec3<f32>(accel.size), o, inv_d, hit.t);
    if span.x > span.y {
        return hit;
    }
    // Direction signs as safe_inverse reads them (-0 counts as positive).
    let up = d >= vec3<f32>(0.0);
    var stack_node: array<u32, STACK_SIZE>;
    var stack_span: array<vec2<f32>, STACK_SIZE>;
    var sp = 0u;
    var index = 0u;
    loop {
        let node = nodes[index];
        // #if COST
        cost_steps += 1u;
        // #endif
        if node.mask == 0u {
            for (var i = 0u; i < node.count; i++) {
                let slot = refs[node.first + i];
                if closer(slot, o, d, &hit) && any_hit {
                    return hit;
                }
            }
            if hit.t <= span.y * SLAB_ROBUST {
                return hit;
            }
        } else {
            let t0 = span.x;
            let t1 = span.y;
            let tm = (node.lo + vec3<f32>(node.size * 0.5) - o) * inv_d;
            // The octant at t0: past a plane already crossed (tm <= t0) on the side the ray
            // heads to, else on the side it comes from.
            let high = (tm <= vec3<f32>(t0)) == up;
            let c0 = select(0u, 1u, high.x) | select(0u, 2u, high.y) | select(0u, 4u, high.z);
            let inside = (tm > vec3<f32>(t0)) & (tm < vec3<f32>(t1));
            let k = u32(inside.x) + u32(inside.y) + u32(inside.z);
            // Sort the crossings (the others at MISS, after them) with their octant bits.
            var ts = select(vec3<f32>(MISS), tm, inside);
            var bs = vec3<u32>(1u, 2u, 4u);
            if ts.y < ts.x {
                ts = ts.yxz;
                bs = bs.yxz;
            }
            if ts.z < ts.y {
                ts = ts.xzy;
                bs = bs.xzy;
            }
            if ts.y < ts.x {
                ts = ts.yxz;
                bs = bs.yxz;
            }
            let starts = vec4<f32>(t0, ts);
            var ends = vec4<f32>(ts, t1);
            ends[k] = t1;
            let kids = vec4<u32>(c0, c0 ^ bs.x, c0 ^ bs.x ^ bs.y, c0 ^ bs.x ^ bs.y ^ bs.z);
            // Farthest first; the nearest one is not pushed but entered at once.
            var next = NO_CHILD;
            var next_span = vec2<f32>(0.0);
            for (var j = k + 1u; j > 0u; j--) {
                let c = kids[j - 1u];
                if ((node.mask >> c) & 1u) != 0u && starts[j - 1u] < hit.t {
                    if next != NO_CHILD {
                        if sp < STACK_SIZE {
                            stack_node[sp] = next;
                            stack_span[sp] = next_span;
                            sp += 1u;
                            stack_pushed(sp);
                        } else {
                            stack_overflowed();
                        }
                    }
                    next = node.first + countOneBits(node.mask & ((1u << c) - 1u));
                    next_span = vec2<f32>(starts[j - 1u], ends[j - 1u]);
                }
            }
            if next != NO_CHILD {
                index = next;
                span = next_span;
                continue;
            }
        }
        if sp == 0u {
            return hit;
        }
        sp -= 1u;
        span = stack_span[sp];
        if span.x >= hit.t {
            return hit;
        }
        index = stack_node[sp];
    }
    return hit;
}

// Nothing to copy ahead of control flow (bvh.wgsl says why the BVH does).
fn accel_prologue() {}

fn accel_trace(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit: Hit) -> Hit {
    return octree_walk(o, d, inv_d, hit, false);
}

fn accel_occluded(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> bool {
    return octree_walk(o, d, inv_d, Hit(t_max, NO_HIT), true).slot != NO_HIT;
}
