// Traversal of the flattened kd-tree (src/accel/kdtree.rs), one ray per invocation.
//
// pbrt's front-to-back walk: the ray is clipped to the root box; at an interior node the child
// on the origin's side of the plane is near (a ray starting in the plane takes the side it moves
// into), and the far child is pushed with [t_split, t_max] where the ray reaches it. A ray lying
// in a split plane (direction component zero, origin on the plane) visits both children over
// the same interval. A leaf references every primitive overlapping it, so a hit found there may
// lie beyond it: the closest so far is kept, and the walk ends only once it lies inside the
// current leaf (t <= the leaf's exit, widened by SLAB_ROBUST) with no in-plane node pending;
// pending nodes entered beyond the closest hit are dropped.
//
// Stack bound: every entry was pushed by a distinct ancestor of the current node, so a walk
// never holds more entries than the tree's depth, which is STACK_SIZE (the builder keeps the
// depth within src/accel/kdtree.rs MAX_DEPTH = 64). Each node is entered at most once per walk,
// so the loop is bounded by the node count.
//
// Needs ray.wgsl, `closer` from trace.wgsl, and from the prelude `nodes`, `refs`, `accel`, STACK_SIZE.

// One node, kept in sync with src/accel/kdtree.rs KdNode (pbrt's 8-byte KdAccelNode).
// Interior: `split_or_first` is the plane's position (f32 bits), `info` = upper child << 2 | axis
// (the lower child is the next node). Leaf: `split_or_first` is the first index into `refs`,
// `info` = count << 2 | 3.
struct KdNode {
    split_or_first: u32,
    info: u32,
}

alias AccelNode = KdNode;

// The tree's frame, kept in sync with src/accel/kdtree.rs KdHeader.
struct KdHeader {
    min: vec3<f32>,
    node_count: u32,
    max: vec3<f32>,
    depth: u32,
}

alias AccelHeader = KdHeader;

const KD_LEAF: u32 = 3u;

// Marks an in-plane entry in the node stack (node indices fit in 30 bits).
const KD_IN_PLANE: u32 = 0x80000000u;

// The ray's interval in the root box, clipped to [0, t_max], the exit widened by SLAB_ROBUST
// (empty where x > y). Like slab_interval, except that an axis the ray is parallel to (|d| <
// 1e-20, as safe_inverse sees it) only asks whether the origin lies in the slab: slab_interval
// gives a ray lying in the box's upper face an exit of 0 there and so loses what lies on it.
fn kd_root_span(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> vec2<f32> {
    let t0 = (accel.min - o) * inv_d;
    let t1 = (accel.max - o) * inv_d;
    let parallel = abs(d) < vec3<f32>(1e-20);
    let inside = (o >= accel.min) & (o <= accel.max);
    if any(parallel & !inside) {
        return vec2<f32>(1.0, 0.0);
    }
    let near = select(min(t0, t1), vec3<f32>(-MISS), parallel);
    let far = select(max(t0, t1), vec3<f32>(MISS), parallel);
    let enter = max(max(near.x, near.y), max(near.z, 0.0));
    let exit = min(min(far.x, far.y), min(far.z, t_max)) * SLAB_ROBUST;
    return vec2<f32>(enter, exit);
}

// ANY_HIT turns the closest-hit walk into an any-hit one: it returns at the first primitive
// nearer than hit.t. The two queries share this one walk so that they cannot drift apart.
fn kd_walk(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, any_hit: bool) -> Hit {
    var hit = hit_in;
    let span = kd_root_span(o, d, inv_d, hit.t);
    if span.x > span.y {
        return hit;
    }
    var t_min = span.x;
    var t_max = span.y;
    var stack_node: array<u32, STACK_SIZE>;
    var stack_span: array<vec2<f32>, STACK_SIZE>;
    var sp = 0u;
    var in_plane = 0u;
    var index = 0u;
    for (var step = 0u; step < accel.node_count; step++) {
        let node = nodes[index];
        // #if COST
        cost_steps += 1u;
        // #endif
        let axis = node.info & 3u;
        if axis != KD_LEAF {
            let split = bitcast<f32>(node.split_or_first);
            let below = index + 1u;
            let above = node.info >> 2u;
            let oa = o[axis];
            let da = d[axis];
            // Parallel to the plane, as safe_inverse sees it (|d| < 1e-20).
            if abs(da) < 1e-20 {
                if oa == split {
                    if sp < STACK_SIZE {
                        stack_node[sp] = above | KD_IN_PLANE;
                        stack_span[sp] = vec2<f32>(t_min, t_max);
                        sp += 1u;
                        in_plane += 1u;
                        stack_pushed(sp);
                    } else {
                        stack_overflowed();
                    }
                    index = below;
                } else {
                    index = select(above, below, oa < split);
                }
                continue;
            }
            let t_plane = (split - oa) * inv_d[axis];
            let below_first = oa < split || (oa == split && da < 0.0);
            let near = select(above, below, below_first);
            let far = select(below, above, below_first);
            if t_plane <= 0.0 || t_plane > t_max * SLAB_ROBUST {
                index = near;
            } else if t_plane * SLAB_ROBUST < t_min {
                index = far;
            } else {
                let ts = clamp(t_plane, t_min, t_max);
                if sp < STACK_SIZE {
                    stack_node[sp] = far;
                    stack_span[sp] = vec2<f32>(ts, t_max);
                    sp += 1u;
                    stack_pushed(sp);
                } else {
                    stack_overflowed();
                }
                index = near;
                t_max = ts;
            }
            continue;
        }
        let first = node.split_or_first;
        let count = node.info >> 2u;
        for (var i = 0u; i < count; i++) {
            let slot = refs[first + i];
            if closer(slot, o, d, &hit) && any_hit {
                return hit;
            }
        }
        // Every pending node other than an in-plane one starts at or beyond this leaf's exit.
        if hit.t <= t_max * SLAB_ROBUST && in_plane == 0u {
            return hit;
        }
        // The next pending node that can still hold a closer hit.
        loop {
            if sp == 0u {
                return hit;
            }
            sp -= 1u;
            let entry = stack_node[sp];
            if (entry & KD_IN_PLANE) != 0u {
                in_plane -= 1u;
            }
            if stack_span[sp].x <= hit.t {
                index = entry & ~KD_IN_PLANE;
                t_min = stack_span[sp].x;
                t_max = stack_span[sp].y;
                break;
            }
        }
    }
    return hit;
}

// Nothing to copy ahead of control flow (bvh.wgsl says why the BVH does).
fn accel_prologue() {}

fn accel_trace(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit: Hit) -> Hit {
    return kd_walk(o, d, inv_d, hit, false);
}

fn accel_occluded(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> bool {
    return kd_walk(o, d, inv_d, Hit(t_max, NO_HIT), true).slot != NO_HIT;
}
