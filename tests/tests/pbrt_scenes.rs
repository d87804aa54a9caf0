//! pbrt-v4 scene files end to end through `outcore render`: the bundled Cornell box written
//! as pbrt-v4 renders the same image as its OBJ bit for bit, through a pinhole and through
//! a thin lens; pbrt files written by others
//! render; what outcore maps is reported once per kind and `--strict` refuses it; a damaged
//! file is refused with its file, line and column, and no image is written.

use outcore_tests::compare::read_exr;
use outcore_tests::scenes::{assert_refused, cornell_as_pbrt, outcore_ok, render_bits};
use outcore_tests::{outcore, scratch, workspace_root};
use std::path::Path;

/// The image size and sampling both renders of the Cornell box use.
const SIZE: u32 = 48;
const SPP: u32 = 8;
const MAX_DEPTH: u32 = 6;

#[test]
fn the_cornell_box_as_pbrt_renders_as_its_obj_does() {
    let dir = scratch("pbrt-cornell");
    outcore_preprocess::assets::write_cornell(&dir).unwrap();
    let camera: serde_json::Value =
        serde_json::from_str(outcore_preprocess::assets::CORNELL_CAMERA).unwrap();
    let mut through_lens = camera.clone();
    through_lens["aperture_radius"] = 20.0.into();
    through_lens["focus_distance"] = 900.0.into();
    for (name, camera) in [("pinhole", camera), ("lens", through_lens)] {
        same_image_as_obj(&dir, name, &camera);
    }
}

/// The Cornell box seen by `camera` (with its thin lens, if it has one) renders the same
/// from its OBJ and from pbrt-v4 text.
fn same_image_as_obj(dir: &Path, name: &str, camera: &serde_json::Value) {
    let mut view = serde_json::json!({
        "eye": camera["eye"], "target": camera["target"], "up": camera["up"],
        "fov_y_deg": camera["fov_y_deg"], "width": SIZE, "height": SIZE
    });
    for key in ["aperture_radius", "focus_distance"] {
        if let Some(v) = camera.get(key) {
            view[key] = v.clone();
        }
    }
    let json = serde_json::json!({
        "camera": view,
        "models": [{"file": "cornell.obj"}],
        "render": {"spp": SPP, "max_depth": MAX_DEPTH}
    });
    let obj_scene = outcore_tests::write_json(dir, &format!("cornell-{name}.json"), &json);
    let pbrt = dir.join(format!("cornell-{name}.pbrt"));
    std::fs::write(&pbrt, cornell_as_pbrt(dir, camera, SIZE, SPP, MAX_DEPTH)).unwrap();

    let (want, _) = render_bits(&obj_scene, &dir.join(format!("obj-{name}.exr")), &[]);
    let lit = want.iter().filter(|&&b| f32::from_bits(b) > 0.0).count();
    assert!(
        lit > want.len() / 2,
        "the box is lit ({lit} of {})",
        want.len()
    );
    // The film, sampler and integrator of the file are the render's defaults.
    let (got, err) = render_bits(&pbrt, &dir.join(format!("pbrt-{name}.exr")), &[]);
    assert_eq!(got.len(), want.len(), "{SIZE}x{SIZE} from the Film");
    assert!(
        got == want,
        "{name}: the pbrt-v4 Cornell box renders otherwise than its OBJ"
    );
    assert!(
        !err.contains("warning"),
        "nothing in it is mapped or left out: {err}"
    );
}

/// pbrt-v4's own scenes (`tests/fixtures/pbrt/README.md`): lit by emitting media, which
/// outcore lacks, so what is checked is what they are read as, the warnings for what is
/// left out, and that they render to images of their film's size.
#[test]
fn pbrt_files_written_by_others_render() {
    let fixtures = workspace_root().join("tests/fixtures/pbrt");
    let dir = scratch("pbrt-foreign");
    for (name, size, fov_y, warned) in [
        (
            "base.pbrt",
            (1300, 1800),
            2.0 * ((37f64.to_radians() / 2.0).tan() * 1800.0 / 1300.0)
                .atan()
                .to_degrees(),
            &[
                "\"interface\"",
                "MakeNamedMedium",
                "\"coateddiffuse\"",
                "\"sensor\"",
            ][..],
        ),
        (
            "base2.pbrt",
            (1920, 1440),
            2.0 * ((45.000042f64.to_radians() / 2.0).tan() * 0.75)
                .atan()
                .to_degrees(),
            &[
                "\"interface\"",
                "\"gaussian\" rendered with a box filter",
                "aces2065-1",
            ][..],
        ),
    ] {
        let scene = fixtures.join(name);
        let mut triangles = 0;
        let imported = outcore_preprocess::pbrt::import(&scene, false, |_| {
            triangles += 1;
            Ok(())
        })
        .unwrap();
        // The disk (the sphere and box are media boundaries, left out), in 96 segments.
        assert_eq!(triangles, 96, "{name}");
        let c = &imported.camera;
        assert_eq!((c.width, c.height), size, "{name}");
        assert!(
            (f64::from(c.fov_y_deg) - fov_y).abs() < 1e-3,
            "{name}: fov {} for {fov_y}",
            c.fov_y_deg
        );
        let exr = dir.join(format!("{name}.exr"));
        let err = outcore_ok(&[
            "render",
            scene.to_str().unwrap(),
            "--spp",
            "1",
            "--out",
            exr.to_str().unwrap(),
        ]);
        for w in warned {
            assert!(
                err.lines().any(|l| l.contains("warning") && l.contains(w)),
                "{name}: no warning of {w}: {err}"
            );
        }
        assert!(err.contains("no emitters: it will render black"), "{err}");
        let image = read_exr(&exr).unwrap();
        assert_eq!((image.width as u32, image.height as u32), size, "{name}");
        assert!(image.data.iter().all(|v| v.is_finite()), "{name}");
    }
}

#[test]
fn mapped_features_warn_once_per_kind_and_strict_refuses_them() {
    let dir = scratch("pbrt-strict");
    let scene = dir.join("skin.pbrt");
    let tri =
        "Shape \"trianglemesh\" \"point3 P\" [-1 -1 0 1 -1 0 0 1 0] \"integer indices\" [0 1 2]\n";
    std::fs::write(
        &scene,
        format!(
            "LookAt 0 0 -4 0 0 0 0 1 0\nCamera \"perspective\" \"float fov\" 40\n\
             Film \"rgb\" \"integer xresolution\" 16 \"integer yresolution\" 16\nWorldBegin\n\
             AttributeBegin\nAreaLightSource \"diffuse\" \"rgb L\" [1 1 1]\n\
             Translate 0 0 2\n{tri}AttributeEnd\n\
             Material \"subsurface\"\n{tri}Translate 0 0 0.5\n{tri}"
        ),
    )
    .unwrap();
    let exr = dir.join("skin.exr");
    let err = outcore_ok(&[
        "render",
        scene.to_str().unwrap(),
        "--spp",
        "1",
        "--out",
        exr.to_str().unwrap(),
    ]);
    let warnings: Vec<&str> = err.lines().filter(|l| l.contains("subsurface")).collect();
    assert_eq!(warnings.len(), 1, "one line for the kind: {err}");
    assert!(
        warnings[0].contains("skin.pbrt line 10") && warnings[0].contains("2 times"),
        "{err}"
    );
    let strict_exr = dir.join("strict.exr");
    let r = outcore(&[
        "render",
        scene.to_str().unwrap(),
        "--strict",
        "--spp",
        "1",
        "--out",
        strict_exr.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        !r.status.success(),
        "--strict accepted a subsurface material"
    );
    assert!(
        err.contains("skin.pbrt: line 10, column 1") && err.contains("--strict"),
        "{err}"
    );
    assert!(!strict_exr.exists(), "no image for a refused scene");
}

#[test]
fn a_damaged_pbrt_file_is_refused_with_its_place_and_no_image_is_written() {
    let dir = scratch("pbrt-bad");
    std::fs::write(
        dir.join("part.pbrt"),
        "Shape \"sphere\" \"float radius\" [ 1\n",
    )
    .unwrap();
    for (name, text, want) in [
        (
            "directive.pbrt",
            "WorldBegin\nShape \"sphere\"\n  Sphere 2\n",
            "directive.pbrt: line 3, column 3: unknown directive \"Sphere\"",
        ),
        (
            "include.pbrt",
            "WorldBegin\nInclude \"part.pbrt\"\n",
            "part.pbrt: line 1",
        ),
        (
            "mesh.pbrt",
            "WorldBegin\nShape \"plymesh\" \"string filename\" \"missing.ply\"\n",
            "missing.ply: cannot read model",
        ),
    ] {
        let scene = dir.join(name);
        std::fs::write(&scene, text).unwrap();
        assert_refused(&scene, name, want);
    }
}

/// A cached pbrt-v4 scene is found again without its files being scanned (the list of the
/// files it reads is kept with their sizes and times), and is preprocessed again when any of
/// them changes, a file that an edited one newly includes as well.
#[test]
fn a_cached_pbrt_scene_is_rebuilt_when_a_file_it_includes_changes() {
    let dir = scratch("pbrt-cache");
    let cache = dir.join("cache");
    outcore_preprocess::assets::write_cornell(&dir).unwrap();
    let camera: serde_json::Value =
        serde_json::from_str(outcore_preprocess::assets::CORNELL_CAMERA).unwrap();
    let text = cornell_as_pbrt(&dir, &camera, SIZE, SPP, MAX_DEPTH);
    let (head, world) = text.split_once("WorldBegin\n").unwrap();
    std::fs::write(dir.join("world.pbrt"), world).unwrap();
    let main = dir.join("main.pbrt");
    std::fs::write(&main, format!("{head}WorldBegin\nInclude \"world.pbrt\"\n")).unwrap();
    let render = || {
        let r = outcore_tests::outcore_with_cache(
            &cache,
            &[
                "render",
                main.to_str().unwrap(),
                "--spp",
                "1",
                "--gpus",
                "0",
                "--force",
                "--out",
                dir.join("main.exr").to_str().unwrap(),
            ],
        );
        let err = String::from_utf8_lossy(&r.stderr).into_owned();
        assert!(r.status.success(), "{err}");
        err.contains("preprocessing")
    };
    let append = |file: &str, line: &str| {
        let path = dir.join(file);
        let mut text = std::fs::read_to_string(&path).unwrap_or_default();
        text.push_str(line);
        std::fs::write(&path, text).unwrap();
    };
    assert!(render(), "the first render preprocesses");
    let lists: Vec<_> = std::fs::read_dir(cache.join("scenes"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(".pbrt-references-")
        })
        .collect();
    assert_eq!(lists.len(), 1, "the list of the files it reads is kept");
    assert!(!render(), "found again");
    append("world.pbrt", "# edited\n");
    assert!(render(), "an included file changed");
    append("world.pbrt", "Include \"more.pbrt\"\n");
    std::fs::write(dir.join("more.pbrt"), "# nothing yet\n").unwrap();
    assert!(render(), "an included file changed again");
    assert!(!render(), "found again");
    append("more.pbrt", "# edited\n");
    assert!(render(), "a file the edited one newly includes changed");
}
