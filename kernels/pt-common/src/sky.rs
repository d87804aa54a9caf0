//! The environment image: an equirectangular (latitude-longitude) map of the radiance that
//! arrives from beyond the scene, stored as tiles like textures so that a large sky need not
//! be resident, and the piecewise-constant 2D distribution that light sampling draws its
//! directions from.
//!
//! Directions map to image coordinates as Mitsuba 3's `envmap` does, with +y up: `u =
//! atan2(d.x, -d.z) / 2 pi` (wrapped into `[0, 1)`, so the image's left edge looks along
//! -z and a quarter of the way across along +x) and `v = acos(d.y) / pi`. Columns sit at
//! texel centres (`u = (x + 0.5) / width`), rows from pole to pole (`v = y / (height - 1)`:
//! row 0 looks straight up, the last row straight down), and lookups are bilinear.
//!
//! The distribution is a grid of `cells_x` x `cells_y` cells, uniform in `(u, v)`, each
//! weighted by the mean luminance of the bilinear radiance over it (exactly: the integral of
//! each texel's bilinear weight over the cell) times the sine of its centre's polar angle.
//! A mean of a continuous non-negative function is positive wherever the function is, so the
//! density is positive wherever the radiance is and the estimate stays unbiased for any
//! image. The grid lives in the light
//! table (sampling needs all of it); each tile also carries the weights of the cells its
//! lookups fall in, so the stage that reads a tile for a ray that escaped can weigh the ray
//! against light sampling without the table.
//!
//! Tile payload: a 48-byte [`SkyTileHeader`], `(w + 2) * (h + 2)` RGB f32 texels (a one-texel
//! apron, wrapped across the image's left and right edges and clamped at the poles), then
//! `cells_w * cells_h` f32 cell weights.

use crate::scene::SkyImage;
use crate::texture::Lookup;
use bytemuck::{Pod, Zeroable};
use glam::Vec3;
use std::f32::consts::PI;

/// Tile header magic.
pub const SKY_TILE_MAGIC: u32 = u32::from_le_bytes(*b"SKYT");

/// Header of a sky tile chunk.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct SkyTileHeader {
    /// [`SKY_TILE_MAGIC`].
    pub magic: u32,
    /// First texel column covered (without apron).
    pub x0: u32,
    /// First texel row covered (without apron).
    pub y0: u32,
    /// Columns covered (without apron).
    pub w: u32,
    /// Rows covered (without apron).
    pub h: u32,
    /// First distribution cell column whose weight the tile carries.
    pub cell_x0: u32,
    /// First distribution cell row whose weight the tile carries.
    pub cell_y0: u32,
    /// Cell columns carried.
    pub cells_w: u32,
    /// Cell rows carried.
    pub cells_h: u32,
    /// Reserved, zero.
    pub reserved: [u32; 3],
}

/// Image coordinates of a unit direction (see the module documentation).
#[inline]
pub fn direction_to_uv(d: Vec3) -> [f32; 2] {
    let u = d.x.atan2(-d.z) * (0.5 / PI);
    let u = if u < 0.0 { u + 1.0 } else { u };
    let v = d.y.clamp(-1.0, 1.0).acos() * (1.0 / PI);
    [u.min(1.0 - f32::EPSILON), v]
}

/// The unit direction at image coordinates `uv` and the sine of its polar angle.
#[inline]
pub fn uv_to_direction(uv: [f32; 2]) -> (Vec3, f32) {
    let (sin_phi, cos_phi) = (uv[0] * 2.0 * PI).sin_cos();
    let (sin_theta, cos_theta) = (uv[1] * PI).sin_cos();
    (
        Vec3::new(sin_theta * sin_phi, cos_theta, -sin_theta * cos_phi),
        sin_theta,
    )
}

/// The solid-angle density of a direction at `uv` drawn with density `pdf_uv` over the image.
#[inline]
pub fn solid_angle_pdf(pdf_uv: f32, sin_theta: f32) -> f32 {
    if sin_theta <= 0.0 {
        0.0
    } else {
        pdf_uv / (2.0 * PI * PI * sin_theta)
    }
}

/// The distribution cell that `uv` falls in.
#[inline]
pub fn cell_of(cells: (u32, u32), uv: [f32; 2]) -> (u32, u32) {
    let at = |t: f32, n: u32| ((t * n as f32) as u32).min(n - 1);
    (at(uv[0], cells.0), at(uv[1], cells.1))
}

/// Locates the bilinear lookup at `uv`: wrapped across the left and right edges, clamped at
/// the poles (the apron holds the copies).
pub fn locate(sky: &SkyImage, uv: [f32; 2]) -> Lookup {
    let t = &sky.tiles;
    let x = uv[0] * t.width as f32 - 0.5;
    let y = uv[1] * (t.height - 1) as f32;
    crate::texture::lookup_at(x, y, (t.width, t.height), t.tile_px, t.tiles_x)
}

/// A sky tile viewed in place.
pub struct SkyTile<'a> {
    header: &'a SkyTileHeader,
    texels: &'a [f32],
    cells: &'a [f32],
}

impl<'a> SkyTile<'a> {
    /// Views and checks a tile payload.
    pub fn parse(payload: &'a [u8]) -> Result<Self, String> {
        let head = payload.get(..48).ok_or("sky tile too short")?;
        let header: &SkyTileHeader =
            bytemuck::try_from_bytes(head).map_err(|e| format!("sky tile: {e}"))?;
        if header.magic != SKY_TILE_MAGIC {
            return Err("not a sky tile".into());
        }
        let texels = (header.w as usize + 2) * (header.h as usize + 2) * 3;
        let cells = header.cells_w as usize * header.cells_h as usize;
        let body: &[f32] =
            bytemuck::try_cast_slice(&payload[48..]).map_err(|e| format!("sky tile: {e}"))?;
        if body.len() != texels + cells {
            return Err("sky tile size does not match its header".into());
        }
        Ok(SkyTile {
            header,
            texels: &body[..texels],
            cells: &body[texels..],
        })
    }

    /// The bilinear radiance of a lookup that [`locate`] placed in this tile.
    pub fn radiance(&self, at: &Lookup) -> Result<[f32; 3], String> {
        let h = self.header;
        let pw = h.w as usize + 2;
        let size = (pw, h.h as usize + 2);
        crate::texture::bilinear_in_tile(at, (h.x0, h.y0), size, |x, y| {
            let o = (y * pw + x) * 3;
            [self.texels[o], self.texels[o + 1], self.texels[o + 2]]
        })
    }

    /// The distribution weight of `cell`, which must be one the tile carries.
    pub fn cell_weight(&self, cell: (u32, u32)) -> Result<f32, String> {
        let h = self.header;
        let (cx, cy) = (
            cell.0.wrapping_sub(h.cell_x0),
            cell.1.wrapping_sub(h.cell_y0),
        );
        if cx >= h.cells_w || cy >= h.cells_h {
            return Err(format!(
                "sky cell {cell:?} is not carried by the tile at ({}, {})",
                h.x0, h.y0
            ));
        }
        Ok(self.cells[(cy * h.cells_w + cx) as usize])
    }
}

/// How image coordinates become texel coordinates along one axis: `t * scale - offset`
/// (columns: `width` and a half texel; rows: `height - 1` and none).
#[derive(Clone, Copy)]
struct Axis {
    scale: f64,
    offset: f64,
}

impl Axis {
    fn columns(width: u32) -> Axis {
        Axis {
            scale: width as f64,
            offset: 0.5,
        }
    }

    fn rows(height: u32) -> Axis {
        Axis {
            scale: (height - 1) as f64,
            offset: 0.0,
        }
    }

    /// The texels whose tents (the bilinear lookup's weight of a texel, falling from 1 at
    /// its centre to 0 a texel away) overlap cell `i` of `n`, each with the mean of its tent
    /// over the cell: the texel as the axis addresses it (it may be outside the image) and
    /// the weight.
    fn tent_weights(self, i: u32, n: u32) -> Vec<(i64, f64)> {
        // The antiderivative of the tent centred at 0.
        let ramp = |t: f64| match t {
            t if t < -1.0 => 0.0,
            t if t < 0.0 => 0.5 * (t + 1.0) * (t + 1.0),
            t if t < 1.0 => 1.0 - 0.5 * (1.0 - t) * (1.0 - t),
            _ => 1.0,
        };
        let a = i as f64 / n as f64 * self.scale - self.offset;
        let b = (i + 1) as f64 / n as f64 * self.scale - self.offset;
        (a.floor() as i64..=b.ceil() as i64)
            .map(|k| (k, (ramp(b - k as f64) - ramp(a - k as f64)) / (b - a)))
            .filter(|&(_, w)| w > 0.0)
            .collect()
    }

    /// The cells of an `n`-cell grid that the lookups whose first texel is one of
    /// `first..first + count` fall in (generously: one cell more on each side is harmless),
    /// as the first and the count.
    fn carried_cells(self, first: u32, count: u32, n: u32) -> (u32, u32) {
        // The first tile also takes the lookups before the first texel centre.
        let lo = if first == 0 {
            0.0
        } else {
            (first as f64 + self.offset) / self.scale
        };
        let hi = ((first + count) as f64 + self.offset) / self.scale;
        let c_lo = ((lo * n as f64).floor() as i64 - 1).max(0) as u32;
        let c_hi = ((hi * n as f64).floor() as i64 + 1).min(n as i64 - 1) as u32;
        (c_lo, c_hi - c_lo + 1)
    }
}

/// The distribution's cell weights for an RGB image (row 0 at the top): each cell's mean
/// luminance of the bilinear radiance over it (so positive wherever the radiance is, and in
/// proportion to it), times the sine of its centre's polar angle.
pub fn cell_weights(rgb: &[f32], width: u32, height: u32, cells: (u32, u32)) -> Vec<f32> {
    let (cells_x, cells_y) = cells;
    let (columns, rows) = (Axis::columns(width), Axis::rows(height));
    let lum: Vec<f32> = rgb
        .chunks_exact(3)
        .map(|c| crate::lights::luminance([c[0], c[1], c[2]]))
        .collect();
    // Along each row first (wrapping across the seam), then down each cell column
    // (clamping at the poles, as the apron does).
    let column_tents: Vec<_> = (0..cells_x)
        .map(|c| columns.tent_weights(c, cells_x))
        .collect();
    let mut across = vec![0f64; cells_x as usize * height as usize];
    for y in 0..height as usize {
        let row = &lum[y * width as usize..(y + 1) * width as usize];
        for (cx, tents) in column_tents.iter().enumerate() {
            across[y * cells_x as usize + cx] = tents
                .iter()
                .map(|&(k, w)| w * row[k.rem_euclid(width as i64) as usize] as f64)
                .sum();
        }
    }
    let mut out = vec![0f32; cells_x as usize * cells_y as usize];
    for cy in 0..cells_y {
        let tents = rows.tent_weights(cy, cells_y);
        let sin_theta = ((cy as f64 + 0.5) / cells_y as f64 * std::f64::consts::PI).sin();
        for cx in 0..cells_x as usize {
            let mean: f64 = tents
                .iter()
                .map(|&(k, w)| {
                    w * across[k.clamp(0, height as i64 - 1) as usize * cells_x as usize + cx]
                })
                .sum();
            out[cy as usize * cells_x as usize + cx] = (mean * sin_theta) as f32;
        }
    }
    out
}

/// The distribution grid for an image: as fine as the image up to 1024 x 512 cells.
pub fn grid_for(width: u32, height: u32) -> (u32, u32) {
    (width.clamp(1, 1024), height.clamp(1, 512))
}

/// Builds the tile payloads of an RGB f32 image (row 0 at the top), in tile order, with the
/// weights of `cells` ([`cell_weights`] over a `grid`).
pub fn encode_tiles(
    rgb: &[f32],
    width: u32,
    height: u32,
    tile_px: u32,
    grid: (u32, u32),
    cells: &[f32],
) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for rect in crate::texture::tile_rects((width, height), tile_px) {
        let [x0, y0, w, h] = rect;
        let (cell_x0, cells_w) = Axis::columns(width).carried_cells(x0, w, grid.0);
        let (cell_y0, cells_h) = Axis::rows(height).carried_cells(y0, h, grid.1);
        let header = SkyTileHeader {
            magic: SKY_TILE_MAGIC,
            x0,
            y0,
            w,
            h,
            cell_x0,
            cell_y0,
            cells_w,
            cells_h,
            reserved: [0; 3],
        };
        let mut body: Vec<f32> = Vec::with_capacity(((w + 2) * (h + 2) * 3) as usize);
        for t in crate::texture::apron_texels(rect, (width, height), false) {
            body.extend_from_slice(&rgb[t * 3..t * 3 + 3]);
        }
        for cy in cell_y0..cell_y0 + cells_h {
            let row = (cy * grid.0) as usize;
            body.extend_from_slice(
                &cells[row + cell_x0 as usize..row + (cell_x0 + cells_w) as usize],
            );
        }
        let mut bytes = bytemuck::bytes_of(&header).to_vec();
        bytes.extend_from_slice(bytemuck::cast_slice(&body));
        out.push(bytes);
    }
    out
}

/// The distribution as the light table stores it: `[cells_x, cells_y, weight sum (f32
/// bits), 0]`, the marginal cdf over rows (`cells_y + 1` floats), each row's cdf over its
/// cells (`cells_x + 1` floats per row) and the cell weights.
pub fn encode_distribution(grid: (u32, u32), cells: &[f32]) -> Vec<u8> {
    let (nx, ny) = (grid.0 as usize, grid.1 as usize);
    let sum: f64 = cells.iter().map(|&c| c as f64).sum();
    let mut words: Vec<u32> = vec![grid.0, grid.1, (sum as f32).to_bits(), 0];
    let row_sums: Vec<f64> = cells
        .chunks_exact(nx)
        .map(|r| r.iter().map(|&c| c as f64).sum())
        .collect();
    let cdf = |weights: &mut dyn Iterator<Item = f64>, total: f64, n: usize| -> Vec<f32> {
        let mut acc = 0.0f64;
        let mut out = vec![0f32];
        for (i, w) in weights.enumerate() {
            acc += w;
            out.push(if i + 1 == n {
                1.0
            } else if total > 0.0 {
                (acc / total).min(1.0) as f32
            } else {
                (i + 1) as f32 / n as f32
            });
        }
        out
    };
    let marginal = cdf(&mut row_sums.iter().copied(), sum, ny);
    words.extend(marginal.iter().map(|f| f.to_bits()));
    for (row, &total) in cells.chunks_exact(nx).zip(&row_sums) {
        let c = cdf(&mut row.iter().map(|&w| w as f64), total, nx);
        words.extend(c.iter().map(|f| f.to_bits()));
    }
    words.extend(cells.iter().map(|f| f.to_bits()));
    bytemuck::cast_slice(&words).to_vec()
}

/// The distribution viewed in place in the light table.
#[derive(Clone, Copy, Debug)]
pub struct SkyDistribution<'a> {
    /// Grid size.
    pub grid: (u32, u32),
    /// Sum of the cell weights.
    pub sum: f32,
    marginal: &'a [f32],
    rows: &'a [f32],
    cells: &'a [f32],
}

/// The bin of a cdf (`n + 1` entries from 0 to 1) that `u` falls in and where in it.
#[inline]
fn sample_cdf(cdf: &[f32], u: f32) -> (usize, f32) {
    let n = cdf.len() - 1;
    let i = cdf.partition_point(|&c| c <= u).clamp(1, n) - 1;
    let width = cdf[i + 1] - cdf[i];
    let t = if width > 0.0 {
        ((u - cdf[i]) / width).clamp(0.0, 1.0 - f32::EPSILON)
    } else {
        0.5
    };
    (i, t)
}

impl<'a> SkyDistribution<'a> {
    /// Views a distribution block ([`encode_distribution`]'s words); also returns the words
    /// it used.
    pub fn parse(words: &'a [f32]) -> Result<(Self, usize), String> {
        let head = words.get(..4).ok_or("sky distribution too short")?;
        let (nx, ny) = (head[0].to_bits() as usize, head[1].to_bits() as usize);
        if nx == 0 || ny == 0 || nx > 1 << 16 || ny > 1 << 16 {
            return Err(format!("sky distribution of {nx} x {ny} cells"));
        }
        let len = 4 + (ny + 1) + ny * (nx + 1) + nx * ny;
        if words.len() < len {
            return Err("sky distribution shorter than its grid".into());
        }
        let marginal = &words[4..5 + ny];
        let rows = &words[5 + ny..5 + ny + ny * (nx + 1)];
        let cells = &words[5 + ny + ny * (nx + 1)..len];
        Ok((
            SkyDistribution {
                grid: (nx as u32, ny as u32),
                sum: head[2],
                marginal,
                rows,
                cells,
            },
            len,
        ))
    }

    /// The density over the image at a cell of weight `weight`.
    #[inline]
    pub fn pdf_of_weight(grid: (u32, u32), sum: f32, weight: f32) -> f32 {
        if sum > 0.0 {
            weight * (grid.0 as f32 * grid.1 as f32) / sum
        } else {
            0.0
        }
    }

    /// The density over the image at `uv`.
    pub fn pdf_uv(&self, uv: [f32; 2]) -> f32 {
        let (cx, cy) = cell_of(self.grid, uv);
        let w = self.cells[(cy * self.grid.0 + cx) as usize];
        Self::pdf_of_weight(self.grid, self.sum, w)
    }

    /// Image coordinates drawn from the distribution with `u` in `[0, 1)^2`, and their
    /// density over the image (0 for a cell of no weight, which only rounding reaches).
    pub fn sample(&self, u: [f32; 2]) -> ([f32; 2], f32) {
        let (nx, ny) = (self.grid.0 as usize, self.grid.1 as usize);
        let (row, tv) = sample_cdf(self.marginal, u[1]);
        let (col, tu) = sample_cdf(&self.rows[row * (nx + 1)..(row + 1) * (nx + 1)], u[0]);
        let uv = [(col as f32 + tu) / nx as f32, (row as f32 + tv) / ny as f32];
        let w = self.cells[row * nx + col];
        (uv, Self::pdf_of_weight(self.grid, self.sum, w))
    }
}

#[cfg(test)]
mod tests;
