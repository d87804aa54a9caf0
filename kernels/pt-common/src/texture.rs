//! Texture tiles: a texture is cut into `tile_px` x `tile_px` tiles, each stored as one chunk
//! with a one-texel apron on every side (copied with wrap-around addressing), so a bilinear
//! lookup never needs a second tile. Texels are sRGB-encoded RGBA8 and decoded to linear.
//!
//! Payload: a 32-byte [`TileHeader`] then `(w + 2) * (h + 2)` texels, row 0 at the top.

use crate::scene::Texture;
use bytemuck::{Pod, Zeroable};

/// Header magic.
pub const TILE_MAGIC: u32 = u32::from_le_bytes(*b"TILE");

/// Header of a tile chunk.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct TileHeader {
    /// [`TILE_MAGIC`].
    pub magic: u32,
    /// Texture index.
    pub texture: u32,
    /// First texel column covered (without apron).
    pub x0: u32,
    /// First texel row covered (without apron).
    pub y0: u32,
    /// Columns covered (without apron).
    pub w: u32,
    /// Rows covered (without apron).
    pub h: u32,
    /// Reserved, zero.
    pub reserved: [u32; 2],
}

/// Where a bilinear lookup at `uv` falls: tile index, integer texel and fractions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lookup {
    /// Tile index within the texture (`ty * tiles_x + tx`).
    pub tile: u32,
    /// Texel column of the lower-left sample (may be -1).
    pub ix: i32,
    /// Texel row of the upper sample (may be -1).
    pub iy: i32,
    /// Horizontal fraction.
    pub fx: f32,
    /// Vertical fraction.
    pub fy: f32,
}

/// Locates a wrap-addressed bilinear lookup. `v` grows upwards (OBJ convention), rows downwards.
pub fn locate(tex: &Texture, uv: [f32; 2]) -> Lookup {
    let u = uv[0] - uv[0].floor();
    let v = uv[1] - uv[1].floor();
    let x = u * tex.width as f32 - 0.5;
    let y = (1.0 - v) * tex.height as f32 - 0.5;
    lookup_at(x, y, (tex.width, tex.height), tex.tile_px, tex.tiles_x)
}

/// The lookup at texel coordinates `(x, y)` (texel centres at integers) of an image of
/// `size` texels cut into tiles of `tile_px`, `tiles_x` to a row: the 2x2 footprint's first
/// texel (-1 reads the apron) and the tile that holds the footprint.
pub(crate) fn lookup_at(x: f32, y: f32, size: (u32, u32), tile_px: u32, tiles_x: u32) -> Lookup {
    let ix = (x.floor() as i32).clamp(-1, size.0 as i32 - 1);
    let iy = (y.floor() as i32).clamp(-1, size.1 as i32 - 1);
    let tx = ix.max(0) as u32 / tile_px;
    let ty = iy.max(0) as u32 / tile_px;
    Lookup {
        tile: ty * tiles_x + tx,
        ix,
        iy,
        fx: (x - ix as f32).clamp(0.0, 1.0),
        fy: (y - iy as f32).clamp(0.0, 1.0),
    }
}

fn srgb_to_linear(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Reads one bilinear lookup from its tile's payload; linear RGB.
pub fn fetch(payload: &[u8], at: &Lookup) -> Result<[f32; 3], String> {
    let head = payload.get(..32).ok_or("texture tile too short")?;
    let h: &TileHeader =
        bytemuck::try_from_bytes(head).map_err(|e| format!("texture tile: {e}"))?;
    if h.magic != TILE_MAGIC {
        return Err("not a texture tile".into());
    }
    let (pw, ph) = (h.w as usize + 2, h.h as usize + 2);
    let texels = &payload[32..];
    if texels.len() != pw * ph * 4 {
        return Err("texture tile size does not match its header".into());
    }
    bilinear_in_tile(at, (h.x0, h.y0), (pw, ph), |x, y| {
        let o = (y * pw + x) * 4;
        [
            srgb_to_linear(texels[o]),
            srgb_to_linear(texels[o + 1]),
            srgb_to_linear(texels[o + 2]),
        ]
    })
}

/// The bilinear lookup `at` in a tile whose first texel (without its apron) is texel
/// `origin` of the image and which holds `size` texels across and down with its one-texel
/// apron, `texel` reading one by its place in the tile.
pub(crate) fn bilinear_in_tile(
    at: &Lookup,
    origin: (u32, u32),
    size: (usize, usize),
    texel: impl Fn(usize, usize) -> [f32; 3],
) -> Result<[f32; 3], String> {
    // Apron-relative coordinates of the 2x2 footprint.
    let lx = at.ix - origin.0 as i32 + 1;
    let ly = at.iy - origin.1 as i32 + 1;
    if lx < 0 || ly < 0 || lx as usize + 1 >= size.0 || ly as usize + 1 >= size.1 {
        return Err(format!(
            "lookup ({}, {}) is outside the tile at ({}, {})",
            at.ix, at.iy, origin.0, origin.1
        ));
    }
    let (x, y) = (lx as usize, ly as usize);
    let (a, b, c, d) = (
        texel(x, y),
        texel(x + 1, y),
        texel(x, y + 1),
        texel(x + 1, y + 1),
    );
    Ok(std::array::from_fn(|k| {
        let top = a[k] + (b[k] - a[k]) * at.fx;
        let bottom = c[k] + (d[k] - c[k]) * at.fx;
        top + (bottom - top) * at.fy
    }))
}

/// The tiles of `tile_px` texels that cut an image of `size` texels, in tile order (rows
/// of tiles from the top): each one's first texel and its width and height.
pub(crate) fn tile_rects(size: (u32, u32), tile_px: u32) -> impl Iterator<Item = [u32; 4]> {
    let (width, height) = size;
    (0..height.div_ceil(tile_px)).flat_map(move |ty| {
        (0..width.div_ceil(tile_px)).map(move |tx| {
            let (x0, y0) = (tx * tile_px, ty * tile_px);
            [x0, y0, tile_px.min(width - x0), tile_px.min(height - y0)]
        })
    })
}

/// The image texels (indices, row-major) that a tile `[x0, y0, w, h]` of an image of `size`
/// stores with its one-texel apron, in the tile's order: rows wrap around the image's left
/// and right edges, and around its top and bottom where `wrap_rows`, else they are clamped.
pub(crate) fn apron_texels(
    rect: [u32; 4],
    size: (u32, u32),
    wrap_rows: bool,
) -> impl Iterator<Item = usize> {
    let [x0, y0, w, h] = rect;
    let (width, height) = (size.0 as i32, size.1 as i32);
    (-1..=h as i32).flat_map(move |y| {
        let y = y0 as i32 + y;
        let sy = if wrap_rows {
            y.rem_euclid(height)
        } else {
            y.clamp(0, height - 1)
        };
        (-1..=w as i32)
            .map(move |x| sy as usize * width as usize + (x0 as i32 + x).rem_euclid(width) as usize)
    })
}

/// Builds the tile payloads of an RGBA8 image (row 0 at the top), in tile order.
pub fn encode_tiles(
    texture: u32,
    rgba: &[u8],
    width: u32,
    height: u32,
    tile_px: u32,
) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for rect in tile_rects((width, height), tile_px) {
        let [x0, y0, w, h] = rect;
        let header = TileHeader {
            magic: TILE_MAGIC,
            texture,
            x0,
            y0,
            w,
            h,
            reserved: [0; 2],
        };
        let mut bytes = bytemuck::bytes_of(&header).to_vec();
        for t in apron_texels(rect, (width, height), true) {
            bytes.extend_from_slice(&rgba[t * 4..t * 4 + 4]);
        }
        out.push(bytes);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiled_lookups_match_the_whole_image() {
        let (w, h, t) = (37u32, 23u32, 8u32);
        let rgba: Vec<u8> = (0..w * h * 4).map(|i| (i * 37 % 251) as u8).collect();
        let tiles = encode_tiles(0, &rgba, w, h, t);
        let tex = Texture {
            name: "t".into(),
            width: w,
            height: h,
            tile_px: t,
            tiles_x: w.div_ceil(t),
            tiles_y: h.div_ceil(t),
            first_chunk: 0,
        };
        let whole = encode_tiles(0, &rgba, w, h, w.max(h));
        let tex1 = Texture {
            tile_px: w.max(h),
            tiles_x: 1,
            tiles_y: 1,
            ..tex.clone()
        };
        for i in 0..500 {
            let uv = [
                (i as f32 * 0.6180339) % 1.7 - 0.3,
                (i as f32 * 0.4142135) % 1.3,
            ];
            let a = locate(&tex, uv);
            let b = locate(&tex1, uv);
            let va = fetch(&tiles[a.tile as usize], &a).unwrap();
            let vb = fetch(&whole[0], &b).unwrap();
            assert_eq!(va, vb, "uv {uv:?}");
        }
    }
}
