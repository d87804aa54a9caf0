// Shading shared by the GPU shade and light-sample kernels: the WGSL twins of
// `pt_common::rng`, `pt_common::bsdf` and the hit helpers of `pt_common::integrator`, in
// the same order of operations.
//
// `params` (from `pt_common::gpu::shading_params`): [max_depth, seed, material count,
// sampler (0 Sobol, 1 independent)],
// then 24 words per material: kd, flags, ks, nu, ke, nv, light_pdf_area, surface, alpha_x,
// alpha_y, eta, k, 0, 0 (surface: 0 standard, 1 dielectric, 2 thin dielectric, 3 conductor;
// a dielectric's index is eta's first word).

const PI: f32 = 3.14159265358979323846;
const FRAC_1_PI: f32 = 0.318309886183790671538;
const MAT_EMISSIVE: u32 = 1u;
const MAT_GLOSSY: u32 = 2u;
const MAT_REFLECTS: u32 = 4u;
const MAT_SPECULAR: u32 = 16u;
const MAT_TRANSMITS: u32 = 32u;
const SURFACE_DIELECTRIC: u32 = 1u;
const SURFACE_THIN: u32 = 2u;
const SURFACE_CONDUCTOR: u32 = 3u;
const MATERIAL_WORDS: u32 = 24u;
// What `bsdf_at` builds: the twin of `bsdf::Bsdf`'s variants.
const BSDF_LAMBERT: u32 = 0u;
const BSDF_GLOSSY: u32 = 1u;
const BSDF_DIELECTRIC: u32 = 2u;
const BSDF_THIN: u32 = 3u;
const BSDF_CONDUCTOR: u32 = 4u;
const SMOOTH_ALPHA: f32 = 1e-3;
const SAMPLER_INDEPENDENT: u32 = 1u;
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

struct Material {
    kd: vec3<f32>, flags: u32, ks: vec3<f32>, nu: f32, ke: vec3<f32>, nv: f32, light_pdf_area: f32,
    surface: u32, alpha_x: f32, alpha_y: f32, eta: vec3<f32>, k: vec3<f32>,
}

// A material index out of range reads as black and non-reflecting (the CPU twin reports it
// as an error; preprocess never writes one).
fn material(m: u32) -> Material {
    if m >= params[2] {
        return Material(vec3<f32>(0.0), 0u, vec3<f32>(0.0), 0.0, vec3<f32>(0.0), 0.0, 0.0,
                        0u, 0.0, 0.0, vec3<f32>(0.0), vec3<f32>(0.0));
    }
    let b = 4u + m * MATERIAL_WORDS;
    return Material(pv3(b), params[b + 3u], pv3(b + 4u), pf(b + 7u), pv3(b + 8u), pf(b + 11u), pf(b + 12u),
                    params[b + 13u], pf(b + 14u), pf(b + 15u), pv3(b + 16u), pv3(b + 19u));
}

// `rng::pcg` and `rng::uniform`.
fn pcg(v: u32) -> u32 {
    let state = v * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}
// `rng::sobol_owen` and its parts.
fn laine_karras(x0: u32, seed: u32) -> u32 {
    var x = x0 + seed;
    x ^= x * 0x6c50b47cu;
    x ^= x * 0xb82f1e52u;
    x ^= x * 0xc7afe638u;
    x ^= x * 0x8d22f6e6u;
    return x;
}
fn owen_scramble(x: u32, seed: u32) -> u32 { return reverseBits(laine_karras(reverseBits(x), seed)); }
fn sobol_second(index: u32) -> u32 {
    var i = index;
    var x = 0u;
    var v = 0x80000000u;
    loop {
        if i == 0u { break; }
        if (i & 1u) != 0u { x ^= v; }
        i = i >> 1u;
        v ^= v >> 1u;
    }
    return x;
}
fn sobol_owen(index: u32, seed: u32, coordinate: u32) -> u32 {
    let shuffled = owen_scramble(index, seed);
    var x = reverseBits(shuffled);
    if coordinate != 0u { x = sobol_second(shuffled); }
    // Burley's hash_combine.
    let cseed = seed ^ (coordinate + 0x9e3779b9u + (seed << 6u) + (seed >> 2u));
    return owen_scramble(x, cseed);
}
// `rng::Purpose::pair`: the pair in x, the coordinate in y.
fn purpose_pair(purpose: u32) -> vec2<u32> {
    switch purpose {
        case 0u: { return vec2<u32>(0u, 0u); }
        case 1u: { return vec2<u32>(0u, 1u); }
        case 2u: { return vec2<u32>(1u, 0u); }
        case 3u: { return vec2<u32>(2u, 0u); }
        case 4u: { return vec2<u32>(2u, 1u); }
        case 5u: { return vec2<u32>(3u, 0u); }
        case 6u: { return vec2<u32>(4u, 0u); }
        case 7u: { return vec2<u32>(4u, 1u); }
        case 8u: { return vec2<u32>(5u, 0u); }
        case 9u: { return vec2<u32>(6u, 0u); }
        default: { return vec2<u32>(6u, 1u); }
    }
}
// `rng::uniform`: params[3] is the sampler (0 Sobol, 1 independent).
fn uniform(pixel: u32, sample: u32, bounce: u32, purpose: u32) -> f32 {
    var h: u32;
    if params[3] == SAMPLER_INDEPENDENT {
        h = pcg(seed() ^ pcg(pixel ^ pcg(sample ^ pcg((bounce * 16u) ^ purpose))));
    } else {
        let pc = purpose_pair(purpose);
        let pair_set = pcg(seed() ^ pcg(pixel ^ pcg((bounce * 16u) ^ pc.x)));
        h = sobol_owen(sample, pair_set, pc.y);
    }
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

// A BSDF (`kind` one of BSDF_*): Lambert (rd the albedo), Ashikhmin-Shirley (rd, rs, nu,
// nv), a dielectric (eta.x relative to the side of wo, alpha), a thin dielectric (eta.x) or a
// conductor (eta, k, alpha).
struct Bsdf { kind: u32, rd: vec3<f32>, rs: vec3<f32>, nu: f32, nv: f32, eta: vec3<f32>, k: vec3<f32>, ax: f32, ay: f32 }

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
// The Ashikhmin-Shirley lobe (`bsdf::Bsdf::AshikhminShirley`).
fn glossy_eval(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    let h = normalized(wo + wi);
    let kh = max(dot(wi, h), 1e-7);
    let spec = as_specular_d(h, b.nu, b.nv) / (4.0 * kh * max(wo.z, wi.z));
    let fresnel = b.rs + (vec3<f32>(1.0) - b.rs) * pow5(1.0 - kh);
    let diffuse = b.rd * (vec3<f32>(1.0) - b.rs)
        * (28.0 / (23.0 * PI) * (1.0 - pow5(1.0 - 0.5 * wi.z)) * (1.0 - pow5(1.0 - 0.5 * wo.z)));
    return (fresnel * spec + diffuse) * wi.z;
}
fn glossy_pdf(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    let ps = specular_probability(b.rd, b.rs);
    let h = normalized(wo + wi);
    let spec = as_specular_d(h, b.nu, b.nv) / (4.0 * max(dot(wo, h), 1e-7));
    return ps * spec + (1.0 - ps) * wi.z * FRAC_1_PI;
}

// `bsdf::microfacet`: GGX with height-correlated Smith masking, visible-normal sampling,
// Fresnel.
fn ggx_smooth(ax: f32, ay: f32) -> bool { return max(ax, ay) < SMOOTH_ALPHA; }
fn ggx_d(ax: f32, ay: f32, wm: vec3<f32>) -> f32 {
    if wm.z <= 0.0 { return 0.0; }
    let s = wm.x * wm.x / (ax * ax) + wm.y * wm.y / (ay * ay) + wm.z * wm.z;
    return 1.0 / (PI * ax * ay * s * s);
}
fn ggx_lambda(ax: f32, ay: f32, w: vec3<f32>) -> f32 {
    let z2 = w.z * w.z;
    if z2 <= 0.0 { return f32_inf(); }
    let a2_tan2 = (w.x * w.x * ax * ax + w.y * w.y * ay * ay) / z2;
    return (sqrt(1.0 + a2_tan2) - 1.0) * 0.5;
}
fn ggx_g1(ax: f32, ay: f32, w: vec3<f32>) -> f32 { return 1.0 / (1.0 + ggx_lambda(ax, ay, w)); }
fn ggx_g(ax: f32, ay: f32, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    return 1.0 / (1.0 + ggx_lambda(ax, ay, wo) + ggx_lambda(ax, ay, wi));
}
fn ggx_visible_pdf(ax: f32, ay: f32, w: vec3<f32>, wm: vec3<f32>) -> f32 {
    let c = abs(w.z);
    if c <= 0.0 { return 0.0; }
    return ggx_g1(ax, ay, w) / c * ggx_d(ax, ay, wm) * max(dot(w, wm), 0.0);
}
fn ggx_sample_visible(ax: f32, ay: f32, w: vec3<f32>, u1: f32, u2: f32) -> vec3<f32> {
    var wh = normalized(vec3<f32>(ax * w.x, ay * w.y, w.z));
    if wh.z < 0.0 { wh = -wh; }
    var t1 = vec3<f32>(1.0, 0.0, 0.0);
    if wh.z < 0.99999 { t1 = normalized(cross(vec3<f32>(0.0, 0.0, 1.0), wh)); }
    let t2 = cross(wh, t1);
    let r = sqrt(u1);
    let theta = 2.0 * PI * u2;
    var p = vec2<f32>(r * cos(theta), r * sin(theta));
    let hh = sqrt(max(1.0 - p.x * p.x, 0.0));
    let s = (1.0 + wh.z) * 0.5;
    p.y = (1.0 - s) * hh + s * p.y;
    let pz = sqrt(max(1.0 - dot(p, p), 0.0));
    let nh = t1 * p.x + t2 * p.y + wh * pz;
    return normalized(vec3<f32>(ax * nh.x, ay * nh.y, max(nh.z, 1e-6)));
}
fn reflect_about(w: vec3<f32>, n: vec3<f32>) -> vec3<f32> { return -w + n * (2.0 * dot(w, n)); }
// `microfacet::refract`: the direction in xyz, w 1 where it exists (0: total internal
// reflection).
fn refract_through(w: vec3<f32>, n: vec3<f32>, eta: f32) -> vec4<f32> {
    let cos_i = dot(n, w);
    let sin2_i = max(1.0 - cos_i * cos_i, 0.0);
    let sin2_t = sin2_i / (eta * eta);
    if sin2_t >= 1.0 { return vec4<f32>(0.0); }
    let cos_t = sqrt(1.0 - sin2_t);
    return vec4<f32>(-w / eta + n * (cos_i / eta - cos_t), 1.0);
}
fn fresnel_dielectric(cos_in: f32, eta: f32) -> f32 {
    let cos_i = clamp(cos_in, 0.0, 1.0);
    let sin2_i = 1.0 - cos_i * cos_i;
    let sin2_t = sin2_i / (eta * eta);
    if sin2_t >= 1.0 { return 1.0; }
    let cos_t = sqrt(max(1.0 - sin2_t, 0.0));
    let parallel = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let perpendicular = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return (parallel * parallel + perpendicular * perpendicular) * 0.5;
}
// Complex numbers as (re, im).
fn c_mul(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> { return vec2<f32>(a.x * b.x - a.y * b.y, a.x * b.y + a.y * b.x); }
fn c_div(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    let scale = 1.0 / (b.x * b.x + b.y * b.y);
    return vec2<f32>(scale * (a.x * b.x + a.y * b.y), scale * (a.y * b.x - a.x * b.y));
}
fn c_norm(a: vec2<f32>) -> f32 { return a.x * a.x + a.y * a.y; }
fn c_sqrt(z: vec2<f32>) -> vec2<f32> {
    let n = sqrt(c_norm(z));
    if n == 0.0 { return vec2<f32>(0.0); }
    let t1 = sqrt(0.5 * (n + abs(z.x)));
    let t2 = 0.5 * z.y / t1;
    if z.x >= 0.0 { return vec2<f32>(t1, t2); }
    return vec2<f32>(abs(t2), select(t1, -t1, z.y < 0.0));
}
fn fresnel_complex(cos_in: f32, eta_re: f32, k: f32) -> f32 {
    let cos_i = clamp(cos_in, 0.0, 1.0);
    let eta = vec2<f32>(eta_re, k);
    let sin2_i = 1.0 - cos_i * cos_i;
    let sin2_t = c_div(vec2<f32>(sin2_i, 0.0), c_mul(eta, eta));
    let cos_t = c_sqrt(vec2<f32>(1.0, 0.0) - sin2_t);
    let ci = vec2<f32>(cos_i, 0.0);
    let parallel = c_div(c_mul(eta, ci) - cos_t, c_mul(eta, ci) + cos_t);
    let perpendicular = c_div(ci - c_mul(eta, cos_t), ci + c_mul(eta, cos_t));
    return (c_norm(parallel) + c_norm(perpendicular)) * 0.5;
}
fn fresnel_conductor(cos_i: f32, eta: vec3<f32>, k: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(fresnel_complex(cos_i, eta.x, k.x), fresnel_complex(cos_i, eta.y, k.y),
                     fresnel_complex(cos_i, eta.z, k.z));
}

// `bsdf::dielectric`.
fn dielectric_specular(b: Bsdf) -> bool { return b.eta.x == 1.0 || ggx_smooth(b.ax, b.ay); }
// The microfacet normal taking wo to wi in xyz and the generalized half vector's index in w
// (0: none does).
fn dielectric_half(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> vec4<f32> {
    var etap = b.eta.x;
    if wi.z > 0.0 { etap = 1.0; }
    let m = wi * etap + wo;
    if wi.z == 0.0 || wo.z == 0.0 || dot(m, m) == 0.0 { return vec4<f32>(0.0); }
    var wm = normalized(m);
    if wm.z < 0.0 { wm = -wm; }
    if dot(wm, wi) * wi.z < 0.0 || dot(wm, wo) * wo.z < 0.0 { return vec4<f32>(0.0); }
    return vec4<f32>(wm, etap);
}
fn dielectric_eval(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    if dielectric_specular(b) || wo.z <= 0.0 { return vec3<f32>(0.0); }
    let hv = dielectric_half(b, wo, wi);
    if hv.w == 0.0 { return vec3<f32>(0.0); }
    let wm = hv.xyz;
    let etap = hv.w;
    let f = fresnel_dielectric(dot(wo, wm), b.eta.x);
    let d = ggx_d(b.ax, b.ay, wm);
    let g = ggx_g(b.ax, b.ay, wo, wi);
    if wi.z > 0.0 { return vec3<f32>(d * g * f / (4.0 * wo.z)); }
    let dn = dot(wi, wm) + dot(wo, wm) / etap;
    let denom = dn * dn * wo.z;
    return vec3<f32>(d * (1.0 - f) * g * abs(dot(wi, wm) * dot(wo, wm) / denom) / (etap * etap));
}
fn dielectric_pdf(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    if dielectric_specular(b) || wo.z <= 0.0 { return 0.0; }
    let hv = dielectric_half(b, wo, wi);
    if hv.w == 0.0 { return 0.0; }
    let wm = hv.xyz;
    let etap = hv.w;
    let r = fresnel_dielectric(dot(wo, wm), b.eta.x);
    let visible = ggx_visible_pdf(b.ax, b.ay, wo, wm);
    if wi.z > 0.0 { return visible / (4.0 * abs(dot(wo, wm))) * r; }
    let dn = dot(wi, wm) + dot(wo, wm) / etap;
    return visible * abs(dot(wi, wm)) / (dn * dn) * (1.0 - r);
}
struct BsdfSample { ok: bool, wi: vec3<f32>, weight: vec3<f32>, pdf: f32 }
fn dielectric_sample(b: Bsdf, wo: vec3<f32>, u_lobe: f32, u1: f32, u2: f32) -> BsdfSample {
    let none = BsdfSample(false, vec3<f32>(0.0), vec3<f32>(0.0), 0.0);
    let eta = b.eta.x;
    if dielectric_specular(b) {
        let r = fresnel_dielectric(wo.z, eta);
        if u_lobe < r { return BsdfSample(true, vec3<f32>(-wo.x, -wo.y, wo.z), vec3<f32>(1.0), 0.0); }
        let t = refract_through(wo, vec3<f32>(0.0, 0.0, 1.0), eta);
        if t.w == 0.0 { return none; }
        return BsdfSample(true, t.xyz, vec3<f32>(1.0 / (eta * eta)), 0.0);
    }
    let wm = ggx_sample_visible(b.ax, b.ay, wo, u1, u2);
    let r = fresnel_dielectric(dot(wo, wm), eta);
    let visible = ggx_visible_pdf(b.ax, b.ay, wo, wm);
    var wi: vec3<f32>;
    var pdf: f32;
    var value: f32;
    if u_lobe < r {
        wi = reflect_about(wo, wm);
        if wi.z <= 0.0 { return none; }
        pdf = visible / (4.0 * abs(dot(wo, wm))) * r;
        value = ggx_d(b.ax, b.ay, wm) * ggx_g(b.ax, b.ay, wo, wi) * r / (4.0 * wo.z);
    } else {
        let t = refract_through(wo, wm, eta);
        if t.w == 0.0 || t.z >= 0.0 { return none; }
        wi = t.xyz;
        let dn = dot(wi, wm) + dot(wo, wm) / eta;
        let denom = dn * dn;
        pdf = visible * abs(dot(wi, wm)) / denom * (1.0 - r);
        value = (1.0 - r) * ggx_d(b.ax, b.ay, wm) * ggx_g(b.ax, b.ay, wo, wi)
            * abs(dot(wi, wm) * dot(wo, wm) / (wo.z * denom)) / (eta * eta);
    }
    if !(pdf > 0.0 && pdf < 3.4e38) { return none; }
    return BsdfSample(true, wi, vec3<f32>(value / pdf), pdf);
}
fn thin_sample(b: Bsdf, wo: vec3<f32>, u_lobe: f32) -> BsdfSample {
    var r = fresnel_dielectric(wo.z, b.eta.x);
    if r < 1.0 {
        let t = 1.0 - r;
        r = r + t * t * r / (1.0 - r * r);
    }
    var wi = -wo;
    if u_lobe < r { wi = vec3<f32>(-wo.x, -wo.y, wo.z); }
    return BsdfSample(true, wi, vec3<f32>(1.0), 0.0);
}

// `bsdf::conductor`.
fn conductor_half(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> vec4<f32> {
    if ggx_smooth(b.ax, b.ay) || wo.z <= 0.0 || wi.z <= 0.0 { return vec4<f32>(0.0); }
    let m = wo + wi;
    if dot(m, m) <= 0.0 { return vec4<f32>(0.0); }
    return vec4<f32>(normalized(m), 1.0);
}
fn conductor_eval(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    let hv = conductor_half(b, wo, wi);
    if hv.w == 0.0 { return vec3<f32>(0.0); }
    let wm = hv.xyz;
    let f = fresnel_conductor(abs(dot(wo, wm)), b.eta, b.k);
    return f * (ggx_d(b.ax, b.ay, wm) * ggx_g(b.ax, b.ay, wo, wi) / (4.0 * wo.z));
}
fn conductor_pdf(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    let hv = conductor_half(b, wo, wi);
    if hv.w == 0.0 { return 0.0; }
    return ggx_visible_pdf(b.ax, b.ay, wo, hv.xyz) / (4.0 * abs(dot(wo, hv.xyz)));
}
fn conductor_sample(b: Bsdf, wo: vec3<f32>, u1: f32, u2: f32) -> BsdfSample {
    let none = BsdfSample(false, vec3<f32>(0.0), vec3<f32>(0.0), 0.0);
    if ggx_smooth(b.ax, b.ay) {
        return BsdfSample(true, vec3<f32>(-wo.x, -wo.y, wo.z), fresnel_conductor(wo.z, b.eta, b.k), 0.0);
    }
    let wm = ggx_sample_visible(b.ax, b.ay, wo, u1, u2);
    let wi = reflect_about(wo, wm);
    if wi.z <= 0.0 { return none; }
    let pdf = ggx_visible_pdf(b.ax, b.ay, wo, wm) / (4.0 * abs(dot(wo, wm)));
    if !(pdf > 0.0 && pdf < 3.4e38) { return none; }
    let f = fresnel_conductor(abs(dot(wo, wm)), b.eta, b.k)
        * (ggx_d(b.ax, b.ay, wm) * ggx_g(b.ax, b.ay, wo, wi) / (4.0 * wo.z));
    return BsdfSample(true, wi, f / pdf, pdf);
}

// `bsdf::Bsdf::eval`, `pdf` and `sample`.
fn bsdf_eval(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> vec3<f32> {
    if b.kind == BSDF_DIELECTRIC { return dielectric_eval(b, wo, wi); }
    if b.kind == BSDF_THIN { return vec3<f32>(0.0); }
    if b.kind == BSDF_CONDUCTOR { return conductor_eval(b, wo, wi); }
    if wo.z <= 0.0 || wi.z <= 0.0 { return vec3<f32>(0.0); }
    if b.kind == BSDF_LAMBERT { return b.rd * (FRAC_1_PI * wi.z); }
    return glossy_eval(b, wo, wi);
}
fn bsdf_pdf(b: Bsdf, wo: vec3<f32>, wi: vec3<f32>) -> f32 {
    if b.kind == BSDF_DIELECTRIC { return dielectric_pdf(b, wo, wi); }
    if b.kind == BSDF_THIN { return 0.0; }
    if b.kind == BSDF_CONDUCTOR { return conductor_pdf(b, wo, wi); }
    if wo.z <= 0.0 || wi.z <= 0.0 { return 0.0; }
    if b.kind == BSDF_LAMBERT { return wi.z * FRAC_1_PI; }
    return glossy_pdf(b, wo, wi);
}
fn bsdf_sample(b: Bsdf, wo: vec3<f32>, u_lobe: f32, u1: f32, u2: f32) -> BsdfSample {
    let none = BsdfSample(false, vec3<f32>(0.0), vec3<f32>(0.0), 0.0);
    if wo.z <= 0.0 { return none; }
    if b.kind == BSDF_DIELECTRIC { return dielectric_sample(b, wo, u_lobe, u1, u2); }
    if b.kind == BSDF_THIN { return thin_sample(b, wo, u_lobe); }
    if b.kind == BSDF_CONDUCTOR { return conductor_sample(b, wo, u1, u2); }
    if b.kind == BSDF_LAMBERT {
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
    let pdf = glossy_pdf(b, wo, wi);
    if wi.z <= 0.0 || !(pdf > 0.0 && pdf < 3.4e38) { return none; }
    return BsdfSample(true, wi, glossy_eval(b, wo, wi) / pdf, pdf);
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
    let zero = vec3<f32>(0.0);
    let none = At(false, Bsdf(BSDF_LAMBERT, zero, zero, 0.0, 0.0, zero, zero, 0.0, 0.0),
                  Frame(zero, zero, zero), zero);
    if (m.flags & MAT_REFLECTS) == 0u { return none; }
    var outward = ng;
    if dot(ng, ns) < 0.0 { outward = -ng; }
    let front = dot(outward, wo) > 0.0;
    if dot(ng, wo) < 0.0 {
        ng = -ng;
        ns = -ns;
    }
    if dot(ns, wo) <= 0.0 { ns = ng; }
    var albedo = m.kd;
    if (input[h + 26u] & HIT_ALBEDO_SET) != 0u { albedo = inv3(h + 28u); }
    var b = Bsdf(BSDF_LAMBERT, albedo, m.ks, m.nu, m.nv, m.eta, m.k, m.alpha_x, m.alpha_y);
    if m.surface == SURFACE_DIELECTRIC {
        b.kind = BSDF_DIELECTRIC;
        if !front { b.eta = vec3<f32>(1.0 / m.eta.x); }
    } else if m.surface == SURFACE_THIN {
        b.kind = BSDF_THIN;
    } else if m.surface == SURFACE_CONDUCTOR {
        b.kind = BSDF_CONDUCTOR;
    } else if (m.flags & MAT_GLOSSY) != 0u {
        b.kind = BSDF_GLOSSY;
    }
    return At(true, b, frame_new(ns, inv3(h + 32u)), ng);
}

// The message start shared by shading results and occlusions: kind, path copied.
fn begin_msg(o: u32, h: u32, kind: u32) {
    zero_out(o, MSG_WORDS);
    put_u(o, kind);
    copy_in(o + 16u, h + 8u, 8u);
}
