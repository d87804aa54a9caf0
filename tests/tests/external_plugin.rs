//! A third party's plugin: the minimal plugin of kernel-api/README.md, kept as a crate of its
//! own outside the workspace (`tests/fixtures/external-plugin`, depending only on
//! `outcore-kernel-api`), built the way its author would build it and run in a pipeline.

use outcore_runtime::{Engine, Pipeline, RunOptions};
use outcore_tests::{build_into, scratch, target_dir, workspace_root, write_json};
use serde_json::json;

#[test]
fn a_plugin_crate_outside_the_workspace_builds_and_runs() {
    let manifest = workspace_root().join("tests/fixtures/external-plugin/Cargo.toml");
    // Its own target directory, as the author's build would have.
    let library = build_into(
        "external-plugin",
        &["--manifest-path", manifest.to_str().unwrap()],
    )
    .join("libdouble.so");
    assert!(library.is_file(), "{} was not built", library.display());

    let dir = scratch("external-plugin");
    let count = 5000u64;
    let pipeline = json!({
        "processors": {"cpu_threads": 2},
        "plugin_path": [target_dir()],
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
