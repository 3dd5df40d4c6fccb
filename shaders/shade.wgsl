// Shading, first cut: emission + ambient + Lambert from each light (no shadows yet), and the
// debug views. The kernel is assembled with only the light kinds the scene has.

// The normal turned to face the viewer, so that both sides of open surfaces are lit.
fn facing(n: vec3<f32>, d: vec3<f32>) -> vec3<f32> {
    return select(n, -n, dot(n, d) > 0.0);
}

// #if SHADED
fn shade_lambert(material: u32, p: vec3<f32>, n_in: vec3<f32>, d: vec3<f32>) -> vec3<f32> {
    let m = materials[material];
    let n = facing(n_in, d);
    var c = m.base;
    // #if LIGHTS
    for (var i = 0u; i < LIGHT_COUNT; i++) {
        let l = lights[i];
        var to_light: vec3<f32>;
        var intensity = l.color;
        switch l.kind {
            // #if LIGHT_DIRECTIONAL
            case 1u: {
                to_light = -l.vector;
            }
            // #endif
            default: {
                let v = l.vector - p;
                let dist = length(v);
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
        c += m.diffuse * intensity * max(dot(n, to_light), 0.0);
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
