//! A third party's plugin: the minimal plugin of kernel-api/README.md, kept as a crate of its
//! own outside the workspace (`tests/fixtures/external-plugin`, depending only on
//! `outcore-kernel-api`), built the way its author would build it and run in a pipeline.

use outcore_runtime::{Engine, Pipeline, RunOptions};
use outcore_tests::{scratch, target_dir, workspace_root, write_json};
use serde_json::json;
use std::process::Command;

#[test]
fn a_plugin_crate_outside_the_workspace_builds_and_runs() {
    let profile_dir = target_dir();
    let profile = profile_dir
        .file_name()
        .unwrap()
        .to_str()
        .unwrap()
        .to_owned();
    let cargo_profile = if profile == "debug" { "dev" } else { &profile };
    let crate_dir = workspace_root().join("tests/fixtures/external-plugin");
    // Its own target directory, as the author's build would have.
    let target = profile_dir.parent().unwrap().join("external-plugin");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = Command::new(cargo)
        .args(["build", "--quiet", "--profile", cargo_profile])
        .arg("--manifest-path")
        .arg(crate_dir.join("Cargo.toml"))
        .arg("--target-dir")
        .arg(&target)
        .status()
        .expect("run cargo build");
    assert!(status.success(), "building the external plugin failed");
    let library = target.join(&profile).join("libdouble.so");
    assert!(library.is_file(), "{} was not built", library.display());

    let dir = scratch("external-plugin");
    let count = 5000u64;
    let pipeline = json!({
        "processors": {"cpu_threads": 2},
        "plugin_path": [profile_dir],
        "kernels": [
            {"name": "src", "plugin": "fixture_relay", "config": {"mode": "source", "count": count, "batch": 100}},
            {"name": "double", "plugin": library},
            {"name": "sink", "plugin": "fixture_relay", "config": {"mode": "sink"}}
        ],
        "edges": [{"from": "src.out", "to": "double"}, {"from": "double.out", "to": "sink"}]
    });
    let path = write_json(&dir, "pipeline.json", &pipeline);
    let report = Engine::build(Pipeline::load(&path, &[]).unwrap())
        .unwrap()
        .run(RunOptions { trace: false })
        .unwrap();
    let sink = &report.stats.to_json()["kernels"]["sink"]["report"];
    assert_eq!(sink["items"], count);
    assert_eq!(
        sink["sum"],
        count * (count - 1),
        "each item doubled: {sink}"
    );
}
