//! Each malformed pipeline fixture under tests/fixtures/pipelines gives its own clear message,
//! naming the file and, where there is one, the JSON path; and the process exits non-zero.

use outcore_tests::{outcore, workspace_root};

const CASES: &[(&str, &[&str])] = &[
    ("not-json.json", &["not valid JSON", "EOF"]),
    ("unknown-field.json", &["unknown field `procesors`"]),
    (
        "unknown-kernel-field.json",
        &["kernels[1]", "unknown field `confg`"],
    ),
    (
        "edge-from-unknown-kernel.json",
        &["edges[1].from", "unknown kernel \"nosuch\""],
    ),
    (
        "edge-to-unknown-kernel.json",
        &["edges[0].to[1]", "unknown kernel \"ghost\""],
    ),
    (
        "edge-to-missing-port.json",
        &["edges[1].from", "has no port \"results\"", "[\"out\"]"],
    ),
    ("no-source.json", &["kernels", "no source"]),
    (
        "unwired-port.json",
        &["edges", "port \"src.out\" is not wired"],
    ),
    (
        "duplicate-kernel.json",
        &["kernels[1].name", "already the name of kernels[0]"],
    ),
    (
        "bad-category.json",
        &["scheduler.cpu[1]", "unknown term \"Q\""],
    ),
    (
        "missing-plugin.json",
        &["libno_such_plugin", "not found; searched"],
    ),
    (
        "bad-kernel-config.json",
        &["kernel \"sink\"", "init", "unknown field `colour`"],
    ),
    (
        "item-size-mismatch.json",
        &["edges[0].to[0]", "8-byte items", "32-byte items"],
    ),
    (
        "gpu-only-kernel.json",
        &["kernels[1]", "no CPU implementation"],
    ),
    (
        "gpus-malformed.json",
        &["processors.gpus", "expected a number of GPUs or"],
    ),
    (
        "missing-static-data.json",
        &["no-such-dir", "manifest.json", "cannot read manifest"],
    ),
    (
        "missing-static-data-with-hint.json",
        &[
            "no-such-dir",
            "manifest.json",
            "no static data there yet",
            "make-data --out",
        ],
    ),
    ("wrong-type.json", &["queueing_threads", "invalid type"]),
    (
        "too-many-threads.json",
        &["processors.cpu_threads", "100000 is more than 1024"],
    ),
    (
        "budget-not-a-number.json",
        &[
            "cache.ram_bytes",
            "\"lots\": expected a number of bytes or \"auto\"",
        ],
    ),
];

#[test]
fn every_malformed_pipeline_has_its_own_message() {
    let dir = workspace_root().join("tests/fixtures/pipelines");
    let mut seen = std::collections::HashSet::new();
    for (file, needles) in CASES {
        let path = dir.join(file);
        let out = outcore(&["run", path.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{file}: {stderr}");
        let message = stderr
            .lines()
            .find(|l| l.starts_with("error: "))
            .unwrap_or_else(|| panic!("{file}: {stderr}"));
        for needle in *needles {
            assert!(
                message.contains(needle),
                "{file}: expected {needle:?} in {message:?}"
            );
        }
        if !file.starts_with("missing-static")
            && !file.starts_with("missing-plugin")
            && !file.starts_with("bad-kernel")
        {
            assert!(
                message.contains(file),
                "{file}: the message should name the pipeline file: {message}"
            );
        }
        assert!(
            seen.insert(message.to_owned()),
            "{file}: message not distinct: {message}"
        );
    }
    let fixtures = std::fs::read_dir(&dir).unwrap().count();
    assert_eq!(fixtures, CASES.len(), "every fixture file has a case");
}
