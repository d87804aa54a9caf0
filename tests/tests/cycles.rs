//! Cycles in a pipeline's graph: one through which items can multiply is warned of when the
//! engine is built, and running it fails with a clear message at the run's bound on
//! transient data (in RAM, or in the spill file) instead of growing until the process is
//! killed; a cycle that passes items on one for one circulates in bounded memory until it
//! is cancelled (`outcore run` on Ctrl-C); a kernel that makes more items than it declares
//! fails naming its port; the path tracer's cycles are not warned of.

use outcore_runtime::{Engine, Pipeline, RunOptions};
use outcore_tests::{outcore_bin, scratch, target_dir, workspace_root, write_json};
use serde_json::{json, Value};
use std::path::Path;
use std::time::{Duration, Instant};

fn build(mut pipeline: Value, dir: &Path) -> Engine {
    pipeline["plugin_path"] = json!([target_dir()]);
    let path = write_json(dir, "pipeline.json", &pipeline);
    Engine::build(Pipeline::load(&path, &[]).unwrap()).unwrap()
}

/// The error the run ends with; it must end with one.
fn run_error(engine: &Engine) -> String {
    match engine.run(RunOptions::default()) {
        Ok(_) => panic!("the run finished"),
        Err(e) => e.to_string(),
    }
}

/// A source feeding `r`, whose output goes back to itself, `fanout` copies per item.
fn self_loop(relay: Value, pools: Value) -> Value {
    json!({
        "processors": {"cpu_threads": 2, "gpus": 0},
        "pools": pools,
        "kernels": [
            {"name": "src", "plugin": "fixture_relay", "config": {"mode": "source", "count": 1000, "batch": 100}},
            {"name": "r", "plugin": "fixture_relay", "config": relay}
        ],
        "edges": [{"from": "src.out", "to": "r"}, {"from": "r.out", "to": "r"}]
    })
}

#[test]
fn a_fan_out_self_loop_is_warned_of_and_stops_at_the_transient_bound() {
    let dir = scratch("cycles-fanout");
    for relay in [
        json!({"mode": "relay", "fanout": 2}),
        json!({"mode": "relay", "fanout": 2, "undeclared": true}),
    ] {
        let engine = build(
            self_loop(relay.clone(), json!({"transient_bytes": 4 << 20})),
            &dir,
        );
        let warnings = engine.warnings().join("\n");
        assert!(
            warnings.contains("\"r.out\"") && warnings.contains("r -> r"),
            "{relay}: {warnings:?}"
        );
        assert_eq!(engine.transient_limit_bytes(), 16 << 20);
        let started = Instant::now();
        let e = run_error(&engine);
        assert!(
            e.contains("pools.transient_bytes")
                && e.contains("faster than it consumes them")
                && e.contains("r -> r"),
            "{e}"
        );
        assert!(started.elapsed() < Duration::from_secs(60));
    }
}

#[test]
fn with_spilling_the_spill_file_is_bounded_too() {
    let dir = scratch("cycles-spill");
    let engine = build(
        self_loop(
            json!({"mode": "relay", "fanout": 2}),
            json!({"transient_bytes": 64 << 20, "spill_above_bytes": 1 << 20,
                   "spill_max_bytes": 8 << 20, "spill_dir": dir.to_str().unwrap()}),
        ),
        &dir,
    );
    let e = run_error(&engine);
    assert!(
        e.contains("pools.spill_max_bytes") && e.contains("the spill file would pass 8 MiB"),
        "{e}"
    );
}

/// A source feeding `a`, and `a` and `b` passing every item to each other, one for one.
fn relay_cycle() -> Value {
    json!({
        "processors": {"cpu_threads": 2, "gpus": 0},
        "pools": {"transient_bytes": 4 << 20},
        "kernels": [
            {"name": "src", "plugin": "fixture_relay", "config": {"mode": "source", "count": 100000, "batch": 1000}},
            {"name": "a", "plugin": "fixture_relay", "config": {"mode": "relay"}},
            {"name": "b", "plugin": "fixture_relay", "config": {"mode": "relay"}}
        ],
        "edges": [{"from": "src.out", "to": "a"}, {"from": "a.out", "to": "b"}, {"from": "b.out", "to": "a"}]
    })
}

#[test]
fn a_relay_cycle_circulates_in_bounded_memory_until_cancelled() {
    let dir = scratch("cycles-relay");
    let engine = build(relay_cycle(), &dir);
    assert!(engine.warnings().is_empty(), "{:?}", engine.warnings());
    let cancel = engine.canceller();
    let report = std::thread::scope(|s| {
        s.spawn(|| {
            std::thread::sleep(Duration::from_millis(1500));
            cancel.store(true, std::sync::atomic::Ordering::Relaxed);
        });
        engine.run(RunOptions::default()).unwrap()
    });
    assert!(report.cancelled);
    let moved = report.stats.kernels["a"].report["items"].as_u64().unwrap();
    assert!(moved > 100000, "the items went round ({moved} through a)");
    // The source pauses at half the pool; what circulates stays within the budget.
    let pool = &report.stats.pool;
    assert!(
        pool.peak_in_use_bytes <= pool.capacity_bytes,
        "peak {} of {}",
        pool.peak_in_use_bytes,
        pool.capacity_bytes
    );
}

#[test]
fn outcore_run_is_cancelled_by_ctrl_c() {
    let dir = scratch("cycles-sigint");
    let mut pipeline = relay_cycle();
    pipeline["plugin_path"] = json!([target_dir()]);
    let path = write_json(&dir, "pipeline.json", &pipeline);
    let child = std::process::Command::new(outcore_bin())
        .args(["run", path.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    let kill = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted: the run was cancelled"), "{err}");
    // Every kernel's finish ran: their reports are printed.
    let reports = String::from_utf8_lossy(&out.stdout);
    assert!(
        reports.contains("a: ") && reports.contains("b: "),
        "{reports}"
    );
}

#[test]
fn a_kernel_that_makes_more_than_it_declares_fails_naming_the_port() {
    let dir = scratch("cycles-declared");
    let engine = build(
        json!({
            "processors": {"cpu_threads": 1, "gpus": 0},
            "kernels": [
                {"name": "src", "plugin": "fixture_relay", "config": {"mode": "source", "count": 100, "batch": 10}},
                {"name": "r", "plugin": "fixture_relay", "config": {"mode": "relay", "fanout": 2, "declared_fanout": 1}},
                {"name": "sink", "plugin": "fixture_relay", "config": {"mode": "sink"}}
            ],
            "edges": [{"from": "src.out", "to": "r"}, {"from": "r.out", "to": "sink"}]
        }),
        &dir,
    );
    assert!(
        engine.warnings().is_empty(),
        "no cycle: {:?}",
        engine.warnings()
    );
    let e = run_error(&engine);
    assert!(
        e.contains("kernel \"r\"")
            && e.contains("on port \"out\"")
            && e.contains("more than the 1 per input item it declares"),
        "{e}"
    );
}

#[test]
fn the_path_tracer_s_cycles_are_not_warned_of() {
    let dir = scratch("cycles-pathtracer");
    let scene = outcore_preprocess::assets::write_cornell(&dir).unwrap();
    let data = dir.join("static");
    outcore_preprocess::preprocess(&scene, &data, &Default::default(), &|_, _, _| {}).unwrap();
    let text = std::fs::read_to_string(workspace_root().join("pipelines/pathtracer.json")).unwrap();
    let mut pipeline: Value = serde_json::from_str(&text).unwrap();
    pipeline["static_data"] = json!(data);
    pipeline["processors"] = json!({"cpu_threads": 1, "gpus": 0});
    let engine = build(pipeline, &dir);
    assert!(engine.warnings().is_empty(), "{:?}", engine.warnings());
}
