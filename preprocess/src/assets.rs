//! Scenes and models bundled into the binary, so that the default render and the generator
//! work from any directory.

use std::path::{Path, PathBuf};

/// The classic Cornell box: OBJ (mm units, 38 triangles).
pub const CORNELL_OBJ: &str = include_str!("../assets/cornell/cornell.obj");
/// Its materials.
pub const CORNELL_MTL: &str = include_str!("../assets/cornell/cornell.mtl");
/// Its camera (512x512).
pub const CORNELL_CAMERA: &str = include_str!("../assets/cornell/camera.json");
/// The Stanford bunny (69451 triangles).
pub const BUNNY_OBJ: &str = include_str!("../assets/models/stanford-bunny.obj");

/// Writes the Cornell box as a scene JSON with its OBJ and MTL into `dir`; returns the
/// scene file's path.
pub fn write_cornell(dir: &Path) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(dir.join("cornell.obj"), CORNELL_OBJ)?;
    std::fs::write(dir.join("cornell.mtl"), CORNELL_MTL)?;
    let camera: serde_json::Value =
        serde_json::from_str(CORNELL_CAMERA).expect("bundled camera is valid JSON");
    let scene = serde_json::json!({
        "camera": {
            "eye": camera["eye"], "target": camera["target"], "up": camera["up"],
            "fov_y_deg": camera["fov_y_deg"], "width": camera["width"], "height": camera["height"],
        },
        "models": [{ "obj": "cornell.obj" }],
        "render": { "spp": 64, "max_depth": 8 },
    });
    let path = dir.join("cornell.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&scene).expect("serializable") + "\n",
    )?;
    Ok(path)
}
