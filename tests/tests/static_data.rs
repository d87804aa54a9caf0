//! Bad static data is refused when it is read, naming the manifest or the chunk: a manifest
//! that lost chunk entries (rather than when a ray first reaches the chunk), a corrupt chunk
//! (reported once), and for the in-core engine every check the pipeline makes.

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
    let copy = edited_copy(data, name, |_, m| {
        let chunks = m["chunks"].as_array_mut().unwrap();
        assert!(chunks.len() > 2, "{} chunks", chunks.len());
        let drop = drop.min(chunks.len() - 1);
        chunks.remove(drop);
    });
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

/// A copy of `data` in `name`, with `edit` applied to its manifest and chunk files.
fn edited_copy(
    data: &Path,
    name: &str,
    edit: impl FnOnce(&Path, &mut Value),
) -> std::path::PathBuf {
    let copy = data.with_file_name(name);
    std::fs::create_dir_all(&copy).unwrap();
    for f in std::fs::read_dir(data).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, copy.join(f.file_name().unwrap())).unwrap();
    }
    let manifest = copy.join("manifest.json");
    let mut m: Value = serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    edit(&copy, &mut m);
    std::fs::write(&manifest, m.to_string()).unwrap();
    copy
}

fn render_incore(data: &Path) -> (Option<i32>, String) {
    let o = outcore(&[
        "render",
        data.to_str().unwrap(),
        "--engine",
        "incore",
        "--spp",
        "1",
        "--out",
        data.join("out.exr").to_str().unwrap(),
        "--force",
    ]);
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The in-core engine refuses what the pipeline refuses, before rendering: a flipped
/// payload byte, a checksum the manifest does not share, a chunk file outside the
/// directory; and damaged geometry whose checksums were made to match is refused or
/// rendered, never a panic.
#[test]
fn the_in_core_engine_refuses_bad_data_as_the_pipeline_does() {
    use outcore_kernel_api::chunk;
    let dir = scratch("incore-bad-data");
    let data = preprocessed(&dir);
    let flipped = edited_copy(&data, "flipped", |d, _| {
        let f = d.join("chunk-000001.bin");
        let mut b = std::fs::read(&f).unwrap();
        let last = b.len() - 1;
        b[last] ^= 0x55;
        std::fs::write(&f, b).unwrap();
    });
    let wrong_sum = edited_copy(&data, "wrong-sum", |_, m| {
        m["chunks"][1]["checksum"] = Value::from("0123456789abcdef");
    });
    let outside = edited_copy(&data, "outside", |_, m| {
        m["chunks"][1]["file"] = Value::from("../static/chunk-000001.bin");
    });
    for (copy, want) in [
        (&flipped, "chunk-000001.bin: chunk 1: "),
        (&wrong_sum, "does not match the manifest"),
        (
            &outside,
            "is not a plain name inside the static-data directory",
        ),
    ] {
        let (code, e) = render_incore(copy);
        assert_eq!(code, Some(1), "{}: {e}", copy.display());
        assert!(
            e.contains(want) && !e.contains("panicked"),
            "{}: {e}",
            copy.display()
        );
        assert!(!copy.join("out.exr").exists(), "{}", copy.display());
    }

    // Every byte of a geometry chunk's payload in turn, checksums rewritten to match.
    let text = std::fs::read_to_string(data.join("manifest.json")).unwrap();
    let m: Value = serde_json::from_str(&text).unwrap();
    let geometry = m["chunks"]
        .as_array()
        .unwrap()
        .iter()
        .position(|c| c["bounds"].is_array())
        .expect("a geometry chunk");
    let file = m["chunks"][geometry]["file"].as_str().unwrap().to_owned();
    let whole = std::fs::read(data.join(&file)).unwrap();
    let payload_len = whole.len() - chunk::HEADER_LEN;
    let (mut refused, mut rendered) = (0, 0);
    for k in 0..24 {
        let at = chunk::HEADER_LEN + k * payload_len / 24;
        let copy = edited_copy(&data, &format!("bit-{k}"), |d, m| {
            let mut b = whole.clone();
            b[at] ^= 0xff;
            let header = chunk::decode_header(&b).unwrap();
            let new = chunk::encode_header(header.kind, header.chunk_id, &b[chunk::HEADER_LEN..]);
            b[..chunk::HEADER_LEN].copy_from_slice(&new);
            let sum = chunk::decode_header(&b).unwrap().checksum;
            m["chunks"][geometry]["checksum"] = Value::from(format!("{sum:016x}"));
            std::fs::write(d.join(&file), b).unwrap();
        });
        let (code, e) = render_incore(&copy);
        assert!(!e.contains("panicked"), "byte {at}: {e}");
        match code {
            Some(0) => rendered += 1,
            Some(1) => refused += 1,
            other => panic!("byte {at}: exit {other:?}: {e}"),
        }
    }
    assert!(
        refused > 0 && refused + rendered == 24,
        "{refused} refused, {rendered} rendered"
    );
}
