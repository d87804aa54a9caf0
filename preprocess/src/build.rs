//! The preprocessing passes, in memory bounded by the chunk size rather than the scene size:
//!
//! 1. **read**: each model is loaded (one at a time), transformed, validated, and its
//!    triangles appended to a spill file; a bounded reservoir sample of their bounds is kept;
//! 2. **textures**: each texture image is read (one at a time) and cut into tile chunks;
//! 3. **partition**: the top-level kd-tree is built from the sample;
//! 4. **distribute**: the spill file is streamed and each triangle clipped into the cells it
//!    touches, appended to per-cell spill files; emitters are gathered into the light table;
//! 5. **chunks**: each cell is read back alone, split further if it would exceed the chunk
//!    size, and written as a geometry chunk with its own BVH.
//!
//! Everything is written through [`StaticDataWriter`], so a failure leaves nothing that looks
//! like a scene; spill files live in a sibling directory removed on every exit path.

use crate::chunks;
use crate::obj::InputTri;
pub use crate::partition::Split;
use crate::partition::{self, Aabb, KdTree};
use crate::scene_file::{framing_camera, Placement, SceneFile};
use crate::spill::{io_err, CellRecord, CellSpill, SpillDir, SpillTri};
use crate::texture_source::TextureSource;
use crate::PreprocessError;
use glam::Vec3;
use outcore_static_data::StaticDataWriter;
use pt_common::geometry::TriAttr;
use pt_common::lights::{self, LightSource};
use pt_common::scene::{self, Cell, Material, PreprocessStats, RenderDefaults, Scene, TopLevel};
use pt_common::{texture, KIND_GEOMETRY, KIND_LIGHTS, KIND_TEXTURE};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Where the scene's camera comes from.
enum Camera {
    /// The input's own (a pbrt-v4 file's, a glTF model's).
    Given(pt_common::scene::Camera),
    /// A scene JSON's fields, the framing camera's for the others.
    Fields(crate::scene_file::CameraEntry),
}

/// What a scene is read from.
enum Input {
    /// A scene JSON, or a bare model as one.
    Json(Box<SceneFile>),
    /// A pbrt-v4 file.
    Pbrt,
}

/// Preprocessing options.
#[derive(Clone, Debug)]
pub struct Options {
    /// Largest geometry chunk payload in bytes.
    pub chunk_bytes: u64,
    /// Split heuristic of the top-level partition.
    pub split: Split,
    /// Texture and environment image tile edge in texels.
    pub tile_px: u32,
    /// Replace an existing output directory.
    pub force: bool,
    /// Triangles kept in the sample the partition is built from.
    pub sample_limit: usize,
    /// Refuse a pbrt-v4 scene with anything outcore would render otherwise than pbrt.
    pub strict: bool,
    /// Set (by a signal handler) to stop: preprocessing then ends with
    /// [`PreprocessError`] "interrupted", its spill files and partial output removed.
    pub interrupt: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

impl Options {
    /// An error where [`Options::interrupt`] is set; checked between units of work.
    fn stop_if_interrupted(&self, input: &Path) -> Result<(), PreprocessError> {
        match &self.interrupt {
            Some(flag) if flag.load(std::sync::atomic::Ordering::Relaxed) => {
                Err(PreprocessError::new(input, INTERRUPTED))
            }
            _ => Ok(()),
        }
    }
}

/// The message of a preprocessing stopped by [`Options::interrupt`].
pub const INTERRUPTED: &str = "interrupted; its spill files and partial output are removed";

impl Default for Options {
    fn default() -> Self {
        Options {
            chunk_bytes: 16 << 20,
            split: Split::Sah,
            tile_px: 256,
            force: false,
            sample_limit: 1 << 20,
            strict: false,
            interrupt: None,
        }
    }
}

/// What preprocessing produced.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    /// Triangles read (after dropping degenerate ones).
    pub triangles: u64,
    /// Degenerate triangles dropped.
    pub degenerate: u64,
    /// Triangle references written (straddlers count once per cell).
    pub references: u64,
    /// Geometry chunks.
    pub geometry_chunks: usize,
    /// Texture tile chunks.
    pub texture_chunks: usize,
    /// Emissive triangles.
    pub lights: usize,
    /// Payload bytes written.
    pub bytes: u64,
    /// Warnings (each also counted above).
    pub warnings: Vec<String>,
    /// Wall time.
    pub seconds: f64,
}

/// Progress reports: stage name, done, total (0 when unknown).
pub type Progress<'a> = &'a (dyn Fn(&str, u64, u64) + Sync);

/// A small deterministic generator for reservoir sampling.
struct Lcg(u64);

impl Lcg {
    fn below(&mut self, n: u64) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) * n) >> 31
    }
}

fn luminance(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// The warnings for `dropped` triangles of `file` (`too_large` of them of an area that
/// overflows f32), if any were.
fn degenerate_warning(file: &Path, dropped: u64, too_large: u64) -> Vec<String> {
    let flat = dropped - too_large;
    let mut out = Vec::new();
    if flat > 0 {
        out.push(format!(
            "{}: dropped {flat} degenerate (zero-area) triangles",
            file.display()
        ));
    }
    if too_large > 0 {
        out.push(format!(
            "{}: dropped {too_large} triangles too large to render (their area overflows f32: \
             coordinates of about 1e19 or more)",
            file.display()
        ));
    }
    out
}

/// Preprocesses `input` (a scene `.json`, a pbrt-v4 `.pbrt`, or a bare model: see
/// [`crate::model`]) into the static-data directory `out`.
pub fn preprocess(
    input: &Path,
    out: &Path,
    opts: &Options,
    progress: Progress<'_>,
) -> Result<Summary, PreprocessError> {
    let started = Instant::now();
    let ext = input
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let (scene, base) = match ext.as_deref() {
        Some("json") => (
            Input::Json(Box::new(SceneFile::read(input)?)),
            input.parent().unwrap_or(Path::new("")).to_owned(),
        ),
        _ if crate::pbrt::is_pbrt(input) => (Input::Pbrt, PathBuf::new()),
        _ if crate::model::ModelFormat::of(input).is_some() => (
            Input::Json(Box::new(SceneFile::bare(input))),
            PathBuf::new(),
        ),
        _ => {
            return Err(PreprocessError::new(
                input,
                format!(
                    "input must be a scene .json or .pbrt, or {}",
                    crate::model::MODEL_FORMATS
                ),
            ))
        }
    };
    if opts.chunk_bytes < 4096 || opts.tile_px < 4 {
        return Err(PreprocessError::new(
            input,
            "chunk size must be at least 4 KiB and tiles at least 4 texels",
        ));
    }
    let mut writer = StaticDataWriter::create(out, opts.force)?;
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    crate::spill::remove_stale(parent, Some(&name));
    let spill = SpillDir(parent.join(format!(".{name}.spill-{}", std::process::id())));
    let _ = std::fs::remove_dir_all(&spill.0);
    std::fs::create_dir_all(&spill.0).map_err(io_err(&spill.0, "cannot create spill directory"))?;
    let mut summary = Summary::default();

    // Pass 1: read every model into the spill file.
    let tri_path = spill.0.join("triangles.bin");
    let mut tri_out = BufWriter::new(
        File::create(&tri_path).map_err(io_err(&tri_path, "cannot create spill file"))?,
    );
    let mut materials: Vec<Material> = Vec::new();
    let mut texture_paths: Vec<Option<TextureSource>> = Vec::new();
    let mut bounds = Aabb::EMPTY;
    let mut sample: Vec<Aabb> = Vec::new();
    let mut rng = Lcg(0x5eed);
    let mut seen = 0u64;
    let mut with_attrs = 0u64;
    // Appends one triangle, with its index among all the materials, to the spill file.
    let mut add = |t: &InputTri, material: u32| -> Result<(), PreprocessError> {
        let s = SpillTri::from_input(t, material);
        tri_out
            .write_all(bytemuck::bytes_of(&s))
            .map_err(io_err(&tri_path, "cannot write spill file"))?;
        let mut b = Aabb::EMPTY;
        t.p.iter().for_each(|p| b.grow(*p));
        bounds.union(&b);
        with_attrs += u64::from(s.flags != 0);
        seen += 1;
        if sample.len() < opts.sample_limit {
            sample.push(b);
        } else {
            let j = rng.below(seen);
            if (j as usize) < opts.sample_limit {
                sample[j as usize] = b;
            }
        }
        if seen.is_multiple_of(1 << 16) {
            opts.stop_if_interrupted(input)?;
        }
        if seen.is_multiple_of(1_000_000) {
            progress("read", seen, 0);
        }
        Ok(())
    };
    let (camera, render, default_light, environment, punctual) = match &scene {
        Input::Json(scene) => {
            let mut model_camera = None;
            let mut model_lights = Vec::new();
            for (i, entry) in scene.models.iter().enumerate() {
                let path = base.join(&entry.file);
                let m = entry.transform.matrix().map_err(|e| {
                    PreprocessError::new(input, format!("models[{i}].transform: {e}"))
                })?;
                let offset = materials.len() as u32;
                let placement = Placement::new(m);
                let (model, counts) =
                    crate::model::load_model(&path, &base, entry, &placement, |t| {
                        add(&t, offset + t.material)
                    })?;
                summary.triangles += counts.triangles;
                summary.degenerate += counts.degenerate;
                summary.warnings.extend(degenerate_warning(
                    &path,
                    counts.degenerate,
                    counts.too_large,
                ));
                summary.warnings.extend(model.warnings);
                model_camera = model_camera.or(model.camera);
                model_lights.extend(model.lights);
                materials.extend(model.materials);
                texture_paths.extend(model.textures);
            }
            let render = RenderDefaults {
                spp: scene.render.spp.unwrap_or(RenderDefaults::default().spp),
                max_depth: (scene.render.max_depth).unwrap_or(RenderDefaults::default().max_depth),
            };
            // A model's own camera (glTF's) where the scene has none; the scene's fields
            // over the framing camera's otherwise.
            let camera = match (&scene.camera, model_camera) {
                (None, Some(c)) => Camera::Given(c),
                (Some(entry), _) => Camera::Fields(entry.clone()),
                (None, None) => Camera::Fields(Default::default()),
            };
            let environment = match &scene.environment {
                Some(env) => Some(
                    env.source(&base)
                        .map_err(|e| PreprocessError::new(input, e))?,
                ),
                None => None,
            };
            let punctual = scene
                .lights
                .iter()
                .map(|l| l.source().expect("checked when the scene was read"))
                .chain(model_lights)
                .collect();
            (camera, render, scene.default_light, environment, punctual)
        }
        Input::Pbrt => {
            let imported = crate::pbrt::import(input, opts.strict, |t| add(&t, t.material))?;
            summary.triangles += imported.triangles;
            summary.degenerate += imported.degenerate;
            summary.warnings.extend(degenerate_warning(
                input,
                imported.degenerate,
                imported.too_large,
            ));
            summary.warnings.extend(
                imported
                    .warnings
                    .iter()
                    .map(|w| format!("{}: {w}", input.display())),
            );
            materials.extend(imported.materials);
            texture_paths.extend(
                imported
                    .textures
                    .into_iter()
                    .map(|t| t.map(TextureSource::File)),
            );
            let render = RenderDefaults {
                spp: imported.spp,
                max_depth: imported.max_depth,
            };
            (
                Camera::Given(imported.camera),
                render,
                false,
                imported.environment,
                imported.lights,
            )
        }
    };
    if summary.triangles == 0 {
        return Err(PreprocessError::new(
            input,
            "empty scene: no triangles (after dropping degenerate ones)",
        ));
    }
    let camera = match camera {
        Camera::Given(c) => c,
        Camera::Fields(entry) => entry.or(framing_camera(bounds.min, bounds.max)),
    };
    pt_common::camera::Camera::new(&camera).map_err(|e| PreprocessError::new(input, e))?;
    if !materials.iter().any(Material::is_emissive) && environment.is_none() && punctual.is_empty()
    {
        if default_light {
            // An area light above the scene, facing down, as large as the scene's footprint.
            let ext = (bounds.max - bounds.min).max(Vec3::splat(1e-3));
            let y = bounds.max.y + 0.5 * ext.y.max(0.25 * ext.length());
            let (x0, x1, z0, z1) = (bounds.min.x, bounds.max.x, bounds.min.z, bounds.max.z);
            let id = materials.len() as u32;
            materials.push(Material {
                name: "default_light".into(),
                kd: [0.0; 3],
                ks: [0.0; 3],
                nu: 1.0,
                nv: 1.0,
                ke: [4.0; 3],
                texture: None,
                light_pdf_area: 0.0,
                surface: Default::default(),
            });
            texture_paths.push(None);
            for p in [
                [[x0, y, z0], [x1, y, z0], [x1, y, z1]],
                [[x0, y, z0], [x1, y, z1], [x0, y, z1]],
            ] {
                let s = SpillTri {
                    p,
                    material: id,
                    ..Default::default()
                };
                tri_out
                    .write_all(bytemuck::bytes_of(&s))
                    .map_err(io_err(&tri_path, "cannot write spill file"))?;
                p.iter().for_each(|v| bounds.grow(Vec3::from(*v)));
                summary.triangles += 1;
            }
            summary
                .warnings
                .push("the scene has no emitters: added a default area light above it".into());
        } else {
            summary
                .warnings
                .push("the scene has no emitters: it will render black".into());
        }
    }
    tri_out
        .flush()
        .map_err(io_err(&tri_path, "cannot write spill file"))?;
    drop(tri_out);

    // Pass 2: textures.
    let mut textures: Vec<scene::Texture> = Vec::new();
    let mut texture_of: Vec<(TextureSource, u32)> = Vec::new();
    for (mi, tp) in texture_paths.iter().enumerate() {
        let Some(tp) = tp else { continue };
        opts.stop_if_interrupted(input)?;
        let index = match texture_of.iter().find(|(p, _)| p == tp) {
            Some((_, i)) => *i,
            None => {
                let img = tp.decode().map_err(|(file, e)| {
                    PreprocessError::new(
                        &file,
                        format!(
                            "{e} (map_Kd, the texture of material {:?})",
                            materials[mi].name
                        ),
                    )
                })?;
                let rgba = img.to_rgba8();
                let (w, h) = rgba.dimensions();
                let first_chunk = writer.chunk_count() as u32;
                let index = textures.len() as u32;
                for tile in texture::encode_tiles(index, rgba.as_raw(), w, h, opts.tile_px) {
                    summary.bytes += tile.len() as u64;
                    writer.add_chunk(KIND_TEXTURE, &tile)?;
                    summary.texture_chunks += 1;
                }
                textures.push(scene::Texture {
                    name: tp.name(),
                    width: w,
                    height: h,
                    tile_px: opts.tile_px,
                    tiles_x: w.div_ceil(opts.tile_px),
                    tiles_y: h.div_ceil(opts.tile_px),
                    first_chunk,
                });
                texture_of.push((tp.clone(), index));
                index
            }
        };
        materials[mi].texture = Some(index);
    }

    // The environment: an image's tiles and its distribution.
    let sky = match &environment {
        Some(source) => {
            opts.stop_if_interrupted(input)?;
            let stored = crate::sky::store(source, opts.tile_px, |tile| {
                summary.bytes += tile.len() as u64;
                summary.texture_chunks += 1;
                writer.add_chunk(pt_common::KIND_SKY, tile)
            })?;
            Some(stored)
        }
        None => None,
    };

    // Pass 3: the top-level partition.
    let pad = (bounds.max - bounds.min).max_element().max(1e-3) * 1e-4;
    let root = Aabb {
        min: bounds.min - Vec3::splat(pad),
        max: bounds.max + Vec3::splat(pad),
    };
    let attr_fraction = with_attrs as f64 / seen.max(1) as f64;
    let max_refs =
        (opts.chunk_bytes as f64 / chunks::estimated_bytes_per_ref(attr_fraction)).max(1.0);
    let refs_per_sample = summary.triangles as f64 / sample.len().max(1) as f64;
    let mut tree = partition::build(sample, refs_per_sample, root, max_refs, opts.split);
    progress(
        "partition",
        tree.cells.len() as u64,
        tree.cells.len() as u64,
    );

    // Pass 4: distribute triangles to cells; gather emitters.
    let mut cells = CellSpill::new(&spill.0, tree.cells.len(), opts.chunk_bytes);
    let mut light_sources: Vec<LightSource> = punctual;
    light_sources.extend(sky.as_ref().and_then(|s| s.light));
    {
        let mut reader = BufReader::new(
            File::open(&tri_path).map_err(io_err(&tri_path, "cannot read spill file"))?,
        );
        let mut buf = [0u8; std::mem::size_of::<SpillTri>()];
        let mut hits = Vec::new();
        let mut done = 0u64;
        loop {
            match reader.read_exact(&mut buf) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => break,
                Err(e) => {
                    return Err(PreprocessError::new(
                        &tri_path,
                        format!("cannot read spill file: {e}"),
                    ))
                }
            }
            let t: SpillTri = bytemuck::pod_read_unaligned(&buf);
            let m = &materials[t.material as usize];
            if m.is_emissive() {
                let p = t.points();
                light_sources.push(LightSource::Triangle {
                    p0: t.p[0],
                    e1: (p[1] - p[0]).into(),
                    e2: (p[2] - p[0]).into(),
                    le: m.ke,
                });
            }
            partition::cells_of(&tree, &t.points(), &mut hits);
            for (cell, b) in &hits {
                cells.push(
                    *cell as usize,
                    &CellRecord {
                        tri: t,
                        min: b.min.into(),
                        max: b.max.into(),
                    },
                )?;
            }
            done += 1;
            if done.is_multiple_of(1 << 16) {
                opts.stop_if_interrupted(input)?;
            }
            if done.is_multiple_of(1_000_000) {
                progress("distribute", done, summary.triangles);
            }
        }
        cells.flush_all()?;
    }
    let _ = std::fs::remove_file(&tri_path);

    // The light table, and each emissive material's light-selection pdf per unit area.
    let mut sky_pick = 0.0;
    let lights = if light_sources.is_empty() {
        None
    } else {
        let (payload, _) = lights::encode(
            &light_sources,
            (bounds.max - bounds.min).length(),
            sky.as_ref().and_then(|s| s.distribution.as_deref()),
        );
        let table =
            lights::LightTable::parse(&payload).map_err(|e| PreprocessError::new(out, e))?;
        let total: f64 = table.lights.iter().map(|l| l.power() as f64).sum();
        sky_pick = table
            .lights
            .iter()
            .find(|l| l.kind == lights::LIGHT_ENVIRONMENT)
            .map_or(0.0, |l| l.pmf);
        summary.bytes += payload.len() as u64;
        let chunk = writer.add_chunk(KIND_LIGHTS, &payload)?;
        summary.lights = light_sources.len();
        Some((
            scene::Lights {
                chunk,
                count: light_sources.len() as u32,
                total_power: total as f32,
            },
            total,
        ))
    };
    let pdf_area = |m: &Material| match &lights {
        Some((_, total)) if m.is_emissive() && *total > 0.0 => {
            (luminance(m.ke) as f64 * std::f64::consts::PI / total) as f32
        }
        _ => 0.0,
    };
    for m in &mut materials {
        m.light_pdf_area = pdf_area(m);
    }
    drop(light_sources);

    // Pass 5: one geometry chunk per non-empty cell, splitting cells that come out too large.
    let mut cell_chunk: Vec<Option<u32>> = vec![None; tree.cells.len()];
    let mut cell_refs: Vec<u64> = vec![0; tree.cells.len()];
    let mut cell_geometry: Vec<Vec<pt_common::scene::BoxBounds>> =
        vec![Vec::new(); tree.cells.len()];
    let mut pending: Vec<(u32, Vec<CellRecord>)> = Vec::new();
    let original = tree.cells.len();
    for cell in 0..original {
        pending.push((cell as u32, cells.read(cell)?));
        while let Some((c, recs)) = pending.pop() {
            opts.stop_if_interrupted(input)?;
            if recs.is_empty() {
                continue;
            }
            let cell_box = tree.cells[c as usize];
            let encoded = chunks::encode(
                &cell_box,
                recs.len(),
                |i| padded_bounds(&recs[i]),
                |i| cell_tri(&recs[i]),
            )
            .map_err(|e| PreprocessError::new(out, format!("cell {c}: {e}")))?;
            let too_large = encoded
                .as_ref()
                .is_none_or(|(payload, _)| payload.len() as u64 > opts.chunk_bytes);
            if too_large && recs.len() > 1 {
                if let Some((axis, at)) = split_plane(&cell_box, &recs) {
                    let (l, r) = partition::split_leaf(&mut tree, c, axis, at);
                    cell_chunk.resize(tree.cells.len(), None);
                    cell_refs.resize(tree.cells.len(), 0);
                    cell_geometry.resize(tree.cells.len(), Vec::new());
                    let (lb, rb) = (tree.cells[l as usize], tree.cells[r as usize]);
                    let (lr, rr) = (reclip(&recs, &lb), reclip(&recs, &rb));
                    pending.push((r, rr));
                    pending.push((l, lr));
                    continue;
                }
            }
            let Some((payload, boxes)) = encoded else {
                return Err(PreprocessError::new(
                    out,
                    format!(
                        "cell {c}: its {} triangles have more than {} distinct corners, the \
                         most a geometry chunk can index, and the cell cannot be split",
                        recs.len(),
                        pt_common::geometry::MAX_VERTICES
                    ),
                ));
            };
            summary.references += recs.len() as u64;
            summary.bytes += payload.len() as u64;
            cell_refs[c as usize] = recs.len() as u64;
            cell_geometry[c as usize] = boxes;
            let bounds = Some([cell_box.min.into(), cell_box.max.into()]);
            cell_chunk[c as usize] =
                Some(writer.add_chunk_with_bounds(KIND_GEOMETRY, &payload, bounds)?);
            summary.geometry_chunks += 1;
            progress("chunks", cell as u64 + 1, original as u64);
        }
    }

    let top = TopLevel {
        min: root.min.into(),
        max: root.max.into(),
        nodes: tree.nodes.clone(),
        cells: tree
            .cells
            .iter()
            .enumerate()
            .map(|(i, b)| Cell {
                chunk: cell_chunk[i],
                min: b.min.into(),
                max: b.max.into(),
                triangles: cell_refs[i],
                geometry: std::mem::take(&mut cell_geometry[i]),
            })
            .collect(),
    };
    let pt = Scene {
        format: scene::SCENE_FORMAT,
        camera,
        render,
        materials,
        textures,
        lights: lights.map(|(l, _)| l),
        environment: sky.map(|s| scene::Environment {
            pick_pdf: sky_pick,
            ..s.environment
        }),
        top,
        stats: PreprocessStats {
            triangles_in: summary.triangles,
            degenerate_dropped: summary.degenerate,
            references: summary.references,
        },
    };
    writer.finish(serde_json::json!({ "pt": pt }))?;
    drop(spill);
    summary.seconds = started.elapsed().as_secs_f64();
    Ok(summary)
}

fn cell_tri(r: &CellRecord) -> chunks::ChunkTri {
    chunks::ChunkTri {
        p: r.tri.p,
        material: r.tri.material,
        attr: (r.tri.flags != 0).then_some(TriAttr {
            n: r.tri.n,
            uv: r.tri.uv,
            flags: r.tri.flags,
            reserved: 0,
        }),
    }
}

/// The bounds of a reference's part inside its cell, padded: clipping rounds, and a few ulps
/// of the coordinates' magnitude keep every hit point on that part inside its BVH leaf's box.
fn padded_bounds(r: &CellRecord) -> Aabb {
    let (min, max) = (Vec3::from(r.min), Vec3::from(r.max));
    let pad = Vec3::splat(1e-6 * (1.0 + min.abs().max(max.abs()).max_element()));
    Aabb {
        min: min - pad,
        max: max + pad,
    }
}

/// A plane splitting an over-full cell: the median of its references' centres along the
/// cell's longest axis.
fn split_plane(cell: &Aabb, recs: &[CellRecord]) -> Option<(usize, f32)> {
    let ext = cell.max - cell.min;
    let mut axes = [0usize, 1, 2];
    axes.sort_by(|&a, &b| ext[b].total_cmp(&ext[a]));
    for axis in axes {
        let mut c: Vec<f32> = recs
            .iter()
            .map(|r| 0.5 * (r.min[axis] + r.max[axis]))
            .collect();
        let mid = c.len() / 2;
        c.select_nth_unstable_by(mid, f32::total_cmp);
        let at = c[mid];
        if at > cell.min[axis] && at < cell.max[axis] {
            return Some((axis, at));
        }
    }
    None
}

/// The references of `recs` that touch `cell`, with their bounds clipped to it.
fn reclip(recs: &[CellRecord], cell: &Aabb) -> Vec<CellRecord> {
    let mut out = Vec::new();
    for r in recs {
        let mut poly = r.tri.points().to_vec();
        for axis in 0..3 {
            poly = partition::clip(&poly, axis, cell.min[axis], false);
            poly = partition::clip(&poly, axis, cell.max[axis], true);
        }
        if poly.is_empty() {
            continue;
        }
        let mut b = Aabb::EMPTY;
        poly.iter().for_each(|p| b.grow(*p));
        out.push(CellRecord {
            tri: r.tri,
            min: b.min.max(cell.min).into(),
            max: b.max.min(cell.max).into(),
        });
    }
    out
}

/// Reads back the top-level tree of a scene for tests and tools.
pub fn top_level_tree(scene: &Scene) -> KdTree {
    KdTree {
        nodes: scene.top.nodes.clone(),
        cells: scene
            .top
            .cells
            .iter()
            .map(|c| Aabb {
                min: c.min.into(),
                max: c.max.into(),
            })
            .collect(),
    }
}
