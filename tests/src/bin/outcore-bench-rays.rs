//! Ray-kernel throughput: the `pt_ray_trace` kernel's CPU implementation on one core against
//! its GPU implementation on each adapter, on the same random rays through a preprocessed
//! scene, batched by chunk as the engine batches them. Prints one JSON line per processor
//! (median of the repetitions); chunk reads, uploads and shader compilation are warmed up
//! first and not counted.
//!
//! `outcore-bench-rays STATIC_DIR [RAYS] [REPEATS]`

use outcore_tests::twin::Twin;
use pt_common::items::{PathState, Ray, RayItem};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(dir) = args.get(1) else {
        eprintln!("usage: outcore-bench-rays STATIC_DIR [RAYS] [REPEATS]");
        std::process::exit(2);
    };
    let n: u32 = args.get(2).map_or(1 << 20, |s| s.parse().expect("RAYS"));
    let repeats: usize = args.get(3).map_or(3, |s| s.parse().expect("REPEATS"));
    let exe = std::env::current_exe().expect("executable path");
    let plugins = exe.parent().expect("executable directory");
    let static_dir = std::path::Path::new(dir);
    let twin = match Twin::new(plugins, "pt_ray_trace", static_dir, 256 << 20) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("outcore-bench-rays: {e}");
            std::process::exit(1);
        }
    };
    let data = outcore_runtime::static_data::StaticData::open(std::path::Path::new(dir))
        .expect("static data");
    let scene =
        pt_common::scene::Scene::from_application_json(&data.application_json).expect("scene");
    let (lo, hi) = (scene.top.min, scene.top.max);
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let rays: Vec<RayItem> = (0..n)
        .map(|i| {
            let org = [0, 1, 2].map(|a| lo[a] + (hi[a] - lo[a]) * (0.05 + 0.9 * next()));
            let z = 1.0 - 2.0 * next();
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = std::f32::consts::TAU * next();
            RayItem {
                ray: Ray {
                    org,
                    t_enter: 0.0,
                    dir: [r * phi.cos(), r * phi.sin(), z],
                    t_max: f32::INFINITY,
                },
                path: PathState {
                    pixel: i,
                    ..Default::default()
                },
            }
        })
        .collect();
    let queues = twin.queue(bytemuck::cast_slice(&rays));
    // Warm up: chunk reads, uploads and shader compilation are not part of throughput.
    for (&c, items) in &queues {
        twin.cpu(c, &items[..items.len().min(64 * 64)]);
        let _ = twin.gpu(c, &items[..items.len().min(64 * 64)]);
    }
    let time = |f: &dyn Fn()| {
        let mut t: Vec<f64> = (0..repeats)
            .map(|_| {
                let s = Instant::now();
                f();
                s.elapsed().as_secs_f64()
            })
            .collect();
        t.sort_by(f64::total_cmp);
        t[t.len() / 2]
    };
    let cpu = time(&|| {
        for (&c, items) in &queues {
            twin.cpu(c, items);
        }
    });
    let line = |who: &str, secs: f64| {
        println!(
            "{}",
            serde_json::json!({
                "processor": who, "rays": n, "queues": queues.len(),
                "seconds": secs, "rays_per_second": n as f64 / secs
            })
        );
    };
    line("cpu (1 core)", cpu);
    let mut adapter = 0;
    let mut gpu = Some(twin);
    while let Some(twin) = gpu {
        for (&c, items) in &queues {
            let _ = twin.gpu(c, items);
        }
        let cap = twin.gpu.capacity(0).unwrap_or(1) as usize * 64;
        let secs = time(&|| {
            for (&c, items) in &queues {
                for part in items.chunks(cap) {
                    twin.gpu(c, part).expect("GPU execute");
                }
            }
        });
        line(&format!("gpu {adapter}: {}", twin.gpu.name), secs);
        adapter += 1;
        gpu = Twin::on_adapter(plugins, "pt_ray_trace", static_dir, 256 << 20, adapter).ok();
    }
}
