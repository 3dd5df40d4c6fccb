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

// Where the camera ray along d starts: at the near plane (src/scene/mod.rs
// CameraFrame::near_distance), or the eye; t is added back. Cast and fill rays share it.
fn near_start(d: vec3<f32>) -> f32 {
    return select(0.0, frame.near / dot(d, frame.towards), frame.near > 0.0);
}

// Rays whose BVH walk runs out of its budget (bvh.wgsl says why it has one) are spilled to
// `spill_out` as records of SPILL_STRIDE rows of four words (kept in sync with src/gpu/kernel.rs
// SPILL_HEAD), SPILL_HEAD rows of the ray, then the walk's own state:
//   0: pixel x, pixel y, the start offset t0, the hit's t;
//   1: the hit's slot, the phase (0: the camera ray's walk; k + 1: the shadow walk of light k,
//      shade.wgsl), cost_steps, cost_tests;
//   2: cost_stack, cost_overflows, cost_shadow_rays, cost_shadow_blocked;
//   3: the colour shaded so far, 0.
// Row 1 carries zeros for counters the kernel lacks; a kernel without COST leaves row 2
// unwritten, one without SHADOWS row 3, and neither reads them back.
// The renderer then dispatches this kernel's resume_rays entry point (a tile record whose width
// is the record count) over `spill_in`, each pass with a fresh loop count, until no ray is left
// or its pass limit is hit.
// Why rows: on llvmpipe a store is a loop over the lanes, run whether or not any lane stores
// (a branch no lane takes still runs, under an empty mask), and a vec4 is one such loop where
// four words were four: every walk pays for the spill code it almost never takes.
const SPILL_HEAD: u32 = 4u;

// Both entry points first copy the frame and tile records from their storage buffers into the
// private `frame` and `tile` (the generated prelude declares both), and the structure its
// header or root (accel_prologue), before any control flow.
// Why: llvmpipe (Mesa 22.3, gallivm emit_load_mem) reads a storage buffer at one address for all
// lanes with a single scalar load only where no lane can be inactive, outside all control flow;
// anywhere else each word is a loop over the 8 lanes with a branch per lane. The kernel reads
// the frame all over (camera, near plane, background, loop guard), nearly all of it under some
// branch. callgrind, 256x256 rays of scenes/floor/sphere-miss.ray: 59.5 M kernel instructions
// before, 34.6 M after (README, Benchmarks).
@compute @workgroup_size(8, 8, 1)
fn cast_rays(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(local_invocation_index) lane: u32,
    @builtin(workgroup_id) group: vec3<u32>,
) {
    frame = frame_buffer;
    tile = tile_buffer.tile;
    var g = gid.xy;
    // #if PACKET
    packet_blocks = vec2<u32>(tile_buffer.entry_shift, tile_buffer.entry_columns);
    // The renderer dispatches a row of the workgroups it lists (src/gpu/entry.rs
    // EntryTree::fill_record), leaving out those whose rays all miss: each reads its block,
    // x | y << 16 in workgroup blocks from the tile's origin, and takes the invocation ids a 2D
    // dispatch would have given it. One address for the whole workgroup, outside all control
    // flow: a single load on llvmpipe.
    let block = cast_blocks[tile_buffer.blocks_at + group.x];
    g = vec2<u32>(block & 0xffffu, block >> 16u) * 8u + vec2<u32>(lane & 7u, lane >> 3u);
    // #endif
    // #if ACCEL
    accel_prologue();
    // #endif
    // #if SHADED
    shade_prologue();
    // #endif
    // #if PACKET_PAIR
    cast_pair(g, lane);
    // #else
    cast_main(g, lane, group.x, false);
    // #endif
}

// Pixels whose rays cannot reach the structure's bounds: the renderer works out the rectangle
// of pixels the bounds' box can cover (src/gpu/renderer.rs cull_rect) and, where the target has
// AOVs, dispatches this entry point over the rest of each tile (without AOVs every such pixel
// gets the one miss colour, and the renderer clears the image to it instead: renderer.rs
// miss_color, the Rust twin of what this writes). It writes what cast_rays writes for a ray that misses
// everything (one finish_pixel for both), without tracing: on llvmpipe every instruction of a
// kernel runs for every SIMD group whatever its lanes decide (README, Benchmarks), so a ray that
// misses the root box still pays for one whole step of the walk, and its shading.
@compute @workgroup_size(8, 8, 1)
fn fill_rays(@builtin(global_invocation_id) gid: vec3<u32>) {
    frame = frame_buffer;
    tile = tile_buffer.tile;
    if gid.x >= tile.size.x || gid.y >= tile.size.y {
        return;
    }
    let px = tile.origin + gid.xy;
    let d = camera_dir(px);
    let t0 = near_start(d);
    finish_pixel(px, frame.eye + d * t0, d, t0, Hit(MISS, NO_HIT), false, false);
}

// #if RESUME
// The same body with `resume` true: each entry point is its own pipeline, and the compiler
// folds the constant, so camera rays carry none of the code that restores a spilled walk, and
// the resume pipeline is compiled (llvmpipe compiles on first dispatch) only for a frame that
// spilled.
@compute @workgroup_size(8, 8, 1)
fn resume_rays(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(local_invocation_index) lane: u32,
    @builtin(workgroup_id) group: vec3<u32>,
) {
    frame = frame_buffer;
    tile = tile_buffer.tile;
    // #if ACCEL
    accel_prologue();
    // #endif
    // #if SHADED
    shade_prologue();
    // #endif
    cast_main(gid.xy, lane, group.x, true);
}
// #endif

fn cast_main(gid: vec2<u32>, lane: u32, group: u32, resume: bool) {
    var px: vec2<u32>;
    var t0: f32;
    // #if RESUME
    // Both modes reach the one call of the walk and of finish_pixel below, so that each pipeline
    // holds one copy of them.
    var hit = Hit(MISS, NO_HIT);
    var record = 0xffffffffu;
    walk_may_spill = true;
    if resume {
        let i = group * 64u + lane;
        if i >= tile.size.x {
            return;
        }
        let base = i * SPILL_STRIDE;
        let row0 = spill_in[base];
        let row1 = spill_in[base + 1u];
        px = row0.xy;
        t0 = bitcast<f32>(row0.z);
        hit = Hit(bitcast<f32>(row0.w), row1.x);
        // #if COST
        let row2 = spill_in[base + 2u];
        cost_steps = row1.z;
        cost_tests = row1.w;
        cost_stack = row2.x;
        cost_overflows = row2.y;
        // #endif
        // #if SHADOWS
        // #if COST
        cost_shadow_rays = row2.z;
        cost_shadow_blocked = row2.w;
        // #endif
        // A shadow walk's record: the camera ray's hit is final; shading resumes at its light.
        let phase = row1.y;
        if phase > 0u {
            shade_from_light = phase;
            shade_from_color = bitcast<vec3<f32>>(spill_in[base + 3u].xyz);
            shade_from_record = i + 1u;
        }
        // #endif
        // The renderer's last resume pass (tile.origin.x = 1) finishes every walk as it stands.
        walk_may_spill = tile.origin.x == 0u;
        record = i;
    } else {
    // #endif
        // #if PACKET
        // The packet walk (bvh.wgsl) needs every lane of the subgroup: a lane outside the tile
        // walks a ray of the tile's last pixel as an inactive lane, and writes nothing.
        // A subgroup of 8 (lanes 8k..8k+7 of the 8x8 workgroup, as on llvmpipe) takes a 4x2 block
        // of pixels, not a row of 8: its rays stay closer together, and its walk's union of
        // nodes smaller. PACKET_WORDS takes the lane's subgroup index to be its local index mod 8
        // (wgpu refuses @builtin(subgroup_invocation_id) with a 2D workgroup): true of llvmpipe,
        // whose subgroups are 8 consecutive local invocations, to be checked elsewhere.
        let j = lane & 7u;
        // #if PACKET_WORDS
        packet_word = j;
        // #endif
        let block = lane >> 3u;
        let local = vec2<u32>((block & 1u) * 4u + (j & 3u), (block >> 1u) * 2u + (j >> 2u));
        let g = (gid & vec2<u32>(~7u)) | local;
        packet_lane_active = g.x < tile.size.x && g.y < tile.size.y;
        // The item the camera rays' walk starts at: every lane of the subgroup reads the same,
        // its 8x8 block lying in one block of the record's (src/gpu/entry.rs).
        let entry_block = g >> vec2<u32>(packet_blocks.x);
        packet_entry = tile_buffer.entries[entry_block.y * packet_blocks.y + entry_block.x];
        px = tile.origin + min(g, tile.size - vec2<u32>(1u));
        // #else
        if gid.x >= tile.size.x || gid.y >= tile.size.y {
            return;
        }
        px = tile.origin + gid;
        // #endif
        t0 = near_start(camera_dir(px));
    // #if RESUME
    }
    // #endif
    let d = camera_dir(px);
    let o = frame.eye + d * t0;
    // #if RESUME
    walk_unfinished = false;
    // #if SHADOWS
    if shade_from_light == 0u {
    // #endif
        hit = trace_from(o, d, hit, record);
        // #if PACKET
        // #if PACKET_SHADOWS
        // Still in uniform control flow, every lane here: the shadow rays walk as packets too.
        if !resume {
            packet_shadows(o, d, hit, packet_lane_active && !walk_unfinished);
        }
        // #endif
        if !resume && !packet_lane_active {
            return;
        }
        // #endif
        if walk_unfinished && spill_ray(px, t0, hit, 0u, vec3<f32>(0.0)) {
            return;
        }
    // #if SHADOWS
    }
    // #endif
    // #else
    let hit = trace(o, d, MISS);
    // #endif
    // A camera ray of cast_rays in a PACKET kernel took the packet walk (trace_from), which kept
    // its hit's triangle (`resume` is a constant in each entry point, so neither pipeline holds
    // the other's way).
    finish_pixel(px, o, d, t0, hit, !resume, true);
}

// #if PACKET_PAIR
// The camera rays of cast_rays two a lane (bvh.wgsl bvh_packet_pair): the workgroup's 8x8
// invocations take 8x16 pixels (the renderer dispatches a workgroup for each such block,
// src/gpu/kernel.rs KernelSpec::cast_block), each subgroup of 8 a 4x4 block, each lane a pixel of
// its top half (ray A) and the one two rows below it (ray B). Then each ray is finished as
// cast_main finishes a packet walk's ray, A and then B, each with its shadow packets in uniform
// control flow. The subgroup reads the same entry as in cast_main: its 4x4 block lies in one
// 8x8 block of the record's.
fn cast_pair(gid: vec2<u32>, lane: u32) {
    let j = lane & 7u;
    // #if PACKET_WORDS
    packet_word = j;
    // #endif
    let block = lane >> 3u;
    let local = vec2<u32>((block & 1u) * 4u + (j & 3u), (block >> 1u) * 4u + (j >> 2u));
    let ga = vec2<u32>(gid.x & ~7u, (gid.y & ~7u) * 2u) | local;
    let gb = ga + vec2<u32>(0u, 2u);
    let live_a = ga.x < tile.size.x && ga.y < tile.size.y;
    let live_b = gb.x < tile.size.x && gb.y < tile.size.y;
    let entry_block = ga >> vec2<u32>(packet_blocks.x);
    let entry = tile_buffer.entries[entry_block.y * packet_blocks.y + entry_block.x];
    let last = tile.size - vec2<u32>(1u);
    let px_a = tile.origin + min(ga, last);
    let px_b = tile.origin + min(gb, last);
    let da = camera_dir(px_a);
    let db = camera_dir(px_b);
    let t0a = near_start(da);
    let t0b = near_start(db);
    let oa = frame.eye + da * t0a;
    let ob = frame.eye + db * t0b;
    walk_may_spill = true;
    let hit_a = bvh_packet_pair(oa, da, ob, db, live_a, live_b, WALK_BUDGET, true, entry, MISS, MISS, false);
    let hit_b = pair_hit_b;
    let unfinished_b = pair_unfinished_b;
    let record_b = pair_spill_record_b;
    let q0_b = pair_q0_b;
    let q1_b = pair_q1_b;
    let q2_b = pair_q2_b;
    // #if PACKET_SHADOWS
    // Both rays' shadow rays, a pair walk a light (shade.wgsl packet_shadows_pair).
    packet_shadows_pair(oa, da, hit_a, live_a && !walk_unfinished, ob, db, hit_b, live_b && !unfinished_b, q0_b, q1_b, q2_b);
    let shadow_known_b = pair_shadow_known_b;
    let shadow_blocked_b = pair_shadow_blocked_b;
    // #endif
    // Ray A, with what the walk left in its own globals, then ray B. Written out twice: as a
    // loop of two passes the compiler cannot unroll, it compiles to one copy, but the bunny's
    // 1920x1080 frame took 6 % more kernel instructions without shadows and 18 % more with them
    // (callgrind), for a compile (LLVM's) of 3.2 G instructions instead of 4.7 G.
    finish_pair_ray(px_a, oa, da, t0a, hit_a, live_a);
    walk_unfinished = unfinished_b;
    walk_spill_record = record_b;
    packet_hit_q0 = q0_b;
    packet_hit_q1 = q1_b;
    packet_hit_q2 = q2_b;
    // #if PACKET_SHADOWS
    packet_shadow_known = shadow_known_b;
    packet_shadow_blocked = shadow_blocked_b;
    // #endif
    ray_unfinished = false;
    // #if RESUME
    // #if SHADOWS
    shade_suspended = false;
    // #endif
    // #endif
    finish_pair_ray(px_b, ob, db, t0b, hit_b, live_b);
}

// One ray of a pair after the walk: walk_unfinished, walk_spill_record, packet_hit_q0..q2 and
// the packet shadow answers hold its own. `live`: whether its pixel is in the tile.
fn finish_pair_ray(px: vec2<u32>, o: vec3<f32>, d: vec3<f32>, t0: f32, hit: Hit, live: bool) {
    if live && !(walk_unfinished && spill_ray(px, t0, hit, 0u, vec3<f32>(0.0))) {
        finish_pixel(px, o, d, t0, hit, true, true);
    }
}
// #endif

// #if RESUME
// Write the head of the spill record the walk took (its own state is written already): the
// pixel, t0, the camera ray's hit, the counters, `phase` and the colour so far; or return false
// when it took none (the spill buffer was full).
fn spill_ray(px: vec2<u32>, t0: f32, hit: Hit, phase: u32, color: vec3<f32>) -> bool {
    if walk_spill_record == 0xffffffffu {
        return false;
    }
    let base = walk_spill_record * SPILL_STRIDE;
    spill_out[base] = vec4<u32>(px, bitcast<u32>(t0), bitcast<u32>(hit.t));
    // #if COST
    var shadow_counts = vec2<u32>(0u);
    // #if SHADOWS
    shadow_counts = vec2<u32>(cost_shadow_rays, cost_shadow_blocked);
    // #endif
    spill_out[base + 1u] = vec4<u32>(hit.slot, phase, cost_steps, cost_tests);
    spill_out[base + 2u] = vec4<u32>(cost_stack, cost_overflows, shadow_counts);
    // #else
    spill_out[base + 1u] = vec4<u32>(hit.slot, phase, 0u, 0u);
    // #endif
    // #if SHADOWS
    spill_out[base + 3u] = vec4<u32>(bitcast<vec3<u32>>(color), 0u);
    // #endif
    // Anything this invocation cut short before the spill (llvmpipe's loop limit) is lost to
    // the resumed ray: count it now.
    if !loops_intact(2u + (frame.width >> 31u)) {
        atomicAdd(&status[0], 1u);
    }
    return true;
}

// #endif

// Shade and write one pixel whose closest hit is known (or, if ray_unfinished, is not).
// `walked`: the hit came from the closest-hit packet walk of cast_rays, which kept its triangle
// (bvh.wgsl packet_hit_q0; only with PACKET_HIT), and ran the shadow packets for it
// (shade_surface's `packets`). `traced`: false for fill_rays, which runs no
// loop and no walk, so that nothing can be unfinished: its pipeline then has neither the loop
// check nor the count (each a loop over the lanes on llvmpipe; bunny 1920x1080, where fill_rays
// writes 71 % of the pixels: README, Benchmarks). Both are constants at every call.
fn finish_pixel(px: vec2<u32>, o: vec3<f32>, d: vec3<f32>, t0: f32, hit_in: Hit, walked: bool, traced: bool) {
    var hit = hit_in;
    // A walk still unfinished here could not be spilled (the spill buffer was full).
    if walk_unfinished {
        ray_unfinished = true;
    }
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
        var info = vec2<u32>(0u);
        // #if PACKET_HIT
        if walked {
            normal = triangle_normal_tri(packet_hit_triangle(), hit.slot, p);
            info = vec2<u32>(packet_hit_q0.w, packet_hit_q1.w);
        } else {
        // #endif
            normal = normal_slot(hit.slot, p);
            // #if HIT_INFO
            info = hit_info[hit.slot];
            // #endif
        // #if PACKET_HIT
        }
        // #endif
        // #if HIT_INFO
        prim = info.x;
        // #endif
        // #if SHADED
        color = shade_surface(info.y, p, normal, d, walked);
        // #if RESUME
        // #if SHADOWS
        if shade_suspended && spill_ray(px, t0, hit_in, shade_suspended_light + 1u, color) {
            return;
        }
        // #endif
        // #endif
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
    if traced && (!loops_intact(2u + (frame.width >> 31u)) || ray_unfinished) {
        atomicAdd(&status[0], 1u);
    }
}
