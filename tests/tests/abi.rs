//! The kernel ABI at the boundary: version refusal, and panics or errors in every entry point
//! leaving the host alive with a clear error and a non-zero exit code.

use outcore_tests::{outcore, scratch, write_json};
use serde_json::json;

fn faulty_pipeline(
    dir: &std::path::Path,
    config: serde_json::Value,
    on_error: &str,
) -> std::path::PathBuf {
    write_json(
        dir,
        "faulty.json",
        &json!({
            "processors": {"cpu_threads": 2},
            "kernels": [{"name": "faulty", "plugin": "fixture_panic", "config": config, "on_error": on_error}],
            "edges": [{"from": "faulty.out", "to": "faulty"}],
        }),
    )
}

#[test]
fn a_plugin_of_another_abi_version_is_refused_naming_file_and_versions() {
    let dir = scratch("abi-version");
    let p = write_json(
        &dir,
        "p.json",
        &json!({"kernels": [{"name": "k", "plugin": "fixture_abi_mismatch"}], "edges": []}),
    );
    let out = outcore(&["run", p.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let v = outcore_kernel_api::ABI_VERSION;
    assert!(err.contains("libfixture_abi_mismatch"), "{err}");
    assert!(
        err.contains(&format!("ABI version {}", v + 1))
            && err.contains(&format!("speaks version {v}")),
        "{err}"
    );
    assert!(
        !err.contains("must never"),
        "the refused plugin must not be initialised: {err}"
    );
}

#[test]
fn a_panic_or_error_in_any_entry_point_fails_the_run_cleanly() {
    let dir = scratch("abi-panic");
    for entry in ["init", "queue_filter", "execute", "post_filter", "finish"] {
        for (key, text) in [
            ("panic_in", "deliberate panic in"),
            ("error_in", "deliberate error in"),
        ] {
            let p = faulty_pipeline(&dir, json!({ key: entry }), "fail");
            let out = outcore(&["run", p.to_str().unwrap()]);
            let err = String::from_utf8_lossy(&out.stderr);
            // Exit code 1 is a clean failure; a crash would be a signal (no code) or 101.
            assert_eq!(out.status.code(), Some(1), "{key} {entry}: {err}");
            let line = err
                .lines()
                .find(|l| l.starts_with("error: "))
                .unwrap_or_else(|| panic!("{err}"));
            assert!(line.contains("kernel \"faulty\""), "{line}");
            assert!(line.contains(&format!("{text} {entry}")), "{line}");
            let during = match entry {
                "queue_filter" => "queue filter".to_owned(),
                "post_filter" => "post filter".to_owned(),
                "execute" => "execute of task".to_owned(),
                other => other.to_owned(),
            };
            assert!(line.contains(&format!("failed in {during}")), "{line}");
        }
    }
}

#[test]
fn on_error_disable_drops_the_kernel_and_finishes() {
    let dir = scratch("abi-disable");
    let p = faulty_pipeline(&dir, json!({"panic_in": "queue_filter"}), "disable");
    let stats = dir.join("stats.json");
    let out = outcore(&[
        "run",
        p.to_str().unwrap(),
        "--stats",
        stats.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(err.contains("disabling kernel \"faulty\""), "{err}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(stats).unwrap()).unwrap();
    assert_eq!(s["kernels"]["faulty"]["disabled"], true);
}
