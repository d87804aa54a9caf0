//! The environment as preprocessing stores it: a constant sky in the manifest, or an
//! equirectangular image (OpenEXR, Radiance HDR, or an sRGB PNG/JPEG) cut into tiles with
//! its sampling distribution, which goes into the light table ([`pt_common::sky`]). pbrt-v4's
//! environment images, square equal-area octahedral maps in the light's own frame, are
//! resampled into an equirectangular image in the scene's frame first.

use crate::PreprocessError;
use pt_common::lights::LightSource;
use pt_common::scene::{Environment, SkyImage};
use pt_common::sky;
use std::path::{Path, PathBuf};

/// Where the environment's light comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum SkySource {
    /// The same radiance (linear RGB) from every direction.
    Constant([f32; 3]),
    /// An equirectangular image, its texels times `scale`.
    Image {
        /// The image file.
        file: PathBuf,
        /// What every texel is multiplied by (linear RGB).
        scale: [f32; 3],
    },
    /// A square equal-area octahedral image (pbrt-v4's `infinite` light's `filename`),
    /// its texels times `scale`, seen through `light_from_world` (the inverse of the light's
    /// transform, columns of a 3x3 matrix).
    EqualArea {
        /// The image file.
        file: PathBuf,
        /// What every texel is multiplied by (linear RGB).
        scale: [f32; 3],
        /// Maps a direction in the scene to the image's frame.
        light_from_world: [[f32; 3]; 3],
    },
}

/// pbrt-v4's `EqualAreaSphereToSquare` (Clarberg's mapping): where unit direction `d` falls
/// in the square `[0, 1]^2`.
pub fn equal_area_sphere_to_square(d: glam::Vec3) -> [f32; 2] {
    let (x, y, z) = (d.x.abs(), d.y.abs(), d.z.abs());
    let r = (1.0 - z).max(0.0).sqrt();
    let (a, b) = (x.max(y), x.min(y));
    let b = if a == 0.0 { 0.0 } else { b / a };
    let mut phi = b.atan() * std::f32::consts::FRAC_2_PI;
    if x < y {
        phi = 1.0 - phi;
    }
    let mut v = phi * r;
    let mut u = r - v;
    if d.z < 0.0 {
        (u, v) = (1.0 - v, 1.0 - u);
    }
    [0.5 * (u.copysign(d.x) + 1.0), 0.5 * (v.copysign(d.y) + 1.0)]
}

/// An equal-area image (`n` x `n`) resampled into an equirectangular one of `2n` x `n`
/// texels in the scene's frame, each texel the equal-area texel its direction falls in
/// (pbrt-v4 looks its environment images up by the nearest texel).
fn equirect_of_equal_area(rgb: &[f32], n: u32, light_from_world: glam::Mat3) -> Vec<f32> {
    let (w, h) = (2 * n, n);
    let mut out = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            let uv = [(x as f32 + 0.5) / w as f32, y as f32 / (h - 1) as f32];
            let (d, _) = sky::uv_to_direction(uv);
            let st = equal_area_sphere_to_square((light_from_world * d).normalize_or_zero());
            let at = |t: f32| ((t * n as f32) as u32).min(n - 1) as usize;
            let o = (at(st[1]) * n as usize + at(st[0])) * 3;
            out.extend_from_slice(&rgb[o..o + 3]);
        }
    }
    out
}

/// The environment once stored: its manifest entry (the pick probability still to be
/// filled in from the light table), its light and its distribution block.
pub struct StoredSky {
    /// The manifest entry.
    pub environment: Environment,
    /// Its light for the light table (an image's; a constant sky is left to BSDF sampling).
    pub light: Option<LightSource>,
    /// The distribution for the light table (an image's).
    pub distribution: Option<Vec<u8>>,
}

/// An image's texels as linear RGB f32, row 0 at the top. High-dynamic-range files are
/// linear already; 8- and 16-bit ones are taken as sRGB-encoded.
fn read_image(file: &Path) -> Result<(Vec<f32>, u32, u32), PreprocessError> {
    let fail = |e: String| PreprocessError::new(file, e);
    let img = image::open(file).map_err(|e| {
        fail(match e {
            image::ImageError::IoError(e) => format!("cannot read environment image: {e}"),
            image::ImageError::Unsupported(_) => {
                "environment image: not an OpenEXR, Radiance HDR, PNG or JPEG file".into()
            }
            e => format!("environment image: {e}"),
        })
    })?;
    let linear = matches!(
        img.color(),
        image::ColorType::Rgb32F | image::ColorType::Rgba32F
    );
    let (w, h) = (img.width(), img.height());
    let mut rgb = img.into_rgb32f().into_raw();
    if !linear {
        for c in &mut rgb {
            *c = if *c <= 0.04045 {
                *c / 12.92
            } else {
                ((*c + 0.055) / 1.055).powf(2.4)
            };
        }
    }
    if let Some(i) = rgb.iter().position(|c| !(c.is_finite() && *c >= 0.0)) {
        let texel = i / 3;
        return Err(fail(format!(
            "environment image: texel ({}, {}) is {}, radiance must be finite and \
             non-negative",
            texel % w as usize,
            texel / w as usize,
            rgb[i]
        )));
    }
    if w < 2 || h < 2 {
        return Err(fail(format!(
            "environment image: {w} x {h} texels, it needs at least 2 x 2"
        )));
    }
    Ok((rgb, w, h))
}

/// Stores the environment: a constant sky as it is; an image as tiles of `tile_px` texels
/// (written through `add_tile`, which returns each tile's chunk id) with its distribution.
pub fn store(
    source: &SkySource,
    tile_px: u32,
    mut add_tile: impl FnMut(&[u8]) -> Result<u32, PreprocessError>,
) -> Result<StoredSky, PreprocessError> {
    match source {
        SkySource::Constant(radiance) => Ok(StoredSky {
            environment: Environment {
                radiance: *radiance,
                image: None,
                pick_pdf: 0.0,
            },
            light: None,
            distribution: None,
        }),
        SkySource::Image { file, scale } | SkySource::EqualArea { file, scale, .. } => {
            let (mut rgb, mut w, mut h) = read_image(file)?;
            if let SkySource::EqualArea {
                light_from_world, ..
            } = source
            {
                if w != h {
                    return Err(PreprocessError::new(
                        file,
                        format!(
                            "environment image: pbrt-v4 reads square equal-area images, this \
                             one is {w} x {h}"
                        ),
                    ));
                }
                let m = glam::Mat3::from_cols_array_2d(light_from_world);
                (rgb, w, h) = (equirect_of_equal_area(&rgb, w, m), 2 * w, h);
            }
            let grid = sky::grid_for(w, h);
            let cells = sky::cell_weights(&rgb, w, h, grid);
            let mut first_chunk = None;
            for tile in sky::encode_tiles(&rgb, w, h, tile_px, grid, &cells) {
                let id = add_tile(&tile)?;
                first_chunk.get_or_insert(id);
            }
            let mean_luminance = mean_luminance(&rgb, w, h);
            let image = SkyImage {
                tiles: pt_common::scene::Texture {
                    name: file
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                    width: w,
                    height: h,
                    tile_px,
                    tiles_x: w.div_ceil(tile_px),
                    tiles_y: h.div_ceil(tile_px),
                    first_chunk: first_chunk.expect("an image has a tile"),
                },
                grid: [grid.0, grid.1],
                weight_sum: cells.iter().map(|&c| c as f64).sum::<f64>() as f32,
            };
            Ok(StoredSky {
                environment: Environment {
                    radiance: *scale,
                    image: Some(image),
                    pick_pdf: 0.0,
                },
                light: Some(LightSource::Environment {
                    scale: *scale,
                    mean_luminance,
                }),
                distribution: Some(sky::encode_distribution(grid, &cells)),
            })
        }
    }
}

/// The image's mean luminance over the sphere: rows (pole to pole) weighted by the sine of
/// their polar angle.
fn mean_luminance(rgb: &[f32], w: u32, h: u32) -> f32 {
    let (mut sum, mut weight) = (0f64, 0f64);
    for y in 0..h as usize {
        let s = (y as f64 / (h - 1) as f64 * std::f64::consts::PI).sin();
        let row: f64 = rgb[y * w as usize * 3..(y + 1) * w as usize * 3]
            .chunks_exact(3)
            .map(|c| 0.2126 * c[0] as f64 + 0.7152 * c[1] as f64 + 0.0722 * c[2] as f64)
            .sum();
        sum += s * row;
        weight += s * w as f64;
    }
    (sum / weight.max(1e-30)) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// pbrt-v4's `EqualAreaSquareToSphere`, the inverse mapping, as pbrt writes it.
    fn square_to_sphere(p: [f32; 2]) -> glam::Vec3 {
        let (u, v) = (2.0 * p[0] - 1.0, 2.0 * p[1] - 1.0);
        let (up, vp) = (u.abs(), v.abs());
        let signed = 1.0 - (up + vp);
        let r = 1.0 - signed.abs();
        let phi = if r == 0.0 { 1.0 } else { (vp - up) / r + 1.0 } * std::f32::consts::FRAC_PI_4;
        let z = (1.0 - r * r).copysign(signed);
        let s = r * (2.0 - r * r).max(0.0).sqrt();
        glam::Vec3::new(phi.cos().copysign(u) * s, phi.sin().copysign(v) * s, z)
    }

    #[test]
    fn equal_area_images_resample_into_the_scene_s_frame() {
        // The forward mapping inverts pbrt's inverse one.
        for i in 0..2000 {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / 2000.0;
            let phi = i as f32 * 2.399_963;
            let r = (1.0 - z * z).sqrt();
            let d = glam::Vec3::new(r * phi.cos(), r * phi.sin(), z);
            let back = square_to_sphere(equal_area_sphere_to_square(d));
            assert!((back - d).length() < 1e-4, "{d} came back as {back}");
        }
        // An image of a smooth function of the light-frame direction, resampled under a
        // quarter turn about x, reads that function of the turned scene direction.
        let n = 64u32;
        let f = |d: glam::Vec3| 1.0 + d.x + 0.5 * d.z;
        let mut img = Vec::new();
        for y in 0..n {
            for x in 0..n {
                let d =
                    square_to_sphere([(x as f32 + 0.5) / n as f32, (y as f32 + 0.5) / n as f32]);
                img.extend([f(d); 3]);
            }
        }
        let world_from_light = glam::Mat3::from_rotation_x(std::f32::consts::FRAC_PI_2);
        let light_from_world = world_from_light.inverse();
        let out = equirect_of_equal_area(&img, n, light_from_world);
        let (w, h) = (2 * n, n);
        let mut worst = 0f32;
        for y in 0..h {
            for x in 0..w {
                let uv = [(x as f32 + 0.5) / w as f32, y as f32 / (h - 1) as f32];
                let (d, _) = sky::uv_to_direction(uv);
                let want = f(light_from_world * d);
                worst = worst.max((out[((y * w + x) * 3) as usize] - want).abs());
            }
        }
        // Nearest texels of a 64 x 64 image: within a texel's worth of the function.
        assert!(worst < 0.12, "worst {worst}");
    }

    #[test]
    fn the_equal_area_mapping_covers_the_square_evenly() {
        // Corners of the octants and the poles land where pbrt-v4 puts them.
        let at = |d: [f32; 3]| equal_area_sphere_to_square(glam::Vec3::from(d).normalize());
        assert_eq!(at([0.0, 0.0, 1.0]), [0.5, 0.5], "+z at the centre");
        let down = at([0.0, 0.0, -1.0]);
        assert!([0.0, 1.0].contains(&down[0]) && [0.0, 1.0].contains(&down[1]));
        let east = at([1.0, 0.0, 0.0]);
        assert!((east[0] - 1.0).abs() < 1e-6 && (east[1] - 0.5).abs() < 1e-6);
        // Equal area: uniform directions fill a grid of the square evenly.
        let n = 8;
        let mut counts = vec![0u32; n * n];
        let m = 64_000;
        for i in 0..m {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / m as f32;
            let phi = i as f32 * 2.399_963;
            let r = (1.0 - z * z).sqrt();
            let st = at([r * phi.cos(), r * phi.sin(), z]);
            let c = |t: f32| ((t * n as f32) as usize).min(n - 1);
            counts[c(st[1]) * n + c(st[0])] += 1;
        }
        let expected = m as f32 / (n * n) as f32;
        for c in counts {
            assert!(
                (c as f32 - expected).abs() < 0.1 * expected,
                "{c} of {expected}"
            );
        }
    }

    #[test]
    fn images_are_stored_as_tiles_and_bad_ones_are_refused() {
        let scratch = crate::testing::dir("sky-store");
        let dir = &scratch.0;
        let (w, h) = (20u32, 10u32);
        let mut img = image::Rgb32FImage::new(w, h);
        for (x, y, p) in img.enumerate_pixels_mut() {
            *p = image::Rgb([x as f32 * 0.1, y as f32 * 0.2, 1.0]);
        }
        let file = dir.join("sky.exr");
        img.save(&file).unwrap();
        let mut tiles = Vec::new();
        let stored = store(
            &SkySource::Image {
                file: file.clone(),
                scale: [2.0; 3],
            },
            8,
            |t| {
                tiles.push(t.to_vec());
                Ok(tiles.len() as u32 + 4)
            },
        )
        .unwrap();
        let image = stored.environment.image.clone().unwrap();
        let t = &image.tiles;
        assert_eq!((t.width, t.height, t.first_chunk), (20, 10, 5));
        assert_eq!(tiles.len(), 3 * 2);
        // A texel centre reads back exactly, unscaled (the scale is applied when shading).
        let uv = [(3.0 + 0.5) / w as f32, 7.0 / (h - 1) as f32];
        let at = sky::locate(&image, uv);
        let l = sky::SkyTile::parse(&tiles[at.tile as usize])
            .unwrap()
            .radiance(&at)
            .unwrap();
        assert!((l[0] - 0.3).abs() < 1e-6 && (l[1] - 1.4).abs() < 1e-6 && l[2] == 1.0);
        let Some(LightSource::Environment { mean_luminance, .. }) = stored.light else {
            panic!("an environment light");
        };
        assert!(mean_luminance > 0.0);
        assert!(stored.distribution.is_some());

        let mut bad = image::Rgb32FImage::new(4, 4);
        bad.put_pixel(1, 2, image::Rgb([f32::NAN, 0.0, 0.0]));
        let bad_file = dir.join("bad.exr");
        bad.save(&bad_file).unwrap();
        let source = |file: &Path| SkySource::Image {
            file: file.to_path_buf(),
            scale: [1.0; 3],
        };
        let err = store(&source(&bad_file), 8, |_| Ok(0)).err().unwrap();
        assert!(
            err.to_string().contains("bad.exr") && err.to_string().contains("texel (1, 2)"),
            "{err}"
        );
        let missing = store(&source(&dir.join("none.hdr")), 8, |_| Ok(0))
            .err()
            .unwrap();
        assert!(missing.to_string().contains("none.hdr"), "{missing}");
        std::fs::write(dir.join("text.exr"), "not an image").unwrap();
        let garbage = store(&source(&dir.join("text.exr")), 8, |_| Ok(0))
            .err()
            .unwrap();
        assert!(garbage.to_string().contains("text.exr"), "{garbage}");
    }
}
