// Closest-hit traversal of the flattened BVH (src/bvh.rs), one ray per invocation.
//
// Stack-based, nearer child first: at an interior node both children's boxes are tested, the
// traversal descends into the nearer and pushes the farther with its entry distance; a popped
// node whose entry lies beyond the closest hit so far is dropped. At most one node is pushed per
// level below the root, and STACK_SIZE is the depth of this scene's tree (the builder keeps every
// tree within src/bvh.rs MAX_DEPTH), so the stack cannot overflow.
//
// Needs, from the generated prelude: `nodes`, STACK_SIZE, MISS, `intersect_slot`, and for scenes
// with planes PLANE_COUNT and PLANE_FIRST_SLOT (planes take the slots after the tree's).

// 1 + 2γ(3): widens a box's exit distance so that rounding in the slab test never loses a box
// the ray touches (Ize, "Robust BVH Ray Traversal", JCGT 2013).
const SLAB_ROBUST: f32 = 1.0000004;

// 1/d, with zero components replaced by a tiny value of either sign so that no 0·∞ NaN reaches
// the slab test (a ray parallel to a slab plane then reads as lying inside or outside it).
fn safe_inverse(d: vec3<f32>) -> vec3<f32> {
    let tiny = vec3<f32>(1e-20);
    let guarded = select(d, select(-tiny, tiny, d >= vec3<f32>(0.0)), abs(d) < tiny);
    return 1.0 / guarded;
}

// Entry distance of the ray into the node's box, or MISS if it misses or enters beyond t_max.
fn slab(node: BvhNode, o: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> f32 {
    let t0 = (node.min - o) * inv_d;
    let t1 = (node.max - o) * inv_d;
    let near = min(t0, t1);
    let far = max(t0, t1);
    let enter = max(max(near.x, near.y), max(near.z, 0.0));
    let exit = min(min(far.x, far.y), min(far.z, t_max)) * SLAB_ROBUST;
    return select(MISS, enter, enter <= exit);
}

// #if COST
// Node visits plus primitive tests of the current ray, for the cost heat map.
var<private> cost: u32;
// #endif

fn trace(o: vec3<f32>, d: vec3<f32>, t_max: f32) -> Hit {
    var hit = Hit(t_max, NO_HIT);
    setup_ray(o, d);
    // #if PLANE
    // Unbounded primitives first: they are outside the tree.
    for (var i = 0u; i < PLANE_COUNT; i++) {
        let t = plane_intersect(i, o, d, hit.t);
        // #if COST
        cost += 1u;
        // #endif
        if t < hit.t {
            hit = Hit(t, PLANE_FIRST_SLOT + i);
        }
    }
    // #endif
    // #if BVH
    let inv_d = safe_inverse(d);
    if slab(nodes[0], o, inv_d, hit.t) == MISS {
        return hit;
    }
    var stack_node: array<u32, STACK_SIZE>;
    var stack_t: array<f32, STACK_SIZE>;
    var sp = 0u;
    var index = 0u;
    loop {
        let node = nodes[index];
        // #if COST
        cost += 1u;
        // #endif
        if node.count > 0u {
            for (var i = 0u; i < node.count; i++) {
                let slot = node.index + i;
                let t = intersect_slot(slot, o, d, hit.t);
                // #if COST
                cost += 1u;
                // #endif
                if t < hit.t {
                    hit = Hit(t, slot);
                }
            }
        } else {
            let a = index + 1u;
            let b = node.index;
            let ta = slab(nodes[a], o, inv_d, hit.t);
            let tb = slab(nodes[b], o, inv_d, hit.t);
            let a_first = ta <= tb;
            let t_near = min(ta, tb);
            let t_far = max(ta, tb);
            if t_near < MISS {
                if t_far < MISS {
                    stack_node[sp] = select(a, b, a_first);
                    stack_t[sp] = t_far;
                    sp += 1u;
                }
                index = select(b, a, a_first);
                continue;
            }
        }
        // Pop the nearest pending node that can still hold a closer hit.
        loop {
            if sp == 0u {
                return hit;
            }
            sp -= 1u;
            if stack_t[sp] < hit.t {
                break;
            }
        }
        index = stack_node[sp];
    }
    // #endif
    return hit;
}
