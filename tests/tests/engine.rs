//! The runtime end to end on the fixture and join plugins: correctness across thread counts
//! and cache budgets, the serial constraint, storage efficiency, statistics and traces.

use outcore_runtime::{Engine, Pipeline, RunOptions};
use outcore_tests::{outcore, scratch, target_dir, write_json, Scratch};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

fn run(pipeline: Value, dir: &Path) -> outcore_runtime::Result<outcore_runtime::RunReport> {
    let mut pipeline = pipeline;
    pipeline["plugin_path"] = json!([target_dir()]);
    let path = write_json(dir, "pipeline.json", &pipeline);
    let p = Pipeline::load(&path, &[])?;
    Engine::build(p)?.run(RunOptions { trace: true })
}

fn report(stats: &outcore_runtime::RunStats, kernel: &str) -> Value {
    stats.kernels[kernel].report.clone()
}

fn relay_chain(count: u64, relay: Value, threads: usize) -> Value {
    json!({
        "processors": {"cpu_threads": threads},
        "kernels": [
            {"name": "src", "plugin": "fixture_relay", "config": {"mode": "source", "count": count, "batch": 10}},
            {"name": "relay", "plugin": "fixture_relay", "config": relay},
            {"name": "sink", "plugin": "fixture_relay", "config": {"mode": "sink"}}
        ],
        "edges": [{"from": "src.out", "to": "relay"}, {"from": "relay.out", "to": "sink"}]
    })
}

#[test]
fn serial_kernels_never_run_twice_at_once() {
    let dir = scratch("serial");
    let serial = run(
        relay_chain(
            400,
            json!({"mode": "relay", "serial": true, "sleep_us": 2000, "max_batch": 10}),
            2,
        ),
        &dir,
    )
    .unwrap();
    assert_eq!(report(&serial.stats, "relay")["max_concurrency"], 1);
    assert_eq!(report(&serial.stats, "sink")["items"], 400);
    assert_eq!(report(&serial.stats, "sink")["sum"], 400 * 399 / 2);
    // The same chain without the flag does overlap, so the check above can fail.
    let parallel = run(
        relay_chain(
            400,
            json!({"mode": "relay", "sleep_us": 2000, "max_batch": 10}),
            2,
        ),
        &dir,
    )
    .unwrap();
    assert_eq!(report(&parallel.stats, "relay")["max_concurrency"], 2);
}

fn kv_data(name: &str, key_space: u64, keys_per_chunk: u64) -> Scratch {
    let dir = scratch(name);
    kv_common::generate(&dir.join("data"), key_space, keys_per_chunk, false).unwrap();
    dir
}

fn kv_pipeline(keys: u64, threads: usize, ram_bytes: u64) -> Value {
    json!({
        "processors": {"cpu_threads": threads},
        "cache": {"ram_bytes": ram_bytes},
        "static_data": "data",
        "kernels": [
            {"name": "source", "plugin": "kv_source", "config": {"keys": keys, "seed": 7, "batch": 4096}},
            {"name": "lookup", "plugin": "kv_lookup"},
            {"name": "sink", "plugin": "kv_sink"}
        ],
        "edges": [{"from": "source.keys", "to": "lookup"}, {"from": "lookup.results", "to": "sink"}]
    })
}

/// Keys looked up by the join tests, over 16 chunks of key-value data.
const JOIN_KEY_SPACE: u64 = 200_000;
const JOIN_KEYS: u64 = 300_000;

/// The join tests' data in a scratch directory `name`, the sink report an exact join gives,
/// and each chunk's resident size.
fn join_case(name: &str) -> (Scratch, Value, Vec<u64>) {
    let dir = kv_data(name, JOIN_KEY_SPACE, 12_500);
    let (items, found, sum) = kv_common::expected(7, JOIN_KEYS, JOIN_KEY_SPACE);
    let expected = json!({"items": items, "found": found, "checksum": format!("{sum:016x}")});
    let data = outcore_runtime::static_data::StaticData::open(&dir.join("data")).unwrap();
    let sizes = data.chunks.iter().map(|c| c.resident_bytes()).collect();
    (dir, expected, sizes)
}

#[test]
fn the_join_is_exact_for_every_thread_count_and_cache_budget() {
    let keys = JOIN_KEYS;
    let (dir, expected, sizes) = join_case("kv-budgets");
    let chunk = *sizes.iter().max().unwrap();
    let total: u64 = sizes.iter().sum();
    assert_eq!(sizes.len(), 16);
    for threads in [1, 2] {
        for budget in [chunk, total / 8, total / 2, total] {
            let r = run(kv_pipeline(keys, threads, budget), &dir).unwrap();
            let s = &r.stats;
            assert_eq!(
                report(s, "sink"),
                expected,
                "threads {threads} budget {budget}"
            );
            let peak = s.cache.peak_resident_bytes;
            assert!(peak <= budget, "peak {peak} > budget {budget}");
            let ratio = s.static_data.storage_bytes_read_per_data_byte;
            if budget >= total / 8 {
                assert!(
                    ratio <= 2.0,
                    "threads {threads} budget {budget}: read {ratio} x the data"
                );
            }
            if budget == total {
                assert_eq!(ratio, 1.0, "with everything cached each chunk is read once");
            }
        }
    }
}

/// The chunk ids of the run's storage reads in the order they happened (from its trace).
fn read_sequence(r: &outcore_runtime::RunReport) -> Vec<u64> {
    let trace = r.trace.as_ref().expect("a traced run");
    let mut reads: Vec<(f64, u64)> = trace["traceEvents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["name"] == "read chunk")
        .map(|e| {
            (
                e["ts"].as_f64().unwrap(),
                e["args"]["chunk"].as_u64().unwrap(),
            )
        })
        .collect();
    reads.sort_by(|a, b| a.0.total_cmp(&b.0));
    reads.into_iter().map(|(_, c)| c).collect()
}

/// How often a sequence of chunk ids changes direction.
fn turns(ids: &[u64]) -> usize {
    let steps: Vec<bool> = ids
        .windows(2)
        .filter(|w| w[0] != w[1])
        .map(|w| w[1] > w[0])
        .collect();
    steps.windows(2).filter(|w| w[0] != w[1]).count()
}

#[test]
fn small_batches_are_read_in_a_sweep_and_both_read_orders_give_the_exact_join() {
    let (dir, expected, sizes) = join_case("kv-sweep");
    let chunk = *sizes.iter().max().unwrap();
    let mut seen = Vec::new();
    for order in ["sweep", "largest"] {
        let mut p = kv_pipeline(JOIN_KEYS, 1, chunk);
        // Every queue below the efficient batch, and every read on demand (a prefetch is
        // not traced as a read), so each read is the read order's pick.
        p["kernels"][1]["config"] = json!({"min_batch": 1 << 30});
        p["storage"] = json!({"prefetch": false, "read_order": order});
        // A small pool keeps the source from emitting every key at once, so the chunks are
        // read over several passes.
        p["pools"] = json!({"transient_bytes": 1 << 20});
        let r = run(p, &dir).unwrap();
        assert_eq!(report(&r.stats, "sink"), expected, "read order {order}");
        assert_eq!(r.stats.to_json()["storage"]["read_order"], order);
        let reads = read_sequence(&r);
        seen.push((order, reads.len(), turns(&reads)));
    }
    let (_, reads, sweep_turns) = seen[0];
    assert!(reads > 32, "{seen:?}");
    // A sweep turns only at the end of a pass, after up to 15 steps over 16 chunks.
    assert!(sweep_turns * 8 <= reads, "{seen:?}");
    let (_, _, largest_turns) = seen[1];
    assert!(largest_turns > sweep_turns, "{seen:?}");
}

#[test]
fn a_corrupt_chunk_fails_the_run_naming_the_file() {
    let dir = kv_data("kv-corrupt", 20_000, 5_000);
    let victim = dir.join("data/chunk-000002.bin");
    let mut bytes = std::fs::read(&victim).unwrap();
    bytes[1000] ^= 0x40;
    std::fs::write(&victim, &bytes).unwrap();
    let e = run(kv_pipeline(10_000, 2, 1 << 30), &dir)
        .err()
        .expect("corruption detected")
        .to_string();
    assert!(
        e.contains("chunk-000002.bin") && e.contains("corrupt payload"),
        "{e}"
    );
    std::fs::write(&victim, &bytes[..bytes.len() - 10]).unwrap();
    let e = run(kv_pipeline(10_000, 2, 1 << 30), &dir)
        .err()
        .expect("truncation detected")
        .to_string();
    assert!(
        e.contains("chunk-000002.bin") && e.contains("truncated"),
        "{e}"
    );
}

#[test]
fn cli_writes_stats_and_a_trace_with_one_track_per_processor() {
    let dir = kv_data("kv-cli", 50_000, 10_000);
    let mut p = kv_pipeline(50_000, 2, 1 << 30);
    p["plugin_path"] = json!([target_dir()]);
    let path = write_json(&dir, "pipeline.json", &p);
    let (stats, trace) = (dir.join("stats.json"), dir.join("trace.json"));
    let args = [
        "run",
        path.to_str().unwrap(),
        "--stats",
        stats.to_str().unwrap(),
        "--trace",
        trace.to_str().unwrap(),
    ];
    let out = outcore(&args);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.starts_with("sink: {") && stdout.contains("\"items\":50000"),
        "{stdout}"
    );
    let s: Value = serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
    assert_eq!(s["kernels"]["lookup"]["cpu"]["items_in"], 50_000);
    assert_eq!(s["kernels"]["lookup"]["cpu"]["items_out"], 50_000);
    assert_eq!(
        s["kernels"]["lookup"]["ports"]["results"], 50_000,
        "per-port output counts"
    );
    assert!(
        s["kernels"]["lookup"]["cpu"]["execute_seconds"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    assert_eq!(s["cache"]["misses"], 5);
    let picks: u64 = s["scheduler"]["cpu"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    let tasks: u64 = ["source", "lookup", "sink"]
        .iter()
        .map(|k| s["kernels"][k]["cpu"]["tasks"].as_u64().unwrap())
        .sum();
    assert_eq!(
        picks, tasks,
        "every task is counted under its scheduler category"
    );
    let t: Value = serde_json::from_str(&std::fs::read_to_string(&trace).unwrap()).unwrap();
    let events = t["traceEvents"].as_array().unwrap();
    let tracks: Vec<&str> = events
        .iter()
        .filter(|e| e["ph"] == "M")
        .map(|e| e["args"]["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        tracks,
        ["cpu 0", "cpu 1", "io 0", "io 1", "io 2", "io 3"],
        "a track per processor and per I/O thread"
    );
    let spans: Vec<&Value> = events.iter().filter(|e| e["ph"] == "X").collect();
    let traced_reads: u64 = spans
        .iter()
        .filter(|e| e["name"] == "read chunk" || e["name"] == "prefetch chunk")
        .map(|e| e["args"]["bytes"].as_u64().unwrap())
        .sum();
    assert_eq!(
        traced_reads,
        s["cache"]["storage_bytes_read"].as_u64().unwrap(),
        "every storage read is a span, a processor's or an I/O thread's"
    );
    assert!(
        spans
            .iter()
            .any(|e| e["name"] == "prefetch chunk" && e["tid"].as_u64().unwrap() >= 2000),
        "prefetches are on the I/O threads' tracks"
    );
    assert_eq!(
        spans.iter().filter(|e| e["name"] == "lookup").count() as u64,
        s["kernels"]["lookup"]["cpu"]["tasks"].as_u64().unwrap()
    );
    // Existing outputs are not overwritten without --force.
    let again = outcore(&args);
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("already exists; pass --force"));
}

#[test]
fn set_overrides_reach_kernel_configs() {
    let dir = kv_data("kv-set", 10_000, 5_000);
    let mut p = kv_pipeline(1000, 1, 1 << 30);
    p["plugin_path"] = json!([target_dir()]);
    let path = write_json(&dir, "pipeline.json", &p);
    let out = outcore(&[
        "run",
        path.to_str().unwrap(),
        "--set",
        "kernels.source.config.keys=123",
        "--threads",
        "2",
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("\"items\":123"));
}

#[test]
fn a_waiting_source_caps_its_work_in_flight_and_a_stuck_one_fails() {
    let dir = scratch("wait");
    let looped = |src: Value| {
        json!({
            "processors": {"cpu_threads": 2},
            "kernels": [
                {"name": "src", "plugin": "fixture_relay", "config": src},
                {"name": "relay", "plugin": "fixture_relay", "config": {"mode": "relay", "sleep_us": 200}}
            ],
            "edges": [{"from": "src.out", "to": "relay"}, {"from": "relay.out", "to": "src"}]
        })
    };
    let r = run(
        looped(json!({"mode": "source", "count": 2000, "batch": 50, "cap": 200})),
        &dir,
    )
    .unwrap();
    let rep = report(&r.stats, "src");
    assert_eq!(rep["items"], 2000, "every item came back to the source");
    assert!(rep["max_in_flight"].as_u64().unwrap() <= 200, "{rep}");
    let e = run(looped(json!({"mode": "source", "always_wait": true})), &dir)
        .err()
        .expect("stuck source")
        .to_string();
    assert!(
        e.contains("kernel \"src\"") && e.contains("nothing is in flight"),
        "{e}"
    );
}

/// Out of core (static data larger than the RAM cache), the runtime raises the pipeline
/// parameter a kernel asks for, before any kernel's init, and sets queues to spill; it
/// leaves it alone where the pipeline gives the parameter itself, and asks nothing where the
/// data fits the cache.
#[test]
fn out_of_core_the_runtime_raises_what_a_kernel_asks_for_unless_the_pipeline_chose() {
    let dir = kv_data("kv-out-of-core", 20_000, 5_000);
    let data = outcore_runtime::static_data::StaticData::open(&dir.join("data")).unwrap();
    let data_bytes: u64 = data.chunks.iter().map(|c| c.resident_bytes()).sum();
    let looped = |ram_bytes: u64, parameters: Value| {
        json!({
            "processors": {"cpu_threads": 2},
            "static_data": "data",
            "cache": {"ram_bytes": ram_bytes},
            "pools": {"spill_dir": dir.to_str().unwrap()},
            "parameters": parameters,
            "kernels": [
                {"name": "src", "plugin": "fixture_relay", "config":
                    {"mode": "source", "count": 2000, "batch": 50, "cap": 200, "out_of_core_cap": 400}},
                {"name": "relay", "plugin": "fixture_relay", "config": {"mode": "relay"}}
            ],
            "edges": [{"from": "src.out", "to": "relay"}, {"from": "relay.out", "to": "src"}]
        })
    };
    let raised = run(looped(data_bytes / 2, json!({})), &dir).unwrap().stats;
    let o = &raised.out_of_core;
    assert!(o.data_larger_than_cache && o.raised, "{o:?}");
    assert_eq!(o.parameters.get("cap"), Some(&400));
    assert_eq!(o.spill_above_bytes, Some(raised.pool.capacity_bytes / 2));
    assert_eq!(raised.spill.threshold_bytes, raised.pool.capacity_bytes / 2);
    let rep = report(&raised, "src");
    assert_eq!(
        (rep["cap"].as_u64(), rep["items"].as_u64()),
        (Some(400), Some(2000))
    );
    // The raised value reached every kernel's init, and the asking kernel's memory is
    // what it declared with it.
    assert_eq!(report(&raised, "relay")["cap"], 400);
    assert_eq!(raised.kernels["src"].host_memory_bytes, 8 * 400);

    let chosen = run(looped(data_bytes / 2, json!({"cap": 100})), &dir)
        .unwrap()
        .stats;
    let o = &chosen.out_of_core;
    assert!(
        o.data_larger_than_cache && !o.raised && o.parameters.is_empty(),
        "{o:?}"
    );
    assert!(
        o.why.as_deref().unwrap().contains("gives parameters.cap"),
        "{o:?}"
    );
    assert_eq!(report(&chosen, "src")["cap"], 100);
    assert_eq!(chosen.spill.threshold_bytes, 0);

    let fits = run(looped(2 * data_bytes, json!({})), &dir).unwrap().stats;
    assert_eq!(fits.out_of_core, Default::default());
    assert_eq!(report(&fits, "src")["cap"], 200);
}

/// Two pumps start together on an idle pipeline and one of them finds the cap taken by the
/// other: that one answers "wait" with no output, which must not count as a stuck source.
#[test]
fn a_pump_that_loses_the_race_for_work_is_not_a_stuck_source() {
    let dir = scratch("race");
    for attempt in 0..12 {
        let pipeline = json!({
            "processors": {"cpu_threads": 2},
            "kernels": [
                {"name": "src", "plugin": "fixture_relay",
                 "config": {"mode": "source", "count": 150, "batch": 50, "cap": 50, "sleep_us": 3000}},
                {"name": "relay", "plugin": "fixture_relay", "config": {"mode": "relay"}}
            ],
            "edges": [{"from": "src.out", "to": "relay"}, {"from": "relay.out", "to": "src"}]
        });
        let r = run(pipeline, &dir).unwrap_or_else(|e| panic!("attempt {attempt}: {e}"));
        assert_eq!(report(&r.stats, "src")["items"], 150, "attempt {attempt}");
    }
}

/// Pages of `path` in the page cache, and its page count (`mincore` over a mapping).
fn cached_pages(path: &Path) -> (usize, usize) {
    use std::os::fd::AsRawFd;
    let f = std::fs::File::open(path).unwrap();
    let len = f.metadata().unwrap().len() as usize;
    let page = 4096;
    let pages = len.div_ceil(page);
    let mut vec = vec![0u8; pages];
    // SAFETY: a read-only shared mapping of a file we hold open, unmapped before returning;
    // mincore writes one byte per page into `vec`.
    unsafe {
        let p = libc::mmap(
            std::ptr::null_mut(),
            len,
            libc::PROT_READ,
            libc::MAP_SHARED,
            f.as_raw_fd(),
            0,
        );
        assert_ne!(p, libc::MAP_FAILED);
        assert_eq!(libc::mincore(p, len, vec.as_mut_ptr()), 0);
        libc::munmap(p, len);
    }
    (vec.iter().filter(|&&b| b & 1 != 0).count(), pages)
}

fn evict_from_page_cache(path: &Path) {
    use std::os::fd::AsRawFd;
    let f = std::fs::File::open(path).unwrap();
    // SAFETY: advice on a valid descriptor.
    unsafe { libc::posix_fadvise(f.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED) };
}

#[test]
fn storage_policies_read_the_same_data_and_the_bandwidth_cap_holds() {
    // On a disk-backed directory (not /tmp, which may be tmpfs): page residency is the point.
    let dir = target_dir().join(format!("test-storage-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    kv_common::generate(&dir.join("data"), 200_000, 12_500, false).unwrap();
    let keys = 100_000;
    let (items, found, sum) = kv_common::expected(7, keys, 200_000);
    let expected = json!({"items": items, "found": found, "checksum": format!("{sum:016x}")});
    let data = outcore_runtime::static_data::StaticData::open(&dir.join("data")).unwrap();
    let files: Vec<PathBuf> = data.chunks.iter().map(|c| c.path.clone()).collect();
    let total: u64 = data.chunks.iter().map(|c| c.resident_bytes()).sum();
    let cached = || {
        let (r, t) = files
            .iter()
            .map(|f| cached_pages(f))
            .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        r as f64 / t as f64
    };
    // `auto` reads past the page cache when the data is larger than the RAM cache (here 4x),
    // and through it when the data fits.
    for (page_cache, prefetch, budget, resolved) in [
        ("use", false, total / 4, "use"),
        ("drop", true, total / 4, "drop"),
        ("bypass", true, total / 4, "bypass"),
        ("auto", true, total / 4, "bypass"),
        ("auto", false, total, "use"),
    ] {
        files.iter().for_each(|f| evict_from_page_cache(f));
        let mut p = kv_pipeline(keys, 2, budget);
        p["storage"] = json!({"page_cache": page_cache, "prefetch": prefetch});
        let r = run(p, &dir).unwrap();
        assert_eq!(report(&r.stats, "sink"), expected, "{page_cache}");
        assert_eq!(
            r.stats.to_json()["storage"]["page_cache"],
            resolved,
            "{page_cache}"
        );
        let page_cache = resolved;
        let prefetches = r.stats.to_json()["cache"]["prefetches"].as_u64().unwrap();
        assert_eq!(
            prefetches > 0,
            prefetch,
            "{page_cache}: {prefetches} prefetches"
        );
        let resident = cached();
        if page_cache == "use" {
            assert!(
                resident > 0.5,
                "buffered reads leave the pages cached ({resident})"
            );
        } else {
            assert!(
                resident < 0.1,
                "{page_cache}: {resident} of the pages stay cached"
            );
        }
    }
    // 10 MB/s in all: the run cannot read faster, however many threads read.
    let mut p = kv_pipeline(keys, 2, total);
    p["storage"] = json!({"mbps": 10});
    let r = run(p, &dir).unwrap();
    assert_eq!(report(&r.stats, "sink"), expected);
    let bytes = r.stats.to_json()["cache"]["storage_bytes_read"]
        .as_f64()
        .unwrap();
    let wall = r.stats.to_json()["wall_seconds"].as_f64().unwrap();
    assert!(
        wall >= 0.95 * bytes / 10e6,
        "{bytes} bytes in {wall} s is faster than 10 MB/s"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn executions_that_outpace_the_queueing_thread_help_it_so_the_job_buffer_stays_bounded() {
    let dir = scratch("backlog");
    let count = 200_000u64;
    // The relay emits 8 copies of every item and the sink's queue filter is slow, so relay
    // output piles up in the job buffer waiting for the one queueing thread: 4.6 MB at peak
    // with a 1 MiB pool before executions helped drain it, about 2 MB since.
    let p = json!({
        "processors": {"cpu_threads": 2},
        "queueing_threads": 1,
        "pools": {"transient_bytes": 1 << 20},
        "kernels": [
            {"name": "src", "plugin": "fixture_relay", "config": {"mode": "source", "count": count, "batch": 4000}},
            {"name": "relay", "plugin": "fixture_relay", "config": {"mode": "relay", "fanout": 8, "max_batch": 4000}},
            {"name": "sink", "plugin": "fixture_relay", "config": {"mode": "sink", "queue_sleep_us": 2000}}
        ],
        "edges": [{"from": "src.out", "to": "relay"}, {"from": "relay.out", "to": "sink"}]
    });
    let r = run(p, &dir).unwrap();
    let sink = report(&r.stats, "sink");
    let sum: u64 = (0..count).sum();
    assert_eq!(
        (sink["items"].as_u64(), sink["sum"].as_u64()),
        (Some(8 * count), Some(8 * sum))
    );
    let peak = r.stats.to_json()["pool"]["peak_in_use_bytes"]
        .as_u64()
        .unwrap();
    assert!(
        peak < 3 << 20,
        "the job buffer grew past the pool's budget: peak {peak} bytes"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn outputs_for_a_cheap_queue_filter_skip_the_job_buffer_and_the_rest_go_through_it() {
    let dir = scratch("queue-inline");
    let count = 400_000u64;
    // The relay's filter costs nanoseconds per item; the sink's sleeps 1 ms per job of at
    // most 4000 items, so at least 250 ns per item. The source pauses while half the 1 MiB
    // pool is in use, so it cannot emit everything before the first jobs are measured.
    let pipeline = |below: f64| {
        json!({
            "processors": {"cpu_threads": 2},
            "queue_inline_below_ns": below,
            "pools": {"transient_bytes": 1 << 20},
            "kernels": [
                {"name": "src", "plugin": "fixture_relay", "config": {"mode": "source", "count": count, "batch": 4000}},
                {"name": "relay", "plugin": "fixture_relay", "config": {"mode": "relay", "max_batch": 4000}},
                {"name": "sink", "plugin": "fixture_relay", "config": {"mode": "sink", "queue_sleep_us": 1000}}
            ],
            "edges": [{"from": "src.out", "to": "relay"}, {"from": "relay.out", "to": "sink"}]
        })
    };
    let sum: u64 = (0..count).sum();
    let items = |r: &outcore_runtime::RunReport, k: &str, what: &str| {
        r.stats.to_json()["kernels"][k][what].as_u64().unwrap()
    };
    let inline = run(pipeline(50.0), &dir).unwrap();
    let buffered = run(pipeline(0.0), &dir).unwrap();
    for r in [&inline, &buffered] {
        let sink = report(&r.stats, "sink");
        assert_eq!(
            (sink["items"].as_u64(), sink["sum"].as_u64()),
            (Some(count), Some(sum))
        );
        assert_eq!(items(r, "relay", "queue_filter_items"), count);
        assert_eq!(items(r, "sink", "queue_filter_inline_items"), 0);
    }
    // The relay's first 4096 items (a job or two) are measured on a queueing thread.
    let relay_inline = items(&inline, "relay", "queue_filter_inline_items");
    assert!(
        relay_inline > 0 && relay_inline <= count - 4096,
        "{relay_inline} of the relay's {count} items queued inline: {}",
        inline.stats.to_json()["kernels"]["relay"]
    );
    assert_eq!(items(&buffered, "relay", "queue_filter_inline_items"), 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn queueing_threads_default_to_one_per_execution_thread() {
    let dir = scratch("queueing-threads");
    for (set, threads, expected) in [(None, 3, 3), (Some(0), 2, 2), (Some(1), 3, 1)] {
        let mut p = relay_chain(1000, json!({"mode": "relay"}), threads);
        if let Some(n) = set {
            p["queueing_threads"] = json!(n);
        }
        let r = run(p, &dir).unwrap();
        assert_eq!(report(&r.stats, "sink")["items"].as_u64(), Some(1000));
        assert_eq!(
            r.stats.to_json()["processors"]["queueing_threads"].as_u64(),
            Some(expected),
            "queueing_threads {set:?} with {threads} CPU threads"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn queues_spill_to_disk_past_their_threshold_and_every_item_comes_back() {
    let dir = scratch("spill");
    let count = 400_000u64;
    // A fast source and a slow relay, with 1 MiB of transient RAM: sources pause while half
    // of it is in use, so without spilling the relay's backlog stays under 512 KiB; with
    // spilling past 256 KiB it grows on disk instead. One queueing thread and every job
    // through it, as the sizes below were set for (with one per execution thread the volume
    // spilled is near 2 MB).
    let pipeline = |threshold: u64| {
        json!({
            "processors": {"cpu_threads": 2},
            "queueing_threads": 1,
            "queue_inline_below_ns": 0,
            "pools": {"transient_bytes": 1 << 20, "spill_above_bytes": threshold, "spill_dir": "."},
            "kernels": [
                {"name": "src", "plugin": "fixture_relay", "config": {"mode": "source", "count": count, "batch": 4000}},
                {"name": "relay", "plugin": "fixture_relay", "config": {"mode": "relay", "sleep_us": 3000, "max_batch": 8000}},
                {"name": "sink", "plugin": "fixture_relay", "config": {"mode": "sink"}}
            ],
            "edges": [{"from": "src.out", "to": "relay"}, {"from": "relay.out", "to": "sink"}]
        })
    };
    let sum: u64 = (0..count).sum();
    let held = run(pipeline(0), &dir).unwrap();
    let spilled = run(pipeline(256 << 10), &dir).unwrap();
    for r in [&held, &spilled] {
        let sink = report(&r.stats, "sink");
        assert_eq!(
            (sink["items"].as_u64(), sink["sum"].as_u64()),
            (Some(count), Some(sum))
        );
    }
    let s = &spilled.stats.to_json()["spill"];
    // The backlog went past what RAM allows: more than the threshold sat on disk at once,
    // and more than the whole pool went through the file (how much more depends on how
    // fast the source runs against the relay, so on the machine's load).
    let written = s["bytes_written"].as_u64().unwrap();
    let on_disk = s["peak_file_bytes"].as_u64().unwrap();
    assert!(
        on_disk > 256 << 10 && written > 1 << 20,
        "{written} bytes spilled, at most {on_disk} on disk at once: {s}"
    );
    // Items of a block being written are taken from memory; the rest are read back.
    assert_eq!(
        s["bytes_read"].as_u64().unwrap() + s["bytes_taken_while_writing"].as_u64().unwrap(),
        written,
        "everything spilled came back: {s}"
    );
    // Each read back is counted, with the time tasks waited for it.
    let calls = s["read_calls"].as_u64().unwrap();
    let wait = s["read_wait_seconds"].as_f64().unwrap();
    assert!(
        calls > 0 && calls <= s["bytes_read"].as_u64().unwrap() && wait > 0.0,
        "{s}"
    );
    assert_eq!(held.stats.to_json()["spill"]["bytes_written"], 0);
    assert_eq!(held.stats.to_json()["spill"]["read_calls"], 0);
    let peak = spilled.stats.to_json()["pool"]["peak_in_use_bytes"]
        .as_u64()
        .unwrap();
    assert!(
        peak < 2 << 20,
        "RAM stayed near the pool's budget: peak {peak}"
    );
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("outcore-spill"))
        .collect();
    assert!(left.is_empty(), "the spill file is unlinked");
}
