// GPU twin of `pt_light_sample`: a point on a light picked by power, as a shadow ray with its
// MIS-weighted contribution (port 0, ShadowItem), or an occlusion message when the sample
// faces away or carries nothing (port 1, ControlMsg). The chunk is the light table.

const LIGHT_WORDS: u32 = 16u;

fn occluded(i: u32, h: u32) {
    begin_msg(out_base(1u, i, 0u), h, MSG_OCCLUDED);
    emit(1u, i, 0u);
}

fn lf(w: u32) -> f32 { return bitcast<f32>(chunk[w]); }
fn lv3(w: u32) -> vec3<f32> { return vec3<f32>(lf(w), lf(w + 1u), lf(w + 2u)); }

// `LightTable::pick`: the first light whose cdf exceeds `u`.
fn pick(u: f32) -> u32 {
    let count = chunk[2];
    var lo = 0u;
    var hi = count;
    while lo < hi {
        let mid = (lo + hi) / 2u;
        if lf(4u + mid * LIGHT_WORDS + 7u) <= u { lo = mid + 1u; } else { hi = mid; }
    }
    return min(lo, count - 1u);
}

fn execute(i: u32) {
    let h = in_base(i);
    if dispatch.chunk == NO_CHUNK || chunk[2] == 0u {
        occluded(i, h);
        return;
    }
    let m = material(input[h + 19u]);
    let at = bsdf_at(h, m);
    if !at.ok { occluded(i, h); return; }
    let pixel = input[h + 8u];
    let sample = input[h + 9u];
    let depth = input[h + 10u];
    let l = 4u + pick(uniform(pixel, sample, depth, P_LIGHT_SELECT)) * LIGHT_WORDS;
    let u = uniform(pixel, sample, depth, P_LIGHT_U);
    let v = uniform(pixel, sample, depth, P_LIGHT_V);
    let su = sqrt(u);
    let b1 = su * (1.0 - v);
    let b2 = su * v;
    let e1 = lv3(l + 4u);
    let e2 = lv3(l + 8u);
    let area = lf(l + 3u);
    let on_light = lv3(l) + e1 * b1 + e2 * b2;
    let p = hit_point(h);
    let to_light = on_light - p;
    let dist2 = dot(to_light, to_light);
    if dist2 <= 0.0 || area <= 0.0 { occluded(i, h); return; }
    let wi = to_light / sqrt(dist2);
    let cos_light = dot(normalize_or_zero(cross(e1, e2)), -wi);
    // Only a transmitting surface sees lights behind it.
    let side = dot(wi, at.ng);
    var behind = side <= 0.0;
    if (m.flags & MAT_TRANSMITS) != 0u { behind = side == 0.0; }
    if cos_light <= 0.0 || behind { occluded(i, h); return; }
    let wo = -hit_dir(h);
    let wo_l = to_local(at.frame, wo);
    let wi_l = to_local(at.frame, wi);
    let f = bsdf_eval(at.bsdf, wo_l, wi_l);
    if all(f == vec3<f32>(0.0)) { occluded(i, h); return; }
    let light_pdf = lf(l + 11u) / area * dist2 / cos_light;
    let weight = power_heuristic(light_pdf, bsdf_pdf(at.bsdf, wo_l, wi_l));
    let contribution = inv3(h + 12u) * f * lv3(l + 12u) * (weight / light_pdf);
    let org = offset_origin(p, at.ng, wi);
    let o = out_base(0u, i, 0u);
    put_v3(o, org);
    put_f(o + 3u, 0.0);
    put_v3(o + 4u, wi);
    put_f(o + 7u, length(on_light - org) * (1.0 - 1e-3));
    put_v3(o + 8u, contribution);
    put_u(o + 11u, pixel);
    put_u(o + 12u, sample);
    put_u(o + 13u, depth);
    put_u(o + 14u, 0u);
    put_u(o + 15u, 0u);
    emit(0u, i, 0u);
}
