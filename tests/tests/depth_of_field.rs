//! Depth of field: the bundled Cornell box through a thin lens against Mitsuba 3's
//! `thinlens` sensor (the reference made by `tests/fixtures/references/make_references.py
//! thinlens`), in both engines.

use outcore_tests::scenes::{against_reference, assert_within_noise, cornell_json};
use outcore_tests::scratch;

/// make_references.py measured Mitsuba's own 64-spp render of the lens view at this
/// corrected relMSE.
const MITSUBA_AT_64: f64 = 0.003101;

/// The Cornell box at 128x128 and 64 spp through a lens of radius 60 focused 1000 along the
/// view is within noise of Mitsuba's 8 x 512-spp reference. At 256 spp, where the renders'
/// own noise is small, a pinhole render of the same view must be at least three times as far
/// from it as the lens render, so that the comparison shows the lens.
#[test]
fn a_thin_lens_matches_mitsuba_s() {
    let dir = scratch("depth-of-field");
    let mut v = cornell_json(&dir, 128);
    let pinhole = outcore_tests::write_json(&dir, "pinhole.json", &v);
    v["camera"]["aperture_radius"] = 60.0.into();
    v["camera"]["focus_distance"] = 1000.0.into();
    let lens = outcore_tests::write_json(&dir, "lens.json", &v);
    for engine in ["pipeline", "incore"] {
        let m = against_reference(&lens, &dir, "thinlens", engine, 64);
        assert_within_noise(&m, MITSUBA_AT_64, engine);
    }
    let at = |scene: &std::path::Path, name: &str| {
        let d = dir.join(name);
        std::fs::create_dir_all(&d).unwrap();
        against_reference(scene, &d, "thinlens", "pipeline", 256).rel_mse_corrected
    };
    let (blurred, sharp) = (at(&lens, "lens-256"), at(&pinhole, "pinhole-256"));
    assert!(
        sharp > 3.0 * blurred,
        "without the lens the image is nearly as close ({sharp} against {blurred}): the \
         comparison cannot see the lens"
    );
}
