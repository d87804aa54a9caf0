//! The scene JSON that `outcore preprocess` and `outcore render` read (docs/scene.md).

use crate::PreprocessError;
use glam::{Mat3, Mat4, Vec3};
use pt_common::lights::LightSource;
use pt_common::scene::{Camera, Surface};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A scene file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// The camera, each field defaulting on its own to that of a camera framing the
    /// scene's bounds from the -z side, 512x512 (the whole camera, where it is absent).
    #[serde(default)]
    pub camera: Option<CameraEntry>,
    /// Models.
    pub models: Vec<ModelEntry>,
    /// Render defaults.
    #[serde(default)]
    pub render: RenderEntry,
    /// Add an area light above the scene when it has no emitters (default false: a scene
    /// without emitters renders black, with a warning; a bare OBJ gets the light).
    #[serde(default)]
    pub default_light: bool,
    /// Light from beyond the scene (a constant sky or an environment image), if any.
    #[serde(default)]
    pub environment: Option<EnvironmentEntry>,
    /// Lights that are not surfaces: point, spot and distant lights.
    #[serde(default)]
    pub lights: Vec<LightEntry>,
}

/// `environment`: a constant sky (`radiance`) or an equirectangular image (`file`, its texels
/// times `scale`), +y up, the image's left edge looking along -z.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentEntry {
    /// A constant sky's radiance (linear RGB).
    #[serde(default)]
    pub radiance: Option<[f32; 3]>,
    /// The image file (OpenEXR, Radiance HDR, PNG or JPEG), relative to the scene file.
    #[serde(default)]
    pub file: Option<String>,
    /// What the image's texels are multiplied by (default 1).
    #[serde(default)]
    pub scale: Option<f32>,
}

impl EnvironmentEntry {
    /// Where the light comes from (a file relative to `base`), or an error naming the
    /// problem.
    pub fn source(&self, base: &Path) -> Result<crate::sky::SkySource, String> {
        match (self.radiance, &self.file) {
            (Some(radiance), None) => {
                if self.scale.is_some() {
                    return Err(
                        "environment: scale applies to an image (file), not to radiance".into(),
                    );
                }
                if radiance.iter().any(|c| !(c.is_finite() && *c >= 0.0)) {
                    return Err(format!(
                        "environment: radiance {radiance:?} must be finite and non-negative"
                    ));
                }
                Ok(crate::sky::SkySource::Constant(radiance))
            }
            (None, Some(file)) => {
                let scale = self.scale.unwrap_or(1.0);
                if !(scale.is_finite() && scale >= 0.0) {
                    return Err(format!(
                        "environment: scale {scale} must be finite and non-negative"
                    ));
                }
                Ok(crate::sky::SkySource::Image {
                    file: base.join(file),
                    scale: [scale; 3],
                })
            }
            (Some(_), Some(_)) => Err("environment: give radiance or file, not both".into()),
            (None, None) => {
                Err("environment: give radiance (a constant sky) or file (an image)".into())
            }
        }
    }
}

/// `lights[]`: a light that is not a surface.
#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum LightEntry {
    /// A point light of radiant `intensity` (W/sr, linear RGB).
    Point {
        /// Where it is.
        position: [f32; 3],
        /// Radiant intensity.
        intensity: [f32; 3],
    },
    /// A spotlight at `position` pointing at `target`: `intensity` inside the cone of half
    /// angle `cone_angle_deg - cone_delta_deg`, falling off smoothly to nothing at
    /// `cone_angle_deg` (pbrt-v4's `spotlight`).
    Spot {
        /// Where it is.
        position: [f32; 3],
        /// A point on its axis.
        target: [f32; 3],
        /// Radiant intensity on the axis.
        intensity: [f32; 3],
        /// The cone's half angle in degrees.
        #[serde(default = "default_cone_angle")]
        cone_angle_deg: f32,
        /// The width of the falloff band at the cone's edge, in degrees.
        #[serde(default = "default_cone_delta")]
        cone_delta_deg: f32,
    },
    /// A distant light (a sun): `irradiance` (W/m^2 on a surface facing it, linear RGB)
    /// travelling along `direction`.
    Distant {
        /// The direction the light travels in.
        direction: [f32; 3],
        /// Irradiance.
        irradiance: [f32; 3],
    },
}

fn default_cone_angle() -> f32 {
    30.0
}

fn default_cone_delta() -> f32 {
    5.0
}

impl LightEntry {
    /// The light, or an error naming the parameter out of range.
    pub fn source(&self) -> Result<LightSource, String> {
        let colour = |name: &str, c: [f32; 3]| {
            if c.iter().all(|v| v.is_finite() && *v >= 0.0) {
                Ok(c)
            } else {
                Err(format!("{name} {c:?} must be finite and non-negative"))
            }
        };
        let point = |name: &str, p: [f32; 3]| {
            if p.iter().all(|v| v.is_finite()) {
                Ok(p)
            } else {
                Err(format!("{name} {p:?} must be finite"))
            }
        };
        let unit = |name: &str, v: Vec3| {
            if v.is_finite() && v.length_squared() > 0.0 {
                Ok(v.normalize().to_array())
            } else {
                Err(format!("{name} {v} must be finite and not zero"))
            }
        };
        Ok(match *self {
            LightEntry::Point {
                position,
                intensity,
            } => LightSource::Point {
                position: point("position", position)?,
                intensity: colour("intensity", intensity)?,
            },
            LightEntry::Spot {
                position,
                target,
                intensity,
                cone_angle_deg,
                cone_delta_deg,
            } => {
                if !(cone_angle_deg > 0.0 && cone_angle_deg <= 180.0) {
                    return Err(format!(
                        "cone_angle_deg {cone_angle_deg} must be in (0, 180]"
                    ));
                }
                if !(0.0..=cone_angle_deg).contains(&cone_delta_deg) {
                    return Err(format!(
                        "cone_delta_deg {cone_delta_deg} must be in [0, cone_angle_deg]"
                    ));
                }
                let axis = Vec3::from(point("target", target)?) - Vec3::from(position);
                LightSource::Spot {
                    position: point("position", position)?,
                    axis: unit("target - position", axis)?,
                    cos_start: (cone_angle_deg - cone_delta_deg).to_radians().cos(),
                    cos_end: cone_angle_deg.to_radians().cos(),
                    intensity: colour("intensity", intensity)?,
                }
            }
            LightEntry::Distant {
                direction,
                irradiance,
            } => LightSource::Distant {
                towards: unit("direction", -Vec3::from(direction))?,
                irradiance: colour("irradiance", irradiance)?,
            },
        })
    }
}

/// `camera`: every field optional.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraEntry {
    /// Eye position.
    pub eye: Option<[f32; 3]>,
    /// Point looked at.
    pub target: Option<[f32; 3]>,
    /// Up direction.
    pub up: Option<[f32; 3]>,
    /// Vertical field of view in degrees.
    pub fov_y_deg: Option<f32>,
    /// Image width in pixels.
    pub width: Option<u32>,
    /// Image height in pixels.
    pub height: Option<u32>,
    /// The image mirrored left to right.
    pub mirror: Option<bool>,
    /// Radius of the thin lens (0: a pinhole).
    pub aperture_radius: Option<f32>,
    /// Distance to the plane in focus along the view (0: the target's).
    pub focus_distance: Option<f32>,
}

impl CameraEntry {
    /// The camera with each field given here, and `default`'s for the others.
    pub fn or(&self, default: Camera) -> Camera {
        Camera {
            eye: self.eye.unwrap_or(default.eye),
            target: self.target.unwrap_or(default.target),
            up: self.up.unwrap_or(default.up),
            fov_y_deg: self.fov_y_deg.unwrap_or(default.fov_y_deg),
            width: self.width.unwrap_or(default.width),
            height: self.height.unwrap_or(default.height),
            mirror: self.mirror.unwrap_or(default.mirror),
            aperture_radius: self.aperture_radius.unwrap_or(default.aperture_radius),
            focus_distance: self.focus_distance.unwrap_or(default.focus_distance),
        }
    }
}

/// `render`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderEntry {
    /// Samples per pixel (default 64).
    pub spp: Option<u32>,
    /// Maximum path segments (default 8).
    pub max_depth: Option<u32>,
}

/// One model.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelEntry {
    /// The model file (OBJ or PLY, see [`crate::model`]), relative to the scene file; `obj`
    /// is another name for the key.
    #[serde(alias = "obj")]
    pub file: String,
    /// Object-to-world transform.
    #[serde(default)]
    pub transform: Transform,
    /// Overrides per MTL material name.
    #[serde(default)]
    pub materials: BTreeMap<String, MaterialOverride>,
    /// Override applied to every material of the model (after `materials`).
    #[serde(default)]
    pub material: Option<MaterialOverride>,
    /// For a glTF model, the name of the camera to take where the scene has none (default:
    /// the first met).
    #[serde(default)]
    pub camera: Option<String>,
}

/// A transform: either `matrix` (16 numbers, row-major, column vectors) or any of
/// `translate`, `rotate_deg` (about x, then y, then z) and `scale` (a number or three).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Transform {
    /// Row-major 4x4 matrix.
    pub matrix: Option<[f32; 16]>,
    /// Translation.
    pub translate: Option<[f32; 3]>,
    /// Euler angles in degrees.
    pub rotate_deg: Option<[f32; 3]>,
    /// Scale.
    pub scale: Option<Scale>,
}

/// Uniform or per-axis scale.
#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
pub enum Scale {
    /// The same on every axis.
    Uniform(f32),
    /// Per axis.
    Axes([f32; 3]),
}

/// Material values replacing those of the MTL file.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialOverride {
    /// Diffuse reflectance.
    pub kd: Option<[f32; 3]>,
    /// Specular reflectance (Ashikhmin-Shirley).
    pub ks: Option<[f32; 3]>,
    /// Emitted radiance.
    pub ke: Option<[f32; 3]>,
    /// Ashikhmin-Shirley exponent along the tangent.
    pub nu: Option<f32>,
    /// Ashikhmin-Shirley exponent along the bitangent.
    pub nv: Option<f32>,
    /// Diffuse texture (PNG or JPEG), relative to the scene file.
    pub map_kd: Option<String>,
    /// The surface model (`{"type": "dielectric", "ior": 1.5}`, `{"type": "conductor",
    /// "eta": [..], "k": [..], "alpha_x": 0.1, "alpha_y": 0.1}`; docs/scene.md).
    pub surface: Option<Surface>,
}

impl Transform {
    /// The matrix, or an error naming the problem.
    pub fn matrix(&self) -> Result<Mat4, String> {
        if let Some(m) = self.matrix {
            if self.translate.is_some() || self.rotate_deg.is_some() || self.scale.is_some() {
                return Err("give either matrix or translate/rotate_deg/scale, not both".into());
            }
            let m = Mat4::from_cols_array(&m).transpose();
            if !m.is_finite() || m.determinant() == 0.0 {
                return Err("matrix is singular or not finite".into());
            }
            return Ok(m);
        }
        let t = Vec3::from(self.translate.unwrap_or([0.0; 3]));
        let r = self.rotate_deg.unwrap_or([0.0; 3]);
        let s = match self.scale {
            None => Vec3::ONE,
            Some(Scale::Uniform(s)) => Vec3::splat(s),
            Some(Scale::Axes(a)) => Vec3::from(a),
        };
        if s.x * s.y * s.z == 0.0 || !s.is_finite() || !t.is_finite() {
            return Err("scale must be non-zero and finite".into());
        }
        let rot = Mat4::from_rotation_z(r[2].to_radians())
            * Mat4::from_rotation_y(r[1].to_radians())
            * Mat4::from_rotation_x(r[0].to_radians());
        Ok(Mat4::from_translation(t) * rot * Mat4::from_scale(s))
    }
}

/// A transform ready to apply to points and normals.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    /// Points.
    pub points: Mat4,
    /// Normals (inverse transpose).
    pub normals: Mat3,
}

impl Placement {
    /// From a matrix.
    pub fn new(m: Mat4) -> Placement {
        Placement {
            points: m,
            normals: Mat3::from_mat4(m).inverse().transpose(),
        }
    }
}

impl SceneFile {
    /// Reads and parses a scene file.
    pub fn read(path: &Path) -> Result<SceneFile, PreprocessError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| PreprocessError::new(path, format!("cannot read scene: {e}")))?;
        let scene: SceneFile = serde_json::from_str(&text)
            .map_err(|e| PreprocessError::new(path, format!("malformed scene: {e}")))?;
        if scene.models.is_empty() {
            return Err(PreprocessError::new(path, "empty scene: no models"));
        }
        for (name, value) in [
            ("render.spp", scene.render.spp),
            ("render.max_depth", scene.render.max_depth),
        ] {
            if value == Some(0) {
                return Err(PreprocessError::new(
                    path,
                    format!("{name} is 0; it must be at least 1"),
                ));
            }
        }
        for (i, light) in scene.lights.iter().enumerate() {
            light
                .source()
                .map_err(|e| PreprocessError::new(path, format!("lights[{i}]: {e}")))?;
        }
        if let Some(c) = &scene.camera {
            check_image_size(c.width.unwrap_or(512), c.height.unwrap_or(512))
                .map_err(|e| PreprocessError::new(path, e))?;
        }
        for (i, m) in scene.models.iter().enumerate() {
            m.transform
                .matrix()
                .map_err(|e| PreprocessError::new(path, format!("models[{i}].transform: {e}")))?;
            let overrides = m.material.iter().map(|o| ("material".to_string(), o));
            let named = m
                .materials
                .iter()
                .map(|(n, o)| (format!("materials.{n}"), o));
            for (at, o) in overrides.chain(named) {
                if let Some(surface) = &o.surface {
                    surface.check().map_err(|e| {
                        PreprocessError::new(path, format!("models[{i}].{at}.surface: {e}"))
                    })?;
                }
            }
        }
        Ok(scene)
    }

    /// A scene of one OBJ file with defaults (the bare-OBJ case).
    pub fn bare(model: &Path) -> SceneFile {
        SceneFile {
            camera: None,
            models: vec![ModelEntry {
                file: model.to_string_lossy().into_owned(),
                transform: Transform::default(),
                materials: BTreeMap::new(),
                material: None,
                camera: None,
            }],
            render: RenderEntry::default(),
            default_light: true,
            environment: None,
            lights: Vec::new(),
        }
    }

    /// Every file the scene depends on directly (its model files and environment image),
    /// resolved against `base`.
    pub fn input_paths(&self, base: &Path) -> Vec<PathBuf> {
        let models = self.models.iter().map(|m| base.join(&m.file));
        let sky = self.environment.iter().filter_map(|e| e.file.as_ref());
        models.chain(sky.map(|f| base.join(f))).collect()
    }
}

/// Refuses an image without pixels or with more than pixel numbers (32-bit) can name.
pub fn check_image_size(width: u32, height: u32) -> Result<(), String> {
    let pixels = u64::from(width) * u64::from(height);
    if pixels == 0 {
        return Err(format!(
            "camera: a {width}x{height} image has no pixels; width and height must be at least 1"
        ));
    }
    if pixels > u64::from(u32::MAX) {
        return Err(format!(
            "camera: a {width}x{height} image has {pixels} pixels; pixels are numbered in 32 \
             bits, so at most {} (65535x65535)",
            u32::MAX
        ));
    }
    Ok(())
}

/// A camera looking at `bounds` from the -z side with +y up.
pub fn framing_camera(min: Vec3, max: Vec3) -> Camera {
    let center = (min + max) * 0.5;
    let radius = ((max - min).length() * 0.5).max(1e-3);
    let fov: f32 = 40.0;
    let distance = radius / (fov.to_radians() * 0.5).sin();
    let eye = center - Vec3::Z * distance;
    Camera {
        eye: eye.into(),
        target: center.into(),
        up: [0.0, 1.0, 0.0],
        fov_y_deg: fov,
        width: 512,
        height: 512,
        ..Default::default()
    }
}
