//! The workspace's shape: the runtime library depends on no application, and the `outcore`
//! command without its `pathtracer` feature builds none of the path tracer yet runs any
//! pipeline (the key-value join, from a build of the runtime, the command and the kv plugins
//! alone).

use outcore_tests::{build_into, scratch, workspace_root};
use std::path::Path;
use std::process::Command;

/// Crates of an application, or libraries only an application's front end needs.
const APPLICATION_CRATES: &[&str] = &[
    "outcore-preprocess",
    "pt-frontend",
    "exr",
    "image",
    "indicatif",
    "mpi",
    "signal-hook",
    "tobj",
    "obvhs",
];

fn is_application(name: &str) -> bool {
    name.starts_with("pt-") || name.starts_with("kv-") || APPLICATION_CRATES.contains(&name)
}

fn cargo() -> Command {
    let mut c = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    c.current_dir(workspace_root());
    c
}

/// The names of the crates `cargo tree` lists for `args` (normal dependencies only).
fn dependency_names(args: &[&str]) -> Vec<String> {
    let out = cargo()
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none"])
        .args(["--format", "{p}"])
        .args(args)
        .output()
        .expect("run cargo tree");
    assert!(
        out.status.success(),
        "cargo tree {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut names: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect();
    names.sort();
    names.dedup();
    names
}

#[test]
fn the_runtime_library_depends_on_no_application() {
    let names = dependency_names(&["-p", "outcore-runtime"]);
    assert!(
        names.iter().any(|n| n == "wgpu"),
        "the tree was read: {names:?}"
    );
    let apps: Vec<&String> = names.iter().filter(|n| is_application(n)).collect();
    assert!(apps.is_empty(), "outcore-runtime depends on {apps:?}");
}

#[test]
fn the_command_without_the_path_tracer_depends_on_none_of_it() {
    let lean = dependency_names(&["-p", "outcore-cli", "--no-default-features"]);
    // The command cancels any pipeline's run on Ctrl-C; the runtime library has no signals.
    let apps: Vec<&String> = lean
        .iter()
        .filter(|n| is_application(n) && *n != "signal-hook")
        .collect();
    assert!(
        apps.is_empty(),
        "outcore-cli without features depends on {apps:?}"
    );
    let full = dependency_names(&["-p", "outcore-cli"]);
    assert!(
        full.iter().any(|n| n == "pt-frontend"),
        "the default command renders: {full:?}"
    );
}

/// Builds the command without the path tracer, and the kv plugins, into a target directory
/// of their own (so the default `outcore` the other tests run is not replaced), with the
/// profile these tests were built with; then joins a small key-value data set with it.
#[test]
fn a_build_without_the_path_tracer_runs_the_key_value_join() {
    let bin = build_into(
        "lean",
        &[
            "-p",
            "outcore-cli",
            "--no-default-features",
            "-p",
            "kv-common",
            "-p",
            "kv-source",
            "-p",
            "kv-lookup",
            "-p",
            "kv-sink",
        ],
    );
    let lean_names = dependency_names(&["-p", "outcore-cli", "--no-default-features"]);
    assert!(!lean_names.iter().any(|n| n.starts_with("pt-")));
    for pt in ["libpt_control.so", "libpt_ray_trace.so"] {
        assert!(
            !bin.join(pt).exists(),
            "{pt} was built into {}",
            bin.display()
        );
    }

    let dir = scratch("lean-kv-join");
    let data = dir.join("data");
    let run = |exe: &Path, args: &[&str]| {
        let out = Command::new(exe)
            .args(args)
            .env("RUST_LOG", "warn")
            .output()
            .expect("run");
        assert!(
            out.status.success(),
            "{} {args:?}: {}",
            exe.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let (keys, key_space) = (50_000u64, 100_000u64);
    run(
        &bin.join("kv-gen"),
        &[
            "--out",
            data.to_str().unwrap(),
            "--key-space",
            &key_space.to_string(),
            "--keys-per-chunk",
            "10000",
        ],
    );
    let pipeline = workspace_root().join("pipelines/examples/kv-join.json");
    let data_set = format!("static_data={}", serde_json::json!(data.to_str().unwrap()));
    let keys_set = format!("kernels.source.config.keys={keys}");
    let stdout = run(
        &bin.join("outcore"),
        &[
            "run",
            pipeline.to_str().unwrap(),
            "--set",
            &data_set,
            "--set",
            &keys_set,
            "--threads",
            "2",
        ],
    );
    let report = stdout
        .lines()
        .find_map(|l| l.strip_prefix("sink: "))
        .unwrap_or_else(|| panic!("no sink report in {stdout:?}"));
    let report: serde_json::Value = serde_json::from_str(report).unwrap();
    let (items, found, sum) = kv_common::expected(1, keys, key_space);
    assert_eq!(report["items"], items);
    assert_eq!(report["found"], found);
    assert_eq!(report["checksum"], format!("{sum:016x}"));
    let help = run(&bin.join("outcore"), &["--help"]);
    assert!(
        help.contains("run") && !help.contains("render"),
        "the lean command has no render: {help}"
    );
}
