//! Scenes the integration tests share: where `../shared` is, and a multi-chunk scene with
//! every material kind (the Cornell box, a glossy bunny and the textured Spot).

use crate::{outcore, workspace_root};
use std::path::{Path, PathBuf};

/// The sibling `shared/` directory (the Mitsuba reference, the test models).
pub fn shared_dir() -> PathBuf {
    let p = workspace_root().join("../shared");
    assert!(
        p.join("peers/mitsuba/reference_4096spp.exr").is_file(),
        "{} must hold the Mitsuba reference (the repository's sibling shared/ directory)",
        p.display()
    );
    p
}

/// Runs `outcore` with `args`, asserting that it succeeds; returns its standard error.
pub fn outcore_ok(args: &[&str]) -> String {
    let r = outcore(args);
    let err = String::from_utf8_lossy(&r.stderr).into_owned();
    assert!(r.status.success(), "outcore {args:?} failed: {err}");
    err
}

/// Preprocesses, into `dir/static`, a 96x96 scene of several geometry chunks and texture
/// tiles: the Cornell box, a glossy (Ashikhmin-Shirley) bunny and the textured Spot.
pub fn mixed_scene(dir: &Path) -> PathBuf {
    let models = shared_dir().join("scenes/models");
    outcore_preprocess::assets::write_cornell(dir).unwrap();
    std::fs::copy(
        models.join("spot_texture.png"),
        dir.join("spot_texture.png"),
    )
    .unwrap();
    std::fs::copy(models.join("spot_triangulated.obj"), dir.join("spot.obj")).unwrap();
    std::fs::write(dir.join("bunny.obj"), outcore_preprocess::assets::BUNNY_OBJ).unwrap();
    let scene = serde_json::json!({
        "camera": {"eye": [278, 273, -800], "target": [278, 273, 0], "up": [0, 1, 0], "fov_y_deg": 39.3, "width": 96, "height": 96},
        "models": [
            {"obj": "cornell.obj"},
            {"obj": "bunny.obj", "transform": {"translate": [420, -30, 130], "scale": 1300},
             "material": {"kd": [0.3, 0.35, 0.5], "ks": [0.4, 0.4, 0.4], "nu": 80, "nv": 10}},
            {"obj": "spot.obj", "transform": {"translate": [160, 230, 150], "rotate_deg": [0, 150, 0], "scale": 90},
             "material": {"map_kd": "spot_texture.png"}}
        ],
        "render": {"spp": 4, "max_depth": 6}
    });
    let p = dir.join("mixed.json");
    std::fs::write(&p, scene.to_string()).unwrap();
    let out = dir.join("static");
    outcore_ok(&[
        "preprocess",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--chunk-mb",
        "0.5",
        "--tile-px",
        "128",
    ]);
    out
}
