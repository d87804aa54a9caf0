//! Point, spot and distant lights: the bundled Cornell box lit by its own light and by a
//! point light, a hard-edged spotlight and a sun, against Mitsuba 3's `point`, `spot` and
//! `directional` emitters (the reference made by
//! `tests/fixtures/references/make_references.py lights`), from a scene JSON in both
//! engines and from pbrt-v4 text (`LightSource "point"`, `"spot"`, `"distant"`); and a light
//! out of range refused with the file and the parameter named.

use outcore_tests::scenes::{
    against_reference, assert_refused, assert_within_noise, cornell_as_pbrt, cornell_json,
};
use outcore_tests::scratch;

/// make_references.py measured Mitsuba's own 64-spp render of the lights scene at this
/// corrected relMSE; outcore must be within noise of its reference.
const MITSUBA_AT_64: f64 = 0.015270;

const POINT: ([f32; 3], [f32; 3]) = ([278.0, 420.0, 280.0], [1.0e5, 0.9e5, 0.7e5]);
const SPOT: ([f32; 3], [f32; 3], f32, [f32; 3]) = (
    [450.0, 520.0, 80.0],
    [185.0, 165.0, 169.0],
    20.0,
    [2.0e5, 2.5e5, 3.0e5],
);
const SUN: ([f32; 3], [f32; 3]) = ([-0.3, -0.4, 1.0], [1.2, 1.1, 0.9]);

#[test]
fn point_spot_and_distant_lights_match_mitsuba_s() {
    let dir = scratch("lights");
    let mut v = cornell_json(&dir, 128);
    v["lights"] = serde_json::json!([
        {"type": "point", "position": POINT.0, "intensity": POINT.1},
        {"type": "spot", "position": SPOT.0, "target": SPOT.1, "intensity": SPOT.3,
         "cone_angle_deg": SPOT.2, "cone_delta_deg": 0},
        {"type": "distant", "direction": SUN.0, "irradiance": SUN.1}
    ]);
    let json = outcore_tests::write_json(&dir, "lights.json", &v);
    for engine in ["pipeline", "incore"] {
        let m = against_reference(&json, &dir, "lights", engine, 64);
        assert_within_noise(&m, MITSUBA_AT_64, engine);
    }

    let camera: serde_json::Value =
        serde_json::from_str(outcore_preprocess::assets::CORNELL_CAMERA).unwrap();
    let v3 = |v: [f32; 3]| format!("{} {} {}", v[0], v[1], v[2]);
    let mut text = cornell_as_pbrt(&dir, &camera, 128, 64, 8);
    // pbrt's distant light travels from `from` to `to`.
    text.push_str(&format!(
        "LightSource \"point\" \"point3 from\" [ {} ] \"rgb I\" [ {} ]\n\
         LightSource \"spot\" \"point3 from\" [ {} ] \"point3 to\" [ {} ] \"float coneangle\" {}\n  \
         \"float conedelta\" 0 \"rgb I\" [ {} ]\n\
         LightSource \"distant\" \"point3 from\" [ 0 0 0 ] \"point3 to\" [ {} ] \"rgb L\" [ {} ]\n",
        v3(POINT.0),
        v3(POINT.1),
        v3(SPOT.0),
        v3(SPOT.1),
        SPOT.2,
        v3(SPOT.3),
        v3(SUN.0),
        v3(SUN.1)
    ));
    let from_pbrt = dir.join("pbrt");
    std::fs::create_dir_all(&from_pbrt).unwrap();
    let pbrt = from_pbrt.join("lights.pbrt");
    std::fs::write(&pbrt, text).unwrap();
    let m = against_reference(&pbrt, &from_pbrt, "lights", "pipeline", 64);
    assert_within_noise(&m, MITSUBA_AT_64, "pbrt-v4");
}

#[test]
fn a_scene_lit_by_a_point_light_alone_is_not_warned_of_and_bad_lights_are_refused() {
    let dir = scratch("lights-bad");
    std::fs::write(
        dir.join("floor.obj"),
        "v -1 0 -1\nv 1 0 -1\nv 1 0 1\nv -1 0 1\nf 1 3 2\nf 1 4 3\n",
    )
    .unwrap();
    let scene = |lights: serde_json::Value| {
        serde_json::json!({
            "camera": {"eye": [0, 2, -3], "target": [0, 0, 0], "up": [0, 1, 0], "width": 16, "height": 16},
            "models": [{"file": "floor.obj", "material": {"kd": [0.5, 0.5, 0.5]}}],
            "lights": lights
        })
    };
    let lit = outcore_tests::write_json(
        &dir,
        "lit.json",
        &scene(
            serde_json::json!([{"type": "point", "position": [0, 1, 0], "intensity": [1, 1, 1]}]),
        ),
    );
    let exr = dir.join("lit.exr");
    let err = outcore_tests::scenes::outcore_ok(&[
        "render",
        lit.to_str().unwrap(),
        "--spp",
        "4",
        "--out",
        exr.to_str().unwrap(),
    ]);
    assert!(!err.contains("warning"), "{err}");
    // Under the light, the floor's radiance is albedo / pi x I / d^2 = 0.5 / pi.
    let image = outcore_tests::compare::read_exr(&exr).unwrap();
    let centre = ((8 * 16 + 8) * 3) as usize;
    let red = image.data[centre];
    assert!(
        (red - 0.5 / std::f32::consts::PI).abs() < 0.02,
        "the floor below the light: {red}"
    );
    for (lights, says) in [
        (
            serde_json::json!([{"type": "point", "position": [0, 1, 0], "intensity": [1, -1, 1]}]),
            "lights[0]: intensity [1.0, -1.0, 1.0] must be finite and non-negative",
        ),
        (
            serde_json::json!([{"type": "spot", "position": [0, 1, 0], "target": [0, 1, 0], "intensity": [1, 1, 1]}]),
            "lights[0]: target - position",
        ),
        (
            serde_json::json!([{"type": "distant", "direction": [0, -1, 0], "irradiance": [1, 1, 1]},
                               {"type": "spot", "position": [0, 1, 0], "target": [0, 0, 0],
                                "intensity": [1, 1, 1], "cone_angle_deg": 10, "cone_delta_deg": 20}]),
            "lights[1]: cone_delta_deg 20 must be in [0, cone_angle_deg]",
        ),
        (
            serde_json::json!([{"type": "area"}]),
            "unknown variant `area`",
        ),
    ] {
        let bad = outcore_tests::write_json(&dir, "bad.json", &scene(lights));
        assert_refused(&bad, "bad.json", says);
    }
}
