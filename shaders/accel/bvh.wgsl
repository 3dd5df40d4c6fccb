// Traversal of the flattened binary BVH (src/accel/bvh.rs), one ray per invocation.
//
// Stack-based, nearer child first: at an interior node both children's boxes are tested, the
// traversal descends into the nearer and pushes the farther with its entry distance; a popped
// node whose entry lies beyond the closest hit so far is dropped. At most one node is pushed per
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
fn bvh_walk(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit_in: Hit, any_hit: bool) -> Hit {
    var hit = hit_in;
    if bvh_enter(0u, o, inv_d, hit.t) == MISS {
        return hit;
    }
    var stack_node: array<u32, STACK_SIZE>;
    var stack_t: array<f32, STACK_SIZE>;
    var sp = 0u;
    var index = 0u;
    loop {
        let node = nodes[index];
        // #if COST
        cost_steps += 1u;
        // #endif
        if node.count > 0u {
            for (var i = 0u; i < node.count; i++) {
                let slot = node.index + i;
                if closer(slot, o, d, &hit) && any_hit {
                    return hit;
                }
            }
        } else {
            let a = index + 1u;
            let b = node.index;
            let ta = bvh_enter(a, o, inv_d, hit.t);
            let tb = bvh_enter(b, o, inv_d, hit.t);
            let a_first = ta <= tb;
            let t_near = min(ta, tb);
            let t_far = max(ta, tb);
            if t_near < MISS {
                if t_far < MISS {
                    if sp < STACK_SIZE {
                        stack_node[sp] = select(a, b, a_first);
                        stack_t[sp] = t_far;
                        sp += 1u;
                        stack_pushed(sp);
                    } else {
                        stack_overflowed();
                    }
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
    return hit;
}

fn accel_trace(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, hit: Hit) -> Hit {
    return bvh_walk(o, d, inv_d, hit, false);
}

fn accel_occluded(o: vec3<f32>, d: vec3<f32>, inv_d: vec3<f32>, t_max: f32) -> bool {
    return bvh_walk(o, d, inv_d, Hit(t_max, NO_HIT), true).slot != NO_HIT;
}
