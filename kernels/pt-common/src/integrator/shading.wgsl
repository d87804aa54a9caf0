// Shading shared by the GPU shade and light-sample kernels: the WGSL twins of
// `pt_common::rng`, `pt_common::bsdf` and the hit helpers of `pt_common::integrator`, in
// the same order of operations.
//
// `params` (from `pt_common::gpu::shading_params`): [max_depth, seed, material count, 0],
// then 16 words per material: kd, flags, ks, nu, ke, nv, 0, 0, 0, 0.

const PI: f32 = 3.14159265358979323846;
const FRAC_1_PI: f32 = 0.318309886183790671538;
const MAT_EMISSIVE: u32 = 1u;
const MAT_GLOSSY: u32 = 2u;
const MAT_REFLECTS: u32 = 4u;
const HIT_ALBEDO_SET: u32 = 1u;
const HIT_WORDS: u32 = 36u;
const MSG_WORDS: u32 = 24u;
const MSG_SHADED: u32 = 2u;
const MSG_OCCLUDED: u32 = 4u;
const MSG_CONTINUE: u32 = 1u;
const MSG_LIGHT_REQUESTED: u32 = 2u;
const P_LIGHT_SELECT: u32 = 2u;
const P_LIGHT_U: u32 = 3u;
const P_LIGHT_V: u32 = 4u;
const P_BSDF_LOBE: u32 = 5u;
const P_BSDF_U: u32 = 6u;
const P_BSDF_V: u32 = 7u;

fn f32_inf() -> f32 { return bitcast<f32>(0x7f800000u); }
fn pf(w: u32) -> f32 { return bitcast<f32>(params[w]); }
fn pv3(w: u32) -> vec3<f32> { return vec3<f32>(pf(w), pf(w + 1u), pf(w + 2u)); }

fn max_depth() -> u32 { return params[0]; }
fn seed() -> u32 { return params[1]; }

struct Material { kd: vec3<f32>, flags: u32, ks: vec3<f32>, nu: f32, ke: vec3<f32>, nv: f32, light_pdf_area: f32 }

// A material index out of range reads as black and non-reflecting (the CPU twin reports it
// as an error; preprocess never writes one).
fn material(m: u32) -> Material {
    if m >= params[2] {
        return Material(vec3<f32>(0.0), 0u, vec3<f32>(0.0), 0.0, vec3<f32>(0.0), 0.0, 0.0);
    }
    let b = 4u + m * 16u;
    return Material(pv3(b), params[b + 3u], pv3(b + 4u), pf(b + 7u), pv3(b + 8u), pf(b + 11u), pf(b + 12u));
}

// `rng::pcg` and `rng::uniform`.
fn pcg(v: u32) -> u32 {
    let state = v * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}
fn uniform(pixel: u32, sample: u32, bounce: u32, purpose: u32) -> f32 {
    let h = pcg(seed() ^ pcg(pixel ^ pcg(sample ^ pcg((bounce * 16u) ^ purpose))));
    return f32(h >> 8u) * (1.0 / 16777216.0);
}

fn normalized(v: vec3<f32>) -> vec3<f32> { return v * (1.0 / sqrt(dot(v, v))); }
fn pow5(x: f32) -> f32 { let x2 = x * x; return x2 * x2 * x; }
// Rust's powf on the ranges used here (a non-negative base).
fn powf(x: f32, y: f32) -> f32 {
    if y == 0.0 { return 1.0; }
    if x <= 0.0 { return 0.0; }
    return pow(x, y);
}

struct Frame { t: vec3<f32>, b: vec3<f32>, n: vec3<f32> }
fn frame_new(n: vec3<f32>, tangent: vec3<f32>) -> Frame {
    let t0 = tangent - n * dot(n, tangent);
    var t: vec3<f32>;
    if dot(t0, t0) > 1e-12 { t = normalized(t0); } else { t = any_orthonormal(n); }
    return Frame(t, cross(n, t), n);
}
fn to_local(f: Frame, v: vec3<f32>) -> vec3<f32> { return vec3<f32>(dot(v, f.t), dot(v, f.b), dot(v, f.n)); }
fn to_world(f: Frame, v: vec3<f32>) -> vec3<f32> { return f.t * v.x + f.b * v.y + f.n * v.z; }

// A BSDF: Lambert (glossy false, rd the albedo) or Ashikhmin-Shirley.
struct Bsdf { glossy: bool, rd: vec3<f32>, rs: vec3<f32>, nu: f32, nv: f32 }

fn luminance(c: vec3<f32>) -> f32 { return 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z; }
fn cosine_hemisphere(u1: f32, u2: f32) -> vec3<f32> {
    let r = sqrt(u1);
    let phi = 2.0 * PI * u2;
    return vec3<f32>(r * cos(phi), r * sin(phi), sqrt(max(1.0 - u1, 0.0)));
}
fn specular_probability(rd: vec3<f32>, rs: vec3<f32>) -> f32 {
    let d = luminance(rd);
    let s = luminance(rs);
    if d + s <= 0.0 { return 0.5; }
    return max(clamp(s / (d + s), 0.1, 0.9), select(0.0, 1.0, d == 0.0));
}
fn as_specular_d(h: vec3<f32>, nu: f32, nv: f32) -> f32 {
    let sin2 = max(1.0 - h.z * h.z, 0.0);
    var e = 0.0;
    if sin2 > 1e-12 { e = (nu * h.x * h.x + nv * h.y * h.y) / sin2; }
    return sqrt((nu + 1.0) * (nv + 1.0)) / (2.0 * PI) * powf(max(h.z, 0.0), e);
}
fn quadrant(ratio: f32, x: f32) -> f32 { return atan(ratio * tan(0.5 * PI * x)); }
fn as_sample_half(nu: f32, nv: f32, u1: f32, u2: f32) -> vec3<f32> {
    let ratio = sqrt((nu + 1.0) / (nv + 1.0));
    var phi: f32;
    if u1 < 0.25 {
        phi = quadrant(ratio, 4.0 * u1);
    } else if u1 < 0.5 {
        phi = PI - quadrant(ratio, 4.0 * (0.5 - u1));
    } else if u1 < 0.75 {
        phi = PI + quadrant(ratio, 4.0 * (u1 - 0.5));
    } else {
        phi = 2.0 * PI - quadrant(ratio, 4.0 * (1.0 - u1));
    }
    let s = sin(phi);
    let c = cos(phi);
    let cos_theta = powf(1.0 - u2, 1.0 / (nu * c * c + nv * s * s + 1.0));
    let sin_theta = sqrt(max(1.0 - cos_theta * cos_theta, 0.0));
    return vec3<f32>(sin_theta * c, sin_theta * s, cos_theta);
}
fn bsdf_eval(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    if wo.z <= 0.0 || wi.z <= 0.0 { return vec3<f32>(0.0); }
    if !b.glossy { return b.rd * (FRAC_1_PI * wi.z); }
    let h = normalized(wo + wi);
    let kh = max(dot(wi, h), 1e-7);
    let spec = as_specular_d(h, b.nu, b.nv) / (4.0 * kh * max(wo.z, wi.z));
    let fresnel = b.rs + (vec3<f32>(1.0) - b.rs) * pow5(1.0 - kh);
    let diffuse = b.rd * (vec3<f32>(1.0) - b.rs)
        * (28.0 / (23.0 * PI) * (1.0 - pow5(1.0 - 0.5 * wi.z)) * (1.0 - pow5(1.0 - 0.5 * wo.z)));
    return (fresnel * spec + diffuse) * wi.z;
}
fn bsdf_pdf(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    if wo.z <= 0.0 || wi.z <= 0.0 { return 0.0; }
    if !b.glossy { return wi.z * FRAC_1_PI; }
    let ps = specular_probability(b.rd, b.rs);
    let h = normalized(wo + wi);
    let spec = as_specular_d(h, b.nu, b.nv) / (4.0 * max(dot(wo, h), 1e-7));
    return ps * spec + (1.0 - ps) * wi.z * FRAC_1_PI;
}
struct BsdfSample { ok: bool, wi: vec3<f32>, weight: vec3<f32>, pdf: f32 }
fn bsdf_sample(b: Bsdf, wo: vec3<f32>, u_lobe: f32, u1: f32, u2: f32) -> BsdfSample {
    let none = BsdfSample(false, vec3<f32>(0.0), vec3<f32>(0.0), 0.0);
    if wo.z <= 0.0 { return none; }
    if !b.glossy {
        let wi = cosine_hemisphere(u1, u2);
        if wi.z <= 0.0 { return none; }
        return BsdfSample(true, wi, b.rd, wi.z * FRAC_1_PI);
    }
    var wi: vec3<f32>;
    if u_lobe < specular_probability(b.rd, b.rs) {
        let h = as_sample_half(b.nu, b.nv, u1, u2);
        wi = -wo + h * (2.0 * dot(wo, h));
    } else {
        wi = cosine_hemisphere(u1, u2);
    }
    let pdf = bsdf_pdf(b, wo, wi);
    if wi.z <= 0.0 || !(pdf > 0.0 && pdf < 3.4e38) { return none; }
    return BsdfSample(true, wi, bsdf_eval(b, wo, wi) / pdf, pdf);
}

// A hit item's fields (word offsets of `items::HitItem`).
fn hit_org(h: u32) -> vec3<f32> { return inv3(h); }
fn hit_dir(h: u32) -> vec3<f32> { return inv3(h + 4u); }
fn hit_t(h: u32) -> f32 { return inf_(h + 7u); }
fn hit_point(h: u32) -> vec3<f32> { return hit_org(h) + hit_dir(h) * hit_t(h); }
fn offset_origin(p: vec3<f32>, ng: vec3<f32>, w: vec3<f32>) -> vec3<f32> {
    var n = ng;
    if dot(ng, w) < 0.0 { n = -ng; }
    let a = abs(p);
    return p + n * (1e-4 * (1.0 + max(max(a.x, a.y), a.z)));
}
fn power_heuristic(a: f32, b: f32) -> f32 {
    let a2 = a * a;
    let b2 = b * b;
    if a2 + b2 > 0.0 { return a2 / (a2 + b2); }
    return 0.0;
}

// `integrator::bsdf_at`.
struct At { ok: bool, bsdf: Bsdf, frame: Frame, ng: vec3<f32> }
fn bsdf_at(h: u32, m: Material) -> At {
    let wo = -hit_dir(h);
    var ng = inv3(h + 16u);
    var ns = inv3(h + 20u);
    let none = At(false, Bsdf(false, vec3<f32>(0.0), vec3<f32>(0.0), 0.0, 0.0),
                  Frame(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0)), vec3<f32>(0.0));
    if (m.flags & MAT_REFLECTS) == 0u { return none; }
    if dot(ng, wo) < 0.0 {
        ng = -ng;
        ns = -ns;
    }
    if dot(ns, wo) <= 0.0 { ns = ng; }
    var albedo = m.kd;
    if (input[h + 26u] & HIT_ALBEDO_SET) != 0u { albedo = inv3(h + 28u); }
    let glossy = (m.flags & MAT_GLOSSY) != 0u;
    return At(true, Bsdf(glossy, albedo, m.ks, m.nu, m.nv), frame_new(ns, inv3(h + 32u)), ng);
}

// The message start shared by shading results and occlusions: kind, path copied.
fn begin_msg(o: u32, h: u32, kind: u32) {
    zero_out(o, MSG_WORDS);
    put_u(o, kind);
    copy_in(o + 16u, h + 8u, 8u);
}
