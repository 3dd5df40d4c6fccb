// Entry point for tests and error measurements: cast arbitrary rays from a buffer (from inside
// shapes, grazing, axis-aligned, ...) through the same traversal and intersection code as
// cast.wgsl, and write t, normal and primitive index per ray. A ray marked `any_hit` asks the
// `occluded` query instead: its primitive index is 1 if something lies nearer than t_max, else 0.
// Rays that did not finish (trace.wgsl ray_unfinished, loops_intact) are counted in status[0].

@compute @workgroup_size(64, 1, 1)
fn probe_rays(@builtin(global_invocation_id) gid: vec3<u32>) {
    // #if ACCEL
    accel_prologue();
    // #endif
    let i = gid.x;
    if i >= arrayLength(&rays) {
        return;
    }
    var r = rays[i];
    // A limit beyond MISS would count MISS itself as a hit.
    r.t_max = min(r.t_max, MISS);
    if r.any_hit != 0u {
        aov[i] = vec4<f32>(0.0);
        prim_ids[i] = select(0u, 1u, occluded(r.origin, r.dir, r.t_max));
    } else {
        let hit = trace(r.origin, r.dir, r.t_max);
        // A probe ray is not resumed: one that ran out of budget is counted as unfinished.
        if walk_unfinished {
            ray_unfinished = true;
        }
        if hit.slot == NO_HIT {
            aov[i] = vec4<f32>(0.0, 0.0, 0.0, bitcast<f32>(0x7f800000u));
            prim_ids[i] = NO_HIT;
        } else {
            let p = r.origin + r.dir * hit.t;
            aov[i] = vec4<f32>(normal_slot(hit.slot, p), hit.t);
            prim_ids[i] = hit_info[hit.slot].x;
        }
    }
    // #if COUNTERS
    // The traversal cost of ray i, as cast.wgsl writes it for a pixel (no shadow rays here).
    counters[2u * i] = vec4<u32>(cost_steps, cost_tests, cost_stack, cost_overflows);
    counters[2u * i + 1u] = vec4<u32>(0u);
    // #endif
    if !loops_intact(2u + (arrayLength(&rays) >> 31u)) || ray_unfinished {
        atomicAdd(&status[0], 1u);
    }
}
