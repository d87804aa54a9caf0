//! The environment's light: what a ray that left the scene brings its pixel, weighed against
//! light sampling (which draws directions towards the environment too), and the image's
//! radiance that a shadow ray towards it is still to be multiplied by. The environment
//! image's tiles are static data ([`crate::sky`]): [`sky_chunk`] names the one a direction
//! reads, and the callers (the sky stage, the in-core engine) hand it in.

#[allow(unused_imports)]
use super::*;
use crate::scene::Environment;
use crate::sky::{cell_of, direction_to_uv, locate, SkyTile};

/// The chunk of the environment image that a lookup along `dir` reads (`None` for a
/// constant sky).
pub fn sky_chunk(env: &Environment, dir: [f32; 3]) -> Option<u32> {
    let img = env.image.as_ref()?;
    Some(img.tiles.first_chunk + locate(img, direction_to_uv(Vec3::from(dir))).tile)
}

/// The environment image's own radiance along `dir` (before the environment's scale) and
/// the weight of the distribution cell it falls in, from `tile` ([`sky_chunk`]'s); `None` for
/// a constant sky.
fn image_radiance(
    env: &Environment,
    dir: [f32; 3],
    tile: Option<&SkyTile<'_>>,
) -> Result<Option<(Vec3, f32)>, String> {
    let Some(img) = &env.image else {
        return Ok(None);
    };
    let tile = tile.ok_or("an environment image lookup without its tile")?;
    let uv = direction_to_uv(Vec3::from(dir));
    let l = Vec3::from(tile.radiance(&locate(img, uv))?);
    let weight = tile.cell_weight(cell_of((img.grid[0], img.grid[1]), uv))?;
    Ok(Some((l, weight)))
}

/// What the ray `ray`, which left the scene, brings its pixel from `env`: the throughput
/// times the radiance, MIS-weighted against light sampling where the BSDF that sampled the
/// ray could also have been reached by a light sample (a `bsdf_pdf` above 0).
pub fn environment_light(
    ray: &RayItem,
    env: &Environment,
    tile: Option<&SkyTile<'_>>,
) -> Result<[f32; 3], String> {
    let (l, weight) = match image_radiance(env, ray.ray.dir, tile)? {
        Some((l, weight)) => (l * Vec3::from(env.radiance), weight),
        None => (Vec3::from(env.radiance), 0.0),
    };
    let bsdf_pdf = ray.path.bsdf_pdf;
    let mis = if bsdf_pdf > 0.0 && env.pick_pdf > 0.0 {
        let light_pdf = env.light_pdf(Vec3::from(ray.ray.dir), weight);
        power_heuristic(F([bsdf_pdf]), F([light_pdf])).0[0]
    } else {
        1.0
    };
    Ok((Vec3::from(ray.path.throughput) * l * mis).into())
}

/// Multiplies a shadow ray's contribution (which light sampling gave the environment's
/// scale) by the environment image's radiance along it, where it is
/// [`crate::items::SHADOW_SKY`], and clears the flag.
pub fn apply_sky(
    s: &mut ShadowItem,
    env: &Environment,
    tile: Option<&SkyTile<'_>>,
) -> Result<(), String> {
    if s.flags & SHADOW_SKY != 0 {
        if let Some((l, _)) = image_radiance(env, s.ray.dir, tile)? {
            s.contribution = (Vec3::from(s.contribution) * l).into();
        }
        s.flags &= !SHADOW_SKY;
    }
    Ok(())
}
