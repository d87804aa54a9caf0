//! A scene's model file, whatever its format: OBJ/MTL ([`crate::obj`]), PLY
//! ([`crate::ply`]) or glTF 2.0 ([`crate::gltf`]), told by its name, loaded into world-space
//! triangles with their materials.
//!
//! A PLY file has no materials: its faces take the default material (diffuse 0.8 grey), with
//! the model entry's `material` override applied (colour, emission, `map_kd` texture).

use crate::obj::{self, InputTri, LoadCounts, ModelMaterials};
use crate::ply;
use crate::scene_file::{ModelEntry, Placement};
use crate::PreprocessError;
use std::path::Path;

/// The formats a model file may have.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelFormat {
    /// Wavefront OBJ, with its MTL files.
    Obj,
    /// PLY, ASCII or binary, gzipped or not.
    Ply,
    /// glTF 2.0, `.gltf` or `.glb`.
    Gltf,
}

impl ModelFormat {
    /// The format of `path` by its name: `.obj`, `.ply` or `.ply.gz`, `.gltf` or `.glb`
    /// (any case).
    pub fn of(path: &Path) -> Option<ModelFormat> {
        let name = path.file_name()?.to_str()?.to_ascii_lowercase();
        if name.ends_with(".obj") {
            Some(ModelFormat::Obj)
        } else if name.ends_with(".ply") || name.ends_with(".ply.gz") {
            Some(ModelFormat::Ply)
        } else if name.ends_with(".gltf") || name.ends_with(".glb") {
            Some(ModelFormat::Gltf)
        } else {
            None
        }
    }
}

/// The model formats, for messages.
pub const MODEL_FORMATS: &str = "an .obj, .ply (or .ply.gz), .gltf or .glb model";

/// Loads the model at `path`, calling `emit` for every non-degenerate world-space triangle;
/// texture overrides (`map_kd`) are resolved against `scene_dir`.
pub fn load_model(
    path: &Path,
    scene_dir: &Path,
    entry: &ModelEntry,
    placement: &Placement,
    emit: impl FnMut(InputTri) -> Result<(), PreprocessError>,
) -> Result<(ModelMaterials, LoadCounts), PreprocessError> {
    match ModelFormat::of(path) {
        Some(ModelFormat::Obj) => obj::load_model(path, scene_dir, entry, placement, emit),
        Some(ModelFormat::Ply) => load_ply(path, scene_dir, entry, placement, emit),
        Some(ModelFormat::Gltf) => crate::gltf::load_model(path, entry, placement, emit),
        None => Err(PreprocessError::new(
            path,
            format!("unknown model format: a model must be {MODEL_FORMATS}"),
        )),
    }
}

/// Refuses a model path that is not a file, saying whether it is missing or a directory.
pub(crate) fn require_file(path: &Path) -> Result<(), PreprocessError> {
    if path.is_file() {
        return Ok(());
    }
    Err(PreprocessError::new(
        path,
        if path.is_dir() {
            "cannot read model: it is a directory"
        } else {
            "cannot read model: no such file"
        },
    ))
}

fn load_ply(
    path: &Path,
    scene_dir: &Path,
    entry: &ModelEntry,
    placement: &Placement,
    mut emit: impl FnMut(InputTri) -> Result<(), PreprocessError>,
) -> Result<(ModelMaterials, LoadCounts), PreprocessError> {
    require_file(path)?;
    if !entry.materials.is_empty() {
        let names: Vec<&String> = entry.materials.keys().collect();
        return Err(PreprocessError::new(
            path,
            format!(
                "material overrides name materials {names:?}, but a PLY model has no named \
                 materials; use \"material\" for the whole model"
            ),
        ));
    }
    let mut material = obj::default_material();
    if let Some(o) = &entry.material {
        obj::apply(&mut material, o);
    }
    let texture = entry
        .material
        .as_ref()
        .and_then(|o| o.map_kd.as_ref())
        .map(|t| scene_dir.join(t));
    let mut counts = LoadCounts::default();
    ply::read(path, |v, idx| {
        let p = idx.map(|i| placement.points.transform_point3(v.positions[i as usize]));
        if counts.drops(&p) {
            return Ok(());
        }
        let n = v
            .normals
            .as_ref()
            .map(|n| idx.map(|i| (placement.normals * n[i as usize]).normalize_or_zero()));
        let uv = v.uvs.as_ref().map(|uv| idx.map(|i| uv[i as usize]));
        counts.triangles += 1;
        emit(InputTri {
            p,
            n,
            uv,
            material: 0,
        })
    })?;
    Ok((
        ModelMaterials {
            materials: vec![material],
            textures: vec![texture.map(crate::texture_source::TextureSource::File)],
            ..Default::default()
        },
        counts,
    ))
}
