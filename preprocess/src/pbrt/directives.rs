//! The pbrt-v4 directives and the graphics state they change: transforms, attributes,
//! named coordinate systems, materials and textures, area lights, shapes, object instances,
//! includes, and the camera, film, sampler and integrator settings outcore reads.

use super::materials::{self, Mapped, TextureValue};
use super::params::Params;
use super::shapes::{self, Mesh};
use super::subdivision;
use super::tokens::{At, Token, Tokens};
use super::{Imported, Warnings};
use crate::obj::InputTri;
use crate::PreprocessError;
use glam::{DMat4, DVec3, Mat3, Vec3};
use pt_common::scene::{Camera, Material};
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::sync::Arc;

mod camera;
mod emit;

use camera::{look_at, CameraSettings};

/// Includes nested deeper than this are taken for a cycle.
pub(super) const MAX_INCLUDE_DEPTH: usize = 32;

/// What the current transform is known to be, for a camera set by `[Scale -1 1 1] LookAt`,
/// which is then taken as given rather than recovered from the matrix (so that the view is
/// exactly the one written).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Hint {
    Other,
    Identity,
    Mirror,
    LookAt {
        eye: [f32; 3],
        target: [f32; 3],
        up: [f32; 3],
        mirror: bool,
    },
}

#[derive(Clone)]
struct State {
    ctm: DMat4,
    hint: Hint,
    reverse: bool,
    material: usize,
    area: Option<[f32; 3]>,
    /// What the area light cannot render as pbrt does, reported per shape it lights.
    area_notes: Arc<Vec<Note>>,
}

/// A kind of mapping a material or light needs, and where it was declared: reported once
/// per shape it affects, so that a warning counts the shapes and one never used is silent.
#[derive(Clone, Debug)]
struct Note {
    kind: String,
    file: PathBuf,
    at: At,
}

/// A shape inside `ObjectBegin`/`ObjectEnd`, with what it was defined under.
struct Instanced {
    mesh: Arc<Mesh>,
    ctm: DMat4,
    material: u32,
}

struct Run<'w, E> {
    /// The directory relative file names are resolved against (the first file's).
    root: PathBuf,
    warnings: &'w mut Warnings,
    emit: E,
    state: State,
    attributes: Vec<State>,
    transforms: Vec<(DMat4, Hint)>,
    named_coordinates: HashMap<String, DMat4>,
    /// pbrt materials (0: the default diffuse), and those named.
    pbrt_materials: Vec<(String, Mapped)>,
    /// The notes of each of `pbrt_materials`.
    material_notes: Vec<Arc<Vec<Note>>>,
    named_materials: HashMap<String, usize>,
    /// Textures by name (`None`: one outcore does not read; grey is used).
    textures: HashMap<String, Option<TextureValue>>,
    /// outcore's materials, one per pbrt material and emission used.
    materials: Vec<Material>,
    material_textures: Vec<Option<PathBuf>>,
    /// The constant `infinite` lights' radiance, summed.
    environment: Option<crate::sky::SkySource>,
    /// The point, spot and distant lights, in world space.
    lights: Vec<pt_common::lights::LightSource>,
    material_of: HashMap<(usize, [u32; 3]), u32>,
    objects: HashMap<String, Vec<Instanced>>,
    defining: Option<(String, Vec<Instanced>)>,
    camera: Option<CameraSettings>,
    resolution: (u32, u32),
    spp: u32,
    max_depth: u32,
    /// `ActiveTransform EndTime`: transforms change the end of a motion, which is not used.
    end_time_only: bool,
    triangles: u64,
    /// Triangles dropped (their `triangles` count unused: `triangles` is).
    dropped: crate::obj::LoadCounts,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> PreprocessError + '_ {
    move |e| PreprocessError::new(path, format!("cannot read: {e}"))
}

/// Runs the scene file at `path` and what it includes.
pub fn run(
    path: &Path,
    warnings: &mut Warnings,
    emit: impl FnMut(InputTri) -> Result<(), PreprocessError>,
) -> Result<Imported, PreprocessError> {
    let state = State {
        ctm: DMat4::IDENTITY,
        hint: Hint::Identity,
        reverse: false,
        material: 0,
        area: None,
        area_notes: Arc::default(),
    };
    let mut run = Run {
        root: path.parent().unwrap_or(Path::new("")).to_owned(),
        warnings,
        emit,
        state,
        attributes: Vec::new(),
        transforms: Vec::new(),
        named_coordinates: HashMap::new(),
        pbrt_materials: vec![("default".into(), Mapped::default_diffuse())],
        material_notes: vec![Arc::default()],
        named_materials: HashMap::new(),
        textures: HashMap::new(),
        materials: Vec::new(),
        material_textures: Vec::new(),
        environment: None,
        lights: Vec::new(),
        material_of: HashMap::new(),
        objects: HashMap::new(),
        defining: None,
        camera: None,
        resolution: (1280, 720),
        spp: 16,
        max_depth: 6,
        end_time_only: false,
        triangles: 0,
        dropped: Default::default(),
    };
    run.file(path, 0)?;
    if run.defining.is_some() {
        return Err(PreprocessError::new(path, "ObjectBegin without ObjectEnd"));
    }
    run.check_screen_window()?;
    let camera = run
        .final_camera()
        .map_err(|m| PreprocessError::new(path, m))?;
    Ok(Imported {
        camera,
        spp: run.spp,
        max_depth: run.max_depth,
        materials: run.materials,
        textures: run.material_textures,
        triangles: run.triangles,
        degenerate: run.dropped.degenerate,
        too_large: run.dropped.too_large,
        warnings: Vec::new(),
        environment: run.environment,
        lights: run.lights,
    })
}

/// Opens a scene file, gzipped or not.
pub(super) fn open(path: &Path) -> Result<Box<dyn BufRead>, PreprocessError> {
    let file = std::fs::File::open(path)
        .map_err(|e| PreprocessError::new(path, format!("cannot read scene: {e}")))?;
    let mut file = BufReader::new(file);
    let gzipped = file
        .fill_buf()
        .map_err(io(path))?
        .starts_with(&[0x1f, 0x8b]);
    Ok(if gzipped {
        Box::new(BufReader::new(flate2::bufread::MultiGzDecoder::new(file)))
    } else {
        Box::new(file)
    })
}

fn number(tok: Option<(Token, At)>, what: &str, at: At) -> Result<f64, String> {
    match tok {
        Some((Token::Word(w), a)) => w
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{a}: {w:?} is not a number ({what})")),
        Some((_, a)) => Err(format!("{a}: {what} takes numbers")),
        None => Err(format!("{at}: the file ends inside {what}")),
    }
}

fn numbers<R: BufRead>(
    t: &mut Tokens<R>,
    n: usize,
    what: &str,
    at: At,
) -> Result<Vec<f64>, String> {
    (0..n).map(|_| number(t.next()?, what, at)).collect()
}

/// `n` numbers, bracketed or not.
fn matrix<R: BufRead>(t: &mut Tokens<R>, what: &str, at: At) -> Result<DMat4, String> {
    let bracketed = matches!(t.peek()?, Some((Token::Open, _)));
    if bracketed {
        t.next()?;
    }
    let m = numbers(t, 16, what, at)?;
    if bracketed {
        match t.next()? {
            Some((Token::Close, _)) => {}
            Some((_, a)) => return Err(format!("{a}: {what} takes 16 numbers")),
            None => return Err(format!("{at}: the file ends inside {what}")),
        }
    }
    // pbrt lists the matrix column by column (its translation is in the last four).
    Ok(DMat4::from_cols_array(&m.try_into().expect("16")))
}

fn string<R: BufRead>(t: &mut Tokens<R>, what: &str, at: At) -> Result<String, String> {
    match t.next()? {
        Some((Token::Str(s), _)) => Ok(s),
        Some((_, a)) => Err(format!("{a}: {what} takes a quoted string")),
        None => Err(format!("{at}: the file ends after {what}")),
    }
}

impl<E: FnMut(InputTri) -> Result<(), PreprocessError>> Run<'_, E> {
    fn file(&mut self, path: &Path, depth: usize) -> Result<(), PreprocessError> {
        let mut t = Tokens::new(open(path)?);
        loop {
            let next = t.next().map_err(|m| PreprocessError::new(path, m))?;
            let Some((tok, at)) = next else {
                return Ok(());
            };
            let Token::Word(directive) = tok else {
                return Err(PreprocessError::new(
                    path,
                    format!("{at}: expected a directive, found {tok:?}"),
                ));
            };
            let place = || format!("{} line {}", path.display(), at.line);
            match self.directive(&directive, &mut t, at, path, depth) {
                Ok(()) => {}
                Err(Failure::Here(m)) => {
                    let m = if m.starts_with("line ") {
                        m
                    } else if m.starts_with("unknown directive") {
                        format!("{at}: {m}")
                    } else {
                        format!("{at}: {directive}: {m}")
                    };
                    return Err(PreprocessError::new(path, m));
                }
                Err(Failure::Warning(kind)) => {
                    let strict = self
                        .warnings
                        .add(format!("{directive}: {kind}"), place)
                        .map_err(|m| PreprocessError::new(path, format!("{at}: {m}")));
                    strict?;
                }
                Err(Failure::Nested(e)) => return Err(e),
            }
        }
    }

    fn warn(&mut self, kind: String, path: &Path, at: At) -> Result<(), Failure> {
        self.warnings
            .add(kind, || format!("{} line {}", path.display(), at.line))
            .map_err(|m| Failure::Here(format!("{at}: {m}")))
    }

    fn set_ctm(&mut self, ctm: DMat4, hint: Hint) {
        if !self.end_time_only {
            self.state.ctm = ctm;
            self.state.hint = hint;
        }
    }

    fn apply(&mut self, m: DMat4) {
        self.set_ctm(self.state.ctm * m, Hint::Other);
    }

    fn directive<R: BufRead>(
        &mut self,
        d: &str,
        t: &mut Tokens<R>,
        at: At,
        path: &Path,
        depth: usize,
    ) -> Result<(), Failure> {
        match d {
            "AttributeBegin" => self.attributes.push(self.state.clone()),
            "AttributeEnd" => {
                self.state = self
                    .attributes
                    .pop()
                    .ok_or_else(|| Failure::Here("AttributeEnd without AttributeBegin".into()))?;
            }
            "TransformBegin" => self.transforms.push((self.state.ctm, self.state.hint)),
            "TransformEnd" => {
                let (ctm, hint) = self
                    .transforms
                    .pop()
                    .ok_or_else(|| Failure::Here("TransformEnd without TransformBegin".into()))?;
                self.state.ctm = ctm;
                self.state.hint = hint;
            }
            "Identity" => self.set_ctm(DMat4::IDENTITY, Hint::Identity),
            "Translate" => {
                let v = numbers(t, 3, d, at)?;
                self.apply(DMat4::from_translation(DVec3::new(v[0], v[1], v[2])));
            }
            "Scale" => {
                let v = numbers(t, 3, d, at)?;
                let mirror = self.state.hint == Hint::Identity && v == [-1.0, 1.0, 1.0];
                self.apply(DMat4::from_scale(DVec3::new(v[0], v[1], v[2])));
                if mirror && !self.end_time_only {
                    self.state.hint = Hint::Mirror;
                }
            }
            "Rotate" => {
                let v = numbers(t, 4, d, at)?;
                let axis = DVec3::new(v[1], v[2], v[3]).normalize_or_zero();
                if axis == DVec3::ZERO {
                    return Err(Failure::Here("a rotation about a zero axis".into()));
                }
                self.apply(DMat4::from_axis_angle(axis, v[0].to_radians()));
            }
            "LookAt" => {
                let v = numbers(t, 9, d, at)?;
                let (eye, target, up) = (
                    DVec3::new(v[0], v[1], v[2]),
                    DVec3::new(v[3], v[4], v[5]),
                    DVec3::new(v[6], v[7], v[8]),
                );
                let before = self.state.hint;
                self.apply(look_at(eye, target, up).map_err(Failure::Here)?);
                let f = |v: DVec3| v.as_vec3().to_array();
                if matches!(before, Hint::Identity | Hint::Mirror) && !self.end_time_only {
                    self.state.hint = Hint::LookAt {
                        eye: f(eye),
                        target: f(target),
                        up: f(up),
                        mirror: before == Hint::Identity,
                    };
                }
            }
            "Transform" => {
                let m = matrix(t, d, at)?;
                self.set_ctm(m, Hint::Other);
            }
            "ConcatTransform" => {
                let m = matrix(t, d, at)?;
                self.apply(m);
            }
            "CoordinateSystem" => {
                let name = string(t, d, at)?;
                self.named_coordinates.insert(name, self.state.ctm);
            }
            "CoordSysTransform" => {
                let name = string(t, d, at)?;
                match self.named_coordinates.get(&name) {
                    Some(&m) => self.set_ctm(m, Hint::Other),
                    None => {
                        return Err(Failure::Warning(format!(
                            "unknown coordinate system {name:?} (left as it was)"
                        )))
                    }
                }
            }
            "ReverseOrientation" => self.state.reverse = !self.state.reverse,
            "ActiveTransform" => {
                let which = match t.next()? {
                    Some((Token::Word(w), _)) => w,
                    _ => return Err(Failure::Here("takes All, StartTime or EndTime".into())),
                };
                self.end_time_only = match which.as_str() {
                    "All" | "StartTime" => false,
                    "EndTime" => true,
                    other => {
                        return Err(Failure::Here(format!(
                            "{other:?}: takes All, StartTime or EndTime"
                        )))
                    }
                };
                if self.end_time_only {
                    return Err(Failure::Warning(
                        "no motion blur: the start of each motion is rendered".into(),
                    ));
                }
            }
            "TransformTimes" => {
                numbers(t, 2, d, at)?;
            }
            "WorldBegin" => {
                self.state.ctm = DMat4::IDENTITY;
                self.state.hint = Hint::Identity;
                self.named_coordinates
                    .insert("world".into(), DMat4::IDENTITY);
            }
            "WorldEnd" => {}
            "Camera" => {
                let ty = string(t, d, at)?;
                let p = Params::read(t)?;
                let fov = p.float("fov", 90.0)?;
                if !(fov > 0.0 && fov < 180.0) {
                    return Err(Failure::Here(format!("fov {fov} is not in (0, 180)")));
                }
                let window = match p.nums("screenwindow")? {
                    None => None,
                    Some(&[x0, x1, y0, y1]) if x0 < x1 && y0 < y1 => {
                        Some(([x0, x1, y0, y1], path.to_owned(), at))
                    }
                    Some(v) => {
                        return Err(Failure::Here(format!(
                            "screenwindow {v:?} is not four numbers x0 < x1, y0 < y1"
                        )))
                    }
                };
                let lens_radius = p.float("lensradius", 0.0)?;
                let focal_distance = p.float("focaldistance", 1e6)?;
                if !(lens_radius >= 0.0 && lens_radius.is_finite()) {
                    return Err(Failure::Here(format!(
                        "lensradius {lens_radius} must be finite and at least 0"
                    )));
                }
                if !(focal_distance > 0.0 && focal_distance.is_finite()) {
                    return Err(Failure::Here(format!(
                        "focaldistance {focal_distance} must be finite and positive"
                    )));
                }
                self.camera = Some(CameraSettings {
                    camera_from_world: self.state.ctm,
                    hint: self.state.hint,
                    fov,
                    window,
                    lens: (lens_radius, focal_distance),
                });
                self.named_coordinates
                    .insert("camera".into(), self.state.ctm.inverse());
                if ty != "perspective" {
                    self.warn(
                        format!("Camera: {ty:?} rendered as a perspective camera"),
                        path,
                        at,
                    )?;
                }
                self.unused(&p, d, path, at, &["screenwindow"])?;
            }
            "Film" => {
                let _ty = string(t, d, at)?;
                let p = Params::read(t)?;
                let (w, h) = (p.int("xresolution", 1280)?, p.int("yresolution", 720)?);
                if !(1..=u32::MAX as i64).contains(&w) || !(1..=u32::MAX as i64).contains(&h) {
                    return Err(Failure::Here(format!("a {w}x{h} film")));
                }
                self.resolution = (w as u32, h as u32);
                // The image's file name is outcore render's --out.
                p.string("filename")?;
                self.unused(&p, d, path, at, &[])?;
            }
            "Sampler" => {
                let _ty = string(t, d, at)?;
                let p = Params::read(t)?;
                let spp = p.int("pixelsamples", 16)?;
                if !(1..=u32::MAX as i64).contains(&spp) {
                    return Err(Failure::Here(format!(
                        "pixelsamples {spp} must be positive"
                    )));
                }
                self.spp = spp as u32;
                p.int("seed", 0)?;
            }
            "Integrator" => {
                let ty = string(t, d, at)?;
                let p = Params::read(t)?;
                let depth = p.int("maxdepth", 5)?;
                if !(0..u32::MAX as i64).contains(&depth) {
                    return Err(Failure::Here(format!(
                        "maxdepth {depth} must be at least 0"
                    )));
                }
                // pbrt counts bounces; outcore counts path segments with the camera ray.
                self.max_depth = depth as u32 + 1;
                if !matches!(ty.as_str(), "path" | "volpath") {
                    self.warn(
                        format!("Integrator: {ty:?} rendered by the path tracer"),
                        path,
                        at,
                    )?;
                }
                p.bool("regularize", false)?;
                self.unused(&p, d, path, at, &[])?;
            }
            "PixelFilter" => {
                let ty = string(t, d, at)?;
                Params::read(t)?;
                if ty != "box" {
                    self.warn(
                        format!("PixelFilter: {ty:?} rendered with a box filter"),
                        path,
                        at,
                    )?;
                }
            }
            "Accelerator" | "Option" => {
                if d == "Accelerator" {
                    string(t, d, at)?;
                }
                Params::read(t)?;
            }
            "ColorSpace" => {
                let name = string(t, d, at)?;
                if name != "srgb" {
                    return Err(Failure::Warning(format!(
                        "colour space {name:?} read as sRGB"
                    )));
                }
            }
            "MakeNamedMedium" => {
                string(t, d, at)?;
                Params::read(t)?;
                return Err(Failure::Warning(
                    "no participating media yet: ignored".into(),
                ));
            }
            "MediumInterface" => {
                string(t, d, at)?;
                if let Some((Token::Str(_), _)) = t.peek()? {
                    t.next()?;
                }
            }
            "Attribute" => {
                let target = string(t, d, at)?;
                Params::read(t)?;
                return Err(Failure::Warning(format!(
                    "attributes for {target:?} are ignored"
                )));
            }
            "Texture" => {
                let name = string(t, d, at)?;
                let _ty = string(t, d, at)?;
                let class = string(t, d, at)?;
                let p = Params::read(t)?;
                let value = materials::texture(&class, &p, &self.root)?;
                let value = match value {
                    Ok(v) => Some(v),
                    Err(kind) => {
                        self.warn(format!("Texture: {kind}: grey used"), path, at)?;
                        None
                    }
                };
                self.textures.insert(name, value);
            }
            "Material" | "MakeNamedMaterial" => {
                let name = (d == "MakeNamedMaterial")
                    .then(|| string(t, d, at))
                    .transpose()?;
                let mut ty = if d == "Material" {
                    Some(string(t, d, at)?)
                } else {
                    None
                };
                let p = Params::read(t)?;
                if ty.is_none() {
                    ty = Some(
                        p.string("type")?
                            .ok_or_else(|| Failure::Here("no \"string type\"".into()))?
                            .to_owned(),
                    );
                }
                let ty = ty.expect("set");
                let textures = &self.textures;
                let lookup = |n: &str| textures.get(n).cloned().flatten();
                let (mapped, notes) = materials::material(&ty, &p, &lookup)?;
                let notes = notes
                    .into_iter()
                    .map(|note| Note {
                        kind: format!("{d} {ty:?}: {note}"),
                        file: path.to_owned(),
                        at,
                    })
                    .collect();
                self.pbrt_materials
                    .push((name.clone().unwrap_or_else(|| ty.clone()), mapped));
                self.material_notes.push(Arc::new(notes));
                let index = self.pbrt_materials.len() - 1;
                match name {
                    Some(n) => {
                        self.named_materials.insert(n, index);
                    }
                    None => self.state.material = index,
                }
                self.unused(&p, d, path, at, &["displacement", "normalmap"])?;
            }
            "NamedMaterial" => {
                let name = string(t, d, at)?;
                self.state.material = *self
                    .named_materials
                    .get(&name)
                    .ok_or_else(|| Failure::Here(format!("no material named {name:?}")))?;
            }
            "LightSource" => {
                let ty = string(t, d, at)?;
                let p = Params::read(t)?;
                if matches!(&ty[..], "point" | "spot" | "distant") {
                    let (light, notes) = materials::punctual_light(&ty, &p, &self.state.ctm)?;
                    for note in notes {
                        self.warn(format!("LightSource {ty:?}: {note}"), path, at)?;
                    }
                    self.lights.push(light);
                    return self.unused(&p, d, path, at, &[]);
                }
                if ty != "infinite" {
                    return Err(Failure::Warning(format!(
                        "{ty:?} lights are not supported yet (area, point, spot, distant and \
                         constant infinite lights are): left out"
                    )));
                }
                let (sky, notes) = materials::infinite_light(&p, &self.root, &self.state.ctm)?;
                for note in notes {
                    self.warn(format!("LightSource \"infinite\": {note}"), path, at)?;
                }
                use crate::sky::SkySource::Constant;
                self.environment = match (self.environment.take(), sky) {
                    (None, sky) => Some(sky),
                    // Several constant skies add up, as their light does.
                    (Some(Constant(a)), Constant(b)) => {
                        Some(Constant([0, 1, 2].map(|c| a[c] + b[c])))
                    }
                    (Some(kept), _) => {
                        self.warn(
                            "LightSource \"infinite\": a second environment beside an \
                             environment image is left out (one image is rendered)"
                                .into(),
                            path,
                            at,
                        )?;
                        Some(kept)
                    }
                };
            }
            "AreaLightSource" => {
                let ty = string(t, d, at)?;
                let p = Params::read(t)?;
                let (l, _, notes) = materials::area_light(&ty, &p)?;
                self.state.area_notes = Arc::new(
                    notes
                        .into_iter()
                        .map(|note| Note {
                            kind: format!("AreaLightSource: {note}"),
                            file: path.to_owned(),
                            at,
                        })
                        .collect(),
                );
                self.state.area = Some(l);
            }
            "Shape" => {
                let ty = string(t, d, at)?;
                let p = Params::read(t)?;
                self.shape(&ty, &p, path, at)?;
            }
            "ObjectBegin" => {
                let name = string(t, d, at)?;
                if self.defining.is_some() {
                    return Err(Failure::Here("ObjectBegin inside another object".into()));
                }
                self.attributes.push(self.state.clone());
                self.defining = Some((name, Vec::new()));
            }
            "ObjectEnd" => {
                let (name, shapes) = self
                    .defining
                    .take()
                    .ok_or_else(|| Failure::Here("ObjectEnd without ObjectBegin".into()))?;
                self.objects.insert(name, shapes);
                self.state = self.attributes.pop().expect("pushed by ObjectBegin");
            }
            "ObjectInstance" => {
                let name = string(t, d, at)?;
                if self.defining.is_some() {
                    return Err(Failure::Here("ObjectInstance inside an object".into()));
                }
                let Some(shapes) = self.objects.remove(&name) else {
                    return Err(Failure::Here(format!("no object named {name:?}")));
                };
                let result = shapes.iter().try_for_each(|s| {
                    let ctm = self.state.ctm * s.ctm;
                    self.emit_mesh(&s.mesh, &ctm, false, s.material, false)
                });
                self.objects.insert(name, shapes);
                result.map_err(Failure::Nested)?;
                self.warn(
                    "ObjectInstance: instances are flattened into copies".into(),
                    path,
                    at,
                )?;
            }
            "Include" | "Import" => {
                let name = string(t, d, at)?;
                if depth >= MAX_INCLUDE_DEPTH {
                    return Err(Failure::Here(format!(
                        "{name:?}: includes nested more than {MAX_INCLUDE_DEPTH} deep (a cycle?)"
                    )));
                }
                let file = self.root.join(&name);
                self.file(&file, depth + 1).map_err(Failure::Nested)?;
            }
            other => return Err(Failure::Here(format!("unknown directive {other:?}"))),
        }
        Ok(())
    }

    /// Warns once per parameter the importer did not read (but `quiet` ones).
    fn unused(
        &mut self,
        p: &Params,
        d: &str,
        path: &Path,
        at: At,
        quiet: &[&str],
    ) -> Result<(), Failure> {
        let names: Vec<String> = p
            .unused()
            .filter(|q| !quiet.contains(&q.name.as_str()))
            .map(|q| q.name.clone())
            .collect();
        for name in names {
            self.warn(format!("{d}: parameter {name:?} is ignored"), path, at)?;
        }
        Ok(())
    }

    /// Records one shape affected by each of `notes`; under `--strict`, the first is an
    /// error at the directive that declared it.
    fn affected(&mut self, notes: &[Note]) -> Result<(), Failure> {
        for n in notes {
            self.warnings
                .add(n.kind.clone(), || {
                    format!("{} line {}", n.file.display(), n.at.line)
                })
                .map_err(|m| {
                    Failure::Nested(PreprocessError::new(&n.file, format!("{}: {m}", n.at)))
                })?;
        }
        Ok(())
    }
}

/// Why a directive stopped: an error at it, a kind of warning, or an error already placed
/// in a file (an include's, a PLY mesh's, the triangle sink's).
enum Failure {
    Here(String),
    Warning(String),
    Nested(PreprocessError),
}

impl From<String> for Failure {
    fn from(m: String) -> Failure {
        Failure::Here(m)
    }
}
