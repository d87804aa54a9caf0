//! `pt_eye_rays`: expands image-sample requests (a tile and a sample number) into camera
//! rays: a pinhole camera from the scene, a box pixel filter (uniform positions in the
//! pixel), random numbers keyed by pixel and sample.
//! It takes no config; it reads `seed` and `sampler` from the pipeline's parameters
//! ([`pt_common::parameters`]).
//!
//! ```json
//! {"name": "eye_rays", "plugin": "pt_eye_rays"}
//! ```

use outcore_kernel_api::{export_kernel, InitContext, Kernel, KernelSpec, Outputs, Task};
use pt_common::camera::Camera;
use pt_common::integrator::eye_ray_lanes;
use pt_common::items::{RayItem, TileRequest};
use pt_common::lanes::LANES;
use pt_common::parameters::Settings;
use pt_common::scene::{parse_config, Scene};
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {}

struct EyeRays {
    camera: Camera,
    sampler: pt_common::rng::Sampler,
}

impl Kernel for EyeRays {
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let _: Config = parse_config(ctx.config_json)?;
        let scene = Scene::from_application_json(ctx.application_json)?;
        let settings = Settings::parse(ctx.parameters_json, &scene)?;
        let camera = Camera::new(&scene.camera)?;
        let spec = KernelSpec::new(std::mem::size_of::<TileRequest>() as u32)
            .port("rays", std::mem::size_of::<RayItem>() as u32)
            .cpu_batch(1, 1024);
        Ok((
            EyeRays {
                camera,
                sampler: settings.sampler,
            },
            spec,
        ))
    }

    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String> {
        for req in task.items.cast::<TileRequest>()? {
            if req.x0 + req.w > self.camera.width || req.y0 + req.h > self.camera.height {
                return Err(format!(
                    "tile at ({}, {}) lies outside the image",
                    req.x0, req.y0
                ));
            }
            for y in req.y0..req.y0 + req.h {
                for x in (req.x0..req.x0 + req.w).step_by(LANES) {
                    let (rays, n) = eye_ray_lanes::<LANES>(req, &self.camera, self.sampler, x, y);
                    for ray in &rays[..n] {
                        out.push(0, ray)?;
                    }
                }
            }
        }
        Ok(())
    }
}

export_kernel!(EyeRays);
