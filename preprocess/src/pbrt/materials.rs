//! pbrt-v4 materials, textures and light spectra mapped onto outcore's materials (Lambertian,
//! Ashikhmin-Shirley, dielectrics and conductors, with a diffuse texture and an emission),
//! with the mapping of each kind outcore does not have yet (docs/scene.md, "pbrt-v4").

use super::params::{Params, Spectrum};
use pt_common::bsdf::microfacet::roughness_to_alpha;
use pt_common::scene::Surface;
use std::path::{Path, PathBuf};

/// A pbrt material as outcore renders it.
#[derive(Clone, Debug, PartialEq)]
pub struct Mapped {
    /// Diffuse reflectance.
    pub kd: [f32; 3],
    /// Diffuse texture, replacing `kd`.
    pub texture: Option<PathBuf>,
    /// Specular reflectance (Ashikhmin-Shirley; zero: Lambertian).
    pub ks: [f32; 3],
    /// Ashikhmin-Shirley exponents.
    pub nu: f32,
    /// Along the other tangent.
    pub nv: f32,
    /// Shapes with this material are not rendered (pbrt's `interface`, a medium boundary).
    pub invisible: bool,
    /// The surface model (dielectrics and conductors; the standard one reads the above).
    pub surface: Surface,
}

impl Mapped {
    /// pbrt's default material: diffuse, reflectance 0.5.
    pub fn default_diffuse() -> Mapped {
        Mapped {
            kd: [0.5; 3],
            texture: None,
            ks: [0.0; 3],
            nu: 1.0,
            nv: 1.0,
            invisible: false,
            surface: Surface::Standard,
        }
    }
}

/// A texture as the materials can use it.
#[derive(Clone, Debug, PartialEq)]
pub enum TextureValue {
    /// An image file outcore reads (PNG or JPEG).
    Image(PathBuf),
    /// A constant colour.
    Constant([f32; 3]),
}

/// Reads a `Texture` directive's class and parameters. `Err(kind)`: a texture class or
/// image format outcore does not read, for the importer to warn about (it then uses grey).
pub fn texture(
    class: &str,
    p: &Params,
    dir: &Path,
) -> Result<Result<TextureValue, String>, String> {
    match class {
        "imagemap" => {
            let Some(file) = p.string("filename")? else {
                return Err("imagemap without a filename".into());
            };
            let path = dir.join(file);
            let ext = path
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase);
            if !matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg")) {
                return Ok(Err(format!(
                    "imagemap of a {} file (PNG and JPEG are read)",
                    ext.unwrap_or_default()
                )));
            }
            Ok(Ok(TextureValue::Image(path)))
        }
        "constant" => match p.spectrum("value")? {
            Some(Spectrum::Rgb(c)) => Ok(Ok(TextureValue::Constant(c))),
            _ => Ok(Ok(TextureValue::Constant([1.0; 3]))),
        },
        other => Ok(Err(format!("texture class {other:?}"))),
    }
}

/// Roughness to an Ashikhmin-Shirley exponent, through the microfacet alpha (pbrt remaps
/// roughness to alpha = sqrt(roughness) unless `remaproughness` is false), with the
/// Blinn-Phong equivalence n = 2 / alpha^2 - 2, capped where the lobe is a mirror in effect.
fn exponent(roughness: f32, remap: bool) -> f32 {
    let alpha = if remap {
        roughness.max(0.0).sqrt()
    } else {
        roughness.max(0.0)
    };
    (2.0 / (alpha * alpha).max(1e-6) - 2.0).clamp(1.0, 10_000.0)
}

/// Normal-incidence Fresnel reflectance of a conductor of index `eta` + i `k`.
fn conductor_f0(eta: [f32; 3], k: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|c| {
        let (n, k) = (eta[c], k[c]);
        ((n - 1.0).powi(2) + k * k) / ((n + 1.0).powi(2) + k * k)
    })
}

/// The index of refraction of pbrt's named glass spectra at the d line (587.6 nm): outcore
/// renders in RGB, without dispersion.
fn named_glass(name: &str) -> Option<f32> {
    Some(match name {
        "glass-BK7" => 1.5168,
        "glass-BAF10" => 1.6700,
        "glass-FK51A" => 1.4866,
        "glass-LASF9" => 1.8503,
        "glass-F5" => 1.6034,
        _ => return None,
    })
}

/// Red, green and blue (650, 550, 450 nm) values of pbrt's named metal spectra.
fn named_metal(name: &str) -> Option<[f32; 3]> {
    Some(match name {
        "metal-Cu-eta" => [0.27, 0.68, 1.22],
        "metal-Cu-k" => [3.61, 2.63, 2.29],
        "metal-Au-eta" => [0.16, 0.42, 1.37],
        "metal-Au-k" => [3.48, 2.35, 1.77],
        "metal-Ag-eta" => [0.15, 0.12, 0.14],
        "metal-Ag-k" => [4.28, 3.35, 2.48],
        "metal-Al-eta" => [1.50, 0.96, 0.62],
        "metal-Al-k" => [7.63, 6.58, 5.40],
        "metal-CuZn-eta" => [0.44, 0.71, 1.35],
        "metal-CuZn-k" => [3.68, 2.60, 2.06],
        "metal-MgO-eta" => [1.73, 1.74, 1.75],
        "metal-MgO-k" => [0.0, 0.0, 0.0],
        "metal-TiO2-eta" => [2.87, 2.99, 3.28],
        "metal-TiO2-k" => [0.0, 0.0, 0.01],
        _ => return None,
    })
}

/// A spectrum parameter as RGB: `Ok(None)` where it is absent, `Err` naming what cannot be
/// read as RGB (the importer warns and uses `fallback`).
fn rgb(p: &Params, name: &str) -> Result<Option<Result<[f32; 3], String>>, String> {
    Ok(match p.spectrum(name)? {
        None => None,
        Some(Spectrum::Rgb(c)) => Some(Ok(c)),
        Some(Spectrum::Blackbody(t)) => Some(Ok(blackbody_rgb(t))),
        Some(Spectrum::Other(s)) => Some(named_metal(&s).ok_or(format!("spectrum {s:?}"))),
        Some(Spectrum::Texture(t)) => Some(Err(format!("texture {t:?} for {name:?}"))),
    })
}

/// A colour-or-texture parameter: the texture's value where it names one.
fn reflectance(
    p: &Params,
    name: &str,
    default: [f32; 3],
    textures: &dyn Fn(&str) -> Option<TextureValue>,
    notes: &mut Vec<String>,
) -> Result<([f32; 3], Option<PathBuf>), String> {
    match p.spectrum(name)? {
        Some(Spectrum::Texture(t)) => match textures(&t) {
            Some(TextureValue::Image(path)) => Ok((default, Some(path))),
            Some(TextureValue::Constant(c)) => Ok((c, None)),
            None => {
                notes.push(format!(
                    "texture {t:?} is not defined or not read: grey used"
                ));
                Ok(([0.5; 3], None))
            }
        },
        _ => match rgb(p, name)? {
            None => Ok((default, None)),
            Some(Ok(c)) => Ok((c, None)),
            Some(Err(what)) => {
                notes.push(format!("{what}: the default used"));
                Ok((default, None))
            }
        },
    }
}

/// Maps a material of pbrt-v4 type `ty`. Returns the material and what the mapping changed
/// (empty where outcore renders it as pbrt does), for the importer's warnings.
pub fn material(
    ty: &str,
    p: &Params,
    textures: &dyn Fn(&str) -> Option<TextureValue>,
) -> Result<(Mapped, Vec<String>), String> {
    let mut notes = Vec::new();
    let mut m = Mapped::default_diffuse();
    let remap = p.bool("remaproughness", true)?;
    let roughness = |p: &Params, prefix: &str| -> Result<(f32, f32), String> {
        let r = p.float(&format!("{prefix}roughness"), 0.0)?;
        let u = p.float(&format!("{prefix}uroughness"), r)?;
        let v = p.float(&format!("{prefix}vroughness"), r)?;
        Ok((u, v))
    };
    let rough = |p: &Params, prefix: &str| -> Result<(f32, f32), String> {
        let (u, v) = roughness(p, prefix)?;
        Ok((exponent(u, remap), exponent(v, remap)))
    };
    // pbrt's GGX alpha of a roughness.
    let alpha = |r: f32| {
        if remap {
            roughness_to_alpha(r)
        } else {
            r.max(0.0)
        }
    };
    match ty {
        "diffuse" => {
            (m.kd, m.texture) = reflectance(p, "reflectance", [0.5; 3], textures, &mut notes)?;
        }
        "coateddiffuse" => {
            (m.kd, m.texture) = reflectance(p, "reflectance", [0.5; 3], textures, &mut notes)?;
            // The coating's Fresnel reflectance at normal incidence for eta 1.5.
            m.ks = [0.04; 3];
            (m.nu, m.nv) = rough(p, "")?;
            notes.push(
                "approximated by Ashikhmin-Shirley: the coat's gloss over the diffuse base".into(),
            );
        }
        "conductor" => {
            let (eta, k) = match rgb(p, "reflectance")? {
                // pbrt-v4's artist-friendly conductor: eta 1 and the k whose normal-incidence
                // reflectance is the given one.
                Some(Ok(r)) => (
                    [1.0; 3],
                    r.map(|r| {
                        2.0 * r.clamp(0.0, 0.9999).sqrt() / (1.0 - r.clamp(0.0, 0.9999)).sqrt()
                    }),
                ),
                _ => {
                    let eta = rgb(p, "eta")?.unwrap_or(Ok([0.27, 0.68, 1.22]));
                    let k = rgb(p, "k")?.unwrap_or(Ok([3.61, 2.63, 2.29]));
                    match (eta, k) {
                        (Ok(eta), Ok(k)) => (eta, k),
                        (Err(w), _) | (_, Err(w)) => {
                            notes.push(format!("{w}: copper used"));
                            ([0.27, 0.68, 1.22], [3.61, 2.63, 2.29])
                        }
                    }
                }
            };
            let (u, v) = roughness(p, "")?;
            m.kd = [0.0; 3];
            m.surface = Surface::Conductor {
                eta,
                k,
                alpha_x: alpha(u),
                alpha_y: alpha(v),
            };
        }
        "coatedconductor" => {
            let prefix = "conductor.";
            m.kd = [0.0; 3];
            m.ks = match rgb(p, "reflectance")? {
                Some(Ok(c)) => c,
                _ => {
                    let eta = rgb(p, &format!("{prefix}eta"))?.unwrap_or(Ok([0.27, 0.68, 1.22]));
                    let k = rgb(p, &format!("{prefix}k"))?.unwrap_or(Ok([3.61, 2.63, 2.29]));
                    match (eta, k) {
                        (Ok(eta), Ok(k)) => conductor_f0(eta, k),
                        (Err(w), _) | (_, Err(w)) => {
                            notes.push(format!("{w}: copper used"));
                            conductor_f0([0.27, 0.68, 1.22], [3.61, 2.63, 2.29])
                        }
                    }
                }
            };
            (m.nu, m.nv) = rough(p, prefix)?;
            notes.push(
                "approximated by Ashikhmin-Shirley with the metal's normal-incidence reflectance"
                    .into(),
            );
        }
        "dielectric" | "thindielectric" => {
            let ior = match p.spectrum("eta")? {
                None => 1.5,
                Some(Spectrum::Rgb(c)) => c[0],
                Some(Spectrum::Other(name)) => named_glass(&name).unwrap_or_else(|| {
                    notes.push(format!("spectrum {name:?} for \"eta\": 1.5 used"));
                    1.5
                }),
                Some(_) => {
                    notes.push("an \"eta\" that is not a number or a named glass: 1.5 used".into());
                    1.5
                }
            };
            if !(ior.is_finite() && ior > 0.0) {
                return Err(format!("\"eta\" is {ior}; it must be above 0"));
            }
            let (u, v) = if ty == "dielectric" {
                roughness(p, "")?
            } else {
                (0.0, 0.0)
            };
            m.kd = [0.0; 3];
            m.surface = Surface::Dielectric {
                ior,
                alpha_x: alpha(u),
                alpha_y: alpha(v),
                thin: ty == "thindielectric",
            };
        }
        "diffusetransmission" => {
            (m.kd, m.texture) = reflectance(p, "reflectance", [0.25; 3], textures, &mut notes)?;
            notes.push("no transmission yet: its reflectance rendered as diffuse".into());
        }
        "interface" => {
            m.invisible = true;
            notes.push("no participating media: the interface's shapes are left out".into());
        }
        "mix" | "measured" | "subsurface" | "hair" => {
            notes.push("not supported yet: rendered as pbrt's default diffuse".into());
        }
        other => return Err(format!("unknown material type {other:?}")),
    }
    Ok((m, notes))
}

/// An area light's emitted radiance and sidedness (`AreaLightSource "diffuse"`): `L`
/// (default: the colour space's white, RGB 1) times `scale`. Returns what the mapping
/// changed, as for [`material`].
pub fn area_light(ty: &str, p: &Params) -> Result<([f32; 3], bool, Vec<String>), String> {
    if ty != "diffuse" {
        return Err(format!("unknown area light type {ty:?}"));
    }
    let mut notes = Vec::new();
    let l = radiance_l(p, &mut notes)?;
    let scale = p.float("scale", 1.0)?;
    if p.float("power", 0.0)? > 0.0 {
        notes.push("\"power\" is not applied: L and scale are".into());
    }
    if p.string("filename")?.is_some() {
        notes.push("emission images are not read: L used".into());
    }
    let two_sided = p.bool("twosided", false)?;
    if two_sided {
        notes.push("two-sided emitters emit on their front side only".into());
    }
    Ok((l.map(|c| c * scale), two_sided, notes))
}

/// A light's `L`: RGB or a blackbody, the colour space's white (RGB 1) where absent or not
/// readable (noted).
fn radiance_l(p: &Params, notes: &mut Vec<String>) -> Result<[f32; 3], String> {
    Ok(match rgb(p, "L")? {
        None => [1.0; 3],
        Some(Ok(c)) => c,
        Some(Err(what)) => {
            notes.push(format!("{what}: white used"));
            [1.0; 3]
        }
    })
}

/// A `point`, `spot` or `distant` light under the transform `ctm`, in world space, with
/// what the mapping changed: `I` (or a distant light's `L`) times `scale`, at `from`,
/// pointing at `to` (a spotlight's `coneangle` and `conedelta`, pbrt's smoothstep falloff;
/// a distant light's light travelling from `from` to `to`).
pub fn punctual_light(
    ty: &str,
    p: &Params,
    ctm: &glam::DMat4,
) -> Result<(pt_common::lights::LightSource, Vec<String>), String> {
    use pt_common::lights::LightSource;
    let mut notes = Vec::new();
    let point = |name: &str, default: [f64; 3]| -> Result<glam::DVec3, String> {
        match p.nums(name)? {
            None => Ok(glam::DVec3::from(default)),
            Some([x, y, z]) => Ok(glam::DVec3::new(*x, *y, *z)),
            Some(v) => Err(format!("{name:?} takes three numbers, not {}", v.len())),
        }
    };
    let from = point("from", [0.0; 3])?;
    let to = point("to", [0.0, 0.0, 1.0])?;
    let scale = p.float("scale", 1.0)?;
    let emitted = |name: &str, notes: &mut Vec<String>| -> Result<[f32; 3], String> {
        Ok(match rgb(p, name)? {
            None => [1.0; 3],
            Some(Ok(c)) => c,
            Some(Err(what)) => {
                notes.push(format!("{what}: white used"));
                [1.0; 3]
            }
        }
        .map(|c| c * scale))
    };
    if p.float("power", 0.0)? > 0.0 {
        notes.push("\"power\" is not applied: I (or L) and scale are".into());
    }
    let unit = |v: glam::DVec3| -> Result<[f32; 3], String> {
        let v = v.normalize_or_zero();
        if v == glam::DVec3::ZERO || !v.is_finite() {
            return Err("\"from\" and \"to\" must differ (after the transform)".into());
        }
        Ok(v.as_vec3().to_array())
    };
    let position = ctm.transform_point3(from).as_vec3().to_array();
    let light = match ty {
        "point" => LightSource::Point {
            position,
            intensity: emitted("I", &mut notes)?,
        },
        "spot" => {
            let cone = p.float("coneangle", 30.0)?;
            let delta = p.float("conedelta", 5.0)?;
            LightSource::Spot {
                position,
                axis: unit(ctm.transform_vector3(to - from))?,
                cos_start: (cone - delta).to_radians().cos(),
                cos_end: cone.to_radians().cos(),
                intensity: emitted("I", &mut notes)?,
            }
        }
        "distant" => {
            if p.float("illuminance", 0.0)? > 0.0 {
                notes.push("\"illuminance\" is not applied: L and scale are".into());
            }
            LightSource::Distant {
                towards: unit(ctm.transform_vector3(from - to))?,
                irradiance: emitted("L", &mut notes)?,
            }
        }
        other => return Err(format!("unknown light type {other:?}")),
    };
    Ok((light, notes))
}

/// An `infinite` light: a constant sky of `L` (default white, RGB 1) times `scale`, or the
/// equal-area image `filename` (relative to `dir`) times `scale` under the transform `ctm`,
/// with what the mapping changed.
pub fn infinite_light(
    p: &Params,
    dir: &Path,
    ctm: &glam::DMat4,
) -> Result<(crate::sky::SkySource, Vec<String>), String> {
    let mut notes = Vec::new();
    if p.float("illuminance", 0.0)? > 0.0 {
        notes.push("\"illuminance\" is not applied: L and scale are".into());
    }
    let scale = p.float("scale", 1.0)?;
    if let Some(file) = p.string("filename")? {
        if p.spectrum("L")?.is_some() {
            return Err("an infinite light takes L or filename, not both".into());
        }
        let world_from_light = glam::DMat3::from_mat4(*ctm);
        if world_from_light.determinant().abs() < 1e-12 {
            return Err("the infinite light's transform is singular".into());
        }
        let light_from_world = world_from_light.inverse().as_mat3();
        return Ok((
            crate::sky::SkySource::EqualArea {
                file: dir.join(file),
                scale: [scale; 3],
                light_from_world: light_from_world.to_cols_array_2d(),
            },
            notes,
        ));
    }
    let l = radiance_l(p, &mut notes)?;
    Ok((crate::sky::SkySource::Constant(l.map(|c| c * scale)), notes))
}

/// The linear sRGB colour of a blackbody at `kelvin`, of luminance 1 (pbrt-v4 normalizes a
/// blackbody emitter's luminance), through a fit of the CIE 1931 matching functions
/// (Wyman, Sloan and Shirley 2013).
pub fn blackbody_rgb(kelvin: f32) -> [f32; 3] {
    let g = |l: f64, mu: f64, s1: f64, s2: f64| {
        let t = (l - mu) / if l < mu { s1 } else { s2 };
        (-0.5 * t * t).exp()
    };
    let (mut x, mut y, mut z) = (0.0, 0.0, 0.0);
    for nm in 360..=830 {
        let l = nm as f64;
        let m = l * 1e-9;
        let planck = 1.0 / (m.powi(5) * ((1.438_777e-2 / (m * kelvin as f64)).exp() - 1.0));
        x += planck
            * (1.056 * g(l, 599.8, 37.9, 31.0) + 0.362 * g(l, 442.0, 16.0, 26.7)
                - 0.065 * g(l, 501.1, 20.4, 26.2));
        y += planck * (0.821 * g(l, 568.8, 46.9, 40.5) + 0.286 * g(l, 530.9, 16.3, 31.1));
        z += planck * (1.217 * g(l, 437.0, 11.8, 36.0) + 0.681 * g(l, 459.0, 26.0, 13.8));
    }
    let (x, z) = (x / y, z / y);
    let y = 1.0;
    [
        3.2406 * x - 1.5372 * y - 0.4986 * z,
        -0.9689 * x + 1.8758 * y + 0.0415 * z,
        0.0557 * x - 0.2040 * y + 1.0570 * z,
    ]
    .map(|c: f64| c.max(0.0) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blackbodies_are_warm_to_cool_with_unit_luminance() {
        let lum = |c: [f32; 3]| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
        let warm = blackbody_rgb(2700.0);
        let d65 = blackbody_rgb(6504.0);
        assert!(warm[0] > warm[1] && warm[1] > warm[2], "{warm:?}");
        for c in d65 {
            assert!((c - 1.0).abs() < 0.12, "6504 K is near white: {d65:?}");
        }
        for c in [warm, d65] {
            assert!((lum(c) - 1.0).abs() < 0.05, "{c:?}");
        }
    }

    #[test]
    fn roughness_maps_to_sharper_lobes_as_it_falls() {
        assert!(exponent(0.0, true) >= 9_999.0);
        assert!(exponent(0.01, true) > exponent(0.1, true));
        assert!((exponent(0.5, false) - 6.0).abs() < 1e-4);
        let f0 = conductor_f0([0.27, 0.68, 1.22], [3.61, 2.63, 2.29]);
        assert!(
            f0[0] > f0[1] && f0[1] > f0[2] && f0[0] > 0.9,
            "copper is red: {f0:?}"
        );
    }
}
