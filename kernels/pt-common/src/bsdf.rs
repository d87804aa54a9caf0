//! BSDFs in a local shading frame (`z` = normal): two-sided Lambertian and Ashikhmin-Shirley
//! (anisotropic Phong, Ashikhmin and Shirley 2000), each with evaluation, sampling and pdf.
//!
//! `eval` returns `f(wo, wi) * cos(theta_i)`; `sample` returns a direction with the weight
//! `f * cos / pdf` and the solid-angle pdf. Directions are in the frame where `wo.z > 0`
//! (the caller flips the frame to the side the ray came from).

use crate::lanes::{F, M, V};
use glam::Vec3;
use std::f32::consts::{FRAC_1_PI, PI};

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
    /// `f * cos / pdf`.
    pub weight: Vec3,
    /// Solid-angle pdf.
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

    /// `f(wo, wi) * cos(theta_i)`.
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        if wo.z <= 0.0 || wi.z <= 0.0 {
            return Vec3::ZERO;
        }
        match *self {
            Bsdf::Lambert { albedo } => {
                lambert::eval::<1>(V::splat(albedo), V::splat(wo), V::splat(wi)).at(0)
            }
            Bsdf::AshikhminShirley { rd, rs, nu, nv } => {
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
        }
    }

    /// Solid-angle pdf of [`Bsdf::sample`] producing `wi`.
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        if wo.z <= 0.0 || wi.z <= 0.0 {
            return 0.0;
        }
        match *self {
            Bsdf::Lambert { .. } => lambert::pdf::<1>(V::splat(wo), V::splat(wi)).0[0],
            Bsdf::AshikhminShirley { rd, rs, nu, nv } => {
                let ps = Self::specular_probability(rd, rs);
                let h = (wo + wi).normalize();
                let spec = as_specular_d(h, nu, nv) / (4.0 * wo.dot(h).max(1e-7));
                ps * spec + (1.0 - ps) * wi.z * FRAC_1_PI
            }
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
mod tests {
    use super::*;

    /// Chi-square test of `sample` against `pdf` over a (cos theta, phi) grid.
    fn chi_square(bsdf: &Bsdf, wo: Vec3) {
        let (nt, np, n) = (10usize, 20usize, 400_000usize);
        let mut observed = vec![0f64; nt * np];
        let mut x = 0x1234_5678u32;
        let mut next = || {
            x = crate::rng::pcg(x);
            (x >> 8) as f32 / 16_777_216.0
        };
        for _ in 0..n {
            if let Some(s) = bsdf.sample(wo, next(), next(), next()) {
                let ct = s.wi.z.clamp(0.0, 0.999_999);
                let phi = s.wi.y.atan2(s.wi.x).rem_euclid(2.0 * PI);
                let (i, j) = (
                    (ct * nt as f32) as usize,
                    ((phi / (2.0 * PI)) * np as f32) as usize % np,
                );
                observed[i * np + j] += 1.0;
            }
        }
        // Expected counts: integrate the pdf over each bin (d omega = d cos d phi).
        let sub = 32;
        let mut expected = vec![0f64; nt * np];
        for i in 0..nt {
            for j in 0..np {
                let mut acc = 0.0;
                for a in 0..sub {
                    for b in 0..sub {
                        let ct = (i as f64 + (a as f64 + 0.5) / sub as f64) / nt as f64;
                        let phi =
                            2.0 * std::f64::consts::PI * (j as f64 + (b as f64 + 0.5) / sub as f64)
                                / np as f64;
                        let st = (1.0 - ct * ct).sqrt();
                        let wi =
                            Vec3::new((st * phi.cos()) as f32, (st * phi.sin()) as f32, ct as f32);
                        acc += bsdf.pdf(wo, wi) as f64;
                    }
                }
                let area = (1.0 / nt as f64) * (2.0 * std::f64::consts::PI / np as f64);
                expected[i * np + j] = acc / (sub * sub) as f64 * area * n as f64;
            }
        }
        // Pool bins with small expectation, as the chi-square test requires.
        let (mut chi2, mut dof, mut pool_o, mut pool_e) = (0.0, 0usize, 0.0, 0.0);
        for (o, e) in observed.iter().zip(&expected) {
            if *e < 5.0 {
                pool_o += o;
                pool_e += e;
            } else {
                chi2 += (o - e) * (o - e) / e;
                dof += 1;
            }
        }
        if pool_e > 5.0 {
            chi2 += (pool_o - pool_e) * (pool_o - pool_e) / pool_e;
            dof += 1;
        }
        let critical = crate::testing::chi2_critical((dof - 1) as f64);
        assert!(
            chi2 < critical,
            "{bsdf:?} wo {wo}: chi2 {chi2:.1} >= {critical:.1} with {dof} bins"
        );
    }

    /// The sampling weights' mean (an albedo estimate) agrees with brute-force integration
    /// of `eval`, so `eval`, `pdf` and `sample` are consistent with each other.
    fn albedo_agrees(bsdf: &Bsdf, wo: Vec3) {
        let mut x = 99u32;
        let mut next = || {
            x = crate::rng::pcg(x);
            (x >> 8) as f32 / 16_777_216.0
        };
        let n = 200_000;
        let mut sampled = Vec3::ZERO;
        for _ in 0..n {
            if let Some(s) = bsdf.sample(wo, next(), next(), next()) {
                sampled += s.weight;
            }
        }
        sampled /= n as f32;
        let (nt, np) = (1000, 400);
        let mut integral = Vec3::ZERO;
        for i in 0..nt {
            let theta = (i as f32 + 0.5) / nt as f32 * 0.5 * PI;
            for j in 0..np {
                let phi = 2.0 * PI * (j as f32 + 0.5) / np as f32;
                let wi = Vec3::new(
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                );
                integral += bsdf.eval(wo, wi) * theta.sin();
            }
        }
        integral *= 0.5 * PI / nt as f32 * 2.0 * PI / np as f32;
        let err = (sampled - integral).abs().max_element();
        assert!(
            err < 0.01 + 0.02 * integral.max_element(),
            "{bsdf:?}: sampled {sampled} vs integral {integral}"
        );
    }

    fn dirs() -> [Vec3; 3] {
        [
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(0.5, 0.2, 0.8).normalize(),
            Vec3::new(-0.8, 0.3, 0.2).normalize(),
        ]
    }

    #[test]
    fn lambert_sampling_matches_its_pdf() {
        let b = Bsdf::Lambert {
            albedo: Vec3::new(0.7, 0.5, 0.2),
        };
        for wo in dirs() {
            chi_square(&b, wo);
            albedo_agrees(&b, wo);
        }
    }

    #[test]
    fn ashikhmin_shirley_sampling_matches_its_pdf() {
        for b in [
            Bsdf::AshikhminShirley {
                rd: Vec3::splat(0.3),
                rs: Vec3::splat(0.4),
                nu: 10.0,
                nv: 10.0,
            },
            Bsdf::AshikhminShirley {
                rd: Vec3::new(0.5, 0.2, 0.1),
                rs: Vec3::splat(0.2),
                nu: 50.0,
                nv: 4.0,
            },
            Bsdf::AshikhminShirley {
                rd: Vec3::ZERO,
                rs: Vec3::splat(0.9),
                nu: 100.0,
                nv: 100.0,
            },
        ] {
            for wo in dirs() {
                chi_square(&b, wo);
                albedo_agrees(&b, wo);
            }
        }
    }

    #[test]
    fn half_vector_distribution_is_normalised() {
        for (nu, nv) in [(1.0, 1.0), (10.0, 100.0), (500.0, 20.0)] {
            let (nt, np) = (4000, 200);
            let mut sum = 0.0f64;
            for i in 0..nt {
                let theta = (i as f32 + 0.5) / nt as f32 * 0.5 * PI;
                for j in 0..np {
                    let phi = 2.0 * PI * (j as f32 + 0.5) / np as f32;
                    let h = Vec3::new(
                        theta.sin() * phi.cos(),
                        theta.sin() * phi.sin(),
                        theta.cos(),
                    );
                    sum += (as_specular_d(h, nu, nv) * theta.sin()) as f64;
                }
            }
            sum *= 0.5 * std::f64::consts::PI / nt as f64 * 2.0 * std::f64::consts::PI / np as f64;
            assert!((sum - 1.0).abs() < 0.01, "nu {nu} nv {nv}: {sum}");
        }
    }

    #[test]
    fn cos_sin_turn_is_within_3e7_of_the_exact_values_in_every_quadrant() {
        let (mut worst, mut worst_norm) = (0.0f64, 0.0f64);
        for i in 0..=200_000u32 {
            let u = i as f32 / 200_000.0;
            let (c, s) = cos_sin_turn(u);
            let phi = 2.0 * std::f64::consts::PI * u as f64;
            worst = worst
                .max((c as f64 - phi.cos()).abs())
                .max((s as f64 - phi.sin()).abs());
            worst_norm = worst_norm.max(((c * c + s * s) as f64 - 1.0).abs());
        }
        assert!(worst < 3e-7, "largest error {worst}");
        assert!(
            worst_norm < 6e-7,
            "largest |cos^2 + sin^2 - 1| {worst_norm}"
        );
        // The quadrants' corners.
        assert_eq!(cos_sin_turn(0.0), (1.0, 0.0));
        assert_eq!(cos_sin_turn(0.25), (-0.0, 1.0));
        assert_eq!(cos_sin_turn(0.5), (-1.0, -0.0));
        assert_eq!(cos_sin_turn(0.75), (0.0, -1.0));
    }
}
