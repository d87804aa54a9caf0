//! GPU processors: each GPU kernel against its CPU twin on random inputs, mixed CPU+GPU
//! renders, a device failing mid-frame, and the Mitsuba reference for the GPU image.
//!
//! These run on whatever adapter the machine has; CI installs Mesa's lavapipe (software
//! Vulkan), and with CI=true a missing adapter fails the tests instead of skipping them.

use outcore_kernel_api::NO_STATIC_DATA;
use outcore_runtime::{Engine, Pipeline, RunOptions};
use outcore_tests::twin::{require_adapter, Twin};
use outcore_tests::{outcore, scratch, target_dir, workspace_root, write_json};
use pt_common::items::{ControlMsg, HitItem, PathState, Ray, RayItem, ShadowItem};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A small deterministic generator (the tests need no statistical quality).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
    fn dir(&mut self) -> [f32; 3] {
        let z = 1.0 - 2.0 * self.next();
        let r = (1.0 - z * z).max(0.0).sqrt();
        let phi = std::f32::consts::TAU * self.next();
        [r * phi.cos(), r * phi.sin(), z]
    }
    fn point(&mut self) -> [f32; 3] {
        // Inside the Cornell box (0..556 on each axis), a little margin off the walls.
        [
            5.0 + 546.0 * self.next(),
            5.0 + 540.0 * self.next(),
            5.0 + 550.0 * self.next(),
        ]
    }
}

/// The Cornell box with the bundled bunny (glossy, Ashikhmin-Shirley), in small chunks so
/// that rays cross several.
fn scene(dir: &Path) -> PathBuf {
    outcore_preprocess::assets::write_cornell(dir).unwrap();
    std::fs::write(dir.join("bunny.obj"), outcore_preprocess::assets::BUNNY_OBJ).unwrap();
    let scene = serde_json::json!({
        "camera": {"eye": [278, 273, -800], "target": [278, 273, 0], "up": [0, 1, 0], "fov_y_deg": 39.3, "width": 64, "height": 64},
        "models": [
            {"obj": "cornell.obj"},
            {"obj": "bunny.obj", "transform": {"translate": [300, -30, 250], "scale": 1800},
             "material": {"kd": [0.3, 0.35, 0.5], "ks": [0.4, 0.4, 0.4], "nu": 80, "nv": 10}}
        ]
    });
    let p = dir.join("scene.json");
    std::fs::write(&p, scene.to_string()).unwrap();
    let out = dir.join("static");
    let o = outcore(&[
        "preprocess",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--chunk-mb",
        "0.1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

fn close3(a: [f32; 3], b: [f32; 3], tol: f32) -> bool {
    (0..3).all(|i| close(a[i], b[i], tol))
}

/// Items of one port, keyed by the id the test stored in them.
fn keyed<T: bytemuck::Pod>(bytes: &[u8], id: impl Fn(&T) -> u32) -> HashMap<u32, T> {
    bytemuck::pod_collect_to_vec::<u8, T>(bytes)
        .into_iter()
        .map(|t| (id(&t), t))
        .collect()
}

/// Fraction of ids on which the two sides disagree about the port an item went to: rays
/// that graze an edge may fall either way under different rounding, nothing else may.
const MAX_DISAGREEMENT: f64 = 0.002;

#[test]
fn gpu_ray_trace_matches_its_cpu_twin_on_random_rays() {
    if !require_adapter("gpu_ray_trace_matches_its_cpu_twin_on_random_rays") {
        return;
    }
    let dir = scratch("gpu-twin-rays");
    let twin = Twin::new(&target_dir(), "pt_ray_trace", &scene(&dir), 64 << 20).unwrap();
    let mut rng = Lcg(7);
    let rays: Vec<RayItem> = (0..30_000u32)
        .map(|i| {
            // A tenth start outside the scene pointing away from it: no chunk at all.
            let outside = i % 10 == 0;
            let org = if outside {
                [-5000.0, 0.0, 0.0]
            } else {
                rng.point()
            };
            let dir = if outside { [-1.0, 0.0, 0.0] } else { rng.dir() };
            RayItem {
                ray: Ray {
                    org,
                    t_enter: 0.0,
                    dir,
                    t_max: f32::INFINITY,
                },
                path: PathState {
                    pixel: i,
                    sample: 3,
                    depth: 2,
                    flags: 0,
                    throughput: [0.5, 0.25, 1.0],
                    bsdf_pdf: 0.3,
                },
            }
        })
        .collect();
    let queues = twin.queue(bytemuck::cast_slice(&rays));
    assert!(queues.len() > 3, "rays should reach several chunks");
    assert!(queues.contains_key(&NO_STATIC_DATA));
    let (mut total, mut disagree, mut hits) = (0usize, 0usize, 0usize);
    for (&chunk, items) in &queues {
        let cpu = twin.cpu(chunk, items);
        let gpu = twin.gpu(chunk, items).unwrap();
        let n = items.len() / 64;
        total += n;
        let ch = keyed::<HitItem>(&cpu[0], |h| h.path.pixel);
        let gh = keyed::<HitItem>(&gpu[0], |h| h.path.pixel);
        let cc = keyed::<RayItem>(&cpu[1], |r| r.path.pixel);
        let gc = keyed::<RayItem>(&gpu[1], |r| r.path.pixel);
        let ce = keyed::<ControlMsg>(&cpu[2], |m| m.next.path.pixel);
        let ge = keyed::<ControlMsg>(&gpu[2], |m| m.next.path.pixel);
        assert_eq!(ch.len() + cc.len() + ce.len(), n);
        assert_eq!(
            gh.len() + gc.len() + ge.len(),
            n,
            "chunk {chunk}: one output per ray"
        );
        for (id, c) in &ch {
            let Some(g) = gh.get(id) else {
                disagree += 1;
                continue;
            };
            hits += 1;
            assert_eq!(c.path, g.path);
            assert_eq!(c.material, g.material, "ray {id}");
            assert_eq!(c.reserved4, g.reserved4, "ray {id}");
            assert_eq!((c.ray.org, c.ray.dir), (g.ray.org, g.ray.dir));
            assert!(
                close(c.ray.t_max, g.ray.t_max, 1e-4),
                "ray {id}: t {c:?} {g:?}"
            );
            assert!(
                close3(c.ng, g.ng, 1e-4),
                "ray {id}: ng {:?} {:?}",
                c.ng,
                g.ng
            );
            assert!(
                close3(c.ns, g.ns, 1e-3),
                "ray {id}: ns {:?} {:?}",
                c.ns,
                g.ns
            );
            assert!(close(c.uv[0], g.uv[0], 1e-3) && close(c.uv[1], g.uv[1], 1e-3));
            assert!(close3(c.tangent, g.tangent, 1e-3), "ray {id}: tangent");
            assert_eq!(
                (g.flags, g.reserved, g.reserved2, g.reserved3),
                (0, 0, 0, 0)
            );
        }
        for (id, c) in &cc {
            match gc.get(id) {
                Some(g) => {
                    assert_eq!(c.path, g.path);
                    assert!(close(c.ray.t_enter, g.ray.t_enter, 1e-5), "ray {id}");
                }
                None => disagree += 1,
            }
        }
        for (id, c) in &ce {
            match ge.get(id) {
                Some(g) => assert_eq!(bytemuck::bytes_of(c), bytemuck::bytes_of(g), "ray {id}"),
                None => disagree += 1,
            }
        }
    }
    assert_eq!(total, rays.len());
    assert!(hits > 10_000, "only {hits} hits compared");
    assert!(
        (disagree as f64) <= MAX_DISAGREEMENT * total as f64,
        "{disagree} of {total} rays went to another port on the GPU"
    );
}

#[test]
fn gpu_shadow_trace_matches_its_cpu_twin_on_random_segments() {
    if !require_adapter("gpu_shadow_trace_matches_its_cpu_twin_on_random_segments") {
        return;
    }
    let dir = scratch("gpu-twin-shadow");
    let twin = Twin::new(&target_dir(), "pt_shadow_trace", &scene(&dir), 64 << 20).unwrap();
    let mut rng = Lcg(11);
    let segments: Vec<ShadowItem> = (0..30_000u32)
        .map(|i| {
            let (a, b) = (rng.point(), rng.point());
            let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            ShadowItem {
                ray: Ray {
                    org: a,
                    t_enter: 0.0,
                    dir: [d[0] / len, d[1] / len, d[2] / len],
                    t_max: len * 0.999,
                },
                contribution: [1.0, 0.5, 0.25],
                pixel: i,
                sample: 1,
                depth: 2,
                reserved: [0; 2],
            }
        })
        .collect();
    let queues = twin.queue(bytemuck::cast_slice(&segments));
    let (mut total, mut disagree, mut occluded) = (0usize, 0usize, 0usize);
    for (&chunk, items) in &queues {
        let cpu = twin.cpu(chunk, items);
        let gpu = twin.gpu(chunk, items).unwrap();
        total += items.len() / 64;
        let cr = keyed::<ControlMsg>(&cpu[0], |m| m.next.path.pixel);
        let gr = keyed::<ControlMsg>(&gpu[0], |m| m.next.path.pixel);
        let cc = keyed::<ShadowItem>(&cpu[1], |s| s.pixel);
        let gc = keyed::<ShadowItem>(&gpu[1], |s| s.pixel);
        for (id, c) in &cr {
            match gr.get(id) {
                Some(g) => {
                    occluded += usize::from(c.kind == pt_common::items::MSG_OCCLUDED);
                    if bytemuck::bytes_of(c) != bytemuck::bytes_of(g) {
                        disagree += 1;
                    }
                }
                None => disagree += 1,
            }
        }
        for (id, c) in &cc {
            match gc.get(id) {
                Some(g) => assert!(close(c.ray.t_enter, g.ray.t_enter, 1e-5), "segment {id}"),
                None => disagree += 1,
            }
        }
    }
    assert_eq!(total, segments.len());
    assert!(
        occluded > 1000,
        "only {occluded} occluded segments compared"
    );
    assert!(
        (disagree as f64) <= MAX_DISAGREEMENT * total as f64,
        "{disagree} of {total} segments differ on the GPU"
    );
}

/// Hits on the twin scene, with varied path states: the CPU ray tracer's output for random
/// rays, a quarter of them carrying a texture albedo.
fn random_hits(dir: &Path, static_dir: &Path) -> Vec<HitItem> {
    let _ = dir;
    let tracer = Twin::new(&target_dir(), "pt_ray_trace", static_dir, 16 << 20).unwrap();
    let mut rng = Lcg(23);
    let rays: Vec<RayItem> = (0..20_000u32)
        .map(|i| RayItem {
            ray: Ray {
                org: rng.point(),
                t_enter: 0.0,
                dir: rng.dir(),
                t_max: f32::INFINITY,
            },
            path: PathState {
                pixel: i,
                sample: i % 7,
                depth: 1 + i % 8,
                flags: 0,
                throughput: [rng.next(), rng.next(), rng.next()],
                bsdf_pdf: if i % 3 == 0 { 0.0 } else { 0.1 + rng.next() },
            },
        })
        .collect();
    let mut hits = Vec::new();
    for (&chunk, items) in &tracer.queue(bytemuck::cast_slice(&rays)) {
        if chunk != NO_STATIC_DATA {
            hits.extend(bytemuck::pod_collect_to_vec::<u8, HitItem>(
                &tracer.cpu(chunk, items)[0],
            ));
        }
    }
    for (i, h) in hits.iter_mut().enumerate() {
        if i % 4 == 0 {
            h.flags = pt_common::items::HIT_ALBEDO_SET;
            h.albedo = [rng.next(), rng.next(), rng.next()];
        }
    }
    hits
}

fn close_msg(c: &ControlMsg, g: &ControlMsg, tol: f32) -> bool {
    c.kind == g.kind
        && c.flags == g.flags
        && close3(c.contribution, g.contribution, tol)
        && c.next.path.pixel == g.next.path.pixel
        && c.next.path.sample == g.next.path.sample
        && c.next.path.depth == g.next.path.depth
        && close3(c.next.path.throughput, g.next.path.throughput, tol)
        && close(c.next.path.bsdf_pdf, g.next.path.bsdf_pdf, tol)
        && close3(c.next.ray.org, g.next.ray.org, tol)
        && close3(c.next.ray.dir, g.next.ray.dir, tol)
        && (c.next.ray.t_max == g.next.ray.t_max)
}

#[test]
fn gpu_shading_and_light_sampling_match_their_cpu_twins_on_random_hits() {
    if !require_adapter("gpu_shading_and_light_sampling_match_their_cpu_twins_on_random_hits") {
        return;
    }
    let dir = scratch("gpu-twin-shading");
    let static_dir = scene(&dir);
    let hits = random_hits(&dir, &static_dir);
    assert!(hits.len() > 10_000, "{} hits", hits.len());
    let bytes: &[u8] = bytemuck::cast_slice(&hits);
    // Tolerance: transcendental functions (sin, cos, tan, atan, pow) differ in the last bits
    // between the CPU's libm and a GPU's; a direction off by 1e-3 changes nothing visible.
    let tol = 2e-3;

    let shade = Twin::new(&target_dir(), "pt_shade", &static_dir, 64 << 20).unwrap();
    let (mut total, mut off, mut continued) = (0usize, 0usize, 0usize);
    for (&chunk, items) in &shade.queue(bytes) {
        let cpu = shade.cpu(chunk, items);
        let gpu = shade.gpu(chunk, items).unwrap();
        let cr = keyed::<ControlMsg>(&cpu[0], |m| m.next.path.pixel);
        let gr = keyed::<ControlMsg>(&gpu[0], |m| m.next.path.pixel);
        assert_eq!(cr.len(), items.len() / 144);
        assert_eq!(gr.len(), cr.len(), "one result per hit");
        assert_eq!(
            cpu[1], gpu[1],
            "the same hits ask for a light sample, unchanged"
        );
        for (id, c) in &cr {
            total += 1;
            continued += usize::from(c.flags & pt_common::items::MSG_CONTINUE != 0);
            if !close_msg(c, &gr[id], tol) {
                off += 1;
            }
        }
    }
    assert!(continued > 5_000, "only {continued} continuations compared");
    assert!(
        off as f64 <= 0.002 * total as f64,
        "{off} of {total} shading results differ"
    );

    let lights = Twin::new(&target_dir(), "pt_light_sample", &static_dir, 64 << 20).unwrap();
    let (mut total, mut off, mut shadows) = (0usize, 0usize, 0usize);
    for (&chunk, items) in &lights.queue(bytes) {
        assert_ne!(chunk, NO_STATIC_DATA, "the scene has lights");
        let cpu = lights.cpu(chunk, items);
        let gpu = lights.gpu(chunk, items).unwrap();
        let cs = keyed::<ShadowItem>(&cpu[0], |s| s.pixel);
        let gs = keyed::<ShadowItem>(&gpu[0], |s| s.pixel);
        let co = keyed::<ControlMsg>(&cpu[1], |m| m.next.path.pixel);
        let go = keyed::<ControlMsg>(&gpu[1], |m| m.next.path.pixel);
        for (id, c) in &cs {
            total += 1;
            shadows += 1;
            let same = gs.get(id).is_some_and(|g| {
                close3(c.ray.org, g.ray.org, tol)
                    && close3(c.ray.dir, g.ray.dir, tol)
                    && close(c.ray.t_max, g.ray.t_max, tol)
                    && close3(c.contribution, g.contribution, tol)
                    && (c.pixel, c.sample, c.depth) == (g.pixel, g.sample, g.depth)
            });
            off += usize::from(!same);
        }
        for (id, c) in &co {
            total += 1;
            let same = go
                .get(id)
                .is_some_and(|g| bytemuck::bytes_of(c) == bytemuck::bytes_of(g));
            off += usize::from(!same);
        }
    }
    assert!(shadows > 5_000, "only {shadows} shadow rays compared");
    assert!(
        off as f64 <= 0.002 * total as f64,
        "{off} of {total} light samples differ"
    );
}

fn run(pipeline: Value, dir: &Path) -> outcore_runtime::Result<outcore_runtime::RunReport> {
    let mut pipeline = pipeline;
    pipeline["plugin_path"] = json!([target_dir()]);
    let path = write_json(dir, "pipeline.json", &pipeline);
    Engine::build(Pipeline::load(&path, &[])?)?.run(RunOptions { trace: true })
}

/// Source (CPU) -> relay (GPU, or both) -> sink (CPU), on one GPU.
fn gpu_chain(relay_processors: &str, fault_after: Option<u64>) -> Value {
    json!({
        "processors": {"cpu_threads": 1, "gpus": 1, "gpu_fault_after_tasks": fault_after},
        "kernels": [
            {"name": "src", "plugin": "fixture_relay", "config": {"mode": "source", "count": 20000, "batch": 500}},
            {"name": "relay", "plugin": "fixture_relay", "config": {"mode": "relay", "processors": "both", "sleep_us": 5000, "max_batch": 500},
             "processors": relay_processors},
            {"name": "sink", "plugin": "fixture_relay", "config": {"mode": "sink"}}
        ],
        "edges": [{"from": "src.out", "to": "relay"}, {"from": "relay.out", "to": "sink"}]
    })
}

#[test]
fn a_gpu_kernel_carries_every_item_and_a_failing_gpu_hands_its_work_to_the_cpus() {
    if !require_adapter(
        "a_gpu_kernel_carries_every_item_and_a_failing_gpu_hands_its_work_to_the_cpus",
    ) {
        return;
    }
    let dir = scratch("gpu-chain");
    let expected_sum: u64 = (0..20000u64).sum();
    // GPU only: every item crosses the device and comes back compacted.
    let r = run(gpu_chain("gpu", None), &dir).unwrap();
    let sink = &r.stats.to_json()["kernels"]["sink"]["report"];
    assert_eq!(
        (sink["items"].as_u64(), sink["sum"].as_u64()),
        (Some(20000), Some(expected_sum))
    );
    let relay = &r.stats.to_json()["kernels"]["relay"];
    assert_eq!(relay["gpu"]["items_in"], 20000, "{relay}");
    assert_eq!(relay["cpu"]["tasks"], 0, "{relay}");
    let gpu = &r.stats.to_json()["processors"]["gpu"][0];
    assert!(
        gpu["readback_bytes"].as_u64().unwrap() >= 20000 * 8,
        "{gpu}"
    );
    let trace = r.trace.unwrap().to_string();
    assert!(trace.contains("gpu 0: "), "the trace has a GPU track");
    assert!(
        trace.contains("upload items") && trace.contains("readback"),
        "uploads and readbacks are on the trace"
    );

    // Both kinds, and the device fails at its third task: its items go back to the queues,
    // the CPU threads finish, nothing is lost or counted twice.
    let r = run(gpu_chain("both", Some(2)), &dir).unwrap();
    let sink = &r.stats.to_json()["kernels"]["sink"]["report"];
    assert_eq!(
        (sink["items"].as_u64(), sink["sum"].as_u64()),
        (Some(20000), Some(expected_sum))
    );
    let gpu = &r.stats.to_json()["processors"]["gpu"][0];
    assert_eq!(
        (gpu["failed"].as_bool(), gpu["requeued_tasks"].as_u64()),
        (Some(true), Some(1)),
        "{gpu}"
    );
    assert!(
        r.stats.to_json()["kernels"]["relay"]["cpu"]["tasks"]
            .as_u64()
            .unwrap()
            > 0
    );

    // GPU only and the device fails: nothing else can run the kernel, so the run fails.
    let e = run(gpu_chain("gpu", Some(1)), &dir)
        .err()
        .expect("no processor left")
        .to_string();
    assert!(e.contains("every GPU processor failed"), "{e}");
}

fn render(dir: &Path, name: &str, spp: u32, extra: &[&str]) -> (PathBuf, Value) {
    let exr = dir.join(format!("{name}.exr"));
    let stats = dir.join(format!("{name}.json"));
    let spp = spp.to_string();
    let mut args = vec![
        "render",
        "--spp",
        &spp,
        "--seed",
        "3",
        "--threads",
        "2",
        "--out",
        exr.to_str().unwrap(),
        "--stats",
        stats.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = outcore(&args);
    assert!(
        o.status.success(),
        "outcore {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let stats: Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    (exr, stats)
}

/// The stated GPU-vs-CPU tolerance: the two images differ only where float rounding sent a
/// path another way, so at most 1 % of the pixel values may differ by more than 1e-3
/// (relative), and the image means agree within 0.1 %.
fn assert_close_images(a: &Path, b: &Path) {
    let (a, b) = (
        outcore_tests::compare::read_exr(a).unwrap(),
        outcore_tests::compare::read_exr(b).unwrap(),
    );
    assert_eq!(a.data.len(), b.data.len());
    let off = a
        .data
        .iter()
        .zip(&b.data)
        .filter(|(x, y)| (*x - *y).abs() > 1e-3 * (1.0 + x.abs().max(y.abs())))
        .count();
    assert!(
        off as f64 <= 0.01 * a.data.len() as f64,
        "{off} of {} values differ beyond the tolerance",
        a.data.len()
    );
    let (ma, mb): (f64, f64) = (
        a.data.iter().map(|&v| v as f64).sum(),
        b.data.iter().map(|&v| v as f64).sum(),
    );
    assert!((ma / mb - 1.0).abs() < 1e-3, "means {ma} vs {mb}");
}

#[test]
fn a_mixed_render_uses_both_kinds_and_matches_the_cpu_image() {
    if !require_adapter("a_mixed_render_uses_both_kinds_and_matches_the_cpu_image") {
        return;
    }
    let dir = scratch("gpu-mixed");
    let (cpu, _) = render(&dir, "cpu", 4, &["--gpus", "0"]);
    let (mixed, stats) = render(&dir, "mixed", 4, &["--gpus", "1"]);
    let traced = |kind: &str| {
        stats["kernels"]["ray_trace"][kind]["tasks"]
            .as_u64()
            .unwrap()
    };
    assert!(
        traced("cpu") > 0 && traced("gpu") > 0,
        "ray tracing ran on one kind only"
    );
    let gpu_picks: u64 = stats["scheduler"]["gpu"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert!(gpu_picks > 0, "no GPU scheduler picks recorded");
    assert_eq!(stats["processors"]["gpus"], 1);
    assert_close_images(&cpu, &mixed);

    // The device fails at its fourth task: the CPU threads finish the same frame.
    let (faulted, stats) = render(
        &dir,
        "faulted",
        4,
        &["--gpus", "1", "--set", "processors.gpu_fault_after_tasks=3"],
    );
    let gpu = &stats["processors"]["gpu"][0];
    assert_eq!(gpu["failed"], true, "{gpu}");
    assert_close_images(&cpu, &faulted);
}

/// The Mitsuba reference check of the render tests, with every stage that has a GPU
/// implementation (ray and shadow tracing, shading, light sampling) on the GPU only; and the
/// same image against the CPU-only one, per pixel.
#[test]
fn the_gpu_image_matches_the_mitsuba_reference() {
    if !require_adapter("the_gpu_image_matches_the_mitsuba_reference") {
        return;
    }
    let refs = workspace_root().join("../shared/peers/mitsuba");
    let dir = scratch("gpu-mitsuba");
    let (exr, stats) = render(
        &dir,
        "gpu",
        32,
        &[
            "--gpus",
            "1",
            "--set",
            "kernels.ray_trace.processors=gpu",
            "--set",
            "kernels.shadow_trace.processors=gpu",
            "--set",
            "kernels.shade.processors=gpu",
            "--set",
            "kernels.light_sample.processors=gpu",
        ],
    );
    for k in ["ray_trace", "shadow_trace", "shade", "light_sample"] {
        assert_eq!(stats["kernels"][k]["cpu"]["tasks"], 0, "{k} ran on a CPU");
        assert!(
            stats["kernels"][k]["gpu"]["tasks"].as_u64().unwrap() > 0,
            "{k}"
        );
    }
    // Per pixel, the GPU-only image is the CPU-only one up to float rounding.
    let (cpu, _) = render(&dir, "cpu", 32, &["--gpus", "0"]);
    assert_close_images(&cpu, &exr);
    let read = outcore_tests::compare::read_exr;
    let m = outcore_tests::compare::compare(
        &read(&exr).unwrap(),
        &read(&refs.join("reference_4096spp.exr")).unwrap(),
        Some(&read(&refs.join("reference_4096spp_var.exr")).unwrap()),
    )
    .unwrap();
    // The bound of render.rs's CPU test: twice Mitsuba's own error at 32 spp.
    let bound = 2.0 * 0.002498 * 64.0 / 32.0;
    assert!(
        m.rel_mse_corrected <= bound,
        "corrected relMSE {} > {bound}",
        m.rel_mse_corrected
    );
    for (c, e) in m.mean_ratio_error.iter().enumerate() {
        assert!(e.abs() < 0.01, "channel {c} mean off by {:.3} %", e * 100.0);
    }
}

#[test]
fn without_an_adapter_auto_renders_on_the_cpu_and_a_count_is_an_error() {
    let dir = scratch("gpu-none");
    let exr = dir.join("none.exr");
    let run = |gpus: &str| {
        std::process::Command::new(outcore_tests::outcore_bin())
            .args(["render", "--spp", "1", "--gpus", gpus, "--force", "--out"])
            .arg(&exr)
            .env("OUTCORE_CACHE", dir.join("cache"))
            .env("RUST_LOG", "warn")
            // An ICD list naming no driver: the Vulkan loader finds no adapter.
            .env("VK_DRIVER_FILES", dir.join("no-such-icd.json"))
            .env("VK_ICD_FILENAMES", dir.join("no-such-icd.json"))
            .output()
            .unwrap()
    };
    let o = run("auto");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert_eq!(
        err.matches("no GPU adapter found").count(),
        1,
        "one clear line: {err}"
    );
    assert!(exr.is_file());
    let o = run("1");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("1 GPUs requested, but 0 Vulkan adapters were found"),
        "{err}"
    );
}

/// The GPU kernel of kernel-api/README.md, run as written: doubled values come back in order, and the
/// items it does not emit are compacted away.
#[test]
fn the_documented_gpu_kernel_runs_and_its_outputs_are_compacted_in_order() {
    if !require_adapter("the_documented_gpu_kernel_runs_and_its_outputs_are_compacted_in_order") {
        return;
    }
    use outcore_kernel_api::{GpuKernel, KernelSpec};
    use outcore_runtime::gpu::{self, ChunkArg, GpuCount, GpuSettings};
    let doc = std::fs::read_to_string(workspace_root().join("kernel-api/README.md")).unwrap();
    let start = doc
        .find("const DOUBLE_WGSL: &str = \"")
        .expect("example in kernel-api/README.md")
        + 27;
    let wgsl = &doc[start..start + doc[start..].find("\";").unwrap()];
    let spec = KernelSpec::new(4).port("out", 4).gpu(
        GpuKernel {
            wgsl: wgsl.into(),
            params: Vec::new(),
            max_outputs: vec![1],
            workgroup_size: 64,
        },
        1,
        0,
    );
    let settings = GpuSettings {
        count: GpuCount::Exactly(1),
        cache_bytes: 1 << 20,
        transient_bytes: 16 << 20,
        scratch_bytes: 4 << 20,
        fault_after_tasks: None,
    };
    let g = gpu::open(&settings, &[("double", &spec)])
        .unwrap()
        .pop()
        .unwrap();
    let cache = outcore_runtime::cache::Cache::new(
        std::sync::Arc::new(outcore_runtime::static_data::StaticData::empty()),
        1 << 20,
    )
    .unwrap();
    // Sizes around the compaction block (256 slots) and past many blocks.
    for n in [1u32, 255, 256, 257, 100_000] {
        let items: Vec<u32> = (0..n).map(|i| if i % 3 == 0 { 0 } else { i }).collect();
        let out = g
            .execute(
                0,
                ChunkArg::None,
                &cache,
                bytemuck::cast_slice(&items),
                n as u64,
            )
            .unwrap();
        let want: Vec<u32> = items.iter().filter(|&&v| v != 0).map(|v| v * 2).collect();
        assert_eq!(
            bytemuck::pod_collect_to_vec::<u8, u32>(&out.ports[0]),
            want,
            "n = {n}"
        );
    }
}

/// A successful run prints no errors: Mesa's Vulkan driver (through libwayland) complains on
/// standard error when XDG_RUNTIME_DIR is unset, as it is in many containers, so `outcore`
/// gives itself a private runtime directory when it has none.
#[test]
fn a_run_without_a_runtime_directory_prints_no_errors() {
    if !require_adapter("a_run_without_a_runtime_directory_prints_no_errors") {
        return;
    }
    let dir = scratch("gpu-no-runtime-dir");
    let exr = dir.join("x.exr");
    let out = std::process::Command::new(outcore_tests::outcore_bin())
        .args([
            "render",
            "--spp",
            "1",
            "--threads",
            "2",
            "--out",
            exr.to_str().unwrap(),
        ])
        .env_remove("XDG_RUNTIME_DIR")
        .env("RUST_LOG", "warn")
        .env(
            "OUTCORE_CACHE",
            std::env::temp_dir().join(format!("outcore-test-cache-{}", std::process::id())),
        )
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        !err.contains("error"),
        "a successful run printed an error: {err}"
    );
}
