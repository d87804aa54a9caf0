//! The path tracer's stages as plain functions of items: eye rays, hit records, shading with
//! emission and BSDF sampling, light sampling with multiple importance sampling, and path
//! continuation with Russian roulette.
//!
//! The kernels of Figure 3 call these, and so does the in-core baseline. Each stage is
//! written once, on the lane vectors of [`crate::lanes`], for any number of items at once:
//! the kernels run eight lanes, the in-core baseline one. Every lane does the one-item float
//! operations in their order, so both produce the same image.
//!
//! Conventions: `max_depth` counts path segments including the camera ray (1 = emitters seen
//! directly, 2 = plus direct light); surfaces scatter on both sides (dielectrics refract
//! from either); emitters emit on their counter-clockwise side only; MIS uses the power
//! heuristic; a path's `bsdf_pdf` is 0 after a delta lobe (as after the camera), so the
//! emitter it reaches counts whole.
//!
//! One file per stage: `eye_rays`, `hit_records`, `shading`, `light_sampling`, `paths`,
//! `environment`;
//! the WGSL twins of shading and light sampling stand beside theirs.

use crate::bsdf::{lambert, Bsdf, Conductor, Dielectric, Frame, Ggx};
use crate::camera::Camera;
use crate::geometry::{GeometryChunk, Hit, ATTR_NORMALS, ATTR_UV};
use crate::items::*;
use crate::lanes::{F, M, U, V};
use crate::lights::{
    LightTable, LightTri, LIGHT_DISTANT, LIGHT_ENVIRONMENT, LIGHT_SPOT, LIGHT_TRIANGLE,
};
use crate::rng::{uniform, uniform_lanes, uniform_pair_lanes, Purpose, Sampler};
use crate::scene::{Material, Surface};
use glam::Vec3;

mod environment;
mod eye_rays;
mod hit_records;
mod light_sampling;
mod paths;
mod shading;

pub use environment::*;
pub use eye_rays::*;
pub use hit_records::*;
pub use light_sampling::*;
pub use paths::*;
pub use shading::*;

/// Settings every shading stage shares.
#[derive(Clone, Debug)]
pub struct Shading {
    /// The scene's materials.
    materials: Vec<Material>,
    /// Maximum path segments including the camera ray.
    pub max_depth: u32,
    /// The sampler of every random number.
    pub sampler: Sampler,
    /// What each material does ([`MaterialKind`]), worked out once: the stages read it per
    /// hit.
    kinds: Vec<MaterialKind>,
}

/// What a material does, as the stages branch on it.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct MaterialKind {
    pub(super) reflects: bool,
    pub(super) glossy: bool,
    pub(super) emits: bool,
    /// A dielectric or a conductor (sampled lane by lane, as glossy ones).
    pub(super) special: bool,
    /// Delta lobes only: no light sample.
    pub(super) specular: bool,
    /// Light may pass to the other side.
    pub(super) transmits: bool,
}

impl Shading {
    /// The scene's materials.
    pub fn materials(&self) -> &[Material] {
        &self.materials
    }

    /// The settings of a scene's materials.
    pub fn new(materials: Vec<Material>, max_depth: u32, sampler: Sampler) -> Shading {
        let kinds = materials
            .iter()
            .map(|m| MaterialKind {
                reflects: m.reflects(),
                glossy: m.is_glossy(),
                emits: m.is_emissive(),
                special: !m.surface.is_standard(),
                specular: m.surface.is_specular(),
                transmits: m.surface.transmits(),
            })
            .collect();
        Shading {
            materials,
            max_depth,
            sampler,
            kinds,
        }
    }
}

/// Russian roulette applies to continuation rays of more than this many segments.
pub const RR_DEPTH: u32 = 3;

/// New ray origins near `p`, pushed off the surface to the side `w` leaves towards, by an
/// amount relative to the coordinates' magnitude (to clear the float error of `p`).
#[inline(always)]
pub fn offset_origin<const N: usize>(p: V<N>, ng: V<N>, w: V<N>) -> V<N> {
    let n = ng.dot(w).lt(F::splat(0.0)).select3(-ng, ng);
    p + n * (1e-4 * (1.0 + p.abs().max_element()))
}

/// The power heuristic's weight of the strategy with pdf `a` against the one with `b`.
#[inline(always)]
pub(super) fn power_heuristic<const N: usize>(a: F<N>, b: F<N>) -> F<N> {
    let (a2, b2) = (a * a, b * b);
    (a2 + b2)
        .gt(F::splat(0.0))
        .select(a2 / (a2 + b2), F::splat(0.0))
}

/// The material a hit names and what it does, or the error that it names none.
#[inline]
pub(super) fn material_and_kind<'a>(
    s: &'a Shading,
    h: &HitItem,
) -> Result<(&'a Material, MaterialKind), String> {
    let i = h.material as usize;
    match (s.materials.get(i), s.kinds.get(i)) {
        (Some(m), Some(k)) => Ok((m, *k)),
        _ => Err(format!(
            "hit names material {}, the scene has {}",
            h.material,
            s.materials.len()
        )),
    }
}

#[cfg(test)]
mod gpu_agreement;
#[cfg(test)]
mod tests;
