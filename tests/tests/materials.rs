//! Dielectrics and conductors in a whole render: the bundled Cornell box with a smooth glass
//! sphere, a rough glass sphere and a rough gold sphere, against Mitsuba 3's `dielectric`,
//! `roughdielectric` and `roughconductor` (the reference made by
//! `tests/fixtures/references/make_references.py materials`), from a scene JSON in both
//! engines and from pbrt-v4 text through pbrt's own materials; and the scene file's
//! `surface` refused with the file and the parameter named when out of range.

use outcore_tests::scenes::{
    against_reference, assert_refused, assert_within_noise, cornell_as_pbrt, cornell_json,
};
use outcore_tests::{scratch, workspace_root};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// make_references.py measured Mitsuba's own 64-spp render of the materials scene at this
/// corrected relMSE; outcore must be within noise of its reference.
const MITSUBA_AT_64: f64 = 0.028407;

const GOLD_ETA: [f32; 3] = [0.166, 0.421, 1.373];
const GOLD_K: [f32; 3] = [3.15, 2.34, 1.80];

/// The Cornell box at 128x128 with make_references.py's three spheres.
fn materials_scene(dir: &Path) -> PathBuf {
    let mut v = cornell_json(dir, 128);
    std::fs::copy(
        workspace_root().join("tests/fixtures/references/sphere.obj"),
        dir.join("sphere.obj"),
    )
    .unwrap();
    let sphere = |centre: [f32; 3], radius: f32, surface: serde_json::Value| {
        serde_json::json!({
            "obj": "sphere.obj",
            "transform": {"translate": centre, "scale": radius},
            "material": {"surface": surface}
        })
    };
    let models = v["models"].as_array_mut().unwrap();
    models.push(sphere(
        [185.0, 240.0, 169.0],
        75.0,
        serde_json::json!({"type": "dielectric", "ior": 1.5}),
    ));
    models.push(sphere(
        [368.0, 390.0, 351.0],
        60.0,
        serde_json::json!({"type": "dielectric", "ior": 1.5, "alpha_x": 0.2, "alpha_y": 0.2}),
    ));
    models.push(sphere(
        [420.0, 70.0, 130.0],
        70.0,
        serde_json::json!({"type": "conductor", "eta": GOLD_ETA, "k": GOLD_K,
                           "alpha_x": 0.2, "alpha_y": 0.2}),
    ));
    outcore_tests::write_json(dir, "materials.json", &v)
}

#[test]
fn glass_and_gold_match_mitsuba_s() {
    let dir = scratch("materials");
    let scene = materials_scene(&dir);
    for engine in ["pipeline", "incore"] {
        let m = against_reference(&scene, &dir, "materials", engine, 64);
        assert_within_noise(&m, MITSUBA_AT_64, engine);
    }
}

/// The spheres as pbrt-v4 `trianglemesh`es of sphere.obj's corners and normals, with
/// pbrt-v4's materials for them (roughness 0.04 is alpha 0.2 after pbrt's remapping).
fn spheres_as_pbrt(dir: &Path) -> String {
    let text = std::fs::read_to_string(dir.join("sphere.obj")).unwrap();
    let numbers = |prefix: &str| -> String {
        text.lines()
            .filter_map(|l| l.strip_prefix(prefix))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let indices: Vec<String> = text
        .lines()
        .filter_map(|l| l.strip_prefix("f "))
        .flat_map(|f| f.split_whitespace())
        .map(|c| (c.split("//").next().unwrap().parse::<usize>().unwrap() - 1).to_string())
        .collect();
    let rgb = |c: [f32; 3]| format!("[ {} {} {} ]", c[0], c[1], c[2]);
    let mut s = String::new();
    for (centre, radius, material) in [
        (
            [185.0, 240.0, 169.0],
            75.0,
            "\"dielectric\" \"float eta\" 1.5".to_string(),
        ),
        (
            [368.0, 390.0, 351.0],
            60.0,
            "\"dielectric\" \"float eta\" 1.5 \"float roughness\" 0.04".to_string(),
        ),
        (
            [420.0, 70.0, 130.0],
            70.0,
            format!(
                "\"conductor\" \"rgb eta\" {} \"rgb k\" {} \"float roughness\" 0.04",
                rgb(GOLD_ETA),
                rgb(GOLD_K)
            ),
        ),
    ] {
        let [x, y, z] = centre;
        writeln!(
            s,
            "AttributeBegin\n  Material {material}\n  Translate {x} {y} {z}\n  Scale {radius} {radius} {radius}\n  \
             Shape \"trianglemesh\" \"point3 P\" [ {} ]\n    \"normal N\" [ {} ]\n    \"integer indices\" [ {} ]\nAttributeEnd",
            numbers("v "),
            numbers("vn "),
            indices.join(" ")
        )
        .unwrap();
    }
    s
}

#[test]
fn pbrt_v4_glass_and_gold_match_mitsuba_s() {
    let dir = scratch("materials-pbrt");
    materials_scene(&dir);
    let camera: serde_json::Value =
        serde_json::from_str(outcore_preprocess::assets::CORNELL_CAMERA).unwrap();
    let mut text = cornell_as_pbrt(&dir, &camera, 128, 64, 8);
    text.push_str(&spheres_as_pbrt(&dir));
    let scene = dir.join("materials.pbrt");
    std::fs::write(&scene, text).unwrap();
    let m = against_reference(&scene, &dir, "materials", "pipeline", 64);
    assert_within_noise(&m, MITSUBA_AT_64, "pbrt-v4");
}

#[test]
fn a_surface_out_of_range_is_refused_naming_the_file_and_the_parameter() {
    let dir = scratch("materials-bad");
    std::fs::write(dir.join("tri.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    for (surface, says) in [
        (
            serde_json::json!({"type": "dielectric", "ior": -1.5}),
            "ior is -1.5",
        ),
        (
            serde_json::json!({"type": "conductor", "eta": [1, 1, 1], "k": [1, 1, 1], "alpha_x": -0.1}),
            "alpha_x is -0.1",
        ),
        (
            serde_json::json!({"type": "plastic"}),
            "unknown variant `plastic`",
        ),
        (
            serde_json::json!({"type": "dielectric"}),
            "missing field `ior`",
        ),
    ] {
        let scene = serde_json::json!({
            "models": [{"obj": "tri.obj", "material": {"surface": surface}}]
        });
        assert_refused(
            &outcore_tests::write_json(&dir, "bad.json", &scene),
            "bad.json",
            says,
        );
    }
}
