//! The path tracer's stages as plain functions of items: eye rays, hit records, shading with
//! emission and BSDF sampling, light sampling with multiple importance sampling, and path
//! continuation with Russian roulette.
//!
//! The kernels of Figure 3 call these, and so does the in-core baseline, so both do the same
//! float operations in the same order for the same path and produce the same image. The
//! kernels go through the eight-at-a-time versions (`eye_ray_lanes`, `make_hit_lanes`,
//! `shade_lanes`, `sample_light_lanes`, on [`crate::lanes`]), which do those operations lane
//! by lane.
//!
//! Conventions: `max_depth` counts path segments including the camera ray (1 = emitters seen
//! directly, 2 = plus direct light); surfaces scatter on both sides; emitters emit on their
//! counter-clockwise side only; MIS uses the power heuristic.
//!
//! One file per stage: `eye_rays`, `hit_records`, `shading`, `light_sampling`, `paths`;
//! the WGSL twins of shading and light sampling stand beside theirs.

use crate::bsdf::{cos_sin_turn, Bsdf, Frame};
use crate::camera::Camera;
use crate::geometry::{GeometryChunk, Hit, ATTR_NORMALS, ATTR_UV};
use crate::items::*;
use crate::lanes::{F8, LANES, M8, U8, V8};
use crate::lights::{LightTable, LightTri};
use crate::rng::{uniform, uniform8, Purpose};
use crate::scene::Material;
use glam::{Vec2, Vec3};
use std::f32::consts::FRAC_1_PI;

mod eye_rays;
mod hit_records;
mod light_sampling;
mod paths;
mod shading;

pub use eye_rays::*;
pub use hit_records::*;
pub use light_sampling::*;
pub use paths::*;
pub use shading::*;

/// Settings every shading stage shares.
#[derive(Clone, Debug)]
pub struct Shading {
    /// The scene's materials.
    pub materials: Vec<Material>,
    /// Maximum path segments including the camera ray.
    pub max_depth: u32,
    /// Seed of every random number.
    pub seed: u32,
}

/// Russian roulette applies to continuation rays of more than this many segments.
pub const RR_DEPTH: u32 = 3;

/// The hit position.
#[inline]
pub fn hit_point(h: &HitItem) -> Vec3 {
    Vec3::from(h.ray.org) + Vec3::from(h.ray.dir) * h.ray.t_max
}

/// A new ray origin near `p`, pushed off the surface to the side `w` leaves towards, by an
/// amount relative to the coordinates' magnitude (to clear the float error of `p`).
#[inline]
pub fn offset_origin(p: Vec3, ng: Vec3, w: Vec3) -> Vec3 {
    let n = if ng.dot(w) < 0.0 { -ng } else { ng };
    p + n * (1e-4 * (1.0 + p.abs().max_element()))
}

#[inline]
pub(super) fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 {
        a2 / (a2 + b2)
    } else {
        0.0
    }
}

#[inline]
pub(super) fn material<'a>(s: &'a Shading, h: &HitItem) -> Result<&'a Material, String> {
    s.materials.get(h.material as usize).ok_or_else(|| {
        format!(
            "hit names material {}, the scene has {}",
            h.material,
            s.materials.len()
        )
    })
}

#[cfg(test)]
mod tests;
