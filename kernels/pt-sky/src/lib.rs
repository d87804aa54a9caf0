//! `pt_sky`: the environment's light, one queue per environment image tile. It runs twice in
//! the path tracer, once per item kind its `items` key names:
//!
//! - `"escaped"`: rays that left the scene (control messages that control forwards where the
//!   environment is an image), each given the environment's radiance times its throughput,
//!   MIS-weighted against light sampling, and sent back to control on `light`;
//! - `"shadow_rays"`: light samples towards the environment image, whose contribution is
//!   multiplied by the image's radiance along them before they are traced, sent on
//!   `shadow_rays`.
//!
//! A constant sky (or none) needs no tile: its items queue without static data.
//!
//! ```json
//! {"name": "sky_escaped", "plugin": "pt_sky", "config": {"items": "escaped"}}
//! ```

use outcore_kernel_api::{
    export_kernel, InitContext, Items, Kernel, KernelSpec, Outputs, Task, NO_STATIC_DATA,
};
use pt_common::integrator::{apply_sky, environment_light, sky_chunk};
use pt_common::items::{ControlMsg, ShadowItem, MSG_ESCAPED, MSG_SKY};
use pt_common::scene::{parse_config, Environment, Scene};
use pt_common::sky::SkyTile;
use serde::Deserialize;

/// Which items the stage reads.
#[derive(Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
enum ItemKind {
    Escaped,
    ShadowRays,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {
    items: ItemKind,
}

struct SkyStage {
    items: ItemKind,
    environment: Option<Environment>,
}

impl SkyStage {
    fn tile<'a>(&self, task: &Task<'a>) -> Result<Option<SkyTile<'a>>, String> {
        match task.chunk {
            Some(_) => Ok(Some(SkyTile::parse(task.static_data)?)),
            None => Ok(None),
        }
    }
}

impl Kernel for SkyStage {
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let config: Config = parse_config(ctx.config_json)?;
        let scene = Scene::from_application_json(ctx.application_json)?;
        let spec = match config.items {
            ItemKind::Escaped => KernelSpec::new(std::mem::size_of::<ControlMsg>() as u32)
                .port_at_most("light", std::mem::size_of::<ControlMsg>() as u32, 1),
            ItemKind::ShadowRays => KernelSpec::new(std::mem::size_of::<ShadowItem>() as u32)
                .port_at_most("shadow_rays", std::mem::size_of::<ShadowItem>() as u32, 1),
        }
        .cpu_batch(64, pt_common::CPU_BATCH_MAX);
        Ok((
            SkyStage {
                items: config.items,
                environment: scene.environment,
            },
            spec,
        ))
    }

    fn queue_filter(&self, items: Items<'_>, chunk_ids: &mut [u32]) -> Result<(), String> {
        let Some(env) = &self.environment else {
            chunk_ids.fill(NO_STATIC_DATA);
            return Ok(());
        };
        let chunk = |dir: [f32; 3]| sky_chunk(env, dir).unwrap_or(NO_STATIC_DATA);
        match self.items {
            ItemKind::Escaped => {
                for (m, id) in items.cast::<ControlMsg>()?.iter().zip(chunk_ids) {
                    *id = chunk(m.next.ray.dir);
                }
            }
            ItemKind::ShadowRays => {
                for (s, id) in items.cast::<ShadowItem>()?.iter().zip(chunk_ids) {
                    *id = chunk(s.ray.dir);
                }
            }
        }
        Ok(())
    }

    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String> {
        let tile = self.tile(task)?;
        match self.items {
            ItemKind::Escaped => {
                let mut msgs = task.items.cast::<ControlMsg>()?.to_vec();
                if let Some(env) = &self.environment {
                    for m in &mut msgs {
                        if m.kind != MSG_ESCAPED {
                            return Err(format!(
                                "sky: message of kind {} is not an escaped ray",
                                m.kind
                            ));
                        }
                        m.contribution = environment_light(&m.next, env, tile.as_ref())?;
                        m.kind = MSG_SKY;
                    }
                }
                out.extend(0, &msgs)
            }
            ItemKind::ShadowRays => {
                let mut rays = task.items.cast::<ShadowItem>()?.to_vec();
                let env = self
                    .environment
                    .as_ref()
                    .ok_or("sky: a light sample towards an environment the scene does not have")?;
                for s in &mut rays {
                    apply_sky(s, env, tile.as_ref())?;
                }
                out.extend(0, &rays)
            }
        }
    }
}

export_kernel!(SkyStage);
