//! `pt_light_sample`: next-event estimation. Picks one of all lights in proportion to its
//! power and a point on it (uniformly by area on an emissive triangle; a direction from the
//! environment's distribution), computes the MIS-weighted contribution the light would
//! deliver, and sends a shadow ray carrying it on `shadow_rays`, or on `sky_rays` where the
//! environment image's radiance along it is still to be applied (`pt_sky`); a sample on the
//! back of the light, or one carrying nothing, goes to control as occluded on `occluded`.
//! The light table is static data: every request queues on its chunk.
//!
//! It takes no config; it reads `seed` and `max_depth` from the pipeline's parameters
//! ([`pt_common::parameters`]).
//!
//! ```json
//! {"name": "light_sample", "plugin": "pt_light_sample"}
//! ```

use outcore_kernel_api::{
    export_kernel, GpuKernel, InitContext, Items, Kernel, KernelSpec, Outputs, Preference, Task,
    NO_STATIC_DATA,
};
use pt_common::integrator::{sample_light_lanes, Shading};
use pt_common::items::{ControlMsg, HitItem, ShadowItem, MSG_OCCLUDED, SHADOW_SKY};
use pt_common::lanes::LANES;
use pt_common::lights::LightTable;
use pt_common::parameters::Settings;
use pt_common::scene::{parse_config, Scene};
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {}

struct LightSample {
    shading: Shading,
    chunk: Option<u32>,
}

impl Kernel for LightSample {
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let _: Config = parse_config(ctx.config_json)?;
        let scene = Scene::from_application_json(ctx.application_json)?;
        let settings = Settings::parse(ctx.parameters_json, &scene)?;
        let chunk = scene.lights.as_ref().map(|l| l.chunk);
        let shading = Shading::new(scene.materials, settings.max_depth, settings.sampler);
        let mut spec = KernelSpec::new(std::mem::size_of::<HitItem>() as u32)
            .port_at_most("shadow_rays", std::mem::size_of::<ShadowItem>() as u32, 1)
            .port_at_most("occluded", std::mem::size_of::<ControlMsg>() as u32, 1)
            .port_at_most("sky_rays", std::mem::size_of::<ShadowItem>() as u32, 1)
            .cpu_batch(64, pt_common::CPU_BATCH_MAX)
            .gpu(
                GpuKernel {
                    wgsl: pt_common::gpu::light_sample_wgsl(),
                    params: pt_common::gpu::shading_params(&shading),
                    max_outputs: vec![1, 1, 1],
                    workgroup_size: 64,
                },
                1024,
                0,
            );
        spec.preference = Preference::None;
        Ok((LightSample { shading, chunk }, spec))
    }

    fn queue_filter(&self, _items: Items<'_>, chunk_ids: &mut [u32]) -> Result<(), String> {
        chunk_ids.fill(self.chunk.unwrap_or(NO_STATIC_DATA));
        Ok(())
    }

    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String> {
        let hits = task.items.cast::<HitItem>()?;
        if task.chunk.is_none() {
            // No lights in the scene: every sample is dark.
            for h in hits {
                let mut m = ControlMsg {
                    kind: MSG_OCCLUDED,
                    ..Default::default()
                };
                m.next.path = h.path;
                out.push(1, &m)?;
            }
            return Ok(());
        }
        let table = LightTable::parse(task.static_data)?;
        let mut sampled = [Ok(ShadowItem::default()); LANES];
        for block in hits.chunks(LANES) {
            sample_light_lanes(block, &table, &self.shading, &mut sampled)?;
            for sampled in &sampled[..block.len()] {
                match sampled {
                    Ok(s) if s.flags & SHADOW_SKY != 0 => out.push(2, s)?,
                    Ok(s) => out.push(0, s)?,
                    Err(m) => out.push(1, m)?,
                }
            }
        }
        Ok(())
    }
}

export_kernel!(LightSample);
