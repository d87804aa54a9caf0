//! Conductors (metals): a smooth mirror or a rough (GGX) surface whose Fresnel reflectance is
//! that of the complex index `eta + i k` per RGB channel, as pbrt-v4's `ConductorBxDF`.

use super::microfacet::{fresnel_conductor, reflect, Ggx};
use super::Sample;
use glam::Vec3;

/// A conductor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conductor {
    /// Real part of the index of refraction per channel.
    pub eta: Vec3,
    /// Imaginary part (absorption) per channel.
    pub k: Vec3,
    /// The microfacet distribution.
    pub ggx: Ggx,
}

impl Conductor {
    /// True when the surface is a mirror (a delta lobe).
    pub fn specular(&self) -> bool {
        self.ggx.smooth()
    }

    /// The half vector of a reflected pair, or `None` where the BSDF is zero.
    fn half_vector(&self, wo: Vec3, wi: Vec3) -> Option<Vec3> {
        if self.specular() || wo.z <= 0.0 || wi.z <= 0.0 {
            return None;
        }
        let wm = wo + wi;
        (wm.length_squared() > 0.0).then(|| wm.normalize())
    }

    /// `f(wo, wi) * cos(theta_i)` and the solid-angle pdf of [`Conductor::sample`]
    /// producing `wi` (both zero for a mirror).
    pub fn eval_pdf(&self, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
        let Some(wm) = self.half_vector(wo, wi) else {
            return (Vec3::ZERO, 0.0);
        };
        let f = fresnel_conductor(wo.dot(wm).abs(), self.eta, self.k);
        (
            f * (self.ggx.d(wm) * self.ggx.g(wo, wi) / (4.0 * wo.z)),
            self.ggx.visible_pdf(wo, wm) / (4.0 * wo.dot(wm).abs()),
        )
    }

    /// A reflected direction from two uniform numbers; a mirror's has pdf 0.
    pub fn sample(&self, wo: Vec3, u1: f32, u2: f32) -> Option<Sample> {
        if wo.z <= 0.0 {
            return None;
        }
        if self.specular() {
            return Some(Sample {
                wi: Vec3::new(-wo.x, -wo.y, wo.z),
                weight: fresnel_conductor(wo.z, self.eta, self.k),
                pdf: 0.0,
            });
        }
        let wm = self.ggx.sample_visible(wo, u1, u2);
        let wi = reflect(wo, wm);
        if wi.z <= 0.0 {
            return None;
        }
        let pdf = self.ggx.visible_pdf(wo, wm) / (4.0 * wo.dot(wm).abs());
        if !(pdf > 0.0 && pdf.is_finite()) {
            return None;
        }
        let f = fresnel_conductor(wo.dot(wm).abs(), self.eta, self.k)
            * (self.ggx.d(wm) * self.ggx.g(wo, wi) / (4.0 * wo.z));
        Some(Sample {
            wi,
            weight: f / pdf,
            pdf,
        })
    }
}
