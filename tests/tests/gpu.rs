//! GPU processors: mixed CPU+GPU renders, a device failing mid-frame, and the Mitsuba
//! reference for the GPU image. Each GPU stage's agreement with its CPU twin is tested beside
//! it (`kernels/pt-common/src/*/gpu_agreement.rs`).
//!
//! These run on whatever adapter the machine has; CI installs Mesa's lavapipe (software
//! Vulkan), and with CI=true a missing adapter fails the tests instead of skipping them.

use outcore_runtime::{Engine, Pipeline, RunOptions};
use outcore_tests::twin::require_adapter;
use outcore_tests::{outcore, scratch, target_dir, workspace_root, write_json};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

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
