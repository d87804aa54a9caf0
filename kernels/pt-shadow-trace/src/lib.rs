//! `pt_shadow_trace`: any-hit tracing of shadow segments across chunks. Queues like ray
//! tracing (one queue per geometry chunk along the segment); an occluded segment, or one that
//! reaches its light, goes to control on `results`; one that leaves the chunk's cell first
//! goes on `continue` to the next chunk's queue. No configuration keys.
//!
//! ```json
//! {"name": "shadow_trace", "plugin": "pt_shadow_trace"}
//! ```

use outcore_kernel_api::{
    export_kernel, Counter, GpuKernel, InitContext, Items, Kernel, KernelSpec, Outputs, Preference,
    Task,
};
use pt_common::geometry::{searches_to_t_max, CheckedChunks, RAY_LANES};
use pt_common::integrator::shadow_result;
use pt_common::items::{ControlMsg, Ray, ShadowItem};
use pt_common::scene::{parse_config, Scene};
use pt_common::toplevel::Partition;
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {}

struct ShadowTrace {
    partition: Partition,
    checked: CheckedChunks,
}

impl Kernel for ShadowTrace {
    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let _: Config = parse_config(ctx.config_json)?;
        let scene = Scene::from_application_json(ctx.application_json)?;
        let partition = Partition::for_geometry(&scene.top)?;
        let checked = CheckedChunks::new(partition.chunk_bound(), partition.geometry_chunks() == 1);
        let mut spec = KernelSpec::new(std::mem::size_of::<ShadowItem>() as u32)
            .port_at_most("results", std::mem::size_of::<ControlMsg>() as u32, 1)
            .port_at_most("continue", std::mem::size_of::<ShadowItem>() as u32, 1)
            // Rays traced: each once, however many chunks it crossed.
            .counter("rays", Counter::InputItemsLessPort("continue".into()))
            .cpu_batch(256, pt_common::CPU_BATCH_MAX)
            .gpu(
                GpuKernel {
                    wgsl: pt_common::gpu::shadow_trace_wgsl(),
                    params: Vec::new(),
                    max_outputs: vec![1; 2],
                    workgroup_size: 64,
                },
                1024,
                0,
            );
        // Tracing runs well on both kinds; the scheduler balances it by where chunks are.
        spec.preference = Preference::None;
        Ok((ShadowTrace { partition, checked }, spec))
    }

    fn queue_filter(&self, items: Items<'_>, chunk_ids: &mut [u32]) -> Result<(), String> {
        let segments = items.cast::<ShadowItem>()?;
        self.partition
            .queue_ids(segments.iter().map(|s| &s.ray), chunk_ids);
        Ok(())
    }

    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String> {
        let segments = task.items.cast::<ShadowItem>()?;
        let Some(chunk_id) = task.chunk else {
            for s in segments {
                out.push(0, &shadow_result(s, false))?;
            }
            return Ok(());
        };
        let chunk = self.checked.view(chunk_id, task.static_data)?;
        // Segments go to the chunk's search a few at a time, as in the ray-tracing kernel.
        if self.partition.is_one_cell() {
            // The whole segment lies in the one cell: nothing past it can occlude.
            for block in segments.chunks(RAY_LANES) {
                let (search, n) = searches_to_t_max(block.iter().map(|s| &s.ray));
                let occluded = chunk.any_hits(&search[..n]);
                for (s, occluded) in block.iter().zip(occluded) {
                    out.push(0, &shadow_result(s, occluded))?;
                }
            }
            return Ok(());
        }
        for block in segments.chunks(RAY_LANES) {
            let mut search = [(Ray::default(), 0.0); RAY_LANES];
            let mut exits = [0.0; RAY_LANES];
            for ((s, q), exit) in block.iter().zip(&mut search).zip(&mut exits) {
                *exit = self.partition.exit(chunk_id, &s.ray)?;
                *q = (s.ray, exit.min(s.ray.t_max));
            }
            let occluded = chunk.any_hits(&search[..block.len()]);
            for ((s, occluded), t1) in block.iter().zip(occluded).zip(exits) {
                if occluded {
                    out.push(0, &shadow_result(s, true))?;
                } else if t1 < s.ray.t_max {
                    // The queue filter finds the next chunk (or none, and the segment is
                    // clear).
                    out.push(
                        1,
                        &ShadowItem {
                            ray: Ray {
                                t_enter: t1,
                                ..s.ray
                            },
                            ..*s
                        },
                    )?;
                } else {
                    out.push(0, &shadow_result(s, false))?;
                }
            }
        }
        Ok(())
    }
}

export_kernel!(ShadowTrace);
