// Shading as the scene files define it (src/reference.rs `Reference::shade` is the f64 twin):
// emission + ambient, and from each light that reaches the point, Lambert and, where materials
// have a specular colour, Phong highlights specular · (R·V)^shininess (the Phong of NFF's
// "Phong cosine power" and of the .ray format's "Phong exponent"). With SHADOWS a shadow ray
// goes to each light the surface faces (the SPD convention: none where N·L ≤ 0, none for a light
// that does not reach the point), through the `occluded` any-hit query. The kernel is assembled
// with only the light kinds, highlights and shadows the scene needs.

// #if SHADED
// #if ONE_MATERIAL
// The material of every shape (src/gpu/kernel.rs LightSet::one_material), read once.
var<private> material_one: Material;
// #endif

// What the shading reads all over, copied before any control flow by the cast entry points
// (shaders/cast.wgsl): on llvmpipe a storage read at one address for all lanes is a single load
// only there, and elsewhere a loop over the lanes for each word. The lights (LIGHT_TABLE: up to
// src/gpu/kernel.rs LIGHT_TABLE_MAX of them, into the generated light_table) and the one
// material. callgrind, 256x256 rays of scenes/floor/sphere-hit.ray without shadows: 54.6 M
// kernel instructions before, 39.3 M after (README, Benchmarks).
fn shade_prologue() {
    // #if LIGHT_TABLE
    light_table_fill();
    // #endif
    // #if ONE_MATERIAL
    material_one = materials[ONE_MATERIAL_INDEX];
    // #endif
}

// The material at `index`.
fn material(index: u32) -> Material {
    // #if ONE_MATERIAL
    return material_one;
    // #else
    return materials[index];
    // #endif
}
// #endif

// #if LIGHTS
// Light i.
fn light(i: u32) -> Light {
    // #if LIGHT_TABLE
    return light_table[i];
    // #else
    return lights[i];
    // #endif
}
// #endif

// The normal turned to face the viewer, so that both sides of open surfaces are lit.
fn facing(n: vec3<f32>, d: vec3<f32>) -> vec3<f32> {
    return select(n, -n, dot(n, d) > 0.0);
}

// #if SHADOWS
// Wächter & Binder, "A Fast and Robust Method for Avoiding Self-Intersection" (Ray Tracing Gems,
// ch. 6): move p off its surface along n by a fixed number of ulps of each coordinate (so the
// offset scales with the rounding of p itself, far from the origin as near it), and by a small
// absolute step for coordinates near 0, where ulps vanish.
const OFFSET_ORIGIN: f32 = 1.0 / 32.0;
const OFFSET_FLOAT_SCALE: f32 = 1.0 / 65536.0;
const OFFSET_INT_SCALE: f32 = 256.0;

fn offset_ray(p: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    let of_i = vec3<i32>(OFFSET_INT_SCALE * n);
    let p_i = vec3<f32>(
        bitcast<f32>(bitcast<i32>(p.x) + select(of_i.x, -of_i.x, p.x < 0.0)),
        bitcast<f32>(bitcast<i32>(p.y) + select(of_i.y, -of_i.y, p.y < 0.0)),
        bitcast<f32>(bitcast<i32>(p.z) + select(of_i.z, -of_i.z, p.z < 0.0)),
    );
    return select(p_i, p + OFFSET_FLOAT_SCALE * n, abs(p) < vec3<f32>(OFFSET_ORIGIN));
}

// #if COST
// Shadow rays cast and blocked for the current pixel (the per-pixel counters).
var<private> cost_shadow_rays: u32;
var<private> cost_shadow_blocked: u32;
// #endif

// #if RESUME
// A shadow walk that runs out of budget and is spilled suspends the shading (shade_suspended):
// cast.wgsl spills the light it was for and the colour so far with it, and a later dispatch
// resumes there: shade_from_light is that light + 1 (0: shade from the first light), with the
// colour so far and shade_from_record + 1 the spill record of its walk.
var<private> shade_from_light: u32;
var<private> shade_from_color: vec3<f32>;
var<private> shade_from_record: u32;
var<private> shade_suspended: bool;
var<private> shade_suspended_light: u32;
// #endif
// #endif

// #if LIGHTS
// What light i gives the point p with the unit normal n (facing the eye): the unit direction
// towards it, the distance to it (MISS for a directional light), its intensity there, N·L, and
// whether it reaches p at all (the SPD convention: not where N·L ≤ 0, nor where the intensity
// is zero), before any shadow ray.
struct LightRay {
    to_light: vec3<f32>,
    dist: f32,
    intensity: vec3<f32>,
    n_dot_l: f32,
    reaches: bool,
}

fn light_ray(i: u32, p: vec3<f32>, n: vec3<f32>) -> LightRay {
    let l = light(i);
    var to_light: vec3<f32>;
    var intensity = l.color;
    var dist = MISS;
    switch l.kind {
        // #if LIGHT_DIRECTIONAL
        case 1u: {
            to_light = -l.vector;
        }
        // #endif
        default: {
            let v = l.vector - p;
            dist = length(v);
            to_light = v / dist;
            let att = l.attenuation.x + dist * (l.attenuation.y + dist * l.attenuation.z);
            intensity = intensity / max(att, 1e-20);
            // #if LIGHT_SPOT
            if l.kind == 2u {
                let cos_axis = dot(-to_light, l.spot_dir);
                intensity = select(vec3<f32>(0.0), intensity * pow(max(cos_axis, 0.0), l.spot_exponent), cos_axis >= l.spot_cos);
            }
            // #endif
        }
    }
    let n_dot_l = dot(n, to_light);
    let reaches = !(n_dot_l <= 0.0 || all(intensity == vec3<f32>(0.0)));
    return LightRay(to_light, dist, intensity, n_dot_l, reaches);
}
// #endif

// #if PACKET_SHADOWS
// The packet walk for shadow rays (issue 11): in the cast kernel, right after the camera rays'
// packet walk, while every lane of the subgroup is still there, the shadow ray of each light
// from each lane's hit walks the BVH as a packet too (an any-hit walk, shaders/accel/bvh.wgsl
// bvh_packet), and its answer is kept here, a bit a light: known, and blocked. The shading
// takes a known answer. A lane whose packet shadow walk ran out of budget (or whose ray has a
// component parallel to the slabs) has none, and leaves that shadow ray to the resume pass
// (shade_surface); a lane of the resume pass (its camera ray was cut short and resumed) has
// none either, and casts it itself (occluded, with its own budget, spill and resume). A lane
// whose camera ray missed shades nothing. The answers are the per-ray walk's: both
// test the same triangles with the same test, and a blocked ray is one with any hit before the
// light. Only for kernels without planes (their test comes before the walk in `occluded`) and
// with at most 32 lights (src/gpu/kernel.rs).
var<private> packet_shadow_known: u32;
var<private> packet_shadow_blocked: u32;

// `lit`: whether this lane's camera ray is finished and its pixel in the tile. Must be called in
// uniform control flow, by every lane of the subgroup.
fn packet_shadows(o: vec3<f32>, d: vec3<f32>, hit: Hit, lit: bool) {
    packet_shadow_known = 0u;
    packet_shadow_blocked = 0u;
    // The camera walk's outcome, which cast.wgsl reads after this.
    let unfinished = walk_unfinished;
    let record = walk_spill_record;
    let found = lit && hit.slot != NO_HIT;
    // As finish_pixel and shade_surface compute them (a lane without a hit computes garbage it
    // never uses).
    let p = o + d * hit.t;
    // #if PACKET_HIT
    let n = facing(triangle_normal_tri(packet_hit_triangle(), select(0u, hit.slot, found), p), d);
    // #else
    let n = facing(normal_slot(select(0u, hit.slot, found), p), d);
    // #endif
    let o_shadow = offset_ray(p, n);
    for (var i = 0u; i < LIGHT_COUNT; i++) {
        let lr = light_ray(i, p, n);
        let need = found && lr.reaches;
        setup_ray(o_shadow, lr.to_light);
        let h = bvh_packet(o_shadow, lr.to_light, safe_inverse(lr.to_light), Hit(lr.dist, NO_HIT), need, true, SHADOW_BUDGET, false, BVH_NO_ITEM);
        let bit = 1u << i;
        packet_shadow_known |= select(0u, bit, need && !walk_unfinished);
        packet_shadow_blocked |= select(0u, bit, h.slot != NO_HIT);
    }
    walk_unfinished = unfinished;
    walk_spill_record = record;
}

// #if PACKET_PAIR
// packet_shadows for the two rays of each lane of a pair walk (cast.wgsl cast_pair): the
// shadow rays of both walk each light as one pair walk (bvh.wgsl bvh_packet_pair, any hit),
// so that each fetch, vote, push and pop serves 16 rays, not 8. Ray A's answers are left in
// packet_shadow_known and packet_shadow_blocked, ray B's in the two below; the answers are the
// per-ray walk's, as packet_shadows' are. `q0_b`..`q2_b`: ray B's triangle (ray A's is in
// packet_hit_q0..q2). Must be called in uniform control flow, by every lane of the subgroup.
var<private> pair_shadow_known_b: u32;
var<private> pair_shadow_blocked_b: u32;

fn packet_shadows_pair(oa: vec3<f32>, da: vec3<f32>, hit_a: Hit, lit_a: bool, ob: vec3<f32>, db: vec3<f32>, hit_b: Hit, lit_b: bool, q0_b: vec4<u32>, q1_b: vec4<u32>, q2_b: vec4<u32>) {
    packet_shadow_known = 0u;
    packet_shadow_blocked = 0u;
    pair_shadow_known_b = 0u;
    pair_shadow_blocked_b = 0u;
    // Ray A's camera walk outcome, which cast.wgsl reads after this.
    let unfinished = walk_unfinished;
    let record = walk_spill_record;
    let found_a = lit_a && hit_a.slot != NO_HIT;
    let found_b = lit_b && hit_b.slot != NO_HIT;
    let pa = oa + da * hit_a.t;
    let pb = ob + db * hit_b.t;
    let tri_b = Triangle(bitcast<vec3<f32>>(q0_b.xyz), 0u, bitcast<vec3<f32>>(q1_b.xyz), 0u, bitcast<vec3<f32>>(q2_b.xyz), 0u);
    let na = facing(triangle_normal_tri(packet_hit_triangle(), select(0u, hit_a.slot, found_a), pa), da);
    let nb = facing(triangle_normal_tri(tri_b, select(0u, hit_b.slot, found_b), pb), db);
    let oa_shadow = offset_ray(pa, na);
    let ob_shadow = offset_ray(pb, nb);
    for (var i = 0u; i < LIGHT_COUNT; i++) {
        let la = light_ray(i, pa, na);
        let lb = light_ray(i, pb, nb);
        let need_a = found_a && la.reaches;
        let need_b = found_b && lb.reaches;
        let h = bvh_packet_pair(oa_shadow, la.to_light, ob_shadow, lb.to_light, need_a, need_b, SHADOW_BUDGET, false, BVH_NO_ITEM, la.dist, lb.dist, true);
        let bit = 1u << i;
        packet_shadow_known |= select(0u, bit, need_a && !walk_unfinished);
        packet_shadow_blocked |= select(0u, bit, h.slot != NO_HIT);
        pair_shadow_known_b |= select(0u, bit, need_b && !pair_unfinished_b);
        pair_shadow_blocked_b |= select(0u, bit, pair_hit_b.slot != NO_HIT);
    }
    walk_unfinished = unfinished;
    walk_spill_record = record;
}
// #endif
// #endif

// #if SHADED
// `packets`: whether the cast's shadow packets ran for this ray (cast_rays, not resume_rays): a
// shadow ray they left unknown is then left to the resume pass (below). A constant at its call.
fn shade_surface(material_index: u32, p: vec3<f32>, n_in: vec3<f32>, d: vec3<f32>, packets: bool) -> vec3<f32> {
    let m = material(material_index);
    let n = facing(n_in, d);
    var c = m.base;
    // #if LIGHTS
    var first = 0u;
    // #if SHADOWS
    let o_shadow = offset_ray(p, n);
    // #if RESUME
    if shade_from_light > 0u {
        first = shade_from_light - 1u;
        c = shade_from_color;
    }
    // #endif
    // #endif
    for (var i = first; i < LIGHT_COUNT; i++) {
        let lr = light_ray(i, p, n);
        let to_light = lr.to_light;
        let intensity = lr.intensity;
        let n_dot_l = lr.n_dot_l;
        if !lr.reaches {
            continue;
        }
        // #if SHADOWS
        var blocked: bool;
        // #if PACKET_SHADOWS
        if (packet_shadow_known & (1u << i)) != 0u {
            // The cast's packet pass answered it (packet_shadows above).
            blocked = (packet_shadow_blocked & (1u << i)) != 0u;
            walk_unfinished = false;
        } else if packets {
            // One the packets left unknown (its walk ran out of budget, or its ray has a
            // component parallel to the slabs): the shading is suspended here and the resume
            // pass casts it, with the per-ray walk from the root (bvh.wgsl bvh_spill_fresh).
            // Why not here: on llvmpipe the per-ray walk would run in every invocation, an
            // iteration of its loop at least even where no lane needs it, and be compiled into
            // the cast pipeline (the bunny at 512x512 with shadows: 10 % of the kernel's
            // instructions, a third of the compile; README, Shadow rays the packets leave unknown).
            // A camera ray that could not finish is counted already; its shading is not kept.
            walk_unfinished = !ray_unfinished;
            walk_spill_record = 0xffffffffu;
            if walk_unfinished {
                bvh_spill_fresh();
                ray_unfinished = walk_spill_record == 0xffffffffu;
            }
        } else {
        // #endif
        // #if RESUME
        if i == first && shade_from_record > 0u {
            blocked = occluded_from(o_shadow, to_light, lr.dist, shade_from_record - 1u);
        } else {
        // #endif
            // #if COST
            cost_shadow_rays += 1u;
            // #endif
            blocked = occluded(o_shadow, to_light, lr.dist);
        // #if RESUME
        }
        // #endif
        // #if PACKET_SHADOWS
        }
        // #endif
        // #if RESUME
        if walk_unfinished && walk_spill_record != 0xffffffffu {
            shade_suspended = true;
            shade_suspended_light = i;
            return c;
        }
        // #endif
        if blocked {
            // #if COST
            cost_shadow_blocked += 1u;
            // #endif
            continue;
        }
        // #endif
        c += m.diffuse * intensity * n_dot_l;
        // #if SPECULAR
        // R = 2(N·L)N − L, the light's mirror direction; V = −d, towards the eye.
        let r_dot_v = dot(2.0 * n_dot_l * n - to_light, -d);
        if r_dot_v > 0.0 {
            c += m.specular * intensity * pow(r_dot_v, m.shininess);
        }
        // #endif
    }
    // #endif
    return c;
}
// #endif

// #if SHADE_ID
// A stable, well-spread colour per primitive index (a 32-bit integer hash).
fn id_color(id: u32) -> vec3<f32> {
    var h = id * 0x9e3779b9u;
    h = (h ^ (h >> 16u)) * 0x85ebca6bu;
    h = h ^ (h >> 13u);
    return vec3<f32>(f32(h & 255u), f32((h >> 8u) & 255u), f32((h >> 16u) & 255u)) / 255.0 * 0.8 + 0.2;
}
// #endif

// #if SHADE_COST
// A heat ramp: dark blue (cheap) through green and yellow to red (at or above the scale).
fn heat(x: f32) -> vec3<f32> {
    let s = clamp(x, 0.0, 1.0);
    return clamp(vec3<f32>(4.0 * s - 2.0, 2.0 - abs(4.0 * s - 2.0), 2.0 - 4.0 * s), vec3<f32>(0.0), vec3<f32>(1.0)) * (0.3 + 0.7 * s);
}
// #endif
