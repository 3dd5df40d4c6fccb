// Entry point: one camera ray per invocation through the centre of its pixel.
//
// P[i] = P1 + ((i+0.5)/height)(P2 − P1) in both image axes, row 0 at the top; the direction is
// normalised so that t is a distance (src/scene/mod.rs CameraFrame::direction is the f64 twin).
// Writes the colour and, when the kernel has AOVs, the hit distance, normal and primitive index.

fn camera_dir(px: vec2<u32>) -> vec3<f32> {
    let u = 2.0 * (f32(px.x) + 0.5) / f32(frame.width) - 1.0;
    let v = 1.0 - 2.0 * (f32(px.y) + 0.5) / f32(frame.height);
    return normalize(frame.towards + frame.right * u + frame.up * v);
}

@compute @workgroup_size(8, 8, 1)
fn cast_rays(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x >= tile.size.x || gid.y >= tile.size.y {
        return;
    }
    let px = tile.origin + gid.xy;
    let d = camera_dir(px);
    // Cast from the near plane (src/scene/mod.rs CameraFrame::near_distance); t is added back.
    let t0 = select(0.0, frame.near / dot(d, frame.towards), frame.near > 0.0);
    let o = frame.eye + d * t0;
    var hit = trace(o, d, MISS);
    // #if SHADED
    var color = frame.background;
    // #else
    var color = vec3<f32>(0.0);
    // #endif
    var normal = vec3<f32>(0.0);
    var prim = NO_HIT;
    if hit.slot != NO_HIT {
        let p = o + d * hit.t;
        hit.t += t0;
        normal = normal_slot(hit.slot, p);
        // #if HIT_INFO
        let info = hit_info[hit.slot];
        prim = info.x;
        // #endif
        // #if SHADED
        color = shade_surface(info.y, p, normal, d);
        // #endif
        // #if SHADE_NORMAL
        color = normal * 0.5 + 0.5;
        // #endif
        // #if SHADE_DEPTH
        color = vec3<f32>(1.0 - clamp((hit.t - frame.depth_near) / (frame.depth_far - frame.depth_near), 0.0, 1.0));
        // #endif
        // #if SHADE_ID
        color = id_color(prim);
        // #endif
    }
    // #if SHADE_COST
    color = heat(f32(cost_steps + cost_tests) / frame.cost_scale);
    // #endif
    // #if COUNTERS
    let counter = 2u * (px.y * frame.width + px.x);
    counters[counter] = vec4<u32>(cost_steps, cost_tests, cost_stack, cost_overflows);
    // #if SHADOWS
    counters[counter + 1u] = vec4<u32>(cost_shadow_rays, cost_shadow_blocked, 0u, 0u);
    // #else
    counters[counter + 1u] = vec4<u32>(0u);
    // #endif
    // #endif
    textureStore(color_out, vec2<i32>(px), vec4<f32>(clamp(color, vec3<f32>(0.0), vec3<f32>(1.0)), 1.0));
    // #if AOV
    let index = px.y * frame.width + px.x;
    let t = select(bitcast<f32>(0x7f800000u), hit.t, hit.slot != NO_HIT);
    aov[index] = vec4<f32>(normal, t);
    prim_ids[index] = prim;
    // #endif
}
