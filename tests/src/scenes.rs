//! Scenes and checks the integration tests share: where `../shared` is, a multi-chunk scene with
//! every material kind (the Cornell box, a glossy bunny and the textured Spot), a small Cornell
//! box, the Cornell
//! box's triangles for writing it in other formats, and the check that bad input is refused.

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

/// Writes the bundled Cornell box into `dir` and returns its scene JSON at `size` x `size`,
/// the view the Mitsuba references of `tests/fixtures/references` are made at (128).
pub fn cornell_json(dir: &Path, size: u32) -> serde_json::Value {
    let scene = outcore_preprocess::assets::write_cornell(dir).unwrap();
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&scene).unwrap()).unwrap();
    v["camera"]["width"] = size.into();
    v["camera"]["height"] = size.into();
    v
}

/// Preprocesses, into `dir/static`, the bundled Cornell box at 96x96.
pub fn small_cornell(dir: &Path) -> PathBuf {
    let scene = outcore_preprocess::assets::write_cornell(dir).unwrap();
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&scene).unwrap()).unwrap();
    v["camera"]["width"] = 96.into();
    v["camera"]["height"] = 96.into();
    std::fs::write(&scene, v.to_string()).unwrap();
    let out = dir.join("static");
    let r = outcore(&[
        "preprocess",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    out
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

/// Renders `input` at 1 spp to an EXR beside it, asserting that the render is refused with
/// a message naming `names` and holding `want`, that nothing panicked, and that no image was
/// written.
pub fn assert_refused(input: &Path, names: &str, want: &str) {
    let exr = input.with_extension("refused.exr");
    let r = outcore(&[
        "render",
        input.to_str().unwrap(),
        "--spp",
        "1",
        "--out",
        exr.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    let name = input.display();
    assert!(!r.status.success(), "{name} was accepted");
    assert!(err.contains(names) && err.contains(want), "{name}: {err}");
    assert!(!err.contains("panicked"), "{name}: {err}");
    assert!(!exr.exists(), "{name}: an image was written");
}

/// The bundled Cornell box's triangles as the OBJ loader hands them out (in order, with
/// their materials), and each corner's normal as the OBJ writes it: the loader hands them
/// out normalized, which a second normalization by another importer could move by a
/// rounding step. `dir` holds `cornell.obj` and `cornell.mtl`.
pub fn cornell_triangles(
    dir: &Path,
) -> (
    Vec<outcore_preprocess::obj::InputTri>,
    Vec<pt_common::scene::Material>,
    Vec<[f32; 3]>,
) {
    let entry: outcore_preprocess::scene_file::ModelEntry =
        serde_json::from_value(serde_json::json!({"file": "cornell.obj"})).unwrap();
    let mut tris = Vec::new();
    let (model, _) = outcore_preprocess::obj::load_model(
        &dir.join("cornell.obj"),
        dir,
        &entry,
        &outcore_preprocess::scene_file::Placement::new(glam::Mat4::IDENTITY),
        |t| {
            tris.push(t);
            Ok(())
        },
    )
    .unwrap();
    let text = std::fs::read_to_string(dir.join("cornell.obj")).unwrap();
    let vn: Vec<[f32; 3]> = text
        .lines()
        .filter_map(|l| l.strip_prefix("vn "))
        .map(|l| {
            let v: Vec<f32> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let normals: Vec<[f32; 3]> = text
        .lines()
        .filter_map(|l| l.strip_prefix("f "))
        .flat_map(|f| f.split_whitespace())
        .map(|c| vn[c.rsplit('/').next().unwrap().parse::<usize>().unwrap() - 1])
        .collect();
    assert_eq!(
        normals.len(),
        3 * tris.len(),
        "one triangle per face, none dropped"
    );
    (tris, model.materials, normals)
}

/// The Cornell box as pbrt-v4 text: its OBJ's triangles in their order, with their
/// normals, one `trianglemesh` per run of one material, under `Scale -1 1 1` (the scene is
/// right-handed), seen by `camera` (a scene JSON's) at `size` x `size` pixels, `spp`
/// samples and outcore's `max_depth`. `dir` holds `cornell.obj` and `cornell.mtl`.
pub fn cornell_as_pbrt(
    dir: &Path,
    camera: &serde_json::Value,
    size: u32,
    spp: u32,
    max_depth: u32,
) -> String {
    use std::fmt::Write as _;
    let (tris, materials, normals) = cornell_triangles(dir);
    let v = |k: &str| {
        camera[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(" ")
    };
    let lens = match (camera.get("aperture_radius"), camera.get("focus_distance")) {
        (Some(r), Some(f)) => {
            format!(" \"float lensradius\" [ {r} ] \"float focaldistance\" [ {f} ]")
        }
        _ => String::new(),
    };
    let mut s = format!(
        "# The Cornell box (right-handed, y up), written for the importer's tests\n\
         Scale -1 1 1\nLookAt {}  {}  {}\nCamera \"perspective\" \"float fov\" [ {} ]{lens}\n\
         Film \"rgb\" \"integer xresolution\" [ {size} ] \"integer yresolution\" [ {size} ]\n\
         \"string filename\" \"cornell.exr\"\n\
         Sampler \"independent\" \"integer pixelsamples\" {spp}\n\
         Integrator \"path\" \"integer maxdepth\" [ {} ]\nWorldBegin\n",
        v("eye"),
        v("target"),
        v("up"),
        camera["fov_y_deg"],
        max_depth - 1
    );
    for (k, end) in material_runs(&tris) {
        let m = &materials[tris[k].material as usize];
        let rgb = |c: [f32; 3]| format!("[ {:?} {:?} {:?} ]", c[0], c[1], c[2]);
        writeln!(
            s,
            "AttributeBegin\n  Material \"diffuse\" \"rgb reflectance\" {}",
            rgb(m.kd)
        )
        .unwrap();
        if m.is_emissive() {
            writeln!(s, "  AreaLightSource \"diffuse\" \"rgb L\" {}", rgb(m.ke)).unwrap();
        }
        s.push_str("  Shape \"trianglemesh\" \"point3 P\" [");
        for t in &tris[k..end] {
            for p in t.p {
                write!(s, " {:?} {:?} {:?}", p.x, p.y, p.z).unwrap();
            }
        }
        s.push_str(" ]\n    \"normal N\" [");
        for n in &normals[3 * k..3 * end] {
            write!(s, " {:?} {:?} {:?}", n[0], n[1], n[2]).unwrap();
        }
        s.push_str(" ]\n    \"integer indices\" [");
        for i in 0..3 * (end - k) {
            write!(s, " {i}").unwrap();
        }
        s.push_str(" ]\nAttributeEnd\n");
    }
    s
}

/// The runs of consecutive triangles of one material, as `(first, end)` index ranges.
pub fn material_runs(tris: &[outcore_preprocess::obj::InputTri]) -> Vec<(usize, usize)> {
    let mut runs = Vec::new();
    let mut k = 0;
    while k < tris.len() {
        let material = tris[k].material;
        let end = tris[k..]
            .iter()
            .position(|t| t.material != material)
            .map_or(tris.len(), |n| k + n);
        runs.push((k, end));
        k = end;
    }
    runs
}

/// Renders `scene` on two threads to `exr` with `extra` arguments, returning the image's
/// bits and the standard error.
pub fn render_bits(scene: &Path, exr: &Path, extra: &[&str]) -> (Vec<u32>, String) {
    let mut args = vec![
        "render",
        scene.to_str().unwrap(),
        "--threads",
        "2",
        "--out",
        exr.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let err = outcore_ok(&args);
    let bits = crate::compare::read_exr(exr)
        .unwrap()
        .data
        .iter()
        .map(|v| v.to_bits())
        .collect();
    (bits, err)
}

/// Renders `scene` at `spp` (seed 3) with `engine` into `dir/NAME-ENGINE.exr` and compares
/// it with the Mitsuba reference `tests/fixtures/references/cornell_NAME_ref.exr` (made by
/// `make_references.py NAME` there), corrected by that reference's variance.
pub fn against_reference(
    scene: &Path,
    dir: &Path,
    name: &str,
    engine: &str,
    spp: u32,
) -> crate::compare::Metrics {
    use crate::compare::{compare, read_exr};
    let refs = workspace_root().join("tests/fixtures/references");
    let reference = read_exr(&refs.join(format!("cornell_{name}_ref.exr"))).unwrap();
    let var = read_exr(&refs.join(format!("cornell_{name}_ref_var.exr"))).unwrap();
    let exr = dir.join(format!("{name}-{engine}.exr"));
    let err = outcore_ok(&[
        "render",
        scene.to_str().unwrap(),
        "--spp",
        &spp.to_string(),
        "--seed",
        "3",
        "--engine",
        engine,
        "--out",
        exr.to_str().unwrap(),
    ]);
    assert!(!err.contains("warning"), "{err}");
    let m = compare(&read_exr(&exr).unwrap(), &reference, Some(&var)).unwrap();
    eprintln!(
        "{name}, {engine}: corrected relMSE {:.6}, channel means off by {:?}",
        m.rel_mse_corrected, m.mean_ratio_error
    );
    m
}

/// Asserts what "within noise" means against a peer: a corrected relMSE at most 2x the
/// peer's own at the same spp (`peer`), and every channel's mean within 1 %.
pub fn assert_within_noise(m: &crate::compare::Metrics, peer: f64, what: &str) {
    assert!(
        m.rel_mse_corrected <= 2.0 * peer,
        "{what}: corrected relMSE {} > 2 x {peer}",
        m.rel_mse_corrected
    );
    for (c, e) in m.mean_ratio_error.iter().enumerate() {
        assert!(
            e.abs() < 0.01,
            "{what}: channel {c} mean off by {:.3} %",
            e * 100.0
        );
    }
}

/// How many samples the checkpoint at `path` has completed.
pub fn samples_done(path: &Path) -> usize {
    pt_common::checkpoint::Checkpoint::read(path)
        .unwrap()
        .completed
        .iter()
        .filter(|&&c| c)
        .count()
}

/// The largest chunk of a preprocessed scene, in MiB, as `--ram-cache-mb` takes it.
pub fn largest_chunk_mb(static_dir: &Path) -> String {
    let data = outcore_runtime::static_data::StaticData::open(static_dir).unwrap();
    let largest = data
        .chunks
        .iter()
        .map(|c| c.resident_bytes())
        .max()
        .unwrap();
    format!("{}", largest as f64 / 1048576.0)
}

/// How many chunks of `kind` a preprocessed scene has.
pub fn chunks_of_kind(static_dir: &Path, kind: u32) -> usize {
    let data = outcore_runtime::static_data::StaticData::open(static_dir).unwrap();
    data.chunks.iter().filter(|c| c.kind == kind).count()
}
