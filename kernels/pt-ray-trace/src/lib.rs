//! `pt_ray_trace`: closest-hit ray tracing, one queue per geometry chunk.
//!
//! The queue filter puts each ray in the queue of the first chunk along it (the top-level
//! partition's walk from the ray's `t_enter`). A task searches its chunk's BVH for the
//! closest hit inside the chunk's cell; a hit goes out on `hits` (the post filter sends it to
//! the texture stage, edge target 0, when its material is textured, else to shading, target
//! 1); a ray that leaves the cell without a hit goes out on `continue`, back to this kernel's
//! queues for the next chunk; a ray with no chunk left (one that left the partition's bounds,
//! or whose queue filter finds none) goes to control on `escaped`.
//! No configuration keys.
//!
//! ```json
//! {"name": "ray_trace", "plugin": "pt_ray_trace"}
//! ```

use outcore_kernel_api::{
    export_kernel, Counter, GpuKernel, InitContext, Items, Kernel, KernelSpec, Outputs, Preference,
    Task,
};
use pt_common::geometry::{searches_to_t_max, CheckedChunks, RAY_LANES};
use pt_common::integrator::{escaped, make_hit_lanes};
use pt_common::items::{ControlMsg, HitItem, Ray, RayItem};
use pt_common::scene::{parse_config, Scene};
use pt_common::toplevel::Partition;
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {}

struct RayTrace {
    partition: Partition,
    textured: Vec<bool>,
    checked: CheckedChunks,
}

impl Kernel for RayTrace {
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let _: Config = parse_config(ctx.config_json)?;
        let scene = Scene::from_application_json(ctx.application_json)?;
        let partition = Partition::for_geometry(&scene.top)?;
        let checked = CheckedChunks::new(partition.chunk_bound(), partition.geometry_chunks() == 1);
        let textured = scene
            .materials
            .iter()
            .map(|m| m.texture.is_some())
            .collect();
        let mut spec = KernelSpec::new(std::mem::size_of::<RayItem>() as u32)
            .port_at_most("hits", std::mem::size_of::<HitItem>() as u32, 1)
            .port_at_most("continue", std::mem::size_of::<RayItem>() as u32, 1)
            .port_at_most("escaped", std::mem::size_of::<ControlMsg>() as u32, 1)
            // Rays traced: each once, however many chunks it crossed.
            .counter("rays", Counter::InputItemsLessPort("continue".into()))
            .cpu_batch(256, pt_common::CPU_BATCH_MAX)
            .gpu(
                GpuKernel {
                    wgsl: pt_common::gpu::ray_trace_wgsl(),
                    params: partition.bounds_params(),
                    max_outputs: vec![1; 3],
                    workgroup_size: 64,
                },
                1024,
                0,
            );
        // Tracing runs well on both kinds; the scheduler balances it by where chunks are.
        spec.preference = Preference::None;
        Ok((
            RayTrace {
                partition,
                textured,
                checked,
            },
            spec,
        ))
    }

    fn queue_filter(&self, items: Items<'_>, chunk_ids: &mut [u32]) -> Result<(), String> {
        let rays = items.cast::<RayItem>()?;
        self.partition
            .queue_ids(rays.iter().map(|r| &r.ray), chunk_ids);
        Ok(())
    }

    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String> {
        let rays = task.items.cast::<RayItem>()?;
        let Some(chunk_id) = task.chunk else {
            for item in rays {
                out.push(2, &escaped(item))?;
            }
            return Ok(());
        };
        let chunk = self.checked.view(chunk_id, task.static_data)?;
        // Rays go to the chunk's search a few at a time: a small chunk's table tests each
        // triangle against all of them at once, and their hit records are made together.
        let mut records = [HitItem::default(); RAY_LANES];
        if self.partition.is_one_cell() {
            // No cell exit to stop at, and no other chunk to continue in.
            for block in rays.chunks(RAY_LANES) {
                let (search, n) = searches_to_t_max(block.iter().map(|item| &item.ray));
                let hits = chunk.closest_hits(&search[..n]);
                make_hit_lanes(block, &chunk, &hits, &mut records);
                for ((item, hit), record) in block.iter().zip(hits).zip(&records) {
                    match hit {
                        Some(_) => out.push(0, record)?,
                        None => out.push(2, &escaped(item))?,
                    }
                }
            }
            return Ok(());
        }
        for block in rays.chunks(RAY_LANES) {
            let mut search = [(Ray::default(), 0.0); RAY_LANES];
            let mut exits = [0.0; RAY_LANES];
            for ((item, s), exit) in block.iter().zip(&mut search).zip(&mut exits) {
                *exit = self.partition.exit(chunk_id, &item.ray)?;
                *s = (item.ray, exit.min(item.ray.t_max));
            }
            let hits = chunk.closest_hits(&search[..block.len()]);
            make_hit_lanes(block, &chunk, &hits, &mut records);
            for (((item, hit), t1), record) in block.iter().zip(hits).zip(exits).zip(&records) {
                match hit {
                    Some(_) => out.push(0, record)?,
                    // The queue filter finds the next chunk (or none, and the ray escapes);
                    // a ray that left the partition's bounds escapes now.
                    None if t1 < item.ray.t_max
                        && !self.partition.leaves_scene_at(&item.ray, t1) =>
                    {
                        out.push(
                            1,
                            &RayItem {
                                ray: Ray {
                                    t_enter: t1,
                                    ..item.ray
                                },
                                ..*item
                            },
                        )?
                    }
                    None => out.push(2, &escaped(item))?,
                }
            }
        }
        Ok(())
    }

    fn post_filter(
        &self,
        port: usize,
        items: Items<'_>,
        destinations: &mut [u32],
    ) -> Result<(), String> {
        if port != 0 {
            destinations.fill(0);
            return Ok(());
        }
        let hits = items.cast::<HitItem>()?;
        if !self.textured.contains(&true) {
            // No textured material: every hit goes to shading, whatever its material index
            // (one the scene lacks fails there, as it would after the texture stage).
            destinations.fill(1);
            return Ok(());
        }
        for (h, d) in hits.iter().zip(destinations) {
            *d = if self
                .textured
                .get(h.material as usize)
                .copied()
                .unwrap_or(false)
            {
                0
            } else {
                1
            };
        }
        Ok(())
    }
}

export_kernel!(RayTrace);
