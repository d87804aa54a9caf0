//! The Trowbridge-Reitz (GGX) microfacet distribution with its height-correlated Smith
//! masking-shadowing and visible-normal sampling, as pbrt-v4 defines them
//! (`TrowbridgeReitzDistribution`), and the Fresnel equations of dielectrics and conductors.
//! The rough dielectric and conductor BSDFs are built from these. WGSL twin: the
//! `microfacet` section of `integrator/shading.wgsl`.
//!
//! Directions are in the local shading frame (`z` = normal); `alpha_x` and `alpha_y` are the
//! roughness along the tangent and the bitangent (pbrt's alpha, after any remapping).

use glam::{Vec2, Vec3};
use std::f32::consts::PI;

/// Below this roughness a surface is treated as perfectly smooth (a delta lobe), as pbrt-v4
/// does (`EffectivelySmooth`).
pub const SMOOTH_ALPHA: f32 = 1e-3;

/// pbrt-v4's `RoughnessToAlpha`: the alpha of a user-facing roughness when
/// `remaproughness` is true.
pub fn roughness_to_alpha(roughness: f32) -> f32 {
    roughness.max(0.0).sqrt()
}

/// A GGX distribution of microfacet normals.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ggx {
    /// Roughness along the tangent.
    pub alpha_x: f32,
    /// Roughness along the bitangent.
    pub alpha_y: f32,
}

impl Ggx {
    /// True when the distribution is a delta lobe (a mirror or perfect refraction).
    pub fn smooth(&self) -> bool {
        self.alpha_x.max(self.alpha_y) < SMOOTH_ALPHA
    }

    /// The density of microfacet normals `wm` (per solid angle, projected: its integral
    /// times `cos` over the hemisphere is 1).
    pub fn d(&self, wm: Vec3) -> f32 {
        if wm.z <= 0.0 {
            return 0.0;
        }
        let (ax, ay) = (self.alpha_x, self.alpha_y);
        let s = wm.x * wm.x / (ax * ax) + wm.y * wm.y / (ay * ay) + wm.z * wm.z;
        1.0 / (PI * ax * ay * s * s)
    }

    /// Smith's auxiliary function of direction `w`.
    pub fn lambda(&self, w: Vec3) -> f32 {
        let z2 = w.z * w.z;
        if z2 <= 0.0 {
            return f32::INFINITY;
        }
        let a2_tan2 = (w.x * w.x * self.alpha_x * self.alpha_x
            + w.y * w.y * self.alpha_y * self.alpha_y)
            / z2;
        ((1.0 + a2_tan2).sqrt() - 1.0) * 0.5
    }

    /// The masking of direction `w`.
    pub fn g1(&self, w: Vec3) -> f32 {
        1.0 / (1.0 + self.lambda(w))
    }

    /// Height-correlated masking-shadowing of the pair.
    pub fn g(&self, wo: Vec3, wi: Vec3) -> f32 {
        1.0 / (1.0 + self.lambda(wo) + self.lambda(wi))
    }

    /// The density of normals visible from `w` (the pdf of [`Ggx::sample_visible`]).
    pub fn visible_pdf(&self, w: Vec3, wm: Vec3) -> f32 {
        let cos = w.z.abs();
        if cos <= 0.0 {
            return 0.0;
        }
        self.g1(w) / cos * self.d(wm) * w.dot(wm).max(0.0)
    }

    /// A normal visible from `w` (`w.z > 0`), from two uniform numbers (Heitz 2018, as
    /// pbrt-v4's `Sample_wm`).
    pub fn sample_visible(&self, w: Vec3, u1: f32, u2: f32) -> Vec3 {
        let wh = Vec3::new(self.alpha_x * w.x, self.alpha_y * w.y, w.z).normalize();
        let wh = if wh.z < 0.0 { -wh } else { wh };
        let t1 = if wh.z < 0.99999 {
            Vec3::Z.cross(wh).normalize()
        } else {
            Vec3::X
        };
        let t2 = wh.cross(t1);
        let mut p = uniform_disk_polar(u1, u2);
        let h = (1.0 - p.x * p.x).max(0.0).sqrt();
        let s = (1.0 + wh.z) * 0.5;
        p.y = (1.0 - s) * h + s * p.y;
        let pz = (1.0 - p.length_squared()).max(0.0).sqrt();
        let nh = t1 * p.x + t2 * p.y + wh * pz;
        Vec3::new(self.alpha_x * nh.x, self.alpha_y * nh.y, nh.z.max(1e-6)).normalize()
    }
}

/// A point on the unit disk, uniform by area (polar mapping).
fn uniform_disk_polar(u1: f32, u2: f32) -> Vec2 {
    let r = u1.sqrt();
    let theta = 2.0 * PI * u2;
    Vec2::new(r * theta.cos(), r * theta.sin())
}

/// `w` mirrored about `n`.
pub fn reflect(w: Vec3, n: Vec3) -> Vec3 {
    -w + n * (2.0 * w.dot(n))
}

/// `w` refracted through a surface of normal `n` (on `w`'s side) with relative index `eta`
/// (inside over outside), or `None` under total internal reflection.
pub fn refract(w: Vec3, n: Vec3, eta: f32) -> Option<Vec3> {
    let cos_i = n.dot(w);
    let sin2_i = (1.0 - cos_i * cos_i).max(0.0);
    let sin2_t = sin2_i / (eta * eta);
    if sin2_t >= 1.0 {
        return None;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    Some(-w / eta + n * (cos_i / eta - cos_t))
}

/// The unpolarized Fresnel reflectance of a dielectric interface of relative index `eta`
/// for a direction at cosine `cos_i` to the normal on its side (`cos_i >= 0`).
pub fn fresnel_dielectric(cos_i: f32, eta: f32) -> f32 {
    let cos_i = cos_i.clamp(0.0, 1.0);
    let sin2_i = 1.0 - cos_i * cos_i;
    let sin2_t = sin2_i / (eta * eta);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin2_t).max(0.0).sqrt();
    let parallel = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let perpendicular = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    (parallel * parallel + perpendicular * perpendicular) * 0.5
}

/// A complex number, for the Fresnel reflectance of conductors.
#[derive(Clone, Copy, Debug)]
struct Complex {
    re: f32,
    im: f32,
}

impl Complex {
    fn add(self, b: Complex) -> Complex {
        Complex {
            re: self.re + b.re,
            im: self.im + b.im,
        }
    }
    fn sub(self, b: Complex) -> Complex {
        Complex {
            re: self.re - b.re,
            im: self.im - b.im,
        }
    }
    fn mul(self, b: Complex) -> Complex {
        Complex {
            re: self.re * b.re - self.im * b.im,
            im: self.re * b.im + self.im * b.re,
        }
    }
    fn div(self, b: Complex) -> Complex {
        let scale = 1.0 / (b.re * b.re + b.im * b.im);
        Complex {
            re: scale * (self.re * b.re + self.im * b.im),
            im: scale * (self.im * b.re - self.re * b.im),
        }
    }
    fn norm(self) -> f32 {
        self.re * self.re + self.im * self.im
    }
    /// The principal square root (pbrt-v4's `pstd::sqrt` of a complex).
    fn sqrt(self) -> Complex {
        let n = self.norm().sqrt();
        if n == 0.0 {
            return Complex { re: 0.0, im: 0.0 };
        }
        let t1 = (0.5 * (n + self.re.abs())).sqrt();
        let t2 = 0.5 * self.im / t1;
        if self.re >= 0.0 {
            Complex { re: t1, im: t2 }
        } else {
            Complex {
                re: t2.abs(),
                im: t1.copysign(self.im),
            }
        }
    }
}

/// The Fresnel reflectance of a conductor of complex index `eta + i k`, one channel.
fn fresnel_complex_channel(cos_i: f32, eta: f32, k: f32) -> f32 {
    let cos_i = cos_i.clamp(0.0, 1.0);
    let real = |re: f32| Complex { re, im: 0.0 };
    let eta = Complex { re: eta, im: k };
    let sin2_i = 1.0 - cos_i * cos_i;
    let sin2_t = real(sin2_i).div(eta.mul(eta));
    let cos_t = real(1.0).sub(sin2_t).sqrt();
    let ci = real(cos_i);
    let parallel = eta.mul(ci).sub(cos_t).div(eta.mul(ci).add(cos_t));
    let perpendicular = ci.sub(eta.mul(cos_t)).div(ci.add(eta.mul(cos_t)));
    (parallel.norm() + perpendicular.norm()) * 0.5
}

/// The Fresnel reflectance of a conductor of complex index `eta + i k` per RGB channel.
pub fn fresnel_conductor(cos_i: f32, eta: Vec3, k: Vec3) -> Vec3 {
    Vec3::new(
        fresnel_complex_channel(cos_i, eta.x, k.x),
        fresnel_complex_channel(cos_i, eta.y, k.y),
        fresnel_complex_channel(cos_i, eta.z, k.z),
    )
}
