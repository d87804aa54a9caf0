//! The environment light. A constant sky: the bundled Cornell box under a sky that shines in
//! through its open front, against Mitsuba 3's `constant` emitter (the reference made by
//! `tests/fixtures/references/make_references.py sky`). An environment image: glass, gold
//! and diffuse spheres on a floor under a sky with a small bright sun, against Mitsuba 3's
//! `envmap` (`make_references.py envmap`). Both in both engines; the image's tiles streamed
//! through a cache of one chunk give the in-core engine's bits; a scene lit by the sky alone
//! is not taken for one without lights; bad environments are refused with the file named.

use outcore_tests::compare::read_exr;
use outcore_tests::scenes::{
    against_reference, assert_refused, assert_within_noise, chunks_of_kind, cornell_json,
    largest_chunk_mb, outcore_ok, render_bits,
};
use outcore_tests::{scratch, workspace_root};
use std::path::{Path, PathBuf};

/// make_references.py measured Mitsuba's own 64-spp render of the sky scene at this corrected
/// relMSE; outcore must be within noise of its reference.
const MITSUBA_AT_64: f64 = 0.007255;

/// The same for the envmap scene.
const MITSUBA_ENVMAP_AT_64: f64 = 0.025080;

const GOLD_ETA: [f32; 3] = [0.166, 0.421, 1.373];
const GOLD_K: [f32; 3] = [3.15, 2.34, 1.80];

/// make_references.py's envmap scene at 128x128 (with the sky image `sky`, relative to `dir`).
fn envmap_json(dir: &Path, sky: &str) -> serde_json::Value {
    let refs = workspace_root().join("tests/fixtures/references");
    for f in ["sphere.obj", "floor.obj", "sky.exr"] {
        std::fs::copy(refs.join(f), dir.join(f)).unwrap();
    }
    let sphere = |centre: [f32; 3], radius: f32, material: serde_json::Value| {
        serde_json::json!({
            "obj": "sphere.obj",
            "transform": {"translate": centre, "scale": radius},
            "material": material
        })
    };
    serde_json::json!({
        "camera": {"eye": [0, 150, -450], "target": [0, 50, 0], "up": [0, 1, 0],
                   "fov_y_deg": 40, "width": 128, "height": 128},
        "render": {"max_depth": 8},
        "models": [
            {"obj": "floor.obj", "material": {"kd": [0.5, 0.5, 0.5]}},
            sphere([-130.0, 60.0, 0.0], 60.0,
                   serde_json::json!({"surface": {"type": "dielectric", "ior": 1.5}})),
            sphere([0.0, 60.0, 120.0], 60.0,
                   serde_json::json!({"surface": {"type": "conductor", "eta": GOLD_ETA,
                                                  "k": GOLD_K, "alpha_x": 0.2, "alpha_y": 0.2}})),
            sphere([130.0, 60.0, 0.0], 60.0,
                   serde_json::json!({"surface": {"type": "dielectric", "ior": 1.5,
                                                  "alpha_x": 0.2, "alpha_y": 0.2}})),
            sphere([0.0, 40.0, -100.0], 40.0, serde_json::json!({"kd": [0.7, 0.15, 0.1]}))
        ],
        "environment": {"file": sky}
    })
}

fn envmap_scene(dir: &Path) -> PathBuf {
    outcore_tests::write_json(dir, "envmap.json", &envmap_json(dir, "sky.exr"))
}

#[test]
fn an_environment_image_matches_mitsuba_s() {
    let dir = scratch("environment-image");
    let scene = envmap_scene(&dir);
    for engine in ["pipeline", "incore"] {
        let m = against_reference(&scene, &dir, "envmap", engine, 64);
        assert_within_noise(&m, MITSUBA_ENVMAP_AT_64, engine);
    }
}

#[test]
fn environment_image_tiles_stream_through_a_cache_of_one_chunk() {
    let dir = scratch("environment-tiles");
    let scene = envmap_scene(&dir);
    let out = dir.join("static");
    outcore_ok(&[
        "preprocess",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--tile-px",
        "32",
    ]);
    let sky_tiles = chunks_of_kind(&out, pt_common::KIND_SKY);
    assert_eq!(sky_tiles, 8 * 4, "the 256 x 128 sky in tiles of 32");
    let one_chunk = largest_chunk_mb(&out);
    let s = out.to_str().unwrap();
    let args = ["--spp", "4", "--seed", "5"];
    let (incore, _) = render_bits(
        &out,
        &dir.join("incore.exr"),
        &[&args[..], &["--engine", "incore"]].concat(),
    );
    let (streamed, _) = render_bits(
        &out,
        &dir.join("streamed.exr"),
        &[&args[..], &["--gpus", "0", "--ram-cache-mb", &one_chunk]].concat(),
    );
    assert!(
        incore == streamed,
        "{s}: the streamed sky differs from the in-core one"
    );
    assert!(incore.iter().any(|&b| f32::from_bits(b) > 0.0));
}

#[test]
fn bad_environments_are_refused_with_the_file_named() {
    let dir = scratch("environment-bad");
    let write = |name: &str, v: serde_json::Value| outcore_tests::write_json(&dir, name, &v);
    let missing = write("missing.json", envmap_json(&dir, "nowhere.exr"));
    assert_refused(&missing, "nowhere.exr", "cannot read environment image");
    std::fs::write(dir.join("text.hdr"), "not an image").unwrap();
    let garbage = write("garbage.json", envmap_json(&dir, "text.hdr"));
    assert_refused(&garbage, "text.hdr", "environment image");
    let mut both = envmap_json(&dir, "sky.exr");
    both["environment"]["radiance"] = serde_json::json!([1, 1, 1]);
    let both = write("both.json", both);
    assert_refused(&both, "both.json", "radiance or file, not both");
    let mut negative = envmap_json(&dir, "sky.exr");
    negative["environment"]["scale"] = serde_json::json!(-2);
    let negative = write("negative.json", negative);
    assert_refused(&negative, "negative.json", "scale -2 must be");
}

const SKY: [f32; 3] = [0.3, 0.45, 0.8];

#[test]
fn a_constant_sky_matches_mitsuba_s() {
    let dir = scratch("environment");
    let mut v = cornell_json(&dir, 128);
    v["environment"] = serde_json::json!({ "radiance": SKY });
    let sky = outcore_tests::write_json(&dir, "sky.json", &v);
    for engine in ["pipeline", "incore"] {
        let m = against_reference(&sky, &dir, "sky", engine, 64);
        assert_within_noise(&m, MITSUBA_AT_64, engine);
    }
}

#[test]
fn a_scene_lit_by_the_sky_alone_renders_and_is_not_warned_of() {
    let dir = scratch("environment-alone");
    std::fs::write(
        dir.join("floor.obj"),
        "v -1 0 -1\nv 1 0 -1\nv 1 0 1\nv -1 0 1\nf 1 3 2\nf 1 4 3\n",
    )
    .unwrap();
    let scene = serde_json::json!({
        "camera": {"eye": [0, 2, -3], "target": [0, 0, 0], "up": [0, 1, 0], "width": 16, "height": 16},
        "models": [{"file": "floor.obj", "material": {"kd": [0.5, 0.5, 0.5]}}],
        "environment": {"radiance": [1, 1, 1]}
    });
    let path = outcore_tests::write_json(&dir, "sky-only.json", &scene);
    let exr = dir.join("sky-only.exr");
    let err = outcore_ok(&[
        "render",
        path.to_str().unwrap(),
        "--spp",
        "16",
        "--out",
        exr.to_str().unwrap(),
    ]);
    assert!(!err.contains("warning"), "{err}");
    let image = read_exr(&exr).unwrap();
    // Every pixel sees the floor (albedo 0.5 under a white sky: radiance 0.5) or the sky (1).
    let mean = image.data.iter().map(|&v| f64::from(v)).sum::<f64>() / image.data.len() as f64;
    assert!(mean > 0.45 && mean < 1.0, "mean {mean}");
    let bad = serde_json::json!({
        "models": [{"file": "floor.obj"}],
        "environment": {"radiance": [1, -1, 1]}
    });
    let path = outcore_tests::write_json(&dir, "bad.json", &bad);
    let r = outcore_tests::outcore(&[
        "render",
        path.to_str().unwrap(),
        "--out",
        dir.join("bad.exr").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success() && err.contains("bad.json") && err.contains("environment: radiance"),
        "{err}"
    );
}
