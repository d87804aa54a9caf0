//! The light table chunk: every light (emissive triangles, point lights, spotlights and
//! distant lights) with what it emits and the cumulative distribution used to pick one in
//! proportion to its power.
//!
//! Payload: a 16-byte header (magic, version, count, total power), `count` [`LightTri`]
//! records of 64 bytes (a record's `kind` says how its fields are read), then, where the
//! environment is an image, its sampling distribution ([`crate::sky::encode_distribution`]).

use bytemuck::{Pod, Zeroable};
use glam::Vec3;

/// Header magic.
pub const LIGHT_MAGIC: u32 = u32::from_le_bytes(*b"LGHT");
/// Header version.
pub const LIGHT_VERSION: u32 = 3;

/// [`LightTri::kind`] of an emissive triangle.
pub const LIGHT_TRIANGLE: u32 = 0;
/// [`LightTri::kind`] of a point light: `p0` its position, `le` its intensity (W/sr).
pub const LIGHT_POINT: u32 = 1;
/// [`LightTri::kind`] of a spotlight: `p0` its position, `e1` its axis (unit), `e2` the
/// cosines where its falloff starts and where it ends (`[start, end, 0]`), `le` its intensity
/// on the axis.
pub const LIGHT_SPOT: u32 = 2;
/// [`LightTri::kind`] of a distant light: `e1` the unit direction towards it, `e2[0]` the
/// length of a shadow ray that leaves the scene's bounds from anywhere inside, `le` its
/// irradiance on a surface facing it (W/m^2).
pub const LIGHT_DISTANT: u32 = 3;
/// [`LightTri::kind`] of an environment image, sampled by the table's distribution: `le` the
/// image's scale, `e1[0]` its mean luminance over the sphere, `e2[0]` the length of a shadow
/// ray that leaves the scene's bounds. (A constant sky is not in the table: BSDF sampling
/// finds it, and a light sample aimed at it through a window would mostly be occluded.)
pub const LIGHT_ENVIRONMENT: u32 = 4;

/// One light: an emissive triangle, or a punctual light of [`LightTri::kind`] (whose `area`
/// is 0 and whose fields the kind's constant describes).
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
    /// [`LIGHT_TRIANGLE`], [`LIGHT_POINT`], [`LIGHT_SPOT`], [`LIGHT_DISTANT`] or
    /// [`LIGHT_ENVIRONMENT`].
    pub kind: u32,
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
    /// Sum of the lights' powers ([`LightTri::power`]).
    pub total_power: f32,
}

/// Rec. 709 luminance of linear RGB.
pub fn luminance(c: [f32; 3]) -> f32 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// Power used to weight light selection: luminance of the radiance times area times pi.
pub fn power(le: [f32; 3], area: f32) -> f32 {
    luminance(le) * area * std::f32::consts::PI
}

impl LightTri {
    /// The power light selection weighs this light by: an emissive triangle's
    /// [`power`]; a point light's luminous intensity over the sphere; a spotlight's over its
    /// cone (pbrt-v4's `SpotLight::Phi`, the falloff band counted half); a distant light's
    /// irradiance over the disk of the scene's bounding sphere; the environment's mean
    /// radiance over the sphere and that disk (pbrt-v4's `Phi` of its infinite lights).
    pub fn power(&self) -> f32 {
        use std::f32::consts::PI;
        let i = luminance(self.le);
        match self.kind {
            LIGHT_POINT => 4.0 * PI * i,
            LIGHT_SPOT => {
                let (start, end) = (self.e2[0], self.e2[1]);
                2.0 * PI * i * ((1.0 - start) + 0.5 * (start - end))
            }
            LIGHT_DISTANT => {
                // `e2[0]` is twice the bounds' diagonal, four times the bounding radius.
                let radius = 0.25 * self.e2[0];
                PI * radius * radius * i
            }
            LIGHT_ENVIRONMENT => {
                let radius = 0.25 * self.e2[0];
                4.0 * PI * PI * radius * radius * i * self.e1[0]
            }
            _ => power(self.le, self.area),
        }
    }
}

/// A light before the table is built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LightSource {
    /// An emissive triangle: vertex 0, the two edges and its radiance (front side).
    Triangle {
        /// Vertex 0.
        p0: [f32; 3],
        /// `p1 - p0`.
        e1: [f32; 3],
        /// `p2 - p0`.
        e2: [f32; 3],
        /// Radiance.
        le: [f32; 3],
    },
    /// A point light.
    Point {
        /// Where it is.
        position: [f32; 3],
        /// Radiant intensity (W/sr, RGB).
        intensity: [f32; 3],
    },
    /// A spotlight: `intensity` along `axis`, falling off as pbrt-v4's does (a smoothstep
    /// in the cosine from `cos_start` to nothing at `cos_end`).
    Spot {
        /// Where it is.
        position: [f32; 3],
        /// The direction it points in (unit).
        axis: [f32; 3],
        /// Cosine of the angle where the falloff starts.
        cos_start: f32,
        /// Cosine of the cone's half angle, where the light ends.
        cos_end: f32,
        /// Radiant intensity on the axis.
        intensity: [f32; 3],
    },
    /// A distant light (a sun without an angular size).
    Distant {
        /// The direction towards the light (unit).
        towards: [f32; 3],
        /// Irradiance on a surface facing it (W/m^2, RGB).
        irradiance: [f32; 3],
    },
    /// An environment image, sampled by the table's distribution.
    Environment {
        /// What the image's texels are multiplied by.
        scale: [f32; 3],
        /// The image's mean luminance over the sphere (before `scale`).
        mean_luminance: f32,
    },
}

impl LightSource {
    /// The record of this light in a scene whose bounds have diagonal `scene_diameter`
    /// (selection fields left for [`encode`]).
    fn record(&self, scene_diameter: f32) -> LightTri {
        match *self {
            LightSource::Triangle { p0, e1, e2, le } => LightTri {
                p0,
                area: 0.5 * Vec3::from(e1).cross(Vec3::from(e2)).length(),
                e1,
                e2,
                le,
                kind: LIGHT_TRIANGLE,
                ..Default::default()
            },
            LightSource::Point {
                position,
                intensity,
            } => LightTri {
                p0: position,
                le: intensity,
                kind: LIGHT_POINT,
                ..Default::default()
            },
            LightSource::Spot {
                position,
                axis,
                cos_start,
                cos_end,
                intensity,
            } => LightTri {
                p0: position,
                e1: axis,
                e2: [cos_start, cos_end, 0.0],
                le: intensity,
                kind: LIGHT_SPOT,
                ..Default::default()
            },
            LightSource::Distant {
                towards,
                irradiance,
            } => LightTri {
                e1: towards,
                // Twice the diagonal: a shadow ray from anywhere in the bounds leaves them,
                // with room for the offset of its origin.
                e2: [2.0 * scene_diameter.max(1e-6), 0.0, 0.0],
                le: irradiance,
                kind: LIGHT_DISTANT,
                ..Default::default()
            },
            LightSource::Environment {
                scale,
                mean_luminance,
            } => LightTri {
                e1: [mean_luminance, 0.0, 0.0],
                e2: [2.0 * scene_diameter.max(1e-6), 0.0, 0.0],
                le: scale,
                kind: LIGHT_ENVIRONMENT,
                ..Default::default()
            },
        }
    }
}

/// Builds the table payload from the lights of a scene whose bounds have diagonal
/// `scene_diameter` and the environment image's distribution block (where one of the lights
/// is an environment image), returning it and each light's selection probability per unit
/// area (for MIS when a path hits an emissive triangle; 0 for punctual lights, which no path
/// hits, and for the environment, whose density is per solid angle).
pub fn encode(
    lights: &[LightSource],
    scene_diameter: f32,
    sky: Option<&[u8]>,
) -> (Vec<u8>, Vec<f32>) {
    let mut records: Vec<LightTri> = lights.iter().map(|l| l.record(scene_diameter)).collect();
    let areas: Vec<f32> = records.iter().map(|r| r.area).collect();
    let powers: Vec<f64> = records.iter().map(|r| r.power() as f64).collect();
    let total: f64 = powers.iter().sum();
    let mut acc = 0.0f64;
    let mut pdf_area = Vec::with_capacity(lights.len());
    for (i, record) in records.iter_mut().enumerate() {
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
        (record.cdf, record.pmf) = (cdf, pmf as f32);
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
    out.extend_from_slice(sky.unwrap_or_default());
    (out, pdf_area)
}

/// The light table viewed in place.
#[derive(Clone, Copy, Debug)]
pub struct LightTable<'a> {
    /// The lights, in table order.
    pub lights: &'a [LightTri],
    /// The environment image's distribution, where the environment is one.
    pub sky: Option<crate::sky::SkyDistribution<'a>>,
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
        let records = header.count as usize * 64;
        if rest.len() < records {
            return Err(format!(
                "light table declares {} lights but holds {} bytes",
                header.count,
                rest.len()
            ));
        }
        let lights: &[LightTri] =
            bytemuck::try_cast_slice(&rest[..records]).map_err(|e| format!("light table: {e}"))?;
        let wants_sky = lights.iter().any(|l| l.kind == LIGHT_ENVIRONMENT);
        let tail: &[f32] =
            bytemuck::try_cast_slice(&rest[records..]).map_err(|e| format!("light table: {e}"))?;
        let sky = match (wants_sky, tail.is_empty()) {
            (false, true) => None,
            (true, false) => {
                let (sky, used) = crate::sky::SkyDistribution::parse(tail)?;
                if used != tail.len() {
                    return Err("light table: bytes after the sky distribution".into());
                }
                Some(sky)
            }
            (true, true) => return Err("light table: the sky's distribution is missing".into()),
            (false, false) => return Err("light table: bytes after its lights".into()),
        };
        Ok(LightTable { lights, sky })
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
        let mut lights: Vec<LightSource> = (0..12)
            .map(|i| {
                let s = 1.0 + i as f32 * 0.7;
                LightSource::Triangle {
                    p0: [i as f32, 0.0, 0.0],
                    e1: [s, 0.0, 0.0],
                    e2: [0.0, 0.0, 1.0 + (i % 3) as f32],
                    le: [1.0 + (i % 4) as f32, 1.0, 0.5],
                }
            })
            .collect();
        lights.extend([
            LightSource::Point {
                position: [0.0, 1.0, 0.0],
                intensity: [2.0, 1.0, 1.0],
            },
            LightSource::Spot {
                position: [0.0, 1.0, 0.0],
                axis: [0.0, -1.0, 0.0],
                cos_start: 0.9,
                cos_end: 0.8,
                intensity: [5.0; 3],
            },
            LightSource::Distant {
                towards: [0.0, 1.0, 0.0],
                irradiance: [0.5; 3],
            },
        ]);
        let (payload, pdf_area) = encode(&lights, 3.0, None);
        let table = LightTable::parse(&payload).unwrap();
        let n = 200_000;
        let mut counts = vec![0f64; lights.len()];
        for i in 0..n {
            let u = crate::rng::uniform(
                crate::rng::Sampler::independent(5),
                i,
                0,
                0,
                crate::rng::Purpose::LightSelect,
            );
            let l = table.pick(u).unwrap();
            counts[table
                .lights
                .iter()
                .position(|x| std::ptr::eq(x, l))
                .unwrap()] += 1.0;
        }
        let total: f32 = table.lights.iter().map(LightTri::power).sum();
        let expected: Vec<f64> = table
            .lights
            .iter()
            .map(|l| (l.power() / total) as f64 * n as f64)
            .collect();
        let (c, dof) = chi2(&counts, &expected);
        assert!(c < critical(dof), "chi2 {c} with {dof} dof");
        for (l, p) in table.lights.iter().zip(pdf_area) {
            if l.kind == LIGHT_TRIANGLE {
                assert!((l.pmf / l.area - p).abs() < 1e-6);
            } else {
                assert_eq!(p, 0.0, "no path hits a punctual light");
            }
        }
        // The punctual lights' powers: 4 pi I, the spot's cone, the sun over the scene's
        // bounding disk (diameter 3, radius 1.5).
        let pi = std::f32::consts::PI;
        let [point, spot, sun] = [12, 13, 14].map(|i| table.lights[i].power());
        let lum = 0.2126 * 2.0 + 0.7152 + 0.0722;
        assert!((point - 4.0 * pi * lum).abs() < 1e-4 * point);
        assert!((spot - 2.0 * pi * 5.0 * (0.1 + 0.05)).abs() < 1e-4 * spot);
        assert!((sun - pi * 1.5 * 1.5 * 0.5).abs() < 1e-4 * sun);
        assert_eq!(
            table.lights[14].e2[0], 6.0,
            "the sun's shadow rays leave the scene"
        );
    }

    #[test]
    fn points_are_uniform_over_the_triangle() {
        // The warp used by light sampling: (sqrt(u) (1 - v), sqrt(u) v).
        let grid = 8;
        let mut counts = vec![0f64; grid * grid];
        let n = 200_000;
        let mut inside = 0.0;
        for i in 0..n {
            let u = crate::rng::uniform(
                crate::rng::Sampler::independent(9),
                i,
                0,
                0,
                crate::rng::Purpose::LightU,
            );
            let v = crate::rng::uniform(
                crate::rng::Sampler::independent(9),
                i,
                0,
                0,
                crate::rng::Purpose::LightV,
            );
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
