//! `pt_shade`: the last material stage: emission (MIS-weighted against light sampling),
//! Lambertian and Ashikhmin-Shirley BSDF sampling. Sends each shaded result with its
//! proposed continuation to control on `results`, and the hits that need a light sample to
//! light sampling on `light_requests`.
//!
//! It takes no config; it reads `seed` and `max_depth` from the pipeline's parameters
//! ([`pt_common::parameters`]).
//!
//! ```json
//! {"name": "shade", "plugin": "pt_shade"}
//! ```

use outcore_kernel_api::{
    export_kernel, GpuKernel, InitContext, Kernel, KernelSpec, Outputs, Preference, Task,
};
use pt_common::integrator::{shade_lanes, Shading};
use pt_common::items::{ControlMsg, HitItem, MSG_LIGHT_REQUESTED};
use pt_common::lanes::LANES;
use pt_common::parameters::Settings;
use pt_common::scene::{parse_config, Scene};
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {}

struct Shade(Shading);

impl Kernel for Shade {
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let _: Config = parse_config(ctx.config_json)?;
        let scene = Scene::from_application_json(ctx.application_json)?;
        let settings = Settings::parse(ctx.parameters_json, &scene)?;
        let shading = Shading::new(scene.materials, settings.max_depth, settings.sampler);
        let mut spec = KernelSpec::new(std::mem::size_of::<HitItem>() as u32)
            .port_at_most("results", std::mem::size_of::<ControlMsg>() as u32, 1)
            .port_at_most("light_requests", std::mem::size_of::<HitItem>() as u32, 1)
            .cpu_batch(64, pt_common::CPU_BATCH_MAX)
            .gpu(
                GpuKernel {
                    wgsl: pt_common::gpu::shade_wgsl(),
                    params: pt_common::gpu::shading_params(&shading),
                    max_outputs: vec![1, 1],
                    workgroup_size: 64,
                },
                1024,
                0,
            );
        spec.preference = Preference::None;
        Ok((Shade(shading), spec))
    }

    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String> {
        let hits = task.items.cast::<HitItem>()?;
        let mut messages = [ControlMsg::default(); LANES];
        for block in hits.chunks(LANES) {
            shade_lanes(block, &self.0, &mut messages)?;
            for (h, msg) in block.iter().zip(&messages) {
                out.push(0, msg)?;
                // Set exactly when `wants_light_sample` holds.
                if msg.flags & MSG_LIGHT_REQUESTED != 0 {
                    out.push(1, h)?;
                }
            }
        }
        Ok(())
    }
}

export_kernel!(Shade);
