//! Framebuffer accumulation in fixed point, and the framebuffer file the control kernel
//! writes.
//!
//! Contributions are converted to integers (2^-32 units of radiance) and summed with atomic
//! integer adds. Integer addition is associative, so the sums, and hence the image, are the
//! same bit for bit whatever order the contributions arrive in. A contribution is clamped to
//! [0, 2^24] first (the count of clamped values is kept), which keeps 4096 samples of the
//! largest value inside an i64.

use std::io::{Read, Write};
use std::path::Path;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering::Relaxed};

const SCALE: f64 = 4_294_967_296.0;
const MAX_CONTRIBUTION: f32 = 16_777_216.0;

/// A fixed-point RGB accumulation buffer.
pub struct Film {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    sums: Vec<AtomicI64>,
    clamped: AtomicU64,
}

impl Film {
    /// An empty film.
    pub fn new(width: u32, height: u32) -> Film {
        let n = width as usize * height as usize * 3;
        Film {
            width,
            height,
            sums: (0..n).map(|_| AtomicI64::new(0)).collect(),
            clamped: AtomicU64::new(0),
        }
    }

    /// Adds a contribution to `pixel`. NaN and negative values count as clamped to 0.
    pub fn add(&self, pixel: u32, c: [f32; 3]) {
        let base = pixel as usize * 3;
        for (k, &v) in c.iter().enumerate() {
            let clean = if v.is_nan() {
                0.0
            } else {
                v.clamp(0.0, MAX_CONTRIBUTION)
            };
            if clean != v {
                self.clamped.fetch_add(1, Relaxed);
            }
            if clean > 0.0 {
                self.sums[base + k].fetch_add((clean as f64 * SCALE).round() as i64, Relaxed);
            }
        }
    }

    /// Contribution channels that were NaN, negative or too large.
    pub fn clamped(&self) -> u64 {
        self.clamped.load(Relaxed)
    }

    /// The per-pixel means for `spp` samples, linear RGB, row 0 at the top.
    pub fn resolve(&self, spp: u32) -> Vec<f32> {
        let inv = 1.0 / (SCALE * spp.max(1) as f64);
        self.sums
            .iter()
            .map(|s| (s.load(Relaxed) as f64 * inv) as f32)
            .collect()
    }
}

/// Magic of a framebuffer file.
pub const FRAMEBUFFER_MAGIC: [u8; 8] = *b"OCFRAME1";

/// A resolved image.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Samples per pixel.
    pub spp: u32,
    /// Linear RGB, row-major, row 0 at the top.
    pub rgb: Vec<f32>,
}

impl Image {
    /// Writes the framebuffer file: magic, width, height, spp (u32 LE), then RGB f32 LE.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let tmp = path.with_extension("partial");
        {
            let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
            f.write_all(&FRAMEBUFFER_MAGIC)?;
            for v in [self.width, self.height, self.spp] {
                f.write_all(&v.to_le_bytes())?;
            }
            for v in &self.rgb {
                f.write_all(&v.to_le_bytes())?;
            }
            f.flush()?;
        }
        std::fs::rename(tmp, path)
    }

    /// Reads a framebuffer file.
    pub fn read(path: &Path) -> Result<Image, String> {
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|mut f| f.read_to_end(&mut bytes))
            .map_err(|e| format!("{}: {e}", path.display()))?;
        if bytes.len() < 20 || bytes[..8] != FRAMEBUFFER_MAGIC {
            return Err(format!("{}: not a framebuffer file", path.display()));
        }
        let u = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
        let (width, height, spp) = (u(8), u(12), u(16));
        let n = width as usize * height as usize * 3;
        if bytes.len() != 20 + n * 4 {
            return Err(format!("{}: framebuffer file is truncated", path.display()));
        }
        let rgb = bytes[20..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        Ok(Image {
            width,
            height,
            spp,
            rgb,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accumulation_is_order_independent() {
        let values: Vec<f32> = (0..1000)
            .map(|i| ((i * 7919) % 1000) as f32 * 1e-3 + 1e-7)
            .collect();
        let a = Film::new(1, 1);
        let b = Film::new(1, 1);
        for v in &values {
            a.add(0, [*v, 0.0, 0.0]);
        }
        for v in values.iter().rev() {
            b.add(0, [*v, 0.0, 0.0]);
        }
        assert_eq!(a.resolve(1)[0].to_bits(), b.resolve(1)[0].to_bits());
        let f64_sum: f64 = values.iter().map(|&v| v as f64).sum();
        assert!((a.resolve(1)[0] as f64 - f64_sum).abs() < 1e-4);
        a.add(0, [f32::NAN, -1.0, 1e30]);
        assert_eq!(a.clamped(), 3);
    }
}
