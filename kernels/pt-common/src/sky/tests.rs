use super::*;
use crate::rng::{uniform, Purpose, Sampler};
use crate::testing::{chi2, chi2_critical};

/// A sky of a smooth gradient, a bright spot and a black band, `w` x `h`.
fn test_sky(w: u32, h: u32) -> Vec<f32> {
    let mut rgb = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let (u, v) = ((x as f32 + 0.5) / w as f32, (y as f32 + 0.5) / h as f32);
            let spot = if (u - 0.3).abs() < 0.04 && (v - 0.3).abs() < 0.05 {
                50.0
            } else {
                0.0
            };
            let black = (0.6..0.7).contains(&v);
            let base = if black { 0.0 } else { 0.2 + u * (1.0 - v) };
            rgb.extend([base + spot, 0.5 * base + spot, 0.1 * base]);
        }
    }
    rgb
}

fn image(w: u32, h: u32, tile_px: u32, grid: (u32, u32), sum: f32) -> SkyImage {
    SkyImage {
        tiles: crate::scene::Texture {
            name: "test".into(),
            width: w,
            height: h,
            tile_px,
            tiles_x: w.div_ceil(tile_px),
            tiles_y: h.div_ceil(tile_px),
            first_chunk: 0,
        },
        grid: [grid.0, grid.1],
        weight_sum: sum,
    }
}

fn rand(i: u32, p: Purpose) -> f32 {
    uniform(Sampler::independent(11), i, 0, 0, p)
}

#[test]
fn directions_map_as_mitsuba_maps_them() {
    let uv = |d: Vec3| direction_to_uv(d.normalize());
    assert!((uv(Vec3::NEG_Z)[0]).abs() < 1e-6, "u = 0 looks along -z");
    assert!((uv(Vec3::X)[0] - 0.25).abs() < 1e-6, "u = 1/4 along +x");
    assert!((uv(Vec3::Z)[0] - 0.5).abs() < 1e-6);
    assert!(uv(Vec3::Y)[1].abs() < 1e-6, "row 0 looks up");
    assert!((uv(Vec3::NEG_Y)[1] - 1.0).abs() < 1e-6);
    for i in 0..1000 {
        let t = [rand(i, Purpose::LightU), rand(i, Purpose::LightV)];
        let (d, s) = uv_to_direction(t);
        assert!((d.length() - 1.0).abs() < 1e-5);
        assert!((s - (1.0 - d.y * d.y).max(0.0).sqrt()).abs() < 1e-4);
        let back = direction_to_uv(d);
        let du = (back[0] - t[0]).abs();
        assert!(
            du.min(1.0 - du) < 1e-4 && (back[1] - t[1]).abs() < 1e-4,
            "{t:?}"
        );
    }
}

#[test]
fn tiled_lookups_match_the_whole_image_and_carry_their_cells() {
    let (w, h) = (37u32, 19u32);
    let rgb = test_sky(w, h);
    for grid in [(37, 19), (16, 8), (5, 3)] {
        let cells = cell_weights(&rgb, w, h, grid);
        let tiles = encode_tiles(&rgb, w, h, 8, grid, &cells);
        let whole = encode_tiles(&rgb, w, h, 64, grid, &cells);
        let (sky, sky1) = (image(w, h, 8, grid, 1.0), image(w, h, 64, grid, 1.0));
        assert_eq!(tiles.len() as u32, sky.tiles.tiles_x * sky.tiles.tiles_y);
        for i in 0..4000 {
            let mut uv = [rand(i, Purpose::BsdfU), rand(i, Purpose::BsdfV)];
            // The seams and the poles too.
            match i % 10 {
                0 => uv[0] = 0.0,
                1 => uv[0] = 1.0 - f32::EPSILON,
                2 => uv[1] = 0.0,
                3 => uv[1] = 1.0,
                _ => {}
            }
            let (a, b) = (locate(&sky, uv), locate(&sky1, uv));
            let ta = SkyTile::parse(&tiles[a.tile as usize]).unwrap();
            let tb = SkyTile::parse(&whole[0]).unwrap();
            assert_eq!(ta.radiance(&a).unwrap(), tb.radiance(&b).unwrap(), "{uv:?}");
            let cell = cell_of(grid, uv);
            let weight = cells[(cell.1 * grid.0 + cell.0) as usize];
            assert_eq!(ta.cell_weight(cell).unwrap(), weight, "{uv:?} {grid:?}");
        }
    }
}

#[test]
fn the_density_is_positive_wherever_the_sky_shines() {
    let (w, h) = (40u32, 20u32);
    let rgb = test_sky(w, h);
    for grid in [(40, 20), (13, 7)] {
        let cells = cell_weights(&rgb, w, h, grid);
        let sum: f32 = cells.iter().sum();
        let block = encode_distribution(grid, &cells);
        let words: &[f32] = bytemuck::cast_slice(&block);
        let (dist, used) = SkyDistribution::parse(words).unwrap();
        assert_eq!(used, words.len());
        let sky = image(w, h, 16, grid, sum);
        let tiles = encode_tiles(&rgb, w, h, 16, grid, &cells);
        for i in 0..20_000 {
            let uv = [rand(i, Purpose::BsdfU), rand(i, Purpose::BsdfV)];
            let at = locate(&sky, uv);
            let l = SkyTile::parse(&tiles[at.tile as usize])
                .unwrap()
                .radiance(&at)
                .unwrap();
            if l.iter().any(|&c| c > 0.0) {
                assert!(
                    dist.pdf_uv(uv) > 0.0,
                    "{uv:?} shines {l:?} but has no density"
                );
            }
        }
    }
}

#[test]
fn samples_follow_the_density_over_the_sphere() {
    let (w, h) = (48u32, 24u32);
    let rgb = test_sky(w, h);
    let grid = (12, 6);
    let cells = cell_weights(&rgb, w, h, grid);
    let block = encode_distribution(grid, &cells);
    let (dist, _) = SkyDistribution::parse(bytemuck::cast_slice(&block)).unwrap();
    // Chi-square over the cells, against each cell's weight.
    let n = 300_000;
    let mut counts = vec![0f64; cells.len()];
    for i in 0..n {
        let (uv, pdf) = dist.sample([rand(i, Purpose::LightU), rand(i, Purpose::LightV)]);
        assert!((0.0..=1.0).contains(&uv[0]) && (0.0..=1.0).contains(&uv[1]));
        assert!(pdf > 0.0);
        let (cx, cy) = cell_of(grid, uv);
        counts[(cy * grid.0 + cx) as usize] += 1.0;
        assert!((dist.pdf_uv(uv) - pdf).abs() <= 1e-4 * pdf, "{uv:?}");
    }
    let sum: f64 = cells.iter().map(|&c| c as f64).sum();
    let expected: Vec<f64> = cells.iter().map(|&c| c as f64 / sum * n as f64).collect();
    let (c, dof) = chi2(&counts, &expected);
    assert!(c < chi2_critical(dof), "chi2 {c} with {dof} dof");
    // The solid-angle density integrates to one over the sphere: its mean over uniform
    // directions is 1 / 4 pi.
    let m = 400_000;
    let mut acc = 0.0f64;
    for i in 0..m {
        let z = 1.0 - 2.0 * rand(i, Purpose::BsdfU);
        let phi = 2.0 * PI * rand(i, Purpose::BsdfV);
        let r = (1.0 - z * z).max(0.0).sqrt();
        let d = Vec3::new(r * phi.cos(), z, r * phi.sin());
        let uv = direction_to_uv(d);
        let (_, sin_theta) = uv_to_direction(uv);
        acc += solid_angle_pdf(dist.pdf_uv(uv), sin_theta) as f64;
    }
    let integral = acc / m as f64 * 4.0 * std::f64::consts::PI;
    assert!((integral - 1.0).abs() < 0.02, "integral {integral}");
}

#[test]
fn bad_payloads_are_refused() {
    let rgb = test_sky(8, 4);
    let cells = cell_weights(&rgb, 8, 4, (8, 4));
    let tiles = encode_tiles(&rgb, 8, 4, 8, (8, 4), &cells);
    assert!(SkyTile::parse(&tiles[0][..100]).is_err());
    let mut wrong = tiles[0].clone();
    wrong[0] ^= 1;
    assert!(SkyTile::parse(&wrong).is_err());
    let block = encode_distribution((8, 4), &cells);
    let words: &[f32] = bytemuck::cast_slice(&block);
    assert!(SkyDistribution::parse(&words[..words.len() - 1]).is_err());
}

#[test]
fn cell_weights_are_the_mean_bilinear_luminance_over_the_cell() {
    let (w, h) = (24u32, 12u32);
    let rgb = test_sky(w, h);
    let grid = (10, 5);
    let cells = cell_weights(&rgb, w, h, grid);
    let tiles = encode_tiles(&rgb, w, h, 64, grid, &cells);
    let sky = image(w, h, 64, grid, 1.0);
    let tile = SkyTile::parse(&tiles[0]).unwrap();
    let lum = |c: [f32; 3]| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
    for (cx, cy) in [(0, 0), (3, 1), (9, 2), (5, 4), (2, 3)] {
        let n = 40;
        let mut sum = 0.0f64;
        for i in 0..n {
            for j in 0..n {
                let uv = [
                    (cx as f32 + (i as f32 + 0.5) / n as f32) / grid.0 as f32,
                    (cy as f32 + (j as f32 + 0.5) / n as f32) / grid.1 as f32,
                ];
                sum += lum(tile.radiance(&locate(&sky, uv)).unwrap()) as f64;
            }
        }
        let mean = sum / (n * n) as f64;
        let sin_theta = ((cy as f64 + 0.5) / grid.1 as f64 * std::f64::consts::PI).sin();
        let weight = cells[(cy * grid.0 + cx) as usize] as f64;
        assert!(
            (weight - mean * sin_theta).abs() <= 2e-3 * (mean * sin_theta),
            "cell ({cx}, {cy}): weight {weight}, mean {}",
            mean * sin_theta
        );
    }
}
