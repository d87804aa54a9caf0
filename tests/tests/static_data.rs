//! A static-data directory whose manifest lost chunk entries is refused when it is read,
//! naming the manifest and the chunk, rather than when a ray first reaches the chunk.

use outcore_tests::{outcore, scratch};
use serde_json::Value;
use std::path::Path;

/// The Cornell box preprocessed into small chunks, so that it has several.
fn preprocessed(dir: &Path) -> std::path::PathBuf {
    outcore_preprocess::assets::write_cornell(dir).unwrap();
    let out = dir.join("static");
    let o = outcore(&[
        "preprocess",
        dir.join("cornell.obj").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--chunk-mb",
        "0.004",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// The render's standard error and whether it succeeded, for a copy of `data` whose chunk
/// table lost entry `drop`.
fn render_without_entry(data: &Path, drop: usize, name: &str) -> (bool, String) {
    let copy = data.with_file_name(name);
    std::fs::create_dir_all(&copy).unwrap();
    for f in std::fs::read_dir(data).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, copy.join(f.file_name().unwrap())).unwrap();
    }
    let manifest = copy.join("manifest.json");
    let mut m: Value = serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    let chunks = m["chunks"].as_array_mut().unwrap();
    assert!(chunks.len() > 2, "{} chunks", chunks.len());
    let drop = drop.min(chunks.len() - 1);
    chunks.remove(drop);
    std::fs::write(&manifest, m.to_string()).unwrap();
    let o = outcore(&[
        "render",
        copy.to_str().unwrap(),
        "--spp",
        "1",
        "--out",
        copy.join("out.exr").to_str().unwrap(),
    ]);
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn a_manifest_without_a_chunk_entry_is_refused_naming_the_manifest() {
    let dir = scratch("manifest-entries");
    let data = preprocessed(&dir);
    let (ok, e) = render_without_entry(&data, 1, "middle");
    assert!(!ok, "rendered without chunk 1: {e}");
    assert!(
        e.contains("manifest.json") && e.contains("chunk 1 is missing"),
        "{e}"
    );
    // The last entry leaves no gap in the ids: the scene's top level still names its chunk.
    let (ok, e) = render_without_entry(&data, usize::MAX, "last");
    assert!(!ok, "rendered without the last chunk: {e}");
    assert!(e.contains("manifest lists"), "{e}");
}

/// A chunk corrupted on disk fails the render with one message naming it: the engine returns
/// the failure, and only the command reports it.
#[test]
fn a_corrupt_chunk_is_reported_once() {
    let dir = scratch("manifest-corrupt");
    let data = preprocessed(&dir);
    let chunk = data.join("chunk-000001.bin");
    let mut bytes = std::fs::read(&chunk).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x55;
    std::fs::write(&chunk, bytes).unwrap();
    let o = outcore(&[
        "render",
        data.to_str().unwrap(),
        "--spp",
        "1",
        "--gpus",
        "0",
        "--out",
        dir.join("out.exr").to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{e}");
    let mentions = e.lines().filter(|l| l.contains("chunk-000001.bin")).count();
    assert_eq!(mentions, 1, "the failure is reported once:\n{e}");
}
