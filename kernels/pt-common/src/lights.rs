//! The light table chunk: every emissive triangle with its emitted radiance and the
//! cumulative distribution used to pick one in proportion to its power.
//!
//! Payload: a 16-byte header (magic, version, count, total power) and `count` [`LightTri`]
//! records of 64 bytes.

use bytemuck::{Pod, Zeroable};
use glam::Vec3;

/// Header magic.
pub const LIGHT_MAGIC: u32 = u32::from_le_bytes(*b"LGHT");
/// Header version.
pub const LIGHT_VERSION: u32 = 1;

/// One emissive triangle.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct LightTri {
    /// Vertex 0.
    pub p0: [f32; 3],
    /// Area.
    pub area: f32,
    /// `p1 - p0`.
    pub e1: [f32; 3],
    /// Cumulative selection probability up to and including this light.
    pub cdf: f32,
    /// `p2 - p0`.
    pub e2: [f32; 3],
    /// Selection probability.
    pub pmf: f32,
    /// Emitted radiance (front, counter-clockwise side).
    pub le: [f32; 3],
    /// Reserved, zero.
    pub reserved: u32,
}

/// Header of the light table.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct LightHeader {
    /// [`LIGHT_MAGIC`].
    pub magic: u32,
    /// [`LIGHT_VERSION`].
    pub version: u32,
    /// Number of lights.
    pub count: u32,
    /// Sum of luminance x area x pi.
    pub total_power: f32,
}

/// Power used to weight light selection: luminance of the radiance times area times pi.
pub fn power(le: [f32; 3], area: f32) -> f32 {
    (0.2126 * le[0] + 0.7152 * le[1] + 0.0722 * le[2]) * area * std::f32::consts::PI
}

/// An emissive triangle before the table is built: vertex 0, the two edges, radiance.
pub type LightSource = ([f32; 3], [f32; 3], [f32; 3], [f32; 3]);

/// Builds the table payload from `(p0, e1, e2, le)` per light, returning it and each
/// light's selection pdf per unit area (for MIS when a path hits the light).
pub fn encode(lights: &[LightSource]) -> (Vec<u8>, Vec<f32>) {
    let areas: Vec<f32> = lights
        .iter()
        .map(|(_, e1, e2, _)| 0.5 * Vec3::from(*e1).cross(Vec3::from(*e2)).length())
        .collect();
    let powers: Vec<f64> = lights
        .iter()
        .zip(&areas)
        .map(|(l, &a)| power(l.3, a) as f64)
        .collect();
    let total: f64 = powers.iter().sum();
    let mut acc = 0.0f64;
    let mut records = Vec::with_capacity(lights.len());
    let mut pdf_area = Vec::with_capacity(lights.len());
    for (i, (p0, e1, e2, le)) in lights.iter().enumerate() {
        let pmf = if total > 0.0 {
            powers[i] / total
        } else {
            1.0 / lights.len() as f64
        };
        acc += pmf;
        let cdf = if i + 1 == lights.len() {
            1.0
        } else {
            acc.min(1.0) as f32
        };
        records.push(LightTri {
            p0: *p0,
            area: areas[i],
            e1: *e1,
            cdf,
            e2: *e2,
            pmf: pmf as f32,
            le: *le,
            reserved: 0,
        });
        pdf_area.push(if areas[i] > 0.0 {
            pmf as f32 / areas[i]
        } else {
            0.0
        });
    }
    let header = LightHeader {
        magic: LIGHT_MAGIC,
        version: LIGHT_VERSION,
        count: lights.len() as u32,
        total_power: total as f32,
    };
    let mut out = bytemuck::bytes_of(&header).to_vec();
    out.extend_from_slice(bytemuck::cast_slice(&records));
    (out, pdf_area)
}

/// The light table viewed in place.
#[derive(Clone, Copy, Debug)]
pub struct LightTable<'a> {
    /// The lights, in table order.
    pub lights: &'a [LightTri],
}

impl<'a> LightTable<'a> {
    /// Views and checks a payload.
    pub fn parse(payload: &'a [u8]) -> Result<Self, String> {
        let head = payload.get(..16).ok_or("light table too short")?;
        let header: &LightHeader =
            bytemuck::try_from_bytes(head).map_err(|e| format!("light table: {e}"))?;
        if header.magic != LIGHT_MAGIC || header.version != LIGHT_VERSION {
            return Err("not a light table of this version".into());
        }
        let rest = &payload[16..];
        if rest.len() != header.count as usize * 64 {
            return Err(format!(
                "light table declares {} lights but holds {} bytes",
                header.count,
                rest.len()
            ));
        }
        let lights: &[LightTri] =
            bytemuck::try_cast_slice(rest).map_err(|e| format!("light table: {e}"))?;
        Ok(LightTable { lights })
    }

    /// The light chosen by `u` in `[0, 1)`: the first whose cdf exceeds `u`.
    #[inline]
    pub fn pick(&self, u: f32) -> Option<&'a LightTri> {
        let i = self.lights.partition_point(|l| l.cdf <= u);
        self.lights.get(i.min(self.lights.len().saturating_sub(1)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::testing::{chi2, chi2_critical as critical};

    #[test]
    fn lights_are_picked_in_proportion_to_power() {
        let lights: Vec<LightSource> = (0..12)
            .map(|i| {
                let s = 1.0 + i as f32 * 0.7;
                (
                    [i as f32, 0.0, 0.0],
                    [s, 0.0, 0.0],
                    [0.0, 0.0, 1.0 + (i % 3) as f32],
                    [1.0 + (i % 4) as f32, 1.0, 0.5],
                )
            })
            .collect();
        let (payload, pdf_area) = encode(&lights);
        let table = LightTable::parse(&payload).unwrap();
        let n = 200_000;
        let mut counts = vec![0f64; lights.len()];
        for i in 0..n {
            let u = crate::rng::uniform(5, i, 0, 0, crate::rng::Purpose::LightSelect);
            let l = table.pick(u).unwrap();
            counts[table
                .lights
                .iter()
                .position(|x| std::ptr::eq(x, l))
                .unwrap()] += 1.0;
        }
        let total: f32 = table.lights.iter().map(|l| power(l.le, l.area)).sum();
        let expected: Vec<f64> = table
            .lights
            .iter()
            .map(|l| (power(l.le, l.area) / total) as f64 * n as f64)
            .collect();
        let (c, dof) = chi2(&counts, &expected);
        assert!(c < critical(dof), "chi2 {c} with {dof} dof");
        for (l, p) in table.lights.iter().zip(pdf_area) {
            assert!((l.pmf / l.area - p).abs() < 1e-6);
        }
    }

    #[test]
    fn points_are_uniform_over_the_triangle() {
        // The warp used by light sampling: (sqrt(u) (1 - v), sqrt(u) v).
        let grid = 8;
        let mut counts = vec![0f64; grid * grid];
        let n = 200_000;
        let mut inside = 0.0;
        for i in 0..n {
            let u = crate::rng::uniform(9, i, 0, 0, crate::rng::Purpose::LightU);
            let v = crate::rng::uniform(9, i, 0, 0, crate::rng::Purpose::LightV);
            let su = u.sqrt();
            let (b1, b2) = (su * (1.0 - v), su * v);
            // In the unit right triangle (0,0) (1,0) (0,1) spanned by the edges.
            let (x, y) = (b1, b2);
            assert!(x >= 0.0 && y >= 0.0 && x + y <= 1.0 + 1e-6);
            counts[((y * grid as f32) as usize).min(grid - 1) * grid
                + ((x * grid as f32) as usize).min(grid - 1)] += 1.0;
            inside += 1.0;
        }
        // Expected: each grid cell's area inside the triangle, times n / (1/2).
        let mut expected = vec![0f64; grid * grid];
        let sub = 64;
        for cy in 0..grid {
            for cx in 0..grid {
                let mut a = 0;
                for sy in 0..sub {
                    for sx in 0..sub {
                        let x = (cx as f64 + (sx as f64 + 0.5) / sub as f64) / grid as f64;
                        let y = (cy as f64 + (sy as f64 + 0.5) / sub as f64) / grid as f64;
                        a += usize::from(x + y <= 1.0);
                    }
                }
                expected[cy * grid + cx] =
                    a as f64 / (sub * sub) as f64 / (grid * grid) as f64 * 2.0 * inside;
            }
        }
        let (c, dof) = chi2(&counts, &expected);
        assert!(c < critical(dof), "chi2 {c} with {dof} dof");
    }
}
