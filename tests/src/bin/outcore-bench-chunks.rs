//! What a chunk costs the CPU once read: the payload checksum the reader verifies and the full
//! check of a geometry chunk (`GeometryChunk::parse`) each tracing kernel does, in GB/s of
//! payload, on the chunk files of a preprocessed scene. The checksum is timed on data in cache
//! (one 1 MiB piece, again and again) and from memory (all the payloads loaded, in turn); the
//! reader meets it from memory, since O_DIRECT reads land in RAM, not in the CPU's caches.
//! Prints one JSON line of medians. To compare two versions of the code, build this binary at
//! each and run them alternately.
//!
//! `outcore-bench-chunks STATIC_DIR [CHUNKS] [REPEATS]`

use outcore_kernel_api::chunk::{self, Checksum};
use pt_common::geometry::GeometryChunk;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// GB/s of `bytes` per call of `f`, median of `repeats`.
fn rate(repeats: usize, bytes: usize, mut f: impl FnMut() -> u64) -> f64 {
    let mut sink = 0;
    let times = (0..repeats)
        .map(|_| {
            let t = Instant::now();
            sink ^= f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    std::hint::black_box(sink);
    bytes as f64 / median(times) / 1e9
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(dir) = args.get(1) else {
        eprintln!("usage: outcore-bench-chunks STATIC_DIR [CHUNKS] [REPEATS]");
        std::process::exit(2);
    };
    let most: usize = args.get(2).map_or(24, |s| s.parse().expect("CHUNKS"));
    let repeats: usize = args.get(3).map_or(5, |s| s.parse().expect("REPEATS"));
    let mut files: Vec<_> = match std::fs::read_dir(dir) {
        Ok(entries) => entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("chunk"))
            })
            .collect(),
        Err(e) => {
            eprintln!("outcore-bench-chunks: {dir}: {e}");
            std::process::exit(1);
        }
    };
    files.sort();
    let payloads: Vec<Vec<u8>> = files
        .iter()
        .map(|f| std::fs::read(f).expect("read chunk")[chunk::HEADER_LEN..].to_vec())
        .filter(|p| GeometryChunk::parse(p).is_ok())
        .take(most)
        .collect();
    if payloads.is_empty() {
        eprintln!("outcore-bench-chunks: {dir}: no geometry chunks");
        std::process::exit(1);
    }
    let total: usize = payloads.iter().map(Vec::len).sum();
    let whole = |p: &[u8]| p.len() / 32 * 32;
    let piece = &payloads[0][..whole(&payloads[0]).min(1 << 20)];
    let laps = 200;
    let cached = rate(repeats, laps * piece.len(), || {
        let mut c = Checksum::new();
        for _ in 0..laps {
            c.blocks(std::hint::black_box(piece));
        }
        c.finish(&[])
    });
    let memory = rate(repeats, total, || {
        payloads.iter().fold(0, |h, p| h ^ chunk::checksum(p))
    });
    let check = rate(repeats, total, || {
        payloads
            .iter()
            .map(|p| GeometryChunk::parse(p).is_ok() as u64)
            .sum()
    });
    println!(
        "{{\"chunks\": {}, \"payload_mb\": {:.1}, \"checksum_in_cache_gbps\": {cached:.2}, \
         \"checksum_from_memory_gbps\": {memory:.2}, \"chunk_check_gbps\": {check:.2}}}",
        payloads.len(),
        total as f64 / 1e6
    );
}
