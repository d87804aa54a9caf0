//! The path tracer's pipeline parameters: the settings its kernels share, given once in the
//! pipeline's `parameters` object (`outcore render` sets them from its flags) and handed to
//! every kernel's init, so that no two kernels can disagree on a seed or a depth.
//!
//! | key | type | meaning | default |
//! |---|---|---|---|
//! | `seed` | integer | random seed | 0 |
//! | `sampler` | `"sobol"` or `"independent"` | how a pixel's samples draw their numbers ([`crate::rng::SamplerKind`]) | `"sobol"` |
//! | `spp` | integer > 0 | samples per pixel | the scene's `render.spp` |
//! | `first_sample` | integer | number of the first sample (disjoint ranges for distributed renders) | 0 |
//! | `max_depth` | integer > 0 | path segments including the camera ray | the scene's `render.max_depth` |
//! | `max_paths_in_flight` | integer > 0 | cap on paths under way (control) | [`DEFAULT_PATHS_IN_FLIGHT`]; the control kernel asks the runtime to raise it for a scene larger than the RAM cache |

use crate::film_slots::DEFAULT_PATHS_IN_FLIGHT;
use crate::rng::{Sampler, SamplerKind};
use crate::scene::Scene;
use serde::Deserialize;

/// The `parameters` object as the path tracer's kernels read it.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parameters {
    #[serde(default)]
    seed: u32,
    #[serde(default)]
    sampler: SamplerKind,
    spp: Option<u32>,
    #[serde(default)]
    first_sample: u32,
    max_depth: Option<u32>,
    max_paths_in_flight: Option<u64>,
}

/// The parameters resolved against the scene's defaults and checked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Settings {
    /// The sampler and its seed.
    pub sampler: Sampler,
    /// Samples per pixel.
    pub spp: u32,
    /// Number of the first sample.
    pub first_sample: u32,
    /// Path segments including the camera ray.
    pub max_depth: u32,
    /// Cap on paths under way.
    pub max_paths_in_flight: u64,
}

impl Settings {
    /// Reads `parameters_json` (the pipeline's `parameters`), with the scene's render
    /// settings as defaults. The error names the parameter.
    pub fn parse(parameters_json: &str, scene: &Scene) -> Result<Settings, String> {
        let p: Parameters =
            serde_json::from_str(parameters_json).map_err(|e| format!("parameters: {e}"))?;
        let s = Settings {
            sampler: Sampler {
                seed: p.seed,
                kind: p.sampler,
            },
            spp: p.spp.unwrap_or(scene.render.spp),
            first_sample: p.first_sample,
            max_depth: p.max_depth.unwrap_or(scene.render.max_depth),
            max_paths_in_flight: p.max_paths_in_flight.unwrap_or(DEFAULT_PATHS_IN_FLIGHT),
        };
        for (name, v) in [
            ("spp", s.spp as u64),
            ("max_depth", s.max_depth as u64),
            ("max_paths_in_flight", s.max_paths_in_flight),
        ] {
            if v == 0 {
                return Err(format!("parameters.{name} must be positive"));
            }
        }
        Ok(s)
    }
}
