//! Image sizes that cannot be rendered are refused with what is wrong, before anything is
//! allocated for them: more pixels than 32-bit pixel numbers name, at preprocessing; a film
//! larger than the process's memory, before the render.

use outcore_tests::{outcore, scratch};
use std::path::Path;

/// The Cornell box seen by a camera of `width` x `height`; the scene file's path.
fn scene(dir: &Path, width: u64, height: u64) -> String {
    outcore_preprocess::assets::write_cornell(dir).unwrap();
    let scene = serde_json::json!({
        "camera": {"eye": [278, 273, -800], "target": [278, 273, 0], "up": [0, 1, 0],
                   "fov_y_deg": 39.3, "width": width, "height": height},
        "models": [{"obj": "cornell.obj"}]
    });
    let p = dir.join("scene.json");
    std::fs::write(&p, scene.to_string()).unwrap();
    p.to_string_lossy().into_owned()
}

fn render(dir: &Path, scene: &str) -> (bool, String) {
    let out = dir.join("out.exr");
    let o = outcore(&[
        "render",
        scene,
        "--spp",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!out.exists(), "no image may be written");
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn more_pixels_than_pixel_numbers_name_are_refused_naming_the_scene() {
    let dir = scratch("image-size-pixels");
    let scene = scene(&dir, u32::MAX as u64, u32::MAX as u64);
    let (ok, e) = render(&dir, &scene);
    assert!(!ok, "{e}");
    assert!(
        e.contains("scene.json") && e.contains("4294967295x4294967295") && e.contains("32"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");
    let (ok, e) = render(&dir, &self::scene(&dir, 0, 64));
    assert!(!ok && e.contains("no pixels"), "{e}");
}

#[test]
fn a_film_larger_than_memory_is_refused_before_the_render() {
    let dir = scratch("image-size-memory");
    // 3.6e9 pixels (below the 32-bit bound) take 130 GB of film and pixels.
    let scene = scene(&dir, 60_000, 60_000);
    let (ok, e) = render(&dir, &scene);
    assert!(!ok, "{e}");
    assert!(
        e.contains("60000x60000") && e.contains("GiB") && e.contains("smaller image"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");
}
