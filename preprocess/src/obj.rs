//! OBJ/MTL loading through tobj: triangles in world space with their materials, validated
//! with errors that name the file and, where it can be found, the line.
//!
//! MTL keys read: `Kd` (diffuse), `Ks` (Ashikhmin-Shirley specular colour; a material with
//! any `Ks` > 0 is Ashikhmin-Shirley, else Lambertian), `Ns` (exponent, both directions),
//! `as_nu` / `as_nv` (anisotropic exponents along the texture u and v directions, overriding
//! `Ns`), `Ke` (emitted radiance: faces with `Ke` > 0 are area lights) and `map_Kd` (diffuse
//! texture, PNG or JPEG, replacing `Kd`).

use crate::scene_file::{MaterialOverride, ModelEntry, Placement};
use crate::texture_source::TextureSource;
use crate::PreprocessError;
use glam::Vec3;
use pt_common::scene::Material;
use std::path::Path;

/// A world-space triangle from a model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputTri {
    /// Vertices.
    pub p: [Vec3; 3],
    /// Vertex normals, if the OBJ has them.
    pub n: Option<[Vec3; 3]>,
    /// Texture coordinates, if the OBJ has them.
    pub uv: Option<[[f32; 2]; 3]>,
    /// Index into the model's material list.
    pub material: u32,
}

/// A model's materials, with the resolved path of each one's texture.
#[derive(Clone, Debug, Default)]
pub struct ModelMaterials {
    /// Materials (the last is the default one for faces without `usemtl`).
    pub materials: Vec<Material>,
    /// Texture image of each material.
    pub textures: Vec<Option<crate::texture_source::TextureSource>>,
    /// The model's own camera, where its format has one (glTF).
    pub camera: Option<pt_common::scene::Camera>,
    /// The model's own lights that are not surfaces, where its format has them (glTF's
    /// `KHR_lights_punctual`).
    pub lights: Vec<pt_common::lights::LightSource>,
    /// What the model's format has that outcore renders otherwise, one line per kind.
    pub warnings: Vec<String>,
}

/// Counts from loading one model.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoadCounts {
    /// Triangles delivered.
    pub triangles: u64,
    /// Triangles dropped: of zero area, or of an area too large for f32 arithmetic.
    pub degenerate: u64,
    /// Of `degenerate`, those whose area overflows f32 (coordinates of about 1e19 and
    /// more), which the render's arithmetic could not intersect.
    pub too_large: u64,
}

impl LoadCounts {
    /// Counts the triangle `p` as dropped and returns true where it cannot be rendered.
    pub(crate) fn drops(&mut self, p: &[glam::Vec3; 3]) -> bool {
        let area2 = (p[1] - p[0]).cross(p[2] - p[0]).length_squared();
        if area2 > 0.0 && area2.is_finite() {
            return false;
        }
        self.degenerate += 1;
        // Finite corners whose area is not: too far out, rather than flat.
        if p.iter().all(|v| v.is_finite()) && !area2.is_finite() {
            self.too_large += 1;
        }
        true
    }
}

/// The material of faces that name none (and of every face of a PLY model).
pub(crate) fn default_material() -> Material {
    Material {
        name: "default".into(),
        kd: [0.8; 3],
        ks: [0.0; 3],
        nu: 1.0,
        nv: 1.0,
        ke: [0.0; 3],
        texture: None,
        light_pdf_area: 0.0,
        surface: Default::default(),
    }
}

/// Applies a model entry's override to a material.
pub(crate) fn apply(m: &mut Material, o: &MaterialOverride) {
    if let Some(v) = o.kd {
        m.kd = v;
    }
    if let Some(v) = o.ks {
        m.ks = v;
    }
    if let Some(v) = o.ke {
        m.ke = v;
    }
    if let Some(v) = o.nu {
        m.nu = v;
    }
    if let Some(v) = o.nv {
        m.nv = v;
    }
    if let Some(v) = o.surface {
        m.surface = v;
    }
}

/// The 1-based line of the `index`-th (0-based) line of `file` starting with `prefix`.
fn nth_line_with(file: &Path, prefix: &str, index: usize) -> Option<usize> {
    let text = std::fs::read_to_string(file).ok()?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.trim_start().starts_with(prefix))
        .nth(index)
        .map(|(i, _)| i + 1)
}

/// The 1-based line of the first face referring to a vertex that does not exist (yet).
fn bad_face_line(file: &Path) -> Option<(usize, String)> {
    let text = std::fs::read_to_string(file).ok()?;
    let mut vertices = 0i64;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim_start();
        if t.starts_with("v ") {
            vertices += 1;
        } else if let Some(rest) = t.strip_prefix("f ") {
            for word in rest.split_whitespace() {
                let idx: i64 = word.split('/').next()?.parse().ok()?;
                let resolved = if idx < 0 { vertices + idx + 1 } else { idx };
                if resolved < 1 || resolved > vertices {
                    return Some((
                        i + 1,
                        format!("face refers to vertex {idx}, but {vertices} vertices are defined"),
                    ));
                }
            }
        }
    }
    None
}

/// Which triangles' faces gave all their vertices a normal (bit 0) and a texture coordinate
/// (bit 1).
///
/// tobj makes up the normal or texture coordinate of a vertex that has none whenever the
/// file holds any (it repeats the previous one), so a face without `vn` in a file that has
/// some would be shaded with another face's normals. Only a file that mixes faces with and
/// without them needs more than `Uniform` (every face agrees, tobj's arrays can be trusted):
/// one entry per triangle tobj makes (a face of n vertices makes n - 2), in file order, which
/// is tobj's order.
enum FaceAttributes {
    Uniform,
    PerTriangle(Vec<u8>),
}

const FACE_NORMALS: u8 = 1;
const FACE_UV: u8 = 2;

fn face_attributes(obj: &Path) -> std::io::Result<FaceAttributes> {
    use std::io::BufRead;
    let scan = |mut each: Box<dyn FnMut(usize, u8) + '_>| -> std::io::Result<()> {
        for line in std::io::BufReader::new(std::fs::File::open(obj)?).lines() {
            let line = line?;
            let Some(rest) = line.trim_start().strip_prefix("f ") else {
                continue;
            };
            let mut n = 0;
            let mut flags = FACE_NORMALS | FACE_UV;
            for word in rest.split_whitespace() {
                n += 1;
                let mut parts = word.split('/');
                parts.next();
                if parts.next().is_none_or(str::is_empty) {
                    flags &= !FACE_UV;
                }
                if parts.next().is_none_or(str::is_empty) {
                    flags &= !FACE_NORMALS;
                }
            }
            each(n, flags);
        }
        Ok(())
    };
    let (mut all, mut any) = (FACE_NORMALS | FACE_UV, 0);
    scan(Box::new(|_, f| {
        all &= f;
        any |= f;
    }))?;
    if all == any {
        return Ok(FaceAttributes::Uniform);
    }
    let mut per = Vec::new();
    scan(Box::new(|n, f| {
        per.extend(std::iter::repeat_n(f, n.saturating_sub(2)))
    }))?;
    Ok(FaceAttributes::PerTriangle(per))
}

fn color(c: Option<[f32; 3]>, what: &str, mtl: &str) -> Result<[f32; 3], String> {
    let c = c.unwrap_or([0.0; 3]);
    if c.iter().any(|v| !v.is_finite() || *v < 0.0) {
        return Err(format!(
            "material {mtl:?}: {what} {c:?} must be finite and non-negative"
        ));
    }
    Ok(c)
}

/// Loads a model, calling `emit` for every non-degenerate world-space triangle. Texture
/// overrides (`map_kd`) are resolved against `scene_dir`.
pub fn load_model(
    obj: &Path,
    scene_dir: &Path,
    entry: &ModelEntry,
    placement: &Placement,
    mut emit: impl FnMut(InputTri) -> Result<(), PreprocessError>,
) -> Result<(ModelMaterials, LoadCounts), PreprocessError> {
    crate::model::require_file(obj)?;
    let options = tobj::LoadOptions {
        // Polygons are split here (`crate::polygon`), not as tobj's fan.
        triangulate: false,
        single_index: false,
        ..Default::default()
    };
    let (models, materials) = tobj::load_obj(obj, &options).map_err(|e| match e {
        tobj::LoadError::FaceVertexOutOfBounds => match bad_face_line(obj) {
            Some((line, msg)) => {
                PreprocessError::new(obj, format!("line {line}: index out of range: {msg}"))
            }
            None => PreprocessError::new(obj, "a face index is out of range"),
        },
        other => PreprocessError::new(obj, format!("cannot parse OBJ: {other}")),
    })?;
    let mtl_dir = obj.parent().unwrap_or(Path::new("."));
    let materials = materials.map_err(|e| {
        let libs: Vec<String> = std::fs::read_to_string(obj)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| {
                l.trim_start()
                    .strip_prefix("mtllib ")
                    .map(|n| mtl_dir.join(n.trim()).display().to_string())
            })
            .collect();
        PreprocessError::new(
            obj,
            format!("cannot load its MTL file {}: {e}", libs.join(", ")),
        )
    })?;
    let mut out = ModelMaterials::default();
    for m in &materials {
        let fail = |msg: String| PreprocessError::new(obj, format!("MTL: {msg}"));
        let mut mat = Material {
            name: m.name.clone(),
            kd: color(m.diffuse, "Kd", &m.name).map_err(fail)?,
            ks: color(m.specular, "Ks", &m.name).map_err(fail)?,
            nu: m.shininess.unwrap_or(1.0),
            nv: m.shininess.unwrap_or(1.0),
            ke: color(m.emissive, "Ke", &m.name).map_err(fail)?,
            texture: None,
            light_pdf_area: 0.0,
            surface: Default::default(),
        };
        for (key, slot) in [("as_nu", &mut mat.nu), ("as_nv", &mut mat.nv)] {
            if let Some(v) = m.unknown_param.get(key) {
                *slot = v.trim().parse().map_err(|_| {
                    PreprocessError::new(
                        obj,
                        format!("MTL material {:?}: {key} {v:?} is not a number", m.name),
                    )
                })?;
            }
        }
        if !(mat.nu >= 0.0 && mat.nv >= 0.0 && mat.nu.is_finite() && mat.nv.is_finite()) {
            return Err(PreprocessError::new(
                obj,
                format!(
                    "MTL material {:?}: exponents must be finite and >= 0",
                    m.name
                ),
            ));
        }
        if let Some(o) = entry.materials.get(&m.name) {
            apply(&mut mat, o);
        }
        if let Some(o) = &entry.material {
            apply(&mut mat, o);
        }
        let mut texture = m.diffuse_texture.as_ref().map(|t| mtl_dir.join(t.trim()));
        for o in [entry.materials.get(&m.name), entry.material.as_ref()]
            .into_iter()
            .flatten()
        {
            if let Some(t) = &o.map_kd {
                texture = Some(scene_dir.join(t));
            }
        }
        out.materials.push(mat);
        out.textures.push(texture.map(TextureSource::File));
    }
    let unknown: Vec<&String> = entry
        .materials
        .keys()
        .filter(|k| !materials.iter().any(|m| &m.name == *k))
        .collect();
    if !unknown.is_empty() {
        return Err(PreprocessError::new(
            obj,
            format!("material overrides name materials the model does not have: {unknown:?}"),
        ));
    }
    let mut default = default_material();
    if let Some(o) = &entry.material {
        apply(&mut default, o);
    }
    let default_id = out.materials.len() as u32;
    out.materials.push(default);
    out.textures.push(
        entry
            .material
            .as_ref()
            .and_then(|o| o.map_kd.as_ref())
            .map(|t| TextureSource::File(scene_dir.join(t))),
    );

    let faces = face_attributes(obj)
        .map_err(|e| PreprocessError::new(obj, format!("cannot read model: {e}")))?;
    let tobj_triangles: usize = models
        .iter()
        .flat_map(|m| faces_of(&m.mesh))
        .map(|(_, arity)| arity.saturating_sub(2))
        .sum();
    // Faces tobj read otherwise than the scan (syntax the scan does not know):
    // no face's normals or texture coordinates can be trusted then, so none are used.
    let per_triangle = match &faces {
        FaceAttributes::Uniform => None,
        FaceAttributes::PerTriangle(p) if p.len() == tobj_triangles => Some(&p[..]),
        FaceAttributes::PerTriangle(_) => Some(&[][..]),
    };
    let mut counts = LoadCounts::default();
    let mut vertex_base = 0usize;
    let mut triangle_base = 0usize;
    let mut face_base = 0usize;
    for model in &models {
        let mesh = &model.mesh;
        let pos = |i: u32| -> Vec3 {
            let i = i as usize * 3;
            Vec3::new(
                mesh.positions[i],
                mesh.positions[i + 1],
                mesh.positions[i + 2],
            )
        };
        if let Some(k) = mesh.positions.iter().position(|v| !v.is_finite()) {
            let line = nth_line_with(obj, "v ", vertex_base + k / 3);
            let at = line.map_or(String::new(), |l| format!("line {l}: "));
            return Err(PreprocessError::new(
                obj,
                format!(
                    "{at}vertex {} is not finite (NaN or infinity)",
                    vertex_base + k / 3 + 1
                ),
            ));
        }
        vertex_base += mesh.positions.len() / 3;
        let material = mesh.material_id.map_or(default_id, |m| m as u32);
        let mesh_n = !mesh.normal_indices.is_empty() && !mesh.normals.is_empty();
        let mesh_uv = !mesh.texcoord_indices.is_empty() && !mesh.texcoords.is_empty();
        for (start, arity) in faces_of(mesh) {
            if arity < 3 {
                // A point or a line: nothing to render, counted as a flat triangle would be.
                counts.degenerate += 1;
                continue;
            }
            let corners: Vec<Vec3> = (start..start + arity)
                .map(|j| pos(mesh.indices[j]))
                .collect();
            let split = crate::polygon::triangulate(&corners).map_err(|e| {
                let at = nth_line_with(obj, "f ", face_base)
                    .map_or(String::new(), |l| format!("line {l}: "));
                PreprocessError::new(obj, format!("{at}{e}"))
            })?;
            face_base += 1;
            for t in split {
                let given = per_triangle.map_or(FACE_NORMALS | FACE_UV, |p| {
                    p.get(triangle_base).copied().unwrap_or(0)
                });
                triangle_base += 1;
                let has_n = mesh_n && given & FACE_NORMALS != 0;
                let has_uv = mesh_uv && given & FACE_UV != 0;
                let corner = t.map(|k| start + k as usize);
                let p = corner.map(|j| placement.points.transform_point3(pos(mesh.indices[j])));
                if counts.drops(&p) {
                    continue;
                }
                let n = has_n.then(|| {
                    corner.map(|j| {
                        let i = mesh.normal_indices[j] as usize * 3;
                        let n =
                            Vec3::new(mesh.normals[i], mesh.normals[i + 1], mesh.normals[i + 2]);
                        (placement.normals * n).normalize_or_zero()
                    })
                });
                let uv = has_uv.then(|| {
                    corner.map(|j| {
                        let i = mesh.texcoord_indices[j] as usize * 2;
                        [mesh.texcoords[i], mesh.texcoords[i + 1]]
                    })
                });
                emit(InputTri { p, n, uv, material })?;
                counts.triangles += 1;
            }
        }
    }
    Ok((out, counts))
}

/// Each face of `mesh` as (its first corner in `mesh.indices`, its corner count).
fn faces_of(mesh: &tobj::Mesh) -> Box<dyn Iterator<Item = (usize, usize)> + '_> {
    if mesh.face_arities.is_empty() {
        return Box::new((0..mesh.indices.len() / 3).map(|f| (3 * f, 3)));
    }
    Box::new(mesh.face_arities.iter().scan(0usize, |start, &a| {
        let face = (*start, a as usize);
        *start += a as usize;
        Some(face)
    }))
}
