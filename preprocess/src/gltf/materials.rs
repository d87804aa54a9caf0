//! glTF's metallic-roughness materials mapped onto outcore's (Lambertian, Ashikhmin-Shirley,
//! conductors and dielectrics, a diffuse texture, an emission), with what the mapping leaves
//! out for the importer's warnings (docs/scene.md, "glTF 2.0").

use crate::texture_source::TextureSource;
use pt_common::scene::{Material, Surface};

/// A glTF material as outcore renders it, its base colour texture, and the texture
/// coordinate transform (`KHR_texture_transform`) that texture's coordinates take.
pub struct Mapped {
    pub material: Material,
    pub texture: Option<TextureSource>,
    pub uv_transform: Option<UvTransform>,
    /// What the mapping changed, one line per kind.
    pub notes: Vec<String>,
}

/// `KHR_texture_transform`: scale, then rotate, then offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UvTransform {
    pub offset: [f32; 2],
    pub rotation: f32,
    pub scale: [f32; 2],
}

impl UvTransform {
    /// The transformed coordinates.
    pub fn apply(&self, uv: [f32; 2]) -> [f32; 2] {
        let (s, c) = self.rotation.sin_cos();
        let (x, y) = (uv[0] * self.scale[0], uv[1] * self.scale[1]);
        [
            c * x + s * y + self.offset[0],
            -s * x + c * y + self.offset[1],
        ]
    }
}

/// Roughness to an Ashikhmin-Shirley exponent through glTF's alpha = roughness², with the
/// Blinn-Phong equivalence n = 2 / alpha² - 2, capped where the lobe is a mirror in effect.
pub fn exponent(roughness: f32) -> f32 {
    let alpha = roughness.clamp(0.0, 1.0).powi(2);
    (2.0 / (alpha * alpha).max(1e-6) - 2.0).clamp(1.0, 10_000.0)
}

/// The conductor whose normal-incidence reflectance is `f0` (index 1, absorption
/// `2 sqrt(f0 / (1 - f0))`, as pbrt-v4's `conductor` of a `reflectance`): glTF's metal, whose
/// Fresnel term is Schlick's from the base colour, with the exact conductor Fresnel.
pub fn conductor_of_reflectance(f0: [f32; 3], alpha: f32) -> Surface {
    Surface::Conductor {
        eta: [1.0; 3],
        k: f0.map(|r| {
            let r = r.clamp(0.0, 0.9999);
            2.0 * (r / (1.0 - r)).sqrt()
        }),
        alpha_x: alpha,
        alpha_y: alpha,
    }
}

/// Maps `m`, its images found by `image`. A full metal (`metallic` 1) is a conductor of its
/// base colour's reflectance; a transmissive material (`KHR_materials_transmission` of at
/// least one half) glass of its `KHR_materials_ior`, thin-walled unless
/// `KHR_materials_volume` gives it a thickness; any other dielectric is Lambertian in its
/// base colour (its few percent of specular reflection are left out until layered materials
/// land); between them, the two are mixed by `metallic` (Ashikhmin-Shirley).
pub fn map(
    m: &gltf::Material,
    image: &dyn Fn(&gltf::Image) -> Result<TextureSource, String>,
) -> Result<Mapped, String> {
    let mut notes = Vec::new();
    let pbr = m.pbr_metallic_roughness();
    let [r, g, b, _alpha] = pbr.base_color_factor();
    let metallic = pbr.metallic_factor().clamp(0.0, 1.0);
    let roughness = pbr.roughness_factor();
    let base = [r, g, b];
    let kd = base.map(|c| c * (1.0 - metallic));
    let ks = base.map(|c| c * metallic);
    let n = exponent(roughness);
    let strength = m.emissive_strength().unwrap_or(1.0);
    let ke = m.emissive_factor().map(|c| c * strength);
    let name = m
        .name()
        .map(str::to_owned)
        .unwrap_or_else(|| match m.index() {
            Some(i) => format!("material {i}"),
            None => "default".into(),
        });
    let mut texture = None;
    let mut uv_transform = None;
    if let Some(info) = pbr.base_color_texture() {
        texture = Some(image(&info.texture().source())?);
        if base != [1.0; 3] {
            notes.push("baseColorFactor with a baseColorTexture: the texture alone is used".into());
        }
        if info.tex_coord() != 0 {
            notes.push("a second texture coordinate set is not read: TEXCOORD_0 used".into());
        }
        if let Some(t) = info.texture_transform() {
            uv_transform = Some(UvTransform {
                offset: t.offset(),
                rotation: t.rotation(),
                scale: t.scale(),
            });
        }
    }
    if pbr.metallic_roughness_texture().is_some() {
        notes.push("metallicRoughnessTexture is not read yet: the factors are used".into());
    }
    if m.normal_texture().is_some() {
        notes.push("normal maps are not read yet: ignored".into());
    }
    if m.emissive_texture().is_some() {
        notes.push("emissiveTexture is not read yet: the emissive factor is used".into());
    }
    if m.alpha_mode() != gltf::material::AlphaMode::Opaque {
        notes.push(format!(
            "alphaMode {:?}: rendered opaque (no cut-outs or blending yet)",
            m.alpha_mode()
        ));
    }
    // glTF's alpha is roughness squared.
    let alpha = roughness.clamp(0.0, 1.0).powi(2);
    let transmission = m.transmission().map_or(0.0, |t| t.transmission_factor());
    let mut surface = Surface::Standard;
    if transmission > 0.0 && metallic < 1.0 {
        if transmission < 1.0 {
            notes.push(format!(
                "partial KHR_materials_transmission: glass where the factor is at least 0.5, \
                 else opaque (this one: {transmission})"
            ));
        }
        if m.transmission()
            .is_some_and(|t| t.transmission_texture().is_some())
        {
            notes.push("transmissionTexture is not read: the factor is used".into());
        }
        if transmission >= 0.5 {
            if base != [1.0; 3] || texture.is_some() {
                notes.push("transmission is not tinted by the base colour yet".into());
            }
            let thick = m.volume().is_some_and(|v| v.thickness_factor() > 0.0);
            surface = Surface::Dielectric {
                ior: m.ior().unwrap_or(1.5),
                alpha_x: alpha,
                alpha_y: alpha,
                thin: !thick,
            };
        }
    } else if metallic >= 1.0 && pbr.metallic_roughness_texture().is_none() {
        if texture.is_some() {
            notes.push("a metal's baseColorTexture is not read yet: its factor is used".into());
        }
        surface = conductor_of_reflectance(base, alpha);
    }
    Ok(Mapped {
        material: Material {
            name,
            kd,
            ks,
            nu: n,
            nv: n,
            ke,
            texture: None,
            light_pdf_area: 0.0,
            surface,
        },
        texture,
        uv_transform,
        notes,
    })
}

/// glTF's default material, for primitives that name none: base colour 1, metallic 1,
/// roughness 1.
pub fn default_material() -> Mapped {
    Mapped {
        material: Material {
            name: "default".into(),
            kd: [0.0; 3],
            ks: [1.0; 3],
            nu: exponent(1.0),
            nv: exponent(1.0),
            ke: [0.0; 3],
            texture: None,
            light_pdf_area: 0.0,
            surface: conductor_of_reflectance([1.0; 3], 1.0),
        },
        texture: None,
        uv_transform: None,
        notes: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roughness_and_uv_transforms_map_as_gltf_defines_them() {
        assert!(exponent(0.0) >= 9_999.0);
        assert!(exponent(0.2) > exponent(0.5));
        assert_eq!(exponent(1.0), 1.0);
        let t = UvTransform {
            offset: [0.5, 0.0],
            rotation: std::f32::consts::FRAC_PI_2,
            scale: [2.0, 1.0],
        };
        // Scaled to (2, 0), rotated a quarter turn (x' = y, y' = -x), then offset.
        let [u, v] = t.apply([1.0, 0.0]);
        assert!((u - 0.5).abs() < 1e-6 && (v + 2.0).abs() < 1e-6, "{u} {v}");
    }
}
