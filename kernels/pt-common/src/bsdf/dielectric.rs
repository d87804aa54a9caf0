//! Dielectrics (glass, water): smooth or rough (GGX) interfaces with exact Fresnel
//! reflectance and refraction, and the thin dielectric (a pane: light passes straight
//! through, after reflections inside it), as pbrt-v4's `DielectricBxDF` and
//! `ThinDielectricBxDF` define them.
//!
//! `eta` is the relative index of the side `wi` may refract into over the side of `wo`
//! (the caller, which knows whether the ray enters or leaves, passes `ior` or `1 / ior`).
//! Radiance is carried: refraction scales it by `1 / eta^2`.

use super::microfacet::{fresnel_dielectric, reflect, refract, Ggx};
use super::Sample;
use glam::Vec3;

/// The mirror direction of `wo` about the frame's normal.
fn mirror(wo: Vec3) -> Vec3 {
    Vec3::new(-wo.x, -wo.y, wo.z)
}

/// A dielectric interface: a delta lobe pair where `ggx` is smooth or `eta` is 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dielectric {
    /// Relative index of refraction (see the module's documentation).
    pub eta: f32,
    /// The microfacet distribution.
    pub ggx: Ggx,
}

impl Dielectric {
    /// True when the interface scatters into two delta directions only.
    pub fn specular(&self) -> bool {
        self.eta == 1.0 || self.ggx.smooth()
    }

    /// The microfacet normal that takes `wo` to `wi`, facing `+z`, and the generalized half
    /// vector's relative index; `None` where no microfacet does (the BSDF is zero).
    pub(super) fn half_vector(&self, wo: Vec3, wi: Vec3) -> Option<(Vec3, f32)> {
        let (cos_o, cos_i) = (wo.z, wi.z);
        let etap = if cos_i > 0.0 { 1.0 } else { self.eta };
        let wm = wi * etap + wo;
        if cos_i == 0.0 || cos_o == 0.0 || wm.length_squared() == 0.0 {
            return None;
        }
        let wm = wm.normalize();
        let wm = if wm.z < 0.0 { -wm } else { wm };
        // Microfacets seen from behind by either direction reflect nothing.
        if wm.dot(wi) * cos_i < 0.0 || wm.dot(wo) * cos_o < 0.0 {
            return None;
        }
        Some((wm, etap))
    }

    /// `f(wo, wi) * |cos(theta_i)|` and the solid-angle pdf of [`Dielectric::sample`]
    /// producing `wi` (both zero for a specular interface).
    pub fn eval_pdf(&self, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
        if self.specular() || wo.z <= 0.0 {
            return (Vec3::ZERO, 0.0);
        }
        let Some((wm, etap)) = self.half_vector(wo, wi) else {
            return (Vec3::ZERO, 0.0);
        };
        let r = fresnel_dielectric(wo.dot(wm), self.eta);
        let (d, g) = (self.ggx.d(wm), self.ggx.g(wo, wi));
        let visible = self.ggx.visible_pdf(wo, wm);
        if wi.z > 0.0 {
            let f = d * g * r / (4.0 * wo.z);
            (Vec3::splat(f), visible / (4.0 * wo.dot(wm).abs()) * r)
        } else {
            let denom = wi.dot(wm) + wo.dot(wm) / etap;
            let f = d * (1.0 - r) * g * (wi.dot(wm) * wo.dot(wm) / (denom * denom * wo.z)).abs()
                / (etap * etap);
            (
                Vec3::splat(f),
                visible * wi.dot(wm).abs() / (denom * denom) * (1.0 - r),
            )
        }
    }

    /// A reflected or refracted direction from three uniform numbers: `u_lobe` picks the
    /// lobe by its Fresnel weight. A specular sample has pdf 0.
    pub fn sample(&self, wo: Vec3, u_lobe: f32, u1: f32, u2: f32) -> Option<Sample> {
        if wo.z <= 0.0 {
            return None;
        }
        if self.specular() {
            let r = fresnel_dielectric(wo.z, self.eta);
            return if u_lobe < r {
                Some(Sample {
                    wi: mirror(wo),
                    weight: Vec3::ONE,
                    pdf: 0.0,
                })
            } else {
                let wi = refract(wo, Vec3::Z, self.eta)?;
                Some(Sample {
                    wi,
                    weight: Vec3::splat(1.0 / (self.eta * self.eta)),
                    pdf: 0.0,
                })
            };
        }
        let wm = self.ggx.sample_visible(wo, u1, u2);
        let r = fresnel_dielectric(wo.dot(wm), self.eta);
        let visible = self.ggx.visible_pdf(wo, wm);
        let (wi, pdf, value) = if u_lobe < r {
            let wi = reflect(wo, wm);
            if wi.z <= 0.0 {
                return None;
            }
            let pdf = visible / (4.0 * wo.dot(wm).abs()) * r;
            let f = self.ggx.d(wm) * self.ggx.g(wo, wi) * r / (4.0 * wo.z);
            (wi, pdf, f)
        } else {
            let wi = refract(wo, wm, self.eta)?;
            if wi.z >= 0.0 {
                return None;
            }
            let denom = wi.dot(wm) + wo.dot(wm) / self.eta;
            let denom = denom * denom;
            let pdf = visible * wi.dot(wm).abs() / denom * (1.0 - r);
            let f = (1.0 - r)
                * self.ggx.d(wm)
                * self.ggx.g(wo, wi)
                * (wi.dot(wm) * wo.dot(wm) / (wo.z * denom)).abs()
                / (self.eta * self.eta);
            (wi, pdf, f)
        };
        if !(pdf > 0.0 && pdf.is_finite()) {
            return None;
        }
        Some(Sample {
            wi,
            weight: Vec3::splat(value / pdf),
            pdf,
        })
    }
}

/// The reflectance of a thin dielectric slab, with the light bounced inside it summed.
pub fn thin_reflectance(cos_o: f32, eta: f32) -> f32 {
    let r = fresnel_dielectric(cos_o, eta);
    if r < 1.0 {
        let t = 1.0 - r;
        r + t * t * r / (1.0 - r * r)
    } else {
        r
    }
}

/// A thin dielectric of index `eta`: specular reflection, or the ray goes on unbent.
pub fn thin_sample(eta: f32, wo: Vec3, u_lobe: f32) -> Option<Sample> {
    if wo.z <= 0.0 {
        return None;
    }
    let wi = if u_lobe < thin_reflectance(wo.z, eta) {
        mirror(wo)
    } else {
        -wo
    };
    Some(Sample {
        wi,
        weight: Vec3::ONE,
        pdf: 0.0,
    })
}
