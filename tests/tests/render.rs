//! The path tracer end to end through `outcore render`: agreement with Mitsuba 3's reference,
//! bit-identical images across threads, cache sizes and engines (a scene of one chunk
//! included), the paths in flight `outcore render` picks for a scene larger than the RAM
//! cache, a white furnace, the direct-lighting pipeline, and bad input.

use outcore_tests::compare::{compare, read_exr};
use outcore_tests::scenes::{mixed_scene, outcore_ok, shared_dir};
use outcore_tests::{outcore_with_cache, scratch, workspace_root};
use std::path::{Path, PathBuf};

fn shared() -> PathBuf {
    shared_dir()
}

fn ok(args: &[&str]) -> String {
    outcore_ok(args)
}

fn pixels(p: &Path) -> Vec<f32> {
    read_exr(p).unwrap().data
}

/// The Cornell box at 512x512 and 32 spp against Mitsuba 3's 4096-spp reference. Mitsuba's
/// own 64-spp render has a corrected relMSE of 0.002498 (peers/mitsuba/README.txt); the
/// error of an unbiased estimator scales as 1/spp, so at 32 spp Mitsuba would score about
/// 0.0050. outcore must stay within 2x of that, with every channel's mean within 1 %.
#[test]
fn cornell_box_matches_the_mitsuba_reference() {
    let refs = shared().join("peers/mitsuba");
    let dir = scratch("render-mitsuba");
    let exr = dir.join("cornell.exr");
    ok(&[
        "render",
        "--spp",
        "32",
        "--seed",
        "3",
        "--out",
        exr.to_str().unwrap(),
    ]);
    let r = read_exr(&refs.join("reference_4096spp.exr")).unwrap();
    let var = read_exr(&refs.join("reference_4096spp_var.exr")).unwrap();
    let m = compare(&read_exr(&exr).unwrap(), &r, Some(&var)).unwrap();
    let mitsuba_at_32 = 0.002498 * 64.0 / 32.0;
    assert!(
        m.rel_mse_corrected <= 2.0 * mitsuba_at_32,
        "corrected relMSE {} > 2 x {mitsuba_at_32}",
        m.rel_mse_corrected
    );
    for (c, e) in m.mean_ratio_error.iter().enumerate() {
        assert!(e.abs() < 0.01, "channel {c} mean off by {:.3} %", e * 100.0);
    }
}

#[test]
fn images_are_bit_identical_across_threads_cache_sizes_and_engines() {
    let dir = scratch("render-identical");
    let scene = mixed_scene(&dir);
    let data = outcore_runtime::static_data::StaticData::open(&scene).unwrap();
    let kinds: Vec<u32> = data.chunks.iter().map(|c| c.kind).collect();
    assert!(
        kinds
            .iter()
            .filter(|&&k| k == pt_common::KIND_GEOMETRY)
            .count()
            >= 3,
        "several geometry chunks"
    );
    assert!(kinds.contains(&pt_common::KIND_TEXTURE), "texture tiles");
    let largest = data
        .chunks
        .iter()
        .map(|c| c.resident_bytes())
        .max()
        .unwrap() as f64
        / 1048576.0;
    let s = scene.to_str().unwrap();
    let render = |name: &str, extra: &[&str]| {
        let exr = dir.join(name);
        let seed = if extra.contains(&"--seed") {
            vec![]
        } else {
            vec!["--seed", "11"]
        };
        let mut args = vec!["render", s, "--out", exr.to_str().unwrap()];
        args.extend_from_slice(&seed);
        args.extend_from_slice(extra);
        (ok(&args), pixels(&exr))
    };
    let one_chunk = format!("{largest}");
    let (_, base) = render("t1.exr", &["--threads", "1"]);
    let (log, small) = render(
        "t2-small-cache.exr",
        &["--threads", "2", "--ram-cache-mb", &one_chunk],
    );
    // Reads ahead of idle processors (the default) put several reads in flight; without
    // them each processor reads for itself.
    let three_chunks = format!("{}", 3.0 * largest);
    let ahead_stats = dir.join("t2-read-ahead.stats.json");
    let (_, ahead) = render(
        "t2-read-ahead.exr",
        &[
            "--threads",
            "2",
            "--ram-cache-mb",
            &three_chunks,
            "--set",
            "storage.io_threads=3",
            "--stats",
            ahead_stats.to_str().unwrap(),
        ],
    );
    let (_, no_ahead) = render(
        "t2-no-read-ahead.exr",
        &[
            "--threads",
            "2",
            "--ram-cache-mb",
            &three_chunks,
            "--set",
            "storage.read_ahead_when_idle=false",
        ],
    );
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&ahead_stats).unwrap()).unwrap();
    // The control kernel declares its films (one per sample slot, plus the main film, 24
    // bytes a pixel on this 96x96 image) across the ABI to the runtime's memory accounting.
    let films = stats["kernels"]["control"]["host_memory_bytes"]
        .as_u64()
        .unwrap();
    let film = 96 * 96 * pt_common::film::Film::BYTES_PER_PIXEL;
    assert!(
        films.is_multiple_of(film) && (4..=1025).contains(&(films / film)),
        "control declares whole films, at least three slots and the main one: {films} bytes"
    );
    // --ram-cache-mb is the user's; the bundled pipeline leaves the pool to "auto": 15 % of
    // the process's memory (its limit, or the RAM), within 16 MiB and 1 GiB.
    let memory = &stats["memory"];
    assert_eq!(
        memory["auto_budgets"],
        serde_json::json!(["pools.transient_bytes"]),
        "{memory}"
    );
    let bytes = memory["bytes"].as_u64().unwrap() as f64;
    assert_eq!(
        stats["pool"]["capacity_bytes"].as_u64().unwrap(),
        ((bytes * 0.15) as u64).clamp(16 << 20, 1 << 30)
    );
    let cache = &stats["cache"];
    assert!(
        cache["prefetch_evictions"].as_u64().unwrap() > 0
            && stats["storage"]["read_ahead_when_idle"] == true,
        "with three chunks cached, reads ahead of idle processors evict: {cache}"
    );
    let (_, incore) = render("incore.exr", &["--threads", "2", "--engine", "incore"]);
    assert!(
        !log.contains("misses 0"),
        "a one-chunk cache must miss: {log}"
    );
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(
        bits(&base),
        bits(&small),
        "1 thread, all cached vs 2 threads, one chunk cached"
    );
    assert_eq!(bits(&base), bits(&ahead), "reads ahead of idle processors");
    assert_eq!(
        bits(&base),
        bits(&no_ahead),
        "no reads ahead of idle processors"
    );
    assert_eq!(bits(&base), bits(&incore), "pipeline vs in-core baseline");
    for other in [
        "t2-small-cache.exr",
        "t2-read-ahead.exr",
        "t2-no-read-ahead.exr",
        "incore.exr",
    ] {
        assert!(
            std::fs::read(dir.join("t1.exr")).unwrap() == std::fs::read(dir.join(other)).unwrap(),
            "EXR file bytes of {other}"
        );
    }
    let mean = base.iter().map(|&v| v as f64).sum::<f64>() / base.len() as f64;
    assert!(mean > 0.05, "the image is lit (mean {mean})");
    let (_, other_seed) = render("seed.exr", &["--seed", "12"]);
    assert_ne!(bits(&base), bits(&other_seed), "the seed changes the noise");
}

/// A scene larger than the RAM cache in a frame of at least four million paths: the control
/// kernel asks for 1M paths in flight, the runtime raises them and spills queues past half
/// the transient pool (`runtime/src/out_of_core.rs`), and the image is the same bit for bit
/// as with the control kernel's default cap, which a `--set` of it keeps. A shorter frame
/// is not raised, and says why.
#[test]
fn a_scene_larger_than_the_cache_gets_more_paths_in_flight_and_the_same_image() {
    let dir = scratch("render-out-of-core");
    let scene = mixed_scene(&dir);
    let data = outcore_runtime::static_data::StaticData::open(&scene).unwrap();
    let sizes: Vec<u64> = data.chunks.iter().map(|c| c.resident_bytes()).collect();
    let cache = 2 * sizes.iter().max().unwrap();
    assert!(
        cache < sizes.iter().sum(),
        "the scene is larger than the cache"
    );
    let cache_mb = format!("{}", cache as f64 / 1048576.0);
    let spill_dir = format!("pools.spill_dir={:?}", dir.to_str().unwrap());
    let render = |name: &str, extra: &[&str]| {
        let exr = dir.join(format!("{name}.exr"));
        let stats = dir.join(format!("{name}.stats.json"));
        let mut args = vec![
            "render",
            scene.to_str().unwrap(),
            "--threads",
            "2",
            "--ram-cache-mb",
            &cache_mb,
            "--set",
            &spill_dir,
            "--out",
            exr.to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let log = ok(&args);
        let stats: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
        (stats, pixels(&exr), log)
    };
    // 96 x 96 x 456 = 4,202,496 paths: at least four caps of 2^20.
    let (raised, raised_image, log) = render("raised", &["--spp", "456"]);
    assert!(
        log.contains("1048576 paths in flight spilling to disk"),
        "the summary says so: {log}"
    );
    let (kept, kept_image, log) = render(
        "kept",
        &[
            "--spp",
            "456",
            "--set",
            "parameters.max_paths_in_flight=262144",
        ],
    );
    assert!(!log.contains("paths in flight spilling"), "{log}");
    let pool = raised["pool"]["capacity_bytes"].as_u64().unwrap();
    assert_eq!(
        raised["out_of_core"],
        serde_json::json!({"data_larger_than_cache": true, "raised": true,
            "parameters": {"max_paths_in_flight": 1 << 20},
            "spill_above_bytes": pool / 2, "transient_bytes": null, "why": null})
    );
    let why = &kept["out_of_core"];
    assert!(
        why["raised"] == false
            && why["why"]
                .as_str()
                .unwrap()
                .contains("--set gives parameters.max_paths_in_flight"),
        "{why}"
    );
    let (short, _, log) = render("short", &["--spp", "8"]);
    assert!(!log.contains("paths in flight spilling"), "{log}");
    let why = &short["out_of_core"];
    assert!(
        why["raised"] == false
            && why["why"]
                .as_str()
                .unwrap()
                .contains("kernel control: the frame is 73728 paths"),
        "{why}"
    );
    assert_eq!(short["spill"]["threshold_bytes"], 0);
    assert_eq!(
        raised["spill"]["threshold_bytes"],
        pool / 2,
        "{}",
        raised["spill"]
    );
    assert_eq!(kept["spill"]["threshold_bytes"], 0, "{}", kept["spill"]);
    // The cap sizes the control kernel's film slots, which it declares.
    let films = |s: &serde_json::Value| {
        s["kernels"]["control"]["host_memory_bytes"]
            .as_u64()
            .unwrap()
            / (96 * 96 * pt_common::film::Film::BYTES_PER_PIXEL)
    };
    let slots = |cap| pt_common::film_slots::slot_count(96, 96, cap) as u64 + 1;
    assert_eq!(films(&raised), slots(1 << 20));
    assert_eq!(films(&kept), slots(1 << 18));
    assert!(slots(1 << 20) > slots(1 << 18));
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert!(
        bits(&raised_image) == bits(&kept_image),
        "the paths in flight do not change the image"
    );
}

/// A scene of one geometry chunk (the mixed scene in 64 MiB chunks: the Cornell box, the
/// bunny and Spot, 76K triangles) is searched through its eight-wide BVH by the kernels and
/// by the in-core engine alike, so the two engines still give the same image bit for bit.
#[test]
fn a_one_chunk_scene_renders_the_same_in_both_engines() {
    let dir = scratch("render-one-chunk");
    mixed_scene(&dir);
    let one = dir.join("static-one");
    ok(&[
        "preprocess",
        dir.join("mixed.json").to_str().unwrap(),
        "--out",
        one.to_str().unwrap(),
        "--chunk-mb",
        "64",
        "--tile-px",
        "128",
    ]);
    let data = outcore_runtime::static_data::StaticData::open(&one).unwrap();
    let geometry = data
        .chunks
        .iter()
        .filter(|c| c.kind == pt_common::KIND_GEOMETRY)
        .count();
    assert_eq!(geometry, 1, "one geometry chunk");
    let render = |name: &str, engine: &str| {
        let exr = dir.join(name);
        ok(&[
            "render",
            one.to_str().unwrap(),
            "--out",
            exr.to_str().unwrap(),
            "--threads",
            "2",
            "--engine",
            engine,
            "--seed",
            "5",
        ]);
        pixels(&exr)
    };
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let (pipeline, incore) = (
        render("pipeline.exr", "pipeline"),
        render("incore.exr", "incore"),
    );
    assert_eq!(
        bits(&pipeline),
        bits(&incore),
        "pipeline vs in-core baseline"
    );
    let mean = pipeline.iter().map(|&v| v as f64).sum::<f64>() / pipeline.len() as f64;
    assert!(mean > 0.05, "the image is lit (mean {mean})");
}

/// Writes an icosphere of radius `r` around `c` (subdivided `n` times) as OBJ faces, facing
/// outwards or inwards, starting at vertex index `base`.
fn icosphere(c: [f32; 3], r: f32, n: u32, inward: bool, base: usize, out: &mut String) -> usize {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut v: Vec<[f32; 3]> = vec![
        [-1., t, 0.],
        [1., t, 0.],
        [-1., -t, 0.],
        [1., -t, 0.],
        [0., -1., t],
        [0., 1., t],
        [0., -1., -t],
        [0., 1., -t],
        [t, 0., -1.],
        [t, 0., 1.],
        [-t, 0., -1.],
        [-t, 0., 1.],
    ];
    let mut f: Vec<[usize; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..n {
        let mut g = Vec::new();
        let mut mid = std::collections::HashMap::new();
        let mut m = |a: usize, b: usize, v: &mut Vec<[f32; 3]>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                v.push([0, 1, 2].map(|k| (v[a][k] + v[b][k]) / 2.0));
                v.len() - 1
            })
        };
        for [a, b, c] in f {
            let (ab, bc, ca) = (m(a, b, &mut v), m(b, c, &mut v), m(c, a, &mut v));
            g.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        f = g;
    }
    for p in &v {
        let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        out.push_str(&format!(
            "v {} {} {}\n",
            c[0] + p[0] / l * r,
            c[1] + p[1] / l * r,
            c[2] + p[2] / l * r
        ));
    }
    for [a, b, cc] in f {
        let (b, cc) = if inward { (cc, b) } else { (b, cc) };
        out.push_str(&format!(
            "f {} {} {}\n",
            base + a + 1,
            base + b + 1,
            base + cc + 1
        ));
    }
    base + v.len()
}

/// A closed white (albedo 1) Lambertian sphere inside an enclosure that emits radiance 1
/// inwards: every point of the convex sphere sees only the enclosure, so every pixel, on
/// the sphere or not, converges to exactly 1.
#[test]
fn white_furnace_converges_to_the_emitted_radiance() {
    let dir = scratch("render-furnace");
    let mut obj = String::from("mtllib furnace.mtl\nusemtl enclosure\n");
    let base = icosphere([0.0; 3], 10.0, 2, true, 0, &mut obj);
    obj.push_str("usemtl white\n");
    icosphere([0.0; 3], 2.0, 3, false, base, &mut obj);
    std::fs::write(dir.join("furnace.obj"), obj).unwrap();
    std::fs::write(
        dir.join("furnace.mtl"),
        "newmtl enclosure\nKd 0 0 0\nKe 1 1 1\nnewmtl white\nKd 1 1 1\n",
    )
    .unwrap();
    let scene = serde_json::json!({
        "camera": {"eye": [0, 0, -6], "target": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 50, "width": 64, "height": 64},
        "models": [{"obj": "furnace.obj"}], "render": {"spp": 64, "max_depth": 4}
    });
    std::fs::write(dir.join("furnace.json"), scene.to_string()).unwrap();
    let out = dir.join("static");
    ok(&[
        "preprocess",
        dir.join("furnace.json").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let exr = dir.join("furnace.exr");
    ok(&[
        "render",
        out.to_str().unwrap(),
        "--out",
        exr.to_str().unwrap(),
    ]);
    let px = pixels(&exr);
    let mean = px.iter().map(|&v| v as f64).sum::<f64>() / px.len() as f64;
    assert!(
        (mean - 1.0).abs() < 0.01,
        "mean radiance {mean}, expected 1"
    );
    // The centre pixels see the sphere; they converge to 1 too.
    let centre: Vec<f32> = (28..36)
        .flat_map(|y| (28..36).flat_map(move |x| (0..3).map(move |c| (y * 64 + x) * 3 + c)))
        .map(|i| px[i])
        .collect();
    let cmean = centre.iter().map(|&v| v as f64).sum::<f64>() / centre.len() as f64;
    assert!(
        (cmean - 1.0).abs() < 0.03,
        "sphere radiance {cmean}, expected 1"
    );
}

#[test]
fn the_direct_lighting_pipeline_equals_depth_two_path_tracing() {
    let dir = scratch("render-direct");
    let rt = workspace_root().join("pipelines/raytracer.json");
    let (a, b, c) = (dir.join("rt.exr"), dir.join("pt2.exr"), dir.join("pt.exr"));
    ok(&[
        "render",
        "--pipeline",
        rt.to_str().unwrap(),
        "--spp",
        "2",
        "--out",
        a.to_str().unwrap(),
    ]);
    ok(&[
        "render",
        "--max-depth",
        "2",
        "--spp",
        "2",
        "--out",
        b.to_str().unwrap(),
    ]);
    ok(&["render", "--spp", "2", "--out", c.to_str().unwrap()]);
    let (a, b, c) = (pixels(&a), pixels(&b), pixels(&c));
    assert_eq!(a, b);
    // Away from the light itself (radiance 17), indirect light adds a lot.
    let sum = |v: &[f32]| v.iter().map(|&x| x.min(1.0) as f64).sum::<f64>();
    assert!(
        sum(&c) > 1.3 * sum(&a),
        "indirect light adds energy: {} vs {}",
        sum(&c),
        sum(&a)
    );
}

/// The front end reads the rays traced from the counter the tracing kernels declare, not
/// from kernel names: a pipeline that renames them reports the same rays, and the counter
/// is what the tracing kernels took in less what they sent on to the next chunk.
#[test]
fn a_pipeline_that_renames_its_kernels_reports_the_same_rays() {
    let dir = scratch("render-renamed");
    let text = std::fs::read_to_string(workspace_root().join("pipelines/pathtracer.json"))
        .unwrap()
        .replace("\"ray_trace", "\"closest_hits")
        .replace("\"shadow_trace", "\"any_hits");
    let renamed = dir.join("renamed-pipeline.json");
    std::fs::write(&renamed, text).unwrap();
    let render = |name: &str, extra: &[&str]| {
        let stats = dir.join(format!("{name}.json"));
        let exr = dir.join(format!("{name}.exr"));
        let mut args = vec!["render", "--spp", "1", "--seed", "2", "--threads", "2"];
        args.extend_from_slice(&[
            "--out",
            exr.to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
        ]);
        args.extend_from_slice(extra);
        let log = ok(&args);
        let stats: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&stats).unwrap()).unwrap();
        (log, stats)
    };
    let (_, bundled) = render("bundled", &[]);
    let (log, renamed) = render("renamed", &["--pipeline", renamed.to_str().unwrap()]);
    let rays = bundled["counters"]["rays"].as_u64().unwrap();
    assert!(rays > 512 * 512, "at least one ray a pixel: {rays}");
    assert_eq!(renamed["counters"]["rays"].as_u64(), Some(rays));
    let traced = |k: &serde_json::Value| {
        k["cpu"]["items_in"].as_u64().unwrap() + k["gpu"]["items_in"].as_u64().unwrap()
            - k["ports"]["continue"].as_u64().unwrap()
    };
    let kernels = &renamed["kernels"];
    assert_eq!(
        traced(&kernels["closest_hits"]) + traced(&kernels["any_hits"]),
        rays
    );
    assert_eq!(
        kernels["closest_hits"]["counters"]["rays"].as_u64(),
        Some(traced(&kernels["closest_hits"]))
    );
    assert!(!log.contains(" 0.00 Mrays/s"), "{log}");
}

/// Outputs that would overwrite each other or a file the user has are refused before any
/// rendering, and a checkpoint that replaces the one it resumes is not one of those.
#[test]
fn outputs_that_collide_or_exist_are_refused_before_rendering() {
    let dir = scratch("render-outputs");
    let cache = dir.join("cache");
    let run = |args: &[&str]| {
        let r = outcore_with_cache(&cache, args);
        (
            r.status.code(),
            String::from_utf8_lossy(&r.stderr).into_owned(),
        )
    };
    let path = |name: &str| dir.join(name).to_str().unwrap().to_owned();
    let (code, e) = run(&["render", "--spp", "1", "--out", &path("x.png")]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("x.png") && e.contains(".exr"), "{e}");
    assert!(!dir.join("x.png").exists(), "nothing written");
    let (code, e) = run(&[
        "render",
        "--spp",
        "1",
        "--out",
        &path("same.exr"),
        "--png",
        &path("same.exr"),
    ]);
    assert_eq!(code, Some(1), "{e}");
    assert!(
        e.contains("same.exr") && e.contains("--out") && e.contains("--png"),
        "{e}"
    );
    assert!(!dir.join("same.exr").exists(), "no empty file left behind");
    let (code, e) = run(&[
        "render",
        "--spp",
        "1",
        "--out",
        &path("a.exr"),
        "--stats",
        &format!("{}/./a.exr", dir.display()),
    ]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("--stats"), "{e}");
    // An existing checkpoint file is the user's.
    std::fs::write(dir.join("keep.ck"), b"mine").unwrap();
    let (code, e) = run(&[
        "render",
        "--spp",
        "1",
        "--out",
        &path("b.exr"),
        "--checkpoint",
        &path("keep.ck"),
    ]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("keep.ck") && e.contains("--force"), "{e}");
    assert_eq!(std::fs::read(dir.join("keep.ck")).unwrap(), b"mine");
    // A checkpoint in a directory that does not exist is found before the render.
    let (code, e) = run(&[
        "render",
        "--spp",
        "1",
        "--out",
        &path("c.exr"),
        "--checkpoint",
        &path("no-such-dir/ck.bin"),
    ]);
    assert_eq!(code, Some(1), "{e}");
    assert!(
        e.contains("no-such-dir") && e.contains("not a directory"),
        "{e}"
    );
    assert!(!dir.join("c.exr").exists());
}

#[test]
fn bad_render_input_is_refused_clearly() {
    let dir = scratch("render-bad");
    let cache = dir.join("cache");
    let err = |args: &[&str]| {
        let r = outcore_with_cache(&cache, args);
        assert_eq!(r.status.code(), Some(1), "{args:?} should fail");
        String::from_utf8_lossy(&r.stderr).into_owned()
    };
    let exr = dir.join("x.exr");
    let e = err(&[
        "render",
        "--pipeline",
        "no-such-pipeline.json",
        "--out",
        exr.to_str().unwrap(),
    ]);
    assert!(
        e.contains("no-such-pipeline.json") && e.contains("cannot read pipeline"),
        "{e}"
    );
    let e = err(&[
        "render",
        "--mpi",
        "--spp",
        "1",
        "--out",
        dir.join("m.exr").to_str().unwrap(),
    ]);
    assert!(
        e.contains("built without MPI") && e.contains("--features"),
        "{e}"
    );
    let e = err(&["render", "--spp", "0"]);
    assert!(e.contains("--spp must be at least 1"), "{e}");
    for engine in ["incore", "pipeline"] {
        let e = err(&["render", "--engine", engine, "--threads", "100000"]);
        assert!(
            e.contains("--threads 100000 is more than 1024"),
            "{engine}: {e}"
        );
    }
    let e = err(&["render", "--out", "/no/such/dir/x.exr"]);
    assert!(
        e.contains("/no/such/dir") && e.contains("cannot write there"),
        "{e}"
    );
    std::fs::write(&exr, b"precious").unwrap();
    let e = err(&["render", "--spp", "1", "--out", exr.to_str().unwrap()]);
    assert!(e.contains("already exists; pass --force"), "{e}");
    assert_eq!(
        std::fs::read(&exr).unwrap(),
        b"precious",
        "nothing is overwritten without --force"
    );
    let broken = dir.join("broken.json");
    let mut p: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(workspace_root().join("pipelines/pathtracer.json")).unwrap(),
    )
    .unwrap();
    p["kernels"]
        .as_array_mut()
        .unwrap()
        .retain(|k| k["name"] != "shade");
    std::fs::write(&broken, p.to_string()).unwrap();
    let e = err(&[
        "render",
        "--pipeline",
        broken.to_str().unwrap(),
        "--out",
        dir.join("y.exr").to_str().unwrap(),
    ]);
    assert!(e.contains("unknown kernel \"shade\""), "{e}");
    // A scene without lights renders black, with one warning.
    std::fs::write(dir.join("dark.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    std::fs::write(
        dir.join("dark.json"),
        r#"{"models": [{"obj": "dark.obj"}]}"#,
    )
    .unwrap();
    let dark = dir.join("dark.exr");
    let r = outcore_with_cache(
        &cache,
        &[
            "render",
            dir.join("dark.json").to_str().unwrap(),
            "--spp",
            "1",
            "--out",
            dark.to_str().unwrap(),
        ],
    );
    let log = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{log}");
    assert_eq!(log.matches("no lights").count(), 1, "{log}");
    assert!(pixels(&dark).iter().all(|&v| v == 0.0));
    // A corrupt chunk is named.
    let scene = dir.join("cache/scenes");
    let cached = std::fs::read_dir(&scene)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.is_dir() && p.to_string_lossy().contains("dark-"))
        .unwrap();
    let chunk = cached.join("chunk-000000.bin");
    let mut bytes = std::fs::read(&chunk).unwrap();
    let n = bytes.len();
    bytes[n - 5] ^= 0xff;
    std::fs::write(&chunk, bytes).unwrap();
    let render_cached = |out: &str| {
        err(&[
            "render",
            cached.to_str().unwrap(),
            "--spp",
            "1",
            "--out",
            dir.join(out).to_str().unwrap(),
        ])
    };
    let e = render_cached("z.exr");
    assert!(
        e.contains("chunk-000000.bin") && e.contains("corrupt"),
        "{e}"
    );
    // A scene preprocessed by an older build is refused with what to do about it, even where
    // its fields are not this format's.
    let manifest = cached.join("manifest.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    m["application"]["pt"]["format"] = serde_json::json!(1);
    m["application"]["pt"]["retired_field"] = serde_json::json!(0);
    for material in m["application"]["pt"]["materials"].as_array_mut().unwrap() {
        material
            .as_object_mut()
            .unwrap()
            .remove("light_pdf_area")
            .unwrap();
    }
    std::fs::write(&manifest, m.to_string()).unwrap();
    let e = render_cached("old.exr");
    assert!(
        e.contains(&*cached.to_string_lossy())
            && e.contains("scene format 1")
            && e.contains("outcore preprocess"),
        "{e}"
    );
}

/// A scene's preprocessed cache is found again after a render writes its image, preview and
/// statistics next to the scene file, and is rebuilt when a file preprocessing reads changes;
/// the version it replaces is removed unless a render still holds it.
#[test]
fn outputs_written_next_to_a_scene_keep_its_cache_and_changed_inputs_rebuild_it() {
    let dir = scratch("render-cache-key");
    let cache = dir.join("cache");
    let assets = workspace_root().join("preprocess/assets/cornell");
    for f in ["cornell.obj", "cornell.mtl"] {
        std::fs::copy(assets.join(f), dir.join(f)).unwrap();
    }
    let scene = outcore_tests::write_json(
        &dir,
        "box.json",
        &serde_json::json!({
            "camera": {"eye": [278, 273, -800], "target": [278, 273, 0], "up": [0, 1, 0],
                       "fov_y_deg": 39.3, "width": 16, "height": 16},
            "models": [{"obj": "cornell.obj"}],
        }),
    );
    let render = || {
        let r = outcore_with_cache(
            &cache,
            &[
                "render",
                scene.to_str().unwrap(),
                "--spp",
                "1",
                "--gpus",
                "0",
                "--force",
                "--out",
                dir.join("box.exr").to_str().unwrap(),
                "--stats",
                dir.join("box-stats.json").to_str().unwrap(),
            ],
        );
        let err = String::from_utf8_lossy(&r.stderr).into_owned();
        assert!(r.status.success(), "{err}");
        err.contains("preprocessing")
    };
    assert!(render(), "the first render preprocesses");
    assert!(dir.join("box.png").is_file() && dir.join("box-stats.json").is_file());
    assert!(!render(), "its own outputs must not invalidate the cache");
    // A changed material file is an input: the scene is preprocessed again.
    let mtl = dir.join("cornell.mtl");
    let mut text = std::fs::read_to_string(&mtl).unwrap();
    text.push_str("\n# edited\n");
    std::fs::write(&mtl, text).unwrap();
    assert!(render(), "an edited MTL file rebuilds the cache");
    assert!(!render());
    let scenes = cache.join("scenes");
    let versions = || {
        let mut v: Vec<String> = std::fs::read_dir(&scenes)
            .unwrap()
            .flatten()
            .filter(|e| e.path().is_dir())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    let current = versions();
    assert_eq!(
        current.len(),
        1,
        "the earlier version is evicted: {current:?}"
    );
    // A version another render holds stays, and goes once it is released.
    let held = std::fs::File::open(scenes.join(format!("{}.lock", current[0]))).unwrap();
    held.lock_shared().unwrap();
    std::fs::write(&mtl, std::fs::read_to_string(&mtl).unwrap() + "# again\n").unwrap();
    assert!(render());
    assert_eq!(versions().len(), 2, "a version in use is kept");
    drop(held);
    assert!(!render(), "the new version is found again");
    assert!(!scenes.join(format!("{}.lock", current[0])).exists());
    let left = versions();
    assert_eq!(left.len(), 1, "the released version is evicted: {left:?}");
    assert_ne!(left, current);
}
