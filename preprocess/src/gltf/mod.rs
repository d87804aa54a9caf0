//! glTF 2.0 models (`.gltf` with external or embedded buffers, `.glb`), read with the `gltf`
//! crate's document model and validation; the binary data is read here ([`buffers`]), one
//! accessor at a time, and materials are mapped in [`materials`].
//!
//! The default scene's node hierarchy is walked with its transforms (under the model
//! entry's own); every triangle primitive becomes world-space triangles wound
//! counter-clockwise about its front face (a node whose transform mirrors turns the winding
//! over, as glTF defines). A mesh used by several nodes is written once per node
//! (instances are flattened for now). The first camera met, or the one the model entry
//! names, becomes the scene's camera where the scene has none; `KHR_lights_punctual` lights
//! become the scene's punctual lights ([`lights`]). What outcore cannot render
//! as glTF defines is one warning per kind with the number of primitives affected.

pub mod buffers;
pub mod lights;
pub mod materials;

use crate::obj::{self, InputTri, LoadCounts, ModelMaterials};
use crate::scene_file::{ModelEntry, Placement};
use crate::texture_source::TextureSource;
use crate::PreprocessError;
use glam::{Mat4, Vec3};
use pt_common::scene::Camera;
use std::collections::BTreeMap;
use std::path::Path;

/// The image's shorter side when a glTF camera sets the aspect ratio alone.
const IMAGE_SIDE: u32 = 512;

/// Warnings per kind, with how many times.
#[derive(Default)]
struct Notes(BTreeMap<String, u64>);

impl Notes {
    fn add(&mut self, kind: impl Into<String>) {
        *self.0.entry(kind.into()).or_insert(0) += 1;
    }

    fn lines(self, path: &Path) -> Vec<String> {
        self.0
            .into_iter()
            .map(|(kind, n)| {
                let times = if n == 1 {
                    String::new()
                } else {
                    format!(" ({n} times)")
                };
                format!("{}: {kind}{times}", path.display())
            })
            .collect()
    }
}

/// Loads the glTF model at `path` under `placement`, calling `emit` for every
/// non-degenerate world-space triangle (its material an index into the returned list).
pub fn load_model(
    path: &Path,
    entry: &ModelEntry,
    placement: &Placement,
    mut emit: impl FnMut(InputTri) -> Result<(), PreprocessError>,
) -> Result<(ModelMaterials, LoadCounts), PreprocessError> {
    crate::model::require_file(path)?;
    let (json, bin) = buffers::open_document(path)?;
    let root = gltf::json::Root::from_slice(&json)
        .map_err(|e| PreprocessError::new(path, format!("glTF: {e}")))?;
    check_positions(&root).map_err(|m| PreprocessError::new(path, m))?;
    let doc = gltf::Document::from_json(root)
        .map_err(|e| PreprocessError::new(path, format!("glTF: {e}")))?;
    let data = buffers::Buffers::new(path, &doc, bin)?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let mut notes = Notes::default();
    for ext in doc.extensions_required() {
        notes.add(format!(
            "extension {ext:?} is required by the file but not read: rendered without it"
        ));
    }

    // Materials: the file's, then glTF's default one (for primitives without a material).
    let mut out = ModelMaterials::default();
    let mut uv_transforms = Vec::new();
    let mut material_notes = Vec::new();
    let image = |img: &gltf::Image| data.image(img, dir);
    let mut file_materials = Vec::new();
    for m in doc.materials() {
        let at = format!("materials/{}", m.index().unwrap_or(0));
        let mapped = materials::map(&m, &image)
            .map_err(|e| PreprocessError::new(path, format!("{at}: {e}")))?;
        file_materials.push((m.name().map(str::to_owned), mapped, m.double_sided()));
    }
    let file_materials = file_materials.into_iter();
    for (name, mapped, double_sided) in file_materials.chain(std::iter::once((
        None,
        materials::default_material(),
        false,
    ))) {
        let mut material = mapped.material;
        if let Some(o) = name.as_deref().and_then(|n| entry.materials.get(n)) {
            obj::apply(&mut material, o);
        }
        if let Some(o) = &entry.material {
            obj::apply(&mut material, o);
        }
        let mut texture = mapped.texture;
        if let Some(t) = entry.material.as_ref().and_then(|o| o.map_kd.as_ref()) {
            texture = Some(TextureSource::File(dir.join(t)));
        }
        let mut these = mapped.notes;
        if material.is_emissive() && double_sided {
            these.push("a doubleSided emitter emits on its front side only".into());
        }
        out.materials.push(material);
        out.textures.push(texture);
        uv_transforms.push(mapped.uv_transform);
        material_notes.push(these);
    }
    let names: Vec<&str> = doc.materials().filter_map(|m| m.name()).collect();
    if let Some(missing) = entry
        .materials
        .keys()
        .find(|k| !names.contains(&k.as_str()))
    {
        return Err(PreprocessError::new(
            path,
            format!("material overrides name {missing:?}, but the model has no such material (it has {names:?})"),
        ));
    }
    let default_material = (out.materials.len() - 1) as u32;

    let scene = doc
        .default_scene()
        .or_else(|| doc.scenes().next())
        .ok_or_else(|| PreprocessError::new(path, "glTF: the file has no scenes"))?;
    let mut counts = LoadCounts::default();
    let mut stack: Vec<(gltf::Node, Mat4)> = scene.nodes().map(|n| (n, placement.points)).collect();
    stack.reverse();
    let mut camera_found: Option<Camera> = None;
    let mut mesh_uses: BTreeMap<usize, u64> = BTreeMap::new();
    let mut gpu_copies = 0u64;
    while let Some((node, parent)) = stack.pop() {
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if let Some(c) = node.camera() {
            let wanted = entry.camera.as_deref();
            if camera_found.is_none() && wanted.is_none_or(|w| c.name() == Some(w)) {
                camera_found = Some(camera(&c, &world, path)?);
            }
        }
        if let Some(light) = node.light() {
            let mapped = lights::punctual(&light, &world)
                .map_err(|e| PreprocessError::new(path, format!("nodes/{}: {e}", node.index())))?;
            if light.range().is_some() {
                notes.add("KHR_lights_punctual: a light's range is ignored (its light reaches on)");
            }
            out.lights.push(mapped);
        }
        if let Some(mesh) = node.mesh() {
            *mesh_uses.entry(mesh.index()).or_insert(0) += 1;
            // EXT_mesh_gpu_instancing: the mesh at each instance's transform, in the node's.
            let instances = gpu_instances(&node, &doc, &data)?;
            gpu_copies += instances.as_ref().map_or(0, |list| list.len() as u64);
            let placements = instances.map_or(vec![world], |list| {
                list.iter().map(|m| world * *m).collect()
            });
            for world in placements {
                let node_placement = Placement::new(world);
                let mirror = world.determinant() < 0.0;
                for (k, prim) in mesh.primitives().enumerate() {
                    let at = format!("meshes/{}/primitives/{k}", mesh.index());
                    let material = prim
                        .material()
                        .index()
                        .map_or(default_material, |i| i as u32);
                    for n in &material_notes[material as usize] {
                        notes.add(format!("{}: {n}", out.materials[material as usize].name));
                    }
                    primitive(
                        &prim,
                        &at,
                        &data,
                        &node_placement,
                        mirror,
                        material,
                        uv_transforms[material as usize],
                        &mut notes,
                        &mut counts,
                        &mut emit,
                    )?;
                }
            }
        }
        let mut children: Vec<_> = node.children().map(|c| (c, world)).collect();
        children.reverse();
        stack.extend(children);
    }
    if gpu_copies > 0 {
        notes.add(format!(
            "EXT_mesh_gpu_instancing: instances are flattened into copies ({gpu_copies} in all)"
        ));
    }
    let instanced: u64 = mesh_uses.values().filter(|&&n| n > 1).map(|n| n - 1).sum();
    if instanced > 0 {
        notes.add(format!(
            "meshes used by several nodes are flattened into copies ({instanced} extra copies)"
        ));
    }
    if let (Some(name), None) = (&entry.camera, &camera_found) {
        return Err(PreprocessError::new(
            path,
            format!("no camera named {name:?} in the default scene"),
        ));
    }
    out.camera = camera_found;
    out.warnings = notes.lines(path);
    Ok((out, counts))
}

/// The transforms of `node`'s `EXT_mesh_gpu_instancing` instances (translation, rotation,
/// scale, each defaulting to none), or `None` without the extension.
fn gpu_instances(
    node: &gltf::Node,
    doc: &gltf::Document,
    data: &buffers::Buffers,
) -> Result<Option<Vec<Mat4>>, PreprocessError> {
    let Some(ext) = node.extension_value("EXT_mesh_gpu_instancing") else {
        return Ok(None);
    };
    let at = format!("nodes/{}/extensions/EXT_mesh_gpu_instancing", node.index());
    let fail = |m: String| PreprocessError::new(&data.path, format!("{at}: {m}"));
    let mut columns: [Option<Vec<f32>>; 3] = [None, None, None];
    let mut count: Option<usize> = None;
    for (k, (name, dims)) in [("TRANSLATION", 3), ("ROTATION", 4), ("SCALE", 3)]
        .into_iter()
        .enumerate()
    {
        let Some(index) = ext["attributes"].get(name) else {
            continue;
        };
        let accessor = index
            .as_u64()
            .and_then(|i| doc.accessors().nth(i as usize))
            .ok_or_else(|| fail(format!("attributes/{name} names no accessor")))?;
        let n = accessor.count();
        if count.is_some_and(|c| c != n) {
            return Err(fail(format!(
                "attributes/{name} has {n} elements, the others {}",
                count.unwrap_or(0)
            )));
        }
        count = Some(n);
        columns[k] = Some(data.floats(&accessor, dims, &format!("{at}/attributes/{name}"))?);
    }
    let [t, r, s] = columns;
    let n = count.ok_or_else(|| fail("no attributes".into()))?;
    Ok(Some(
        (0..n)
            .map(|i| {
                let t = t
                    .as_ref()
                    .map_or(Vec3::ZERO, |t| Vec3::from_slice(&t[3 * i..]));
                let r = r.as_ref().map_or(glam::Quat::IDENTITY, |r| {
                    glam::Quat::from_slice(&r[4 * i..]).normalize()
                });
                let s = s
                    .as_ref()
                    .map_or(Vec3::ONE, |s| Vec3::from_slice(&s[3 * i..]));
                Mat4::from_scale_rotation_translation(s, r, t)
            })
            .collect(),
    ))
}

/// Refuses a `POSITION` attribute naming an accessor the file lacks, which the `gltf`
/// crate's validation would index without a bounds check.
fn check_positions(root: &gltf::json::Root) -> Result<(), String> {
    use gltf::json::validation::Checked;
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (k, prim) in mesh.primitives.iter().enumerate() {
            let position = prim
                .attributes
                .get(&Checked::Valid(gltf::json::mesh::Semantic::Positions));
            if let Some(i) = position {
                if i.value() >= root.accessors.len() {
                    return Err(format!(
                        "meshes/{m}/primitives/{k}/attributes/POSITION: accessor {} does not \
                         exist (there are {})",
                        i.value(),
                        root.accessors.len()
                    ));
                }
            }
        }
    }
    Ok(())
}

/// One primitive's triangles.
#[allow(clippy::too_many_arguments)]
fn primitive(
    prim: &gltf::Primitive,
    at: &str,
    data: &buffers::Buffers,
    placement: &Placement,
    mirror: bool,
    material: u32,
    uv_transform: Option<materials::UvTransform>,
    notes: &mut Notes,
    counts: &mut LoadCounts,
    emit: &mut impl FnMut(InputTri) -> Result<(), PreprocessError>,
) -> Result<(), PreprocessError> {
    use gltf::mesh::Mode;
    let mode = prim.mode();
    if !matches!(
        mode,
        Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
    ) {
        notes.add(format!("{mode:?} primitives are not rendered: left out"));
        return Ok(());
    }
    let positions = prim
        .get(&gltf::Semantic::Positions)
        .ok_or_else(|| PreprocessError::new(&data.path, format!("{at}: no POSITION attribute")))?;
    let p = data.floats(&positions, 3, "POSITION")?;
    let vertices = p.len() / 3;
    let normals = match prim.get(&gltf::Semantic::Normals) {
        Some(a) => Some(data.floats(&a, 3, "NORMAL")?),
        None => None,
    };
    let uvs = match prim.get(&gltf::Semantic::TexCoords(0)) {
        Some(a) => Some(data.floats(&a, 2, "TEXCOORD_0")?),
        None => None,
    };
    for (name, len) in [
        ("NORMAL", normals.as_ref().map(|n| n.len() / 3)),
        ("TEXCOORD_0", uvs.as_ref().map(|n| n.len() / 2)),
    ] {
        if let Some(len) = len {
            if len != vertices {
                return Err(PreprocessError::new(
                    &data.path,
                    format!("{at}: {name} has {len} elements, POSITION {vertices}"),
                ));
            }
        }
    }
    let indices: Vec<u32> = match prim.indices() {
        Some(a) => {
            let idx = data.indices(&a)?;
            if let Some((k, &i)) = idx
                .iter()
                .enumerate()
                .find(|(_, &i)| i as usize >= vertices)
            {
                return Err(PreprocessError::new(
                    &data.path,
                    format!(
                        "{at}: index {k} of accessors/{} is {i}, but there are {vertices} vertices",
                        a.index()
                    ),
                ));
            }
            idx
        }
        None => (0..vertices as u32).collect(),
    };
    let triangles: Vec<[u32; 3]> = match mode {
        Mode::Triangles => indices
            .chunks_exact(3)
            .map(|t| [t[0], t[1], t[2]])
            .collect(),
        Mode::TriangleStrip => (2..indices.len())
            .map(|k| {
                let (a, b, c) = (indices[k - 2], indices[k - 1], indices[k]);
                if k % 2 == 0 {
                    [a, b, c]
                } else {
                    [b, a, c]
                }
            })
            .collect(),
        _ => (2..indices.len())
            .map(|k| [indices[0], indices[k - 1], indices[k]])
            .collect(),
    };
    let at3 = |v: &[f32], i: u32| Vec3::from_slice(&v[3 * i as usize..3 * i as usize + 3]);
    for t in triangles {
        let t = if mirror { [t[0], t[2], t[1]] } else { t };
        let pw = t.map(|i| placement.points.transform_point3(at3(&p, i)));
        if counts.drops(&pw) {
            continue;
        }
        let n = normals
            .as_ref()
            .map(|n| t.map(|i| (placement.normals * at3(n, i)).normalize_or_zero()));
        let uv = uvs.as_ref().map(|uv| {
            t.map(|i| {
                let c = [uv[2 * i as usize], uv[2 * i as usize + 1]];
                let c = uv_transform.map_or(c, |x| x.apply(c));
                // glTF's v runs down the image; outcore's, like OBJ's, up.
                [c[0], 1.0 - c[1]]
            })
        });
        counts.triangles += 1;
        emit(InputTri {
            p: pw,
            n,
            uv,
            material,
        })?;
    }
    Ok(())
}

/// outcore's camera for glTF camera `c` at a node whose world transform is `world`: it
/// looks down the node's -z with +y up; the image is `IMAGE_SIDE` on its shorter side
/// at the camera's aspect ratio.
fn camera(c: &gltf::Camera, world: &Mat4, path: &Path) -> Result<Camera, PreprocessError> {
    let gltf::camera::Projection::Perspective(p) = c.projection() else {
        return Err(PreprocessError::new(
            path,
            format!(
                "cameras/{}: orthographic cameras are not supported",
                c.index()
            ),
        ));
    };
    let aspect = p.aspect_ratio().unwrap_or(1.0);
    let (width, height) = if aspect >= 1.0 {
        ((IMAGE_SIDE as f32 * aspect).round() as u32, IMAGE_SIDE)
    } else {
        (IMAGE_SIDE, (IMAGE_SIDE as f32 / aspect).round() as u32)
    };
    let eye = world.transform_point3(Vec3::ZERO);
    let forward = world.transform_vector3(-Vec3::Z);
    let up = world.transform_vector3(Vec3::Y);
    // A mirroring transform flips the camera's right against its forward and up.
    let mirror = world.determinant() < 0.0;
    Ok(Camera {
        eye: eye.to_array(),
        target: (eye + forward).to_array(),
        up: up.to_array(),
        fov_y_deg: (f64::from(p.yfov())).to_degrees() as f32,
        width,
        height,
        mirror,
        ..Default::default()
    })
}

#[cfg(test)]
mod tests;
