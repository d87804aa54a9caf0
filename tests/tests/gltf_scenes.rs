//! glTF 2.0 models end to end through `outcore render`: the bundled Cornell box written as
//! glTF (external buffer and `.glb`) renders the same image as its OBJ bit for bit; a
//! texture embedded in a `.glb` renders as its file does; a `KHR_lights_punctual` point light
//! renders as the scene JSON's point light of its intensity over 683 lm/W; glTF files written by Blender's
//! exporter render, with their camera; a damaged file is refused
//! naming it and no image is written.

use outcore_tests::compare::read_exr;
use outcore_tests::scenes::{
    assert_refused, cornell_triangles, material_runs, outcore_ok, render_bits,
};
use outcore_tests::{scratch, workspace_root};
use serde_json::json;
use std::path::Path;

const SIZE: u32 = 48;
const SPP: u32 = 8;

/// The Cornell box as glTF: its OBJ's triangles in their order with the OBJ's own normals
/// (as written, so that both are normalized once), one mesh per run of one material, each
/// on its own node; the light's emission as an emissive factor of exact binary fractions
/// times `KHR_materials_emissive_strength`. Returns the document and its buffer.
fn cornell_as_gltf(dir: &Path) -> (serde_json::Value, Vec<u8>) {
    let (tris, materials_in, normals) = cornell_triangles(dir);
    let (mut bin, mut views, mut accessors, mut meshes, mut nodes) =
        (Vec::new(), vec![], vec![], vec![], vec![]);
    let mut materials = vec![];
    for (k, end) in material_runs(&tris) {
        let material = tris[k].material;
        let m = &materials_in[material as usize];
        let n = 3 * (end - k);
        let at = bin.len();
        for t in &tris[k..end] {
            for p in t.p {
                p.to_array()
                    .iter()
                    .for_each(|c| bin.extend(c.to_le_bytes()));
            }
        }
        for v in &normals[3 * k..3 * end] {
            v.iter().for_each(|c| bin.extend(c.to_le_bytes()));
        }
        views.push(json!({"buffer": 0, "byteOffset": at, "byteLength": 12 * n}));
        views.push(json!({"buffer": 0, "byteOffset": at + 12 * n, "byteLength": 12 * n}));
        let (lo, hi) = tris[k..end].iter().flat_map(|t| t.p).fold(
            ([f32::MAX; 3], [f32::MIN; 3]),
            |(lo, hi), p| {
                (
                    [lo[0].min(p.x), lo[1].min(p.y), lo[2].min(p.z)],
                    [hi[0].max(p.x), hi[1].max(p.y), hi[2].max(p.z)],
                )
            },
        );
        let a = accessors.len();
        accessors.push(
            json!({"bufferView": views.len() - 2, "componentType": 5126, "count": n,
                              "type": "VEC3", "min": lo, "max": hi}),
        );
        accessors.push(
            json!({"bufferView": views.len() - 1, "componentType": 5126, "count": n,
                              "type": "VEC3"}),
        );
        let mut mat = json!({"name": m.name,
            "pbrMetallicRoughness": {"baseColorFactor": [m.kd[0], m.kd[1], m.kd[2], 1.0],
                                     "metallicFactor": 0.0, "roughnessFactor": 1.0}});
        if m.is_emissive() {
            let strength = 32.0f32;
            mat["emissiveFactor"] = json!(m.ke.map(|c| c / strength));
            mat["extensions"] =
                json!({"KHR_materials_emissive_strength": {"emissiveStrength": strength}});
        }
        materials.push(mat);
        meshes.push(
            json!({"primitives": [{"attributes": {"POSITION": a, "NORMAL": a + 1},
                                           "material": materials.len() - 1}]}),
        );
        nodes.push(json!({"mesh": meshes.len() - 1}));
    }
    let doc = json!({
        "asset": {"version": "2.0", "generator": "outcore tests"},
        "extensionsUsed": ["KHR_materials_emissive_strength"],
        "scene": 0,
        "scenes": [{"nodes": (0..nodes.len()).collect::<Vec<_>>()}],
        "nodes": nodes, "meshes": meshes, "materials": materials,
        "accessors": accessors, "bufferViews": views,
        "buffers": [{"byteLength": bin.len(), "uri": "cornell.bin"}]
    });
    (doc, bin)
}

fn glb(doc: &serde_json::Value, bin: &[u8]) -> Vec<u8> {
    let mut doc = doc.clone();
    doc["buffers"][0].as_object_mut().unwrap().remove("uri");
    let mut json = doc.to_string().into_bytes();
    json.resize(json.len().next_multiple_of(4), b' ');
    let mut bin = bin.to_vec();
    bin.resize(bin.len().next_multiple_of(4), 0);
    let mut out = b"glTF".to_vec();
    out.extend(2u32.to_le_bytes());
    out.extend(((28 + json.len() + bin.len()) as u32).to_le_bytes());
    out.extend((json.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(json);
    out.extend((bin.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(bin);
    out
}

/// A scene JSON of `model` in `dir`, seen by the Cornell box's camera at SIZE x SIZE.
fn small_scene(dir: &Path, model: &str) -> std::path::PathBuf {
    let camera: serde_json::Value =
        serde_json::from_str(outcore_preprocess::assets::CORNELL_CAMERA).unwrap();
    let json = json!({
        "camera": {"eye": camera["eye"], "target": camera["target"], "up": camera["up"],
                   "fov_y_deg": camera["fov_y_deg"], "width": SIZE, "height": SIZE},
        "models": [{"file": model}],
        "render": {"spp": SPP, "max_depth": 6}
    });
    outcore_tests::write_json(dir, &format!("{model}.json"), &json)
}

#[test]
fn the_cornell_box_as_gltf_renders_as_its_obj_does() {
    let dir = scratch("gltf-cornell");
    outcore_preprocess::assets::write_cornell(&dir).unwrap();
    let scene = |model: &str| small_scene(&dir, model);
    let (doc, bin) = cornell_as_gltf(&dir);
    std::fs::write(dir.join("cornell.bin"), &bin).unwrap();
    std::fs::write(dir.join("cornell.gltf"), doc.to_string()).unwrap();
    std::fs::write(dir.join("cornell.glb"), glb(&doc, &bin)).unwrap();
    let (want, _) = render_bits(&scene("cornell.obj"), &dir.join("obj.exr"), &[]);
    let lit = want.iter().filter(|&&b| f32::from_bits(b) > 0.0).count();
    assert!(
        lit > want.len() / 2,
        "the box is lit ({lit} of {})",
        want.len()
    );
    for model in ["cornell.gltf", "cornell.glb"] {
        let (got, err) = render_bits(&scene(model), &dir.join(format!("{model}.exr")), &[]);
        assert!(got == want, "{model} renders otherwise than the OBJ");
        assert!(
            !err.contains("warning"),
            "{model}: nothing is mapped: {err}"
        );
    }
}

/// A `KHR_lights_punctual` point light in the Cornell box (683e5 cd) gives the image of the
/// scene JSON's point light of 1e5 W/sr at the same place.
#[test]
fn a_gltf_point_light_renders_as_the_scene_json_s_does() {
    let dir = scratch("gltf-light");
    outcore_preprocess::assets::write_cornell(&dir).unwrap();
    let (mut doc, bin) = cornell_as_gltf(&dir);
    std::fs::write(dir.join("cornell.bin"), &bin).unwrap();
    let position = [278.0, 420.0, 280.0];
    doc["extensionsUsed"] = json!(["KHR_materials_emissive_strength", "KHR_lights_punctual"]);
    doc["extensions"] =
        json!({"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 683e5}]}});
    let node = doc["nodes"].as_array().unwrap().len();
    doc["nodes"].as_array_mut().unwrap().push(
        json!({"translation": position, "extensions": {"KHR_lights_punctual": {"light": 0}}}),
    );
    doc["scenes"][0]["nodes"]
        .as_array_mut()
        .unwrap()
        .push(json!(node));
    std::fs::write(dir.join("lit.gltf"), doc.to_string()).unwrap();
    let (from_gltf, err) = render_bits(&small_scene(&dir, "lit.gltf"), &dir.join("gltf.exr"), &[]);
    assert!(!err.contains("warning"), "{err}");
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(small_scene(&dir, "cornell.gltf")).unwrap())
            .unwrap();
    std::fs::write(dir.join("cornell.gltf"), {
        let mut plain = doc.clone();
        plain["nodes"].as_array_mut().unwrap().pop();
        plain["scenes"][0]["nodes"].as_array_mut().unwrap().pop();
        plain.to_string()
    })
    .unwrap();
    json["lights"] = json!([{"type": "point", "position": position, "intensity": [1e5, 1e5, 1e5]}]);
    let with_json = outcore_tests::write_json(&dir, "json-light.json", &json);
    let (from_json, _) = render_bits(&with_json, &dir.join("json.exr"), &[]);
    let (unlit, _) = render_bits(
        &small_scene(&dir, "cornell.gltf"),
        &dir.join("unlit.exr"),
        &[],
    );
    assert!(
        from_gltf == from_json,
        "the glTF light renders otherwise than the JSON one"
    );
    assert!(from_gltf != unlit, "the light adds nothing");
}

/// A base colour texture renders the same from an image file and from the image embedded
/// in a `.glb`'s BIN chunk, and it is read (the image differs from the untextured one).
#[test]
fn an_embedded_texture_renders_as_its_file_does() {
    let dir = scratch("gltf-texture");
    outcore_preprocess::assets::write_cornell(&dir).unwrap();
    let scene = |model: &str| small_scene(&dir, model);
    let png =
        std::fs::read(outcore_tests::scenes::shared_dir().join("scenes/models/spot_texture.png"))
            .unwrap();
    let (mut doc, mut bin) = cornell_as_gltf(&dir);
    std::fs::write(dir.join("cornell.bin"), &bin).unwrap();
    std::fs::write(dir.join("plain.gltf"), doc.to_string()).unwrap();
    let (plain, _) = render_bits(&scene("plain.gltf"), &dir.join("plain.exr"), &[]);
    for m in doc["materials"].as_array_mut().unwrap() {
        m["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": 0});
        m["pbrMetallicRoughness"]["baseColorFactor"] = json!([1.0, 1.0, 1.0, 1.0]);
    }
    doc["textures"] = json!([{"source": 0}]);
    doc["images"] = json!([{"uri": "spot.png"}]);
    std::fs::write(dir.join("spot.png"), &png).unwrap();
    std::fs::write(dir.join("file.gltf"), doc.to_string()).unwrap();
    bin.resize(bin.len().next_multiple_of(4), 0);
    let at = bin.len();
    bin.extend(&png);
    let views = doc["bufferViews"].as_array_mut().unwrap();
    views.push(json!({"buffer": 0, "byteOffset": at, "byteLength": png.len()}));
    let view = views.len() - 1;
    doc["buffers"][0]["byteLength"] = json!(bin.len());
    doc["images"] = json!([{"bufferView": view, "mimeType": "image/png"}]);
    std::fs::write(dir.join("embedded.glb"), glb(&doc, &bin)).unwrap();
    let (want, _) = render_bits(&scene("file.gltf"), &dir.join("file.exr"), &[]);
    let (got, err) = render_bits(&scene("embedded.glb"), &dir.join("embedded.exr"), &[]);
    assert!(
        got == want,
        "the embedded image renders otherwise than its file: {err}"
    );
    assert!(want != plain, "the texture is read");
}

/// Files Blender 4.5's glTF exporter wrote of the bundled Cornell box
/// (`tests/fixtures/gltf/README.md`), rendered as bare models with their own camera: the
/// image is the bundled Cornell box's, within the float rounding of Blender's +Y-up
/// conversion (the same samples, so far below the noise), not mirrored, not offset.
#[test]
fn gltf_files_written_by_blender_render_with_their_camera() {
    let fixtures = workspace_root().join("tests/fixtures/gltf");
    let dir = scratch("gltf-blender");
    let reference = dir.join("bundled.exr");
    outcore_ok(&["render", "--spp", "4", "--out", reference.to_str().unwrap()]);
    let reference = read_exr(&reference).unwrap();
    for name in ["cornell-blender.glb", "cornell-blender.gltf"] {
        let model = fixtures.join(name);
        let mut triangles = 0;
        let entry: outcore_preprocess::scene_file::ModelEntry =
            serde_json::from_value(json!({"file": name})).unwrap();
        let (m, _) = outcore_preprocess::gltf::load_model(
            &model,
            &entry,
            &outcore_preprocess::scene_file::Placement::new(glam::Mat4::IDENTITY),
            |_| {
                triangles += 1;
                Ok(())
            },
        )
        .unwrap();
        assert_eq!(triangles, 38, "{name}: the Cornell box's triangles");
        let c = m.camera.expect("Blender's camera");
        assert_eq!((c.width, c.height), (512, 512), "{name}");
        let light = m
            .materials
            .iter()
            .find(|m| m.is_emissive())
            .expect("an emitter");
        assert!(
            light.ke.iter().all(|&c| c > 1.0),
            "{name}: emission above 1 through KHR_materials_emissive_strength: {:?}",
            light.ke
        );
        let exr = dir.join(format!("{name}.exr"));
        outcore_ok(&[
            "render",
            model.to_str().unwrap(),
            "--spp",
            "4",
            "--out",
            exr.to_str().unwrap(),
        ]);
        let image = read_exr(&exr).unwrap();
        let m = outcore_tests::compare::compare(&image, &reference, None).unwrap();
        assert!(
            m.rel_mse < 1e-4 && m.mean_ratio_error.iter().all(|e| e.abs() < 1e-3),
            "{name} renders otherwise than the bundled Cornell box: {m:?}"
        );
    }
}

#[test]
fn a_damaged_gltf_is_refused_naming_it_and_no_image_is_written() {
    let dir = scratch("gltf-bad");
    let cases: [(&str, Vec<u8>, &str); 3] = [
        ("syntax.gltf", b"{\"asset\": {\"version\": \"2.0\"},".to_vec(), "glTF:"),
        ("cut.glb", b"glTF\x02\x00\x00\x00\xff\x00\x00\x00".to_vec(), "the file ends inside its 20-byte header"),
        (
            "nobuffer.gltf",
            br#"{"asset":{"version":"2.0"},"buffers":[{"byteLength":12,"uri":"gone.bin"}],"scenes":[{"nodes":[]}]}"#.to_vec(),
            "gone.bin",
        ),
    ];
    for (name, bytes, want) in cases {
        let model = dir.join(name);
        std::fs::write(&model, bytes).unwrap();
        assert_refused(&model, name, want);
    }
}
