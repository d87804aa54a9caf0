//! The glTF importer on files written here: node transforms and winding, materials and
//! their warnings, cameras, `.glb` and `data:` buffers against external ones, and bad input
//! named by its JSON path or accessor, with thousands of damaged files read without panics.

use super::*;
use crate::testing::{dir, Dir, Lcg};
use pt_common::scene::Surface;
use serde_json::json;
use std::path::PathBuf;

/// A document with one triangle mesh (positions, normals, uvs, u16 indices) in one buffer,
/// and `extra` merged into its top level (nodes, materials, cameras...).
fn triangle_doc(extra: serde_json::Value) -> (serde_json::Value, Vec<u8>) {
    let mut bin = Vec::new();
    for v in [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
        v.iter().for_each(|c| bin.extend(c.to_le_bytes()));
    }
    for _ in 0..3 {
        [0.0f32, 0.0, 1.0]
            .iter()
            .for_each(|c| bin.extend(c.to_le_bytes()));
    }
    for uv in [[0.0f32, 0.0], [1.0, 0.0], [0.0, 1.0]] {
        uv.iter().for_each(|c| bin.extend(c.to_le_bytes()));
    }
    for i in [0u16, 1, 2] {
        bin.extend(i.to_le_bytes());
    }
    bin.extend([0, 0]);
    let mut doc = json!({
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2}, "indices": 3}]}],
        "buffers": [{"byteLength": bin.len(), "uri": "tri.bin"}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": 36, "byteLength": 36},
            {"buffer": 0, "byteOffset": 72, "byteLength": 24},
            {"buffer": 0, "byteOffset": 96, "byteLength": 6}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC2"},
            {"bufferView": 3, "componentType": 5123, "count": 3, "type": "SCALAR"}
        ]
    });
    for (k, v) in extra.as_object().unwrap() {
        doc[k] = v.clone();
    }
    (doc, bin)
}

fn entry(camera: Option<&str>) -> ModelEntry {
    let mut e: ModelEntry = serde_json::from_value(json!({"file": "x"})).unwrap();
    e.camera = camera.map(str::to_owned);
    e
}

fn load(path: &Path, e: &ModelEntry) -> Result<(ModelMaterials, Vec<InputTri>), String> {
    let mut tris = Vec::new();
    load_model(path, e, &Placement::new(Mat4::IDENTITY), |t| {
        tris.push(t);
        Ok(())
    })
    .map(|(m, _)| (m, tris))
    .map_err(|e| e.to_string())
}

fn write_gltf(d: &Dir, doc: &serde_json::Value, bin: &[u8]) -> PathBuf {
    std::fs::write(d.0.join("tri.bin"), bin).unwrap();
    let p = d.0.join("tri.gltf");
    std::fs::write(&p, doc.to_string()).unwrap();
    p
}

/// The same document as a `.glb`, its buffer in the BIN chunk.
fn glb(doc: &serde_json::Value, bin: &[u8]) -> Vec<u8> {
    let mut doc = doc.clone();
    doc["buffers"][0].as_object_mut().unwrap().remove("uri");
    let mut json = doc.to_string().into_bytes();
    json.resize(json.len().next_multiple_of(4), b' ');
    let mut bin = bin.to_vec();
    bin.resize(bin.len().next_multiple_of(4), 0);
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = Vec::new();
    out.extend(b"glTF");
    out.extend(2u32.to_le_bytes());
    out.extend((total as u32).to_le_bytes());
    out.extend((json.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(json);
    out.extend((bin.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(bin);
    out
}

#[test]
fn nodes_place_triangles_and_a_mirror_keeps_the_front_face() {
    let d = dir("nodes");
    let (doc, bin) = triangle_doc(json!({
        "scenes": [{"nodes": [0, 2]}],
        "nodes": [
            {"translation": [0, 0, 5], "children": [1]},
            {"mesh": 0, "scale": [2, 2, 2]},
            {"mesh": 0, "scale": [-1, 1, 1]}
        ]
    }));
    let (m, tris) = load(&write_gltf(&d, &doc, &bin), &entry(None)).unwrap();
    assert_eq!(tris.len(), 2);
    assert_eq!(
        tris[0].p,
        [
            Vec3::new(0.0, 0.0, 5.0),
            Vec3::new(2.0, 0.0, 5.0),
            Vec3::new(0.0, 2.0, 5.0)
        ]
    );
    let facing = |t: &InputTri| (t.p[1] - t.p[0]).cross(t.p[2] - t.p[0]).normalize();
    assert_eq!(facing(&tris[0]), Vec3::Z);
    // Mirrored in x: the winding turned over, so the front face still faces +z, as its
    // normals do.
    assert_eq!(facing(&tris[1]), Vec3::Z);
    assert_eq!(tris[1].n.unwrap()[0], Vec3::Z);
    // glTF's v runs down the image.
    assert_eq!(tris[0].uv.unwrap()[2], [0.0, 0.0]);
    assert!(
        m.warnings
            .iter()
            .any(|w| w.contains("flattened into copies (1 extra copies)")),
        "{:?}",
        m.warnings
    );
    // No material: glTF's default, a rough white metal.
    assert_eq!(tris[0].material as usize, m.materials.len() - 1);
    assert_eq!(
        m.materials[tris[0].material as usize].surface,
        materials::conductor_of_reflectance([1.0; 3], 1.0)
    );
}

#[test]
fn metals_are_conductors_and_transmissive_materials_glass() {
    let d = dir("metal-glass");
    let (mut doc, bin) = triangle_doc(json!({
        "materials": [
            {"name": "gold", "pbrMetallicRoughness": {"baseColorFactor": [1, 0.8, 0.3, 1], "metallicFactor": 1, "roughnessFactor": 0.4}},
            {"name": "pane", "pbrMetallicRoughness": {"metallicFactor": 0, "roughnessFactor": 0},
             "extensions": {"KHR_materials_transmission": {"transmissionFactor": 1}, "KHR_materials_ior": {"ior": 1.45}}},
            {"name": "bottle", "pbrMetallicRoughness": {"metallicFactor": 0, "roughnessFactor": 0.3},
             "extensions": {"KHR_materials_transmission": {"transmissionFactor": 0.7},
                            "KHR_materials_volume": {"thicknessFactor": 0.2}}}
        ],
        "extensionsUsed": ["KHR_materials_transmission", "KHR_materials_ior", "KHR_materials_volume"]
    }));
    let primitive = doc["meshes"][0]["primitives"][0].clone();
    doc["meshes"] = json!([0, 1, 2].map(|i| {
        let mut p = primitive.clone();
        p["material"] = json!(i);
        json!({"primitives": [p]})
    }));
    doc["nodes"] = json!([{"mesh": 0}, {"mesh": 1}, {"mesh": 2}]);
    doc["scenes"] = json!([{"nodes": [0, 1, 2]}]);
    let path = write_gltf(&d, &doc, &bin);
    let (m, tris) = load(&path, &entry(None)).unwrap();
    let of = |name: &str| {
        let t = tris
            .iter()
            .find(|t| m.materials[t.material as usize].name == name)
            .unwrap();
        m.materials[t.material as usize].surface
    };
    assert_eq!(
        of("gold"),
        materials::conductor_of_reflectance([1.0, 0.8, 0.3], 0.4f32.powi(2))
    );
    let f0 = match of("gold") {
        Surface::Conductor { eta, k, .. } => {
            pt_common::bsdf::microfacet::fresnel_conductor(1.0, eta.into(), k.into())
        }
        other => panic!("{other:?}"),
    };
    assert!(
        (f0 - Vec3::new(1.0, 0.8, 0.3)).abs().max_element() < 1e-3,
        "{f0}"
    );
    let glass = |ior: f32, alpha: f32, thin: bool| Surface::Dielectric {
        ior,
        alpha_x: alpha,
        alpha_y: alpha,
        thin,
    };
    assert_eq!(
        of("pane"),
        glass(1.45, 0.0, true),
        "thin-walled without a volume"
    );
    assert!(
        (match of("bottle") {
            Surface::Dielectric {
                ior, alpha_x, thin, ..
            } => ior == 1.5 && (alpha_x - 0.09).abs() < 1e-6 && !thin,
            _ => false,
        }),
        "{:?}",
        of("bottle")
    );
    let text = m.warnings.join("\n");
    assert!(
        text.contains("bottle: partial KHR_materials_transmission"),
        "{text}"
    );
    assert!(!text.contains("pane"), "{text}");
}

#[test]
fn materials_map_and_say_what_they_leave_out() {
    let d = dir("materials");
    let (mut doc, bin) = triangle_doc(json!({
        "materials": [{
            "name": "lamp",
            "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.4, 0.2, 1], "metallicFactor": 0.25, "roughnessFactor": 0.5},
            "emissiveFactor": [1, 0.5, 0.25],
            "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 8}},
            "alphaMode": "BLEND",
            "normalTexture": {"index": 0}
        }],
        "textures": [{"source": 0}],
        "images": [{"uri": "n.png"}],
        "extensionsUsed": ["KHR_materials_emissive_strength"],
        "extensions": {"KHR_lights_punctual": {"lights": [{"type": "point"}]}}
    }));
    doc["meshes"][0]["primitives"][0]["material"] = json!(0);
    doc["nodes"] = json!([{"mesh": 0}, {"extensions": {"KHR_lights_punctual": {"light": 0}}}]);
    doc["scenes"] = json!([{"nodes": [0, 1]}]);
    let path = write_gltf(&d, &doc, &bin);
    let (m, tris) = load(&path, &entry(None)).unwrap();
    let lamp = &m.materials[tris[0].material as usize];
    assert_eq!(lamp.name, "lamp");
    assert_eq!(lamp.kd, [0.8 * 0.75, 0.4 * 0.75, 0.2 * 0.75]);
    assert_eq!(lamp.ks, [0.8 * 0.25, 0.4 * 0.25, 0.2 * 0.25]);
    assert_eq!(lamp.ke, [8.0, 4.0, 2.0]);
    assert_eq!(lamp.nu, materials::exponent(0.5));
    let text = m.warnings.join("\n");
    for want in ["lamp: alphaMode Blend", "lamp: normal maps"] {
        assert!(text.contains(want), "{want}: {text}");
    }
    assert!(text.contains("tri.gltf"), "{text}");
    // An entry's override by material name, and one naming no material of the file.
    let mut e: ModelEntry =
        serde_json::from_value(json!({"file": "x", "materials": {"lamp": {"kd": [0, 1, 0]}}}))
            .unwrap();
    let (m, tris) = load(&path, &e).unwrap();
    assert_eq!(m.materials[tris[0].material as usize].kd, [0.0, 1.0, 0.0]);
    e.materials.insert("nope".into(), Default::default());
    e.materials.remove("lamp");
    let err = load(&path, &e).map(|_| ()).unwrap_err();
    assert!(err.contains("\"nope\"") && err.contains("lamp"), "{err}");
}

#[test]
fn punctual_lights_take_their_node_s_place_in_radiometric_units() {
    use pt_common::lights::LightSource;
    let d = dir("lights");
    let (mut doc, bin) = triangle_doc(json!({
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": [
            {"type": "point", "color": [1, 0.5, 0.25], "intensity": 683, "range": 10},
            {"type": "spot", "intensity": 1366, "spot": {"innerConeAngle": 0.2, "outerConeAngle": 0.5}},
            {"type": "directional", "intensity": 2.0}
        ]}}
    }));
    // A quarter turn about x turns a node's -z (where its light points) to -y.
    let down = json!([
        -std::f32::consts::FRAC_1_SQRT_2,
        0,
        0,
        std::f32::consts::FRAC_1_SQRT_2
    ]);
    doc["nodes"] = json!([
        {"mesh": 0},
        {"translation": [1, 2, 3], "extensions": {"KHR_lights_punctual": {"light": 0}}},
        {"translation": [0, 5, 0], "rotation": down, "extensions": {"KHR_lights_punctual": {"light": 1}}},
        {"rotation": down, "extensions": {"KHR_lights_punctual": {"light": 2}}}
    ]);
    doc["scenes"] = json!([{"nodes": [0, 1, 2, 3]}]);
    let path = write_gltf(&d, &doc, &bin);
    let (m, _) = load(&path, &entry(None)).unwrap();
    let near = |a: [f32; 3], b: [f32; 3]| (0..3).all(|i| (a[i] - b[i]).abs() < 1e-5);
    let [LightSource::Point {
        position,
        intensity,
    }, LightSource::Spot {
        position: spot_at,
        axis,
        cos_start,
        cos_end,
        intensity: spot,
    }, LightSource::Distant {
        towards,
        irradiance,
    }] = m.lights[..]
    else {
        panic!("{:?}", m.lights);
    };
    assert!(near(position, [1.0, 2.0, 3.0]) && near(intensity, [1.0, 0.5, 0.25]));
    assert!(near(spot_at, [0.0, 5.0, 0.0]) && near(axis, [0.0, -1.0, 0.0]) && near(spot, [2.0; 3]));
    assert!((cos_start - 0.2f32.cos()).abs() < 1e-6 && (cos_end - 0.5f32.cos()).abs() < 1e-6);
    assert!(near(towards, [0.0, 1.0, 0.0]) && near(irradiance, [2.0 / 683.0; 3]));
    let text = m.warnings.join("\n");
    assert!(text.contains("range is ignored"), "{text}");
    // Cone angles out of order are refused, naming the node.
    doc["extensions"]["KHR_lights_punctual"]["lights"][1]["spot"] =
        json!({"innerConeAngle": 0.6, "outerConeAngle": 0.5});
    let path = write_gltf(&d, &doc, &bin);
    let err = load(&path, &entry(None)).map(|_| ()).unwrap_err();
    assert!(
        err.contains("nodes/2") && err.contains("cone angles"),
        "{err}"
    );
}

#[test]
fn cameras_look_down_their_nodes_minus_z() {
    let d = dir("camera");
    let (mut doc, bin) = triangle_doc(json!({
        "cameras": [
            {"name": "wide", "type": "perspective", "perspective": {"yfov": 1.0, "aspectRatio": 1.5, "znear": 0.1}},
            {"name": "tall", "type": "perspective", "perspective": {"yfov": 0.5, "aspectRatio": 0.5, "znear": 0.1}}
        ]
    }));
    // The first camera at (0, 0, 5) looking down -z; the second turned half a turn about y.
    doc["nodes"] = json!([
        {"mesh": 0},
        {"camera": 0, "translation": [0, 0, 5]},
        {"camera": 1, "translation": [0, 0, -5], "rotation": [0, 1, 0, 0]}
    ]);
    doc["scenes"] = json!([{"nodes": [0, 1, 2]}]);
    let path = write_gltf(&d, &doc, &bin);
    let c = load(&path, &entry(None)).unwrap().0.camera.unwrap();
    assert_eq!(
        (c.eye, c.target, c.up),
        ([0.0, 0.0, 5.0], [0.0, 0.0, 4.0], [0.0, 1.0, 0.0])
    );
    assert_eq!((c.width, c.height, c.mirror), (768, 512, false));
    assert!((c.fov_y_deg - 1f32.to_degrees()).abs() < 1e-4);
    let c = load(&path, &entry(Some("tall"))).unwrap().0.camera.unwrap();
    assert!((c.target[2] + 4.0).abs() < 1e-6, "{:?}", c.target);
    assert_eq!((c.width, c.height), (512, 1024));
    let err = load(&path, &entry(Some("none"))).map(|_| ()).unwrap_err();
    assert!(err.contains("no camera named \"none\""), "{err}");
}

#[test]
fn glb_and_data_uri_buffers_read_as_external_ones_do() {
    let d = dir("containers");
    let (doc, bin) = triangle_doc(json!({}));
    let want = load(&write_gltf(&d, &doc, &bin), &entry(None)).unwrap().1;
    let p = d.0.join("tri.glb");
    std::fs::write(&p, glb(&doc, &bin)).unwrap();
    assert_eq!(load(&p, &entry(None)).unwrap().1, want);
    let mut embedded = doc.clone();
    embedded["buffers"][0]["uri"] = json!(format!(
        "data:application/octet-stream;base64,{}",
        base64(&bin)
    ));
    let p = d.0.join("embedded.gltf");
    std::fs::write(&p, embedded.to_string()).unwrap();
    assert_eq!(load(&p, &entry(None)).unwrap().1, want);
}

fn base64(bytes: &[u8]) -> String {
    const B64: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut text = String::new();
    for c in bytes.chunks(3) {
        let n = c.iter().fold(0u32, |a, &b| (a << 8) | u32::from(b)) << (8 * (3 - c.len()));
        for k in 0..=c.len() {
            text.push(B64[((n >> (18 - 6 * k)) & 63) as usize] as char);
        }
        text.push_str(&"=".repeat(3 - c.len()));
    }
    text
}

/// A 3x2 PNG of distinct colours.
fn png() -> (Vec<u8>, Vec<u8>) {
    let rgba: Vec<u8> = (0..6u8)
        .flat_map(|i| [40 * i, 255 - 30 * i, 7 * i, 255])
        .collect();
    let mut out = std::io::Cursor::new(Vec::new());
    image::RgbaImage::from_raw(3, 2, rgba.clone())
        .unwrap()
        .write_to(&mut out, image::ImageFormat::Png)
        .unwrap();
    (out.into_inner(), rgba)
}

#[test]
fn images_in_files_glb_chunks_data_uris_and_data_buffers_decode_alike() {
    let d = dir("images");
    let (png, rgba) = png();
    let (mut doc, mut bin) = triangle_doc(json!({
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
        "textures": [{"source": 0}],
        "images": [{"uri": "t.png"}]
    }));
    doc["meshes"][0]["primitives"][0]["material"] = json!(0);
    std::fs::write(d.0.join("t.png"), &png).unwrap();
    let texture_of = |path: &Path| {
        let (m, tris) = load(path, &entry(None)).unwrap();
        m.textures[tris[0].material as usize]
            .clone()
            .expect("a texture")
    };
    let pixels = |t: &TextureSource| t.decode().unwrap().to_rgba8().into_raw();
    let file = texture_of(&write_gltf(&d, &doc, &bin));
    assert_eq!(file, TextureSource::File(d.0.join("t.png")));
    assert_eq!(pixels(&file), rgba);

    // The image in the buffer, after the mesh data, by a buffer view.
    bin.resize(bin.len().next_multiple_of(4), 0);
    let at = bin.len();
    bin.extend(&png);
    doc["buffers"][0]["byteLength"] = json!(bin.len());
    doc["bufferViews"]
        .as_array_mut()
        .unwrap()
        .push(json!({"buffer": 0, "byteOffset": at, "byteLength": png.len()}));
    doc["images"] = json!([{"bufferView": 4, "mimeType": "image/png"}]);
    let glb_path = d.0.join("tri.glb");
    std::fs::write(&glb_path, glb(&doc, &bin)).unwrap();
    let in_glb = texture_of(&glb_path);
    assert!(
        matches!(&in_glb, TextureSource::Range { name, .. } if name == "tri.glb#images/0"),
        "{in_glb:?}"
    );
    assert_eq!(pixels(&in_glb), rgba);
    let mut data_buffer = doc.clone();
    data_buffer["buffers"][0]["uri"] = json!(format!(
        "data:application/octet-stream;base64,{}",
        base64(&bin)
    ));
    let p = d.0.join("data-buffer.gltf");
    std::fs::write(&p, data_buffer.to_string()).unwrap();
    assert_eq!(pixels(&texture_of(&p)), rgba);
    let mut data_image = doc.clone();
    data_image["images"] = json!([{"uri": format!("data:image/png;base64,{}", base64(&png))}]);
    let p = d.0.join("data-image.gltf");
    std::fs::write(&p, data_image.to_string()).unwrap();
    std::fs::write(d.0.join("tri.bin"), &bin).unwrap();
    assert_eq!(pixels(&texture_of(&p)), rgba);

    // A view past its buffer is refused by the image's path.
    let mut short = doc.clone();
    short["bufferViews"][4]["byteLength"] = json!(png.len() + 64);
    let p = d.0.join("short.glb");
    std::fs::write(&p, glb(&short, &bin)).unwrap();
    let e = load(&p, &entry(None)).map(|_| ()).unwrap_err();
    assert!(e.contains("materials/0") && e.contains("images/0"), "{e}");
}

#[test]
fn gpu_instances_are_the_mesh_at_each_instance_s_transform() {
    let d = dir("gpu-instancing");
    let (mut doc, mut bin) = triangle_doc(json!({}));
    let t = [[0.0f32, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, -2.0, 3.0]];
    let half = std::f32::consts::FRAC_1_SQRT_2;
    let r = [
        [0.0f32, 0.0, 0.0, 1.0],
        [0.0, 0.0, half, half],
        [half, 0.0, 0.0, half],
    ];
    let sc = [[1.0f32, 1.0, 1.0], [2.0, 2.0, 2.0], [1.0, 3.0, 1.0]];
    let mut add = |values: &[f32], kind: &str, count: usize| {
        let at = bin.len();
        values.iter().for_each(|v| bin.extend(v.to_le_bytes()));
        let views = doc["bufferViews"].as_array_mut().unwrap();
        views.push(json!({"buffer": 0, "byteOffset": at, "byteLength": values.len() * 4}));
        let view = views.len() - 1;
        let accessors = doc["accessors"].as_array_mut().unwrap();
        accessors
            .push(json!({"bufferView": view, "componentType": 5126, "count": count, "type": kind}));
        accessors.len() - 1
    };
    let (ta, ra, sa) = (
        add(t.as_flattened(), "VEC3", 3),
        add(r.as_flattened(), "VEC4", 3),
        add(sc.as_flattened(), "VEC3", 3),
    );
    doc["buffers"][0]["byteLength"] = json!(bin.len());
    doc["extensionsUsed"] = json!(["EXT_mesh_gpu_instancing"]);
    doc["nodes"] = json!([{"mesh": 0, "translation": [0, 10, 0], "extensions": {"EXT_mesh_gpu_instancing":
        {"attributes": {"TRANSLATION": ta, "ROTATION": ra, "SCALE": sa}}}}]);
    let (m, got) = load(&write_gltf(&d, &doc, &bin), &entry(None)).unwrap();
    assert!(
        m.warnings
            .join("\n")
            .contains("EXT_mesh_gpu_instancing: instances are flattened into copies (3 in all)"),
        "{:?}",
        m.warnings
    );
    // The same as one node per instance, under a parent node of the instancing node's.
    let children: Vec<serde_json::Value> = (0..3)
        .map(|i| json!({"mesh": 0, "translation": t[i], "rotation": r[i], "scale": sc[i]}))
        .collect();
    let mut nodes = vec![json!({"translation": [0, 10, 0], "children": [1, 2, 3]})];
    nodes.extend(children);
    doc["nodes"] = json!(nodes);
    doc.as_object_mut().unwrap().remove("extensionsUsed");
    let (_, want) = load(&write_gltf(&d, &doc, &bin), &entry(None)).unwrap();
    assert_eq!(got.len(), 3);
    for (g, w) in got.iter().zip(&want) {
        for (a, b) in g.p.iter().zip(&w.p) {
            assert!((*a - *b).length() < 1e-5, "{a} against {b}");
        }
    }
    doc["nodes"] = json!([{"mesh": 0, "extensions": {"EXT_mesh_gpu_instancing":
        {"attributes": {"TRANSLATION": 99}}}}]);
    let e = load(&write_gltf(&d, &doc, &bin), &entry(None))
        .map(|_| ())
        .unwrap_err();
    assert!(
        e.contains(
            "nodes/0/extensions/EXT_mesh_gpu_instancing: attributes/TRANSLATION names no accessor"
        ),
        "{e}"
    );
}

#[test]
fn bad_files_are_named_by_their_json_path_or_accessor() {
    let d = dir("bad");
    let (doc, bin) = triangle_doc(json!({}));
    let cases: Vec<(serde_json::Value, Vec<u8>, &str)> = vec![
        (
            { let mut x = doc.clone(); x["bufferViews"][0]["byteLength"] = json!(30); x },
            bin.clone(),
            "accessors/0 (POSITION): 3 elements from byte 0 need 36 bytes, but bufferViews/0 has 30",
        ),
        (doc.clone(), bin[..50].to_vec(), "buffers/0: byteLength is 104, but the data has only 50 bytes"),
        (
            { let mut x = doc.clone(); x["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(9); x },
            bin.clone(),
            "meshes/0/primitives/0/attributes/POSITION: accessor 9 does not exist (there are 4)",
        ),
        (
            { let mut x = doc.clone(); x["accessors"][0]["bufferView"] = json!(9); x },
            bin.clone(),
            "accessors[0].bufferView",
        ),
        (
            { let mut x = doc.clone(); x["accessors"][3]["count"] = json!(3); x["bufferViews"][3]["byteLength"] = json!(6); x },
            { let mut b = bin.clone(); b[100] = 7; b },
            "index 2 of accessors/3 is 7, but there are 3 vertices",
        ),
        (
            { let mut x = doc.clone(); x["accessors"][1]["type"] = json!("VEC2"); x["accessors"][1]["count"] = json!(3); x },
            bin.clone(),
            "NORMAL",
        ),
    ];
    for (doc, bin, want) in cases {
        let err = load(&write_gltf(&d, &doc, &bin), &entry(None))
            .map(|_| ())
            .unwrap_err();
        assert!(
            err.contains(want) && err.contains("tri.gltf"),
            "{want}: {err}"
        );
    }
    std::fs::remove_file(d.0.join("tri.bin")).unwrap();
    let err = load(&d.0.join("tri.gltf"), &entry(None))
        .map(|_| ())
        .unwrap_err();
    assert!(
        err.contains("tri.bin") && err.contains("cannot read buffer (buffers/0)"),
        "{err}"
    );
    let whole = glb(&doc, &bin);
    let p = d.0.join("cut.glb");
    std::fs::write(&p, &whole[..whole.len() - 9]).unwrap();
    let err = load(&p, &entry(None)).map(|_| ()).unwrap_err();
    assert!(
        err.contains("cut.glb") && err.contains("the file has"),
        "{err}"
    );
}

/// Damaged `.glb` files never panic the importer, and what it hands out is finite or
/// refused.
#[test]
fn mutated_glb_files_are_read_or_refused_without_panicking() {
    let d = dir("fuzz");
    let (doc, bin) = triangle_doc(json!({"nodes": [{"mesh": 0, "translation": [1, 2, 3]}]}));
    let valid = glb(&doc, &bin);
    let p = d.0.join("m.glb");
    let mut rng = Lcg(5);
    let mut refused = 0;
    for _ in 0..1500 {
        let mut bytes = valid.clone();
        for _ in 0..1 + rng.below(4) {
            let at = rng.below(bytes.len());
            match rng.below(3) {
                0 => bytes[at] = rng.below(256) as u8,
                1 => bytes[at] ^= 1 << rng.below(8),
                _ => bytes.truncate(at.max(1)),
            }
        }
        std::fs::write(&p, &bytes).unwrap();
        match load(&p, &entry(None)) {
            Ok((_, tris)) => assert!(tris.iter().all(|t| t.p.iter().all(|v| v.is_finite()))),
            Err(e) => {
                assert!(e.contains("m.glb"), "{e}");
                refused += 1;
            }
        }
    }
    assert!(refused > 300, "most damaged files are refused ({refused})");
}
