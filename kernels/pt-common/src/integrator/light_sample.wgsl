// GPU twin of `pt_light_sample`: a point on a light picked by power (a direction towards
// the environment, or the punctual light itself), as a shadow ray with its contribution
// (MIS-weighted for emissive triangles and the environment) (port 0, ShadowItem; port 2 for
// one towards the environment image, whose radiance the sky stage applies), or an occlusion
// message when the sample faces away or carries nothing (port 1, ControlMsg). The chunk is
// the light table.

const LIGHT_WORDS: u32 = 16u;
// `lights::LIGHT_*`: a record's kind, its last word.
const LIGHT_TRIANGLE: u32 = 0u;
const LIGHT_SPOT: u32 = 2u;
const LIGHT_DISTANT: u32 = 3u;
const LIGHT_ENVIRONMENT: u32 = 4u;
// `items::SHADOW_SKY`.
const SHADOW_SKY: u32 = 1u;

// `light_sampling::smoothstep`.
fn smooth_step(a: f32, b: f32, x: f32) -> f32 {
    if a == b { return select(1.0, 0.0, x < a); }
    let t = clamp((x - a) / (b - a), 0.0, 1.0);
    return t * t * (3.0 - 2.0 * t);
}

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

// `sky::sample_cdf`: the bin of the cdf of `n` bins at word `base` that `u` falls in, and
// where in it.
struct Bin { i: u32, t: f32 }

fn sample_cdf(base: u32, n: u32, u: f32) -> Bin {
    var lo = 0u;
    var hi = n + 1u;
    while lo < hi {
        let mid = (lo + hi) / 2u;
        if lf(base + mid) <= u { lo = mid + 1u; } else { hi = mid; }
    }
    let i = clamp(lo, 1u, n) - 1u;
    let width = lf(base + i + 1u) - lf(base + i);
    var t = 0.5;
    if width > 0.0 { t = clamp((u - lf(base + i)) / width, 0.0, 1.0 - 1.1920929e-7); }
    return Bin(i, t);
}

// `light_sampling::environment_direction`: the direction and its solid-angle density (0
// where there is none to draw). The image's distribution follows the records
// (`sky::encode_distribution`).
fn environment_direction(u: vec2<f32>) -> vec4<f32> {
    let d = 4u + chunk[2] * LIGHT_WORDS;
    let nx = chunk[d];
    let ny = chunk[d + 1u];
    let sum = lf(d + 2u);
    let marginal = d + 4u;
    let rows = marginal + ny + 1u;
    let cells = rows + ny * (nx + 1u);
    let row = sample_cdf(marginal, ny, u.y);
    let col = sample_cdf(rows + row.i * (nx + 1u), nx, u.x);
    let uv = vec2<f32>((f32(col.i) + col.t) / f32(nx), (f32(row.i) + row.t) / f32(ny));
    let w = lf(cells + row.i * nx + col.i);
    var pdf_uv = 0.0;
    if sum > 0.0 { pdf_uv = w * (f32(nx) * f32(ny)) / sum; }
    let phi = uv.x * 2.0 * PI;
    let sin_theta = sin(uv.y * PI);
    let cos_theta = cos(uv.y * PI);
    let dir = vec3<f32>(sin_theta * sin(phi), cos_theta, -sin_theta * cos(phi));
    var pdf = 0.0;
    if sin_theta > 0.0 { pdf = pdf_uv / (2.0 * PI * PI * sin_theta); }
    return vec4<f32>(dir, pdf);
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
    let kind = chunk[l + 15u];
    let p = hit_point(h);
    var wi: vec3<f32>;
    // Where the shadow ray ends, the estimate's radiance-like factor and the light's pdf.
    var end: vec3<f32>;
    var li: vec3<f32>;
    var light_pdf: f32;
    if kind == LIGHT_TRIANGLE {
        let u = uniform(pixel, sample, depth, P_LIGHT_U);
        let v = uniform(pixel, sample, depth, P_LIGHT_V);
        let su = sqrt(u);
        let b1 = su * (1.0 - v);
        let b2 = su * v;
        let e1 = lv3(l + 4u);
        let e2 = lv3(l + 8u);
        let area = lf(l + 3u);
        end = lv3(l) + e1 * b1 + e2 * b2;
        let to_light = end - p;
        let dist2 = dot(to_light, to_light);
        if dist2 <= 0.0 || area <= 0.0 { occluded(i, h); return; }
        wi = to_light / sqrt(dist2);
        let cos_light = dot(normalize_or_zero(cross(e1, e2)), -wi);
        if cos_light <= 0.0 { occluded(i, h); return; }
        li = lv3(l + 12u);
        light_pdf = lf(l + 11u) / area * dist2 / cos_light;
    } else if kind == LIGHT_DISTANT {
        wi = lv3(l + 4u);
        end = p + wi * lf(l + 8u);
        li = lv3(l + 12u);
        light_pdf = lf(l + 11u);
    } else if kind == LIGHT_ENVIRONMENT {
        let u = uniform(pixel, sample, depth, P_LIGHT_U);
        let v = uniform(pixel, sample, depth, P_LIGHT_V);
        let drawn = environment_direction(vec2<f32>(u, v));
        if drawn.w <= 0.0 { occluded(i, h); return; }
        wi = drawn.xyz;
        end = p + wi * lf(l + 8u);
        li = lv3(l + 12u);
        light_pdf = lf(l + 11u) * drawn.w;
    } else {
        let to_light = lv3(l) - p;
        let d2 = dot(to_light, to_light);
        if d2 <= 0.0 { occluded(i, h); return; }
        wi = to_light / sqrt(d2);
        end = lv3(l);
        li = lv3(l + 12u) / d2;
        if kind == LIGHT_SPOT {
            li = li * smooth_step(lf(l + 9u), lf(l + 8u), -dot(wi, lv3(l + 4u)));
        }
        light_pdf = lf(l + 11u);
    }
    if all(li == vec3<f32>(0.0)) { occluded(i, h); return; }
    // Only a transmitting surface sees lights behind it.
    let side = dot(wi, at.ng);
    var behind = side <= 0.0;
    if (m.flags & MAT_TRANSMITS) != 0u { behind = side == 0.0; }
    if behind { occluded(i, h); return; }
    let wo = -hit_dir(h);
    let wo_l = to_local(at.frame, wo);
    let wi_l = to_local(at.frame, wi);
    let f = bsdf_eval(at.bsdf, wo_l, wi_l);
    if all(f == vec3<f32>(0.0)) { occluded(i, h); return; }
    // A punctual light has no area for BSDF sampling to find: its sample is the only way.
    var weight = 1.0;
    if kind == LIGHT_TRIANGLE || kind == LIGHT_ENVIRONMENT {
        weight = power_heuristic(light_pdf, bsdf_pdf(at.bsdf, wo_l, wi_l));
    }
    let contribution = inv3(h + 12u) * f * li * (weight / light_pdf);
    let org = offset_origin(p, at.ng, wi);
    var port = 0u;
    var flags = 0u;
    if kind == LIGHT_ENVIRONMENT {
        port = 2u;
        flags = SHADOW_SKY;
    }
    let o = out_base(port, i, 0u);
    put_v3(o, org);
    put_f(o + 3u, 0.0);
    put_v3(o + 4u, wi);
    put_f(o + 7u, length(end - org) * (1.0 - 1e-3));
    put_v3(o + 8u, contribution);
    put_u(o + 11u, pixel);
    put_u(o + 12u, sample);
    put_u(o + 13u, depth);
    put_u(o + 14u, flags);
    put_u(o + 15u, 0u);
    emit(port, i, 0u);
}
