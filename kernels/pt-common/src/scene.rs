//! The `application.pt` section of a preprocessed scene's manifest: camera, render defaults,
//! materials, textures, the light table's chunk and the top-level partition. Written by
//! `outcore-preprocess`, read by every path-tracing kernel's init.

use serde::{Deserialize, Serialize};

/// Version of the preprocessed scene: this section's layout and the chunk formats it names
/// (2: geometry chunks whose triangles index a vertex table; 3: their BVH boxes quantized to
/// 16 bits; 7: vertex indices packed in 21 bits, materials in runs; 8: materials with a
/// surface model; 9: point, spot and distant lights in the light table; 10: environment
/// lights sampled from the light table, environment images).
pub const SCENE_FORMAT: u32 = 10;

/// A perspective camera: a pinhole, or a thin lens where `aperture_radius` is set.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Eye position.
    pub eye: [f32; 3],
    /// Point looked at.
    pub target: [f32; 3],
    /// Up direction.
    pub up: [f32; 3],
    /// Vertical field of view in degrees.
    pub fov_y_deg: f32,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// The image mirrored left to right: world +x on the right when looking down +z with +y
    /// up (a pbrt-v4 camera whose transform keeps handedness sees the world so).
    #[serde(default, skip_serializing_if = "is_false")]
    pub mirror: bool,
    /// Radius of the thin lens in world units (0: a pinhole, everything in focus).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub aperture_radius: f32,
    /// Distance from the lens to the plane in focus, along the view direction (0: the
    /// distance from the eye to the target).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub focus_distance: f32,
}

fn is_false(b: &bool) -> bool {
    !b
}

fn is_zero(v: &f32) -> bool {
    *v == 0.0
}

/// Render defaults stored with the scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderDefaults {
    /// Samples per pixel.
    pub spp: u32,
    /// Maximum path segments including the camera ray.
    pub max_depth: u32,
}

impl Default for RenderDefaults {
    fn default() -> Self {
        RenderDefaults {
            spp: 64,
            max_depth: 8,
        }
    }
}

/// A material: its [`Surface`] (for the standard one, Lambertian when `ks` is zero, else
/// Ashikhmin-Shirley); emissive when `ke` > 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Name from the MTL file.
    pub name: String,
    /// Diffuse reflectance (linear RGB).
    pub kd: [f32; 3],
    /// Specular reflectance (Ashikhmin-Shirley Rs).
    pub ks: [f32; 3],
    /// Ashikhmin-Shirley exponent along the tangent.
    pub nu: f32,
    /// Ashikhmin-Shirley exponent along the bitangent.
    pub nv: f32,
    /// Emitted radiance (front side only).
    pub ke: [f32; 3],
    /// Diffuse texture index (replaces `kd`), if any.
    pub texture: Option<u32>,
    /// For an emitter, the probability density per unit area with which light sampling
    /// picks a point on one of its triangles (selection by power, then uniform by area, so
    /// the same for all of them); 0 otherwise. Set by preprocessing, which knows the lights;
    /// shading needs it for multiple importance sampling when a path hits the emitter.
    pub light_pdf_area: f32,
    /// What the surface scatters like; the standard surface reads `kd`, `ks`, `nu`, `nv`
    /// and the texture, the others their own parameters.
    #[serde(default, skip_serializing_if = "Surface::is_standard")]
    pub surface: Surface,
}

/// How a material's surface scatters light.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Surface {
    /// Lambertian (`kd`, or the texture), or Ashikhmin-Shirley where `ks` is above zero.
    #[default]
    Standard,
    /// A dielectric interface (glass, water): Fresnel reflection and refraction, smooth
    /// where both roughnesses are below 0.001, else GGX microfacets. The geometric normal,
    /// turned to agree with the shading normal, points outside.
    Dielectric {
        /// Index of refraction inside over outside.
        ior: f32,
        /// GGX alpha along the tangent.
        #[serde(default)]
        alpha_x: f32,
        /// GGX alpha along the bitangent.
        #[serde(default)]
        alpha_y: f32,
        /// A thin slab (a window pane): light passes unbent; always smooth.
        #[serde(default)]
        thin: bool,
    },
    /// A conductor (metal) of complex index of refraction `eta + i k` per RGB channel.
    Conductor {
        /// Real part per channel.
        eta: [f32; 3],
        /// Imaginary part per channel.
        k: [f32; 3],
        /// GGX alpha along the tangent.
        #[serde(default)]
        alpha_x: f32,
        /// GGX alpha along the bitangent.
        #[serde(default)]
        alpha_y: f32,
    },
}

impl Surface {
    /// True for the Lambertian / Ashikhmin-Shirley surface.
    pub fn is_standard(&self) -> bool {
        matches!(self, Surface::Standard)
    }

    /// True when the surface scatters into delta directions only (a light sample finds
    /// nothing through it).
    pub fn is_specular(&self) -> bool {
        let smooth = |ax: f32, ay: f32| ax.max(ay) < crate::bsdf::microfacet::SMOOTH_ALPHA;
        match *self {
            Surface::Standard => false,
            Surface::Dielectric {
                ior,
                alpha_x,
                alpha_y,
                thin,
            } => thin || ior == 1.0 || smooth(alpha_x, alpha_y),
            Surface::Conductor {
                alpha_x, alpha_y, ..
            } => smooth(alpha_x, alpha_y),
        }
    }

    /// True when light may pass through to the other side.
    pub fn transmits(&self) -> bool {
        matches!(self, Surface::Dielectric { .. })
    }

    /// An error naming the first parameter out of its range.
    pub fn check(&self) -> Result<(), String> {
        let alpha = |ax: f32, ay: f32| {
            for (name, v) in [("alpha_x", ax), ("alpha_y", ay)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(format!("{name} is {v}; it must be finite and at least 0"));
                }
            }
            Ok(())
        };
        match *self {
            Surface::Standard => Ok(()),
            Surface::Dielectric {
                ior,
                alpha_x,
                alpha_y,
                ..
            } => {
                if !(ior.is_finite() && ior > 0.0) {
                    return Err(format!("ior is {ior}; it must be finite and above 0"));
                }
                alpha(alpha_x, alpha_y)
            }
            Surface::Conductor {
                eta,
                k,
                alpha_x,
                alpha_y,
            } => {
                for (name, v) in [("eta", eta), ("k", k)] {
                    if v.iter().any(|c| !(c.is_finite() && *c >= 0.0)) {
                        return Err(format!("{name} is {v:?}; it must be finite and at least 0"));
                    }
                }
                alpha(alpha_x, alpha_y)
            }
        }
    }
}

impl Material {
    /// True when the material emits light.
    #[inline]
    pub fn is_emissive(&self) -> bool {
        self.ke.iter().any(|&c| c > 0.0)
    }
    /// True when the material uses the Ashikhmin-Shirley model.
    #[inline]
    pub fn is_glossy(&self) -> bool {
        self.surface.is_standard() && self.ks.iter().any(|&c| c > 0.0)
    }
    /// True when the material scatters light at all.
    #[inline]
    pub fn reflects(&self) -> bool {
        !self.surface.is_standard()
            || self.texture.is_some()
            || self.is_glossy()
            || self.kd.iter().any(|&c| c > 0.0)
    }
}

/// A texture split into tiles, one chunk each.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Texture {
    /// Source file name.
    pub name: String,
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Tile edge in texels (without the 1-texel apron).
    pub tile_px: u32,
    /// Tiles per row.
    pub tiles_x: u32,
    /// Tile rows.
    pub tiles_y: u32,
    /// Chunk id of tile (0, 0); tile (x, y) is `first_chunk + y * tiles_x + x`.
    pub first_chunk: u32,
}

/// The light table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lights {
    /// Chunk id of the light table.
    pub chunk: u32,
    /// Lights: emissive triangles and point, spot and distant lights.
    pub count: u32,
    /// Total emitted power (luminance x area x pi).
    pub total_power: f32,
}

/// An axis-aligned box: lower and upper corner.
pub type BoxBounds = [[f32; 3]; 2];

/// One leaf cell of the top-level partition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cell {
    /// Geometry chunk id, or `None` for an empty cell.
    pub chunk: Option<u32>,
    /// Lower corner.
    pub min: [f32; 3],
    /// Upper corner.
    pub max: [f32; 3],
    /// Triangle references in the cell.
    pub triangles: u64,
    /// Boxes (lower and upper corner) that together hold all of the chunk's geometry: its
    /// BVH's nodes a few levels below the root, which leave out much of the cell's empty
    /// space. A ray whose part in the cell misses every one has nothing to hit there and
    /// skips the chunk without reading it. Empty for an empty cell.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub geometry: Vec<BoxBounds>,
}

/// A top-level kd-tree node: `[axis, split, left, right]` for an inner node (axis 0..2),
/// `[3, cell, 0, 0]` for a leaf.
pub type KdNode = (u32, f32, u32, u32);

/// The top-level partition.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopLevel {
    /// Scene bounds, lower corner.
    pub min: [f32; 3],
    /// Scene bounds, upper corner.
    pub max: [f32; 3],
    /// Nodes; node 0 is the root.
    pub nodes: Vec<KdNode>,
    /// Leaf cells.
    pub cells: Vec<Cell>,
}

/// Counts recorded by preprocessing.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreprocessStats {
    /// Triangles read.
    pub triangles_in: u64,
    /// Degenerate (zero-area) triangles dropped.
    pub degenerate_dropped: u64,
    /// Triangle references stored in chunks (straddling triangles count once per cell).
    pub references: u64,
}

/// Light from infinitely far away, arriving from every direction: a constant sky, or an
/// environment image ([`crate::sky`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Environment {
    /// A constant sky's radiance (linear RGB), or the factor an image's texels are scaled by.
    pub radiance: [f32; 3],
    /// The environment image (absent: a constant sky).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<SkyImage>,
    /// The probability that light sampling picks the environment, by which a ray that
    /// escapes weighs itself against light sampling (0 for a constant sky, which light
    /// sampling does not aim at).
    pub pick_pdf: f32,
}

/// An environment image stored as tiles ([`crate::sky`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkyImage {
    /// The image's tiles, laid out as a texture's are (its `name` the source file's).
    pub tiles: Texture,
    /// The sampling distribution's cells across and down.
    pub grid: [u32; 2],
    /// The sum of the distribution's cell weights.
    pub weight_sum: f32,
}

impl Environment {
    /// The solid-angle density with which light sampling draws direction `d` (picking
    /// included), given the weight of the distribution cell `d` falls in; 0 for a constant
    /// sky, which light sampling leaves to BSDF sampling.
    pub fn light_pdf(&self, d: glam::Vec3, cell_weight: f32) -> f32 {
        match &self.image {
            None => 0.0,
            Some(img) => {
                let sin_theta = (1.0 - d.y * d.y).max(0.0).sqrt();
                let pdf_uv = crate::sky::SkyDistribution::pdf_of_weight(
                    (img.grid[0], img.grid[1]),
                    img.weight_sum,
                    cell_weight,
                );
                self.pick_pdf * crate::sky::solid_angle_pdf(pdf_uv, sin_theta)
            }
        }
    }
}

/// The `application.pt` object.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// [`SCENE_FORMAT`].
    pub format: u32,
    /// The camera.
    pub camera: Camera,
    /// Render defaults.
    pub render: RenderDefaults,
    /// Materials.
    pub materials: Vec<Material>,
    /// Textures.
    pub textures: Vec<Texture>,
    /// The light table (absent when the scene has no emitters).
    pub lights: Option<Lights>,
    /// Light from beyond the scene, which rays that leave it gather (absent: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub environment: Option<Environment>,
    /// The top-level partition.
    pub top: TopLevel,
    /// Preprocessing counts.
    pub stats: PreprocessStats,
}

impl Scene {
    /// Reads the `pt` section from a manifest's `application` JSON text.
    pub fn from_application_json(text: &str) -> Result<Scene, String> {
        // Parsed into the typed structs directly, in two passes: a first one that skips
        // everything but the format, then the scene. Through a `serde_json::Value` and a copy
        // of its `pt` subtree, the parse was much of the start-up on a scene of many cells,
        // whose manifest every kernel reads.
        #[derive(Deserialize)]
        struct Probe {
            pt: Option<FormatProbe>,
        }
        #[derive(Deserialize)]
        struct FormatProbe {
            format: Option<serde_json::Value>,
        }
        #[derive(Deserialize)]
        struct Application {
            pt: Scene,
        }
        let probe: Probe =
            serde_json::from_str(text).map_err(|e| format!("application JSON: {e}"))?;
        let pt = probe.pt.ok_or("the static data is not a path-tracing scene (no application.pt): make it with `outcore preprocess`")?;
        // The format first: another format's fields would fail the parse with a message
        // about a field instead of the one that says what to do.
        let format = pt.format.as_ref().and_then(serde_json::Value::as_u64);
        if format != Some(SCENE_FORMAT as u64) {
            let found = format.map_or_else(|| "no".to_owned(), |f| f.to_string());
            return Err(format!(
                "preprocessed as scene format {found}, this build reads format {SCENE_FORMAT}: \
                 run `outcore preprocess` on the scene again (`outcore render SCENE.json` does \
                 that into its cache by itself)"
            ));
        }
        let app: Application = serde_json::from_str(text).map_err(|e| {
            // serde_json's path-less message names the line and column of the manifest's
            // application text.
            format!("application.pt: {e}")
        })?;
        Ok(app.pt)
    }
}

/// Parses a kernel's `config` JSON into `T`, with the error naming the config.
pub fn parse_config<T: serde::de::DeserializeOwned>(json: &str) -> Result<T, String> {
    serde_json::from_str(json).map_err(|e| format!("config: {e}"))
}
