//! `KHR_lights_punctual`: a glTF node's point, spot or directional light as one of outcore's
//! punctual lights, placed by the node's world transform (a light sits at the node's origin
//! and points down its local -z, as the extension defines).
//!
//! glTF gives photometric units (candela for point and spot lights, lux for directional
//! ones); outcore's lights are radiometric, so they are divided by 683 lm/W, the luminous
//! efficacy that defines the candela (as Blender's glTF importer does in its standard
//! lighting mode). A spotlight's falloff between `innerConeAngle` and `outerConeAngle` is
//! pbrt-v4's smoothstep in the cosine rather than glTF's suggested squared linear ramp; the
//! cone angles are kept. `range`, a cut-off glTF lets renderers ignore, is ignored.

use glam::{Mat4, Vec3};
use gltf::khr_lights_punctual::{Kind, Light};
use pt_common::lights::LightSource;

/// Lumens per watt: the luminous efficacy the candela is defined at.
pub const LUMENS_PER_WATT: f32 = 683.0;

/// The light of a node with world transform `world`, or an error naming what is wrong.
pub fn punctual(light: &Light, world: &Mat4) -> Result<LightSource, String> {
    let at = format!("KHR_lights_punctual/lights/{}", light.index());
    let intensity = light.intensity();
    let colour = light.color();
    if !(intensity.is_finite() && intensity >= 0.0)
        || colour.iter().any(|c| !(c.is_finite() && *c >= 0.0))
    {
        return Err(format!(
            "{at}: intensity {intensity} and color {colour:?} must be finite and non-negative"
        ));
    }
    let radiometric = colour.map(|c| c * intensity / LUMENS_PER_WATT);
    let position = world.transform_point3(Vec3::ZERO);
    let axis = world.transform_vector3(Vec3::NEG_Z);
    if !(position.is_finite() && axis.is_finite() && axis.length_squared() > 0.0) {
        return Err(format!("{at}: the node's transform places it nowhere"));
    }
    let axis = axis.normalize();
    Ok(match light.kind() {
        Kind::Point => LightSource::Point {
            position: position.into(),
            intensity: radiometric,
        },
        Kind::Spot {
            inner_cone_angle,
            outer_cone_angle,
        } => {
            if !(0.0..=std::f32::consts::FRAC_PI_2).contains(&outer_cone_angle)
                || !(0.0..=outer_cone_angle).contains(&inner_cone_angle)
            {
                return Err(format!(
                    "{at}: cone angles {inner_cone_angle} and {outer_cone_angle} must satisfy \
                     0 <= inner <= outer <= pi/2"
                ));
            }
            LightSource::Spot {
                position: position.into(),
                axis: axis.into(),
                cos_start: inner_cone_angle.cos(),
                cos_end: outer_cone_angle.cos(),
                intensity: radiometric,
            }
        }
        // The light travels down -z: it comes from +z.
        Kind::Directional => LightSource::Distant {
            towards: (-axis).into(),
            irradiance: radiometric,
        },
    })
}
