//! The environment light (a constant sky): the bundled Cornell box under a sky that shines in
//! through its open front, against Mitsuba 3's `constant` emitter (the reference made by
//! `tests/fixtures/references/make_references.py sky`), in both engines; a scene lit by the
//! sky alone is not taken for one without lights.

use outcore_tests::compare::read_exr;
use outcore_tests::scenes::{against_reference, assert_within_noise, cornell_json, outcore_ok};
use outcore_tests::scratch;

/// make_references.py measured Mitsuba's own 64-spp render of the sky scene at this corrected
/// relMSE; outcore must be within noise of its reference.
const MITSUBA_AT_64: f64 = 0.007255;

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
