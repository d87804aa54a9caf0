//! Depth of field: the bundled Cornell box through a thin lens against Mitsuba 3's
//! `thinlens` sensor (the reference made by `tests/fixtures/references/make_references.py thinlens`),
//! and the same through the in-core engine.

use outcore_tests::compare::{compare, read_exr};
use outcore_tests::scenes::outcore_ok;
use outcore_tests::{scratch, workspace_root};

/// The Cornell box at 128x128 and 64 spp through a lens of radius 60 focused 1000 along the
/// view, against Mitsuba's 8 x 512-spp reference of the same. make_references.py thinlens measured
/// Mitsuba's own 64-spp render of it at a corrected relMSE of MITSUBA_AT_64; outcore must
/// stay within 2x of that, with every channel's mean within 1 %. A pinhole render of the
/// same view must fail the comparison, so that it shows the lens.
const MITSUBA_AT_64: f64 = 0.003101;

#[test]
fn a_thin_lens_matches_mitsuba_s() {
    let dir = scratch("depth-of-field");
    let scene = outcore_preprocess::assets::write_cornell(&dir).unwrap();
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&scene).unwrap()).unwrap();
    v["camera"]["width"] = 128.into();
    v["camera"]["height"] = 128.into();
    let pinhole = outcore_tests::write_json(&dir, "pinhole.json", &v);
    v["camera"]["aperture_radius"] = 60.0.into();
    v["camera"]["focus_distance"] = 1000.0.into();
    let lens = outcore_tests::write_json(&dir, "lens.json", &v);
    let refs = workspace_root().join("tests/fixtures/references");
    let reference = read_exr(&refs.join("cornell_thinlens_ref.exr")).unwrap();
    let var = read_exr(&refs.join("cornell_thinlens_ref_var.exr")).unwrap();
    let render = |scene: &std::path::Path, name: &str, engine: &str| {
        let exr = dir.join(format!("{name}.exr"));
        outcore_ok(&[
            "render",
            scene.to_str().unwrap(),
            "--spp",
            "64",
            "--seed",
            "3",
            "--engine",
            engine,
            "--out",
            exr.to_str().unwrap(),
        ]);
        compare(&read_exr(&exr).unwrap(), &reference, Some(&var)).unwrap()
    };
    for engine in ["pipeline", "incore"] {
        let m = render(&lens, &format!("lens-{engine}"), engine);
        eprintln!(
            "{engine}: corrected relMSE {:.6}, channel means off by {:?}",
            m.rel_mse_corrected, m.mean_ratio_error
        );
        assert!(
            m.rel_mse_corrected <= 2.0 * MITSUBA_AT_64,
            "{engine}: corrected relMSE {} > 2 x {MITSUBA_AT_64}",
            m.rel_mse_corrected
        );
        for (c, e) in m.mean_ratio_error.iter().enumerate() {
            assert!(
                e.abs() < 0.01,
                "{engine}: channel {c} mean off by {:.3} %",
                e * 100.0
            );
        }
    }
    let sharp = render(&pinhole, "pinhole", "pipeline");
    assert!(
        sharp.rel_mse_corrected > 2.0 * MITSUBA_AT_64,
        "without the lens the image is as close ({}): the comparison cannot see the lens",
        sharp.rel_mse_corrected
    );
}
