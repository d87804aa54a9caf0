//! BSDFs in a local shading frame (`z` = normal): two-sided Lambertian, Ashikhmin-Shirley
//! (anisotropic Phong, Ashikhmin and Shirley 2000), dielectrics (`dielectric.rs`) and
//! conductors (`conductor.rs`) on the GGX microfacets of `microfacet.rs`, each with
//! evaluation, sampling and pdf.
//!
//! `eval` returns `f(wo, wi) * |cos(theta_i)|`; `sample` returns a direction with the weight
//! `f * |cos| / pdf` and the solid-angle pdf, which is 0 for a delta lobe (a mirror or a
//! perfect refraction: `eval` and `pdf` are zero there, so light sampling never finds it).
//! Directions are in the frame where `wo.z > 0` (the caller flips the frame to the side the
//! ray came from); only dielectrics return directions with `wi.z < 0` (transmission).

use crate::lanes::{F, M, V};
use glam::Vec3;
use std::f32::consts::{FRAC_1_PI, PI};

pub mod conductor;
pub mod dielectric;
pub mod microfacet;

pub use conductor::Conductor;
pub use dielectric::Dielectric;
pub use microfacet::Ggx;

/// Orthonormal shading frames, one per lane.
#[derive(Clone, Copy, Debug)]
pub struct Frame<const N: usize> {
    /// Tangent (x).
    pub t: V<N>,
    /// Bitangent (y).
    pub b: V<N>,
    /// Normal (z).
    pub n: V<N>,
}

impl<const N: usize> Frame<N> {
    /// Frames around `n` whose x axis is `tangent` made orthogonal to `n` (any
    /// perpendicular axis where `tangent` is parallel to `n` or zero).
    #[inline(always)]
    pub fn new(n: V<N>, tangent: V<N>) -> Frame<N> {
        let t = tangent - n * n.dot(tangent);
        let along = t.length_squared().gt(F::splat(1e-12));
        let t = if along.all() {
            t.normalize()
        } else {
            along.select3(t.normalize(), n.any_orthonormal_vector())
        };
        Frame {
            t,
            b: n.cross(t),
            n,
        }
    }
    /// World to local.
    #[inline(always)]
    pub fn to_local(&self, v: V<N>) -> V<N> {
        V {
            x: v.dot(self.t),
            y: v.dot(self.b),
            z: v.dot(self.n),
        }
    }
    /// Local to world.
    #[inline(always)]
    pub fn to_world(&self, v: V<N>) -> V<N> {
        self.t * v.x + self.b * v.y + self.n * v.z
    }
}

/// A sampled direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Direction (local frame).
    pub wi: Vec3,
    /// `f * |cos| / pdf`.
    pub weight: Vec3,
    /// Solid-angle pdf; 0 for a delta lobe.
    pub pdf: f32,
}

/// A material's scattering at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bsdf {
    /// Lambertian with the given reflectance.
    Lambert {
        /// Reflectance.
        albedo: Vec3,
    },
    /// Ashikhmin-Shirley: a diffuse substrate `rd` under a glossy coat `rs` with exponents
    /// `nu` (along the tangent) and `nv`.
    AshikhminShirley {
        /// Diffuse reflectance.
        rd: Vec3,
        /// Specular reflectance at normal incidence.
        rs: Vec3,
        /// Exponent along the tangent.
        nu: f32,
        /// Exponent along the bitangent.
        nv: f32,
    },
    /// A dielectric interface (reflection and refraction).
    Dielectric(Dielectric),
    /// A thin dielectric slab of index `eta` (reflection, or straight through).
    ThinDielectric {
        /// Index of refraction of the slab.
        eta: f32,
    },
    /// A conductor.
    Conductor(Conductor),
}

fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

/// Cosine-weighted hemisphere direction.
pub fn cosine_hemisphere(u1: f32, u2: f32) -> Vec3 {
    cosine_hemisphere_lanes(F([u1]), F([u2])).at(0)
}

/// [`cosine_hemisphere`] per lane.
#[inline(always)]
pub fn cosine_hemisphere_lanes<const N: usize>(u1: F<N>, u2: F<N>) -> V<N> {
    let r = u1.sqrt();
    let (mut cos, mut sin) = (F::splat(0.0), F::splat(0.0));
    for l in 0..N {
        (cos.0[l], sin.0[l]) = cos_sin_turn(u2.0[l]);
    }
    V {
        x: r * cos,
        y: r * sin,
        z: (1.0 - u1).max(F::splat(0.0)).sqrt(),
    }
}

/// The Lambertian BSDF per lane, for stages that shade many hits at once; [`Bsdf::Lambert`]
/// is its one-lane case.
pub mod lambert {
    use super::*;

    /// Lanes where either direction is below the surface (where the BSDF is zero).
    #[inline(always)]
    fn below<const N: usize>(wo: V<N>, wi: V<N>) -> M<N> {
        let zero = F::splat(0.0);
        wo.z.le(zero) | wi.z.le(zero)
    }

    /// `f(wo, wi) * cos(theta_i)`.
    #[inline(always)]
    pub fn eval<const N: usize>(albedo: V<N>, wo: V<N>, wi: V<N>) -> V<N> {
        below(wo, wi).select3(V::splat(Vec3::ZERO), albedo * (FRAC_1_PI * wi.z))
    }

    /// Solid-angle pdf of [`sample`] producing `wi`.
    #[inline(always)]
    pub fn pdf<const N: usize>(wo: V<N>, wi: V<N>) -> F<N> {
        below(wo, wi).select(F::splat(0.0), wi.z * FRAC_1_PI)
    }

    /// A cosine-weighted direction, its pdf, and where it is a sample (the weight is the
    /// albedo).
    #[inline(always)]
    pub fn sample<const N: usize>(wo: V<N>, u1: F<N>, u2: F<N>) -> (V<N>, F<N>, M<N>) {
        let wi = cosine_hemisphere_lanes(u1, u2);
        let zero = F::splat(0.0);
        (wi, wi.z * FRAC_1_PI, !wo.z.le(zero) & !wi.z.le(zero))
    }
}

/// The cosine and sine of `2 pi u` for `u` in `[0, 1]`, within 3e-7 (and `cos^2 + sin^2`
/// within 6e-7 of 1): the quadrant, then Taylor polynomials on `[0, pi/2)`.
///
/// Branch-free, so a loop over lanes vectorizes, where libm's `sincosf` is a call per lane;
/// the sampling stages call it lane by lane and one item at a time alike, so both get the
/// same bits.
#[inline(always)]
pub fn cos_sin_turn(u: f32) -> (f32, f32) {
    let x = u * 4.0;
    let quadrant = x.floor();
    let a = (x - quadrant) * std::f32::consts::FRAC_PI_2;
    let a2 = a * a;
    let sin = a
        * (1.0
            + a2 * (-1.0 / 6.0
                + a2 * (1.0 / 120.0
                    + a2 * (-1.0 / 5040.0 + a2 * (1.0 / 362_880.0 + a2 * (-1.0 / 39_916_800.0))))));
    let cos = 1.0
        + a2 * (-0.5
            + a2 * (1.0 / 24.0
                + a2 * (-1.0 / 720.0
                    + a2 * (1.0 / 40_320.0
                        + a2 * (-1.0 / 3_628_800.0 + a2 * (1.0 / 479_001_600.0))))));
    // 2 pi u = q pi / 2 + a: quadrants 1 and 3 swap the two, 1 and 2 negate the cosine,
    // 2 and 3 the sine.
    let q = (quadrant as i32) & 3;
    let (c, s) = if q & 1 != 0 { (sin, cos) } else { (cos, sin) };
    let c = if q == 1 || q == 2 { -c } else { c };
    let s = if q >= 2 { -s } else { s };
    (c, s)
}

impl Bsdf {
    /// Probability of picking the specular lobe of Ashikhmin-Shirley.
    fn specular_probability(rd: Vec3, rs: Vec3) -> f32 {
        let (d, s) = (luminance(rd), luminance(rs));
        if d + s <= 0.0 {
            0.5
        } else {
            (s / (d + s))
                .clamp(0.1, 0.9)
                .max(if d == 0.0 { 1.0 } else { 0.0 })
        }
    }

    /// `f(wo, wi) * |cos(theta_i)|`.
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        match *self {
            Bsdf::Lambert { albedo } => {
                lambert::eval::<1>(V::splat(albedo), V::splat(wo), V::splat(wi)).at(0)
            }
            Bsdf::AshikhminShirley { rd, rs, nu, nv } => {
                if wo.z <= 0.0 || wi.z <= 0.0 {
                    return Vec3::ZERO;
                }
                let h = (wo + wi).normalize();
                let kh = wi.dot(h).max(1e-7);
                let spec = as_specular_d(h, nu, nv) / (4.0 * kh * wo.z.max(wi.z));
                let fresnel = rs + (Vec3::ONE - rs) * (1.0 - kh).powi(5);
                let diffuse = rd
                    * (Vec3::ONE - rs)
                    * (28.0 / (23.0 * PI)
                        * (1.0 - (1.0 - 0.5 * wi.z).powi(5))
                        * (1.0 - (1.0 - 0.5 * wo.z).powi(5)));
                (fresnel * spec + diffuse) * wi.z
            }
            Bsdf::Dielectric(d) => d.eval_pdf(wo, wi).0,
            Bsdf::ThinDielectric { .. } => Vec3::ZERO,
            Bsdf::Conductor(c) => c.eval_pdf(wo, wi).0,
        }
    }

    /// Solid-angle pdf of [`Bsdf::sample`] producing `wi` (0 for a delta lobe).
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        match *self {
            Bsdf::Lambert { .. } => lambert::pdf::<1>(V::splat(wo), V::splat(wi)).0[0],
            Bsdf::AshikhminShirley { rd, rs, nu, nv } => {
                if wo.z <= 0.0 || wi.z <= 0.0 {
                    return 0.0;
                }
                let ps = Self::specular_probability(rd, rs);
                let h = (wo + wi).normalize();
                let spec = as_specular_d(h, nu, nv) / (4.0 * wo.dot(h).max(1e-7));
                ps * spec + (1.0 - ps) * wi.z * FRAC_1_PI
            }
            Bsdf::Dielectric(d) => d.eval_pdf(wo, wi).1,
            Bsdf::ThinDielectric { .. } => 0.0,
            Bsdf::Conductor(c) => c.eval_pdf(wo, wi).1,
        }
    }

    /// [`Bsdf::eval`] and [`Bsdf::pdf`] together, sharing the microfacet normal and its
    /// Fresnel term where the model has them.
    pub fn eval_pdf(&self, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
        match *self {
            Bsdf::Dielectric(d) => d.eval_pdf(wo, wi),
            Bsdf::Conductor(c) => c.eval_pdf(wo, wi),
            _ => (self.eval(wo, wi), self.pdf(wo, wi)),
        }
    }

    /// Samples a direction from three uniform numbers.
    pub fn sample(&self, wo: Vec3, u_lobe: f32, u1: f32, u2: f32) -> Option<Sample> {
        if wo.z <= 0.0 {
            return None;
        }
        let wi = match *self {
            Bsdf::Lambert { albedo } => {
                let (wi, pdf, sampled) = lambert::sample(V::splat(wo), F([u1]), F([u2]));
                return sampled.at(0).then(|| Sample {
                    wi: wi.at(0),
                    weight: albedo,
                    pdf: pdf.0[0],
                });
            }
            Bsdf::AshikhminShirley { rd, rs, nu, nv } => {
                if u_lobe < Self::specular_probability(rd, rs) {
                    let h = as_sample_half(nu, nv, u1, u2);
                    -wo + h * (2.0 * wo.dot(h))
                } else {
                    cosine_hemisphere(u1, u2)
                }
            }
            Bsdf::Dielectric(d) => return d.sample(wo, u_lobe, u1, u2),
            Bsdf::ThinDielectric { eta } => return dielectric::thin_sample(eta, wo, u_lobe),
            Bsdf::Conductor(c) => return c.sample(wo, u1, u2),
        };
        let pdf = self.pdf(wo, wi);
        if wi.z <= 0.0 || pdf <= 0.0 || !pdf.is_finite() {
            return None;
        }
        Some(Sample {
            wi,
            weight: self.eval(wo, wi) / pdf,
            pdf,
        })
    }
}

/// The pdf of half vectors (solid angle) of the anisotropic Phong lobe, which also appears
/// in the BRDF itself:
/// `sqrt((nu+1)(nv+1)) / (2 pi) * h.z^((nu hx^2 + nv hy^2) / (1 - hz^2))`.
fn as_specular_d(h: Vec3, nu: f32, nv: f32) -> f32 {
    let sin2 = (1.0 - h.z * h.z).max(0.0);
    let exponent = if sin2 <= 1e-12 {
        0.0
    } else {
        (nu * h.x * h.x + nv * h.y * h.y) / sin2
    };
    ((nu + 1.0) * (nv + 1.0)).sqrt() / (2.0 * PI) * h.z.max(0.0).powf(exponent)
}

fn as_sample_half(nu: f32, nv: f32, u1: f32, u2: f32) -> Vec3 {
    let ratio = ((nu + 1.0) / (nv + 1.0)).sqrt();
    let quadrant = |x: f32| (ratio * (0.5 * PI * x).tan()).atan();
    let phi = if u1 < 0.25 {
        quadrant(4.0 * u1)
    } else if u1 < 0.5 {
        PI - quadrant(4.0 * (0.5 - u1))
    } else if u1 < 0.75 {
        PI + quadrant(4.0 * (u1 - 0.5))
    } else {
        2.0 * PI - quadrant(4.0 * (1.0 - u1))
    };
    let (s, c) = phi.sin_cos();
    let cos_theta = (1.0 - u2).powf(1.0 / (nu * c * c + nv * s * s + 1.0));
    let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
    Vec3::new(sin_theta * c, sin_theta * s, cos_theta)
}

#[cfg(test)]
mod tests;
