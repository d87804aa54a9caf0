//! Framebuffer accumulation in fixed point, and the framebuffer file the control kernel
//! writes.
//!
//! Contributions are converted to integers (2^-32 units of radiance) and summed with atomic
//! integer adds. Integer addition is associative, so the sums, and hence the image, are the
//! same bit for bit whatever order the contributions arrive in. A contribution is clamped to
//! [0, 2^24] first (the count of clamped values is kept), which keeps 4096 samples of the
//! largest value inside an i64.
//!
//! A film's sums live in an anonymous mapping of their own, so that [`Film::absorb`] can
//! hand a finished film's pages back to the system: the control kernel keeps several sample
//! films (up to hundreds of MiB, or three full frames on a large image), and only those of
//! samples in progress then hold memory. Where they take little memory together, it keeps
//! their pages instead and the fold clears them.

use std::path::Path;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering::Relaxed};

const SCALE: f64 = 4_294_967_296.0;
const MAX_CONTRIBUTION: f32 = 16_777_216.0;

/// Zero-initialized atomic sums in a private anonymous mapping, whose pages are only
/// resident once written and can be given back ([`Sums::release`]).
struct Sums {
    ptr: std::ptr::NonNull<AtomicI64>,
    len: usize,
    /// Bytes mapped: `len` sums rounded up to whole pages, at least one.
    mapped: usize,
}

// SAFETY: the mapping is owned by this value and only reached through `&[AtomicI64]`.
unsafe impl Send for Sums {}
// SAFETY: as above; atomics may be shared.
unsafe impl Sync for Sums {}

impl Sums {
    fn zeroed(len: usize) -> Sums {
        let page = 4096;
        let mapped = (len * std::mem::size_of::<AtomicI64>())
            .max(1)
            .div_ceil(page)
            * page;
        // SAFETY: a fresh private anonymous mapping; no existing memory is affected.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                mapped,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        assert!(
            ptr != libc::MAP_FAILED,
            "cannot map {mapped} bytes for a film: {}",
            std::io::Error::last_os_error()
        );
        Sums {
            ptr: std::ptr::NonNull::new(ptr.cast()).expect("mmap returned null"),
            len,
            mapped,
        }
    }

    fn as_slice(&self) -> &[AtomicI64] {
        // SAFETY: `len` sums fit in the mapping, which lives as long as `self`; zero bytes
        // are a valid `AtomicI64`, and the mapping is page-aligned.
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }

    /// Gives the pages back to the system; every sum reads as zero again. No sum may be
    /// written meanwhile (such a write could be lost, as with a racing store of zero).
    fn release(&self) {
        // SAFETY: the whole mapping, owned by this value. MADV_DONTNEED on private
        // anonymous memory makes its pages read as zero on next access, which is what
        // storing zero into every sum would do.
        let r =
            unsafe { libc::madvise(self.ptr.as_ptr().cast(), self.mapped, libc::MADV_DONTNEED) };
        if r != 0 {
            // Not expected on Linux; clear the sums the slow way.
            for v in self.as_slice() {
                v.store(0, Relaxed);
            }
        }
    }
}

impl Drop for Sums {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `zeroed`, unmapped only here.
        unsafe { libc::munmap(self.ptr.as_ptr().cast(), self.mapped) };
    }
}

impl std::ops::Deref for Sums {
    type Target = [AtomicI64];
    fn deref(&self) -> &[AtomicI64] {
        self.as_slice()
    }
}

/// A fixed-point RGB accumulation buffer.
pub struct Film {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    sums: Sums,
    clamped: AtomicU64,
}

impl Film {
    /// Memory per pixel: three fixed-point sums.
    pub const BYTES_PER_PIXEL: u64 = 3 * std::mem::size_of::<AtomicI64>() as u64;

    /// An empty film. Its memory becomes resident as pixels are written.
    pub fn new(width: u32, height: u32) -> Film {
        Film {
            width,
            height,
            sums: Sums::zeroed(width as usize * height as usize * 3),
            clamped: AtomicU64::new(0),
        }
    }

    /// Adds a contribution to `pixel`. NaN and negative values count as clamped to 0.
    #[inline]
    pub fn add(&self, pixel: u32, c: [f32; 3]) {
        // Most messages carry nothing (an occluded light sample, a bounce off a surface that
        // does not emit): test that inline before the per-channel clamping and rounding.
        if c == [0.0; 3] {
            return;
        }
        self.add_nonzero(pixel, c);
    }

    fn add_nonzero(&self, pixel: u32, c: [f32; 3]) {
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

    /// Adds another film's sums into this one (exact: integer addition) and clears it. With
    /// `give_back`, `other`'s memory goes back to the system until it is written again;
    /// without, its sums are stored as zero and its pages stay, which is cheaper than
    /// faulting them in again for the next sample where the memory can stay
    /// ([`crate::film_slots::slot_films_give_back`] decides).
    ///
    /// Neither film may be written meanwhile (an add racing with it may be lost): the
    /// caller absorbs a finished sample's film into the main one under its lock. Plain loads
    /// and stores, not read-modify-writes: this runs once per channel per sample.
    pub fn absorb(&self, other: &Film, give_back: bool) {
        let pairs = self.sums.iter().zip(other.sums.iter());
        if give_back {
            for (mine, theirs) in pairs {
                let v = theirs.load(Relaxed);
                if v != 0 {
                    mine.store(mine.load(Relaxed) + v, Relaxed);
                }
            }
            other.sums.release();
        } else {
            for (mine, theirs) in pairs {
                let v = theirs.load(Relaxed);
                if v != 0 {
                    mine.store(mine.load(Relaxed) + v, Relaxed);
                    theirs.store(0, Relaxed);
                }
            }
        }
    }

    /// The raw fixed-point sums (for checkpoints).
    pub fn sums(&self) -> Vec<i64> {
        self.sums.iter().map(|s| s.load(Relaxed)).collect()
    }

    /// Replaces the sums with `sums` (from a checkpoint); an error if the size differs.
    pub fn set_sums(&self, sums: &[i64]) -> Result<(), String> {
        if sums.len() != self.sums.len() {
            return Err(format!(
                "{} sums for a film of {} channels",
                sums.len(),
                self.sums.len()
            ));
        }
        for (s, v) in self.sums.iter().zip(sums) {
            s.store(*v, Relaxed);
        }
        Ok(())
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
    /// The framebuffer format: magic, width, height, spp (u32 LE), then RGB f32 LE. The
    /// control kernel hands its image to the host in it, and writes it to a file in it.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut bytes = Vec::with_capacity(20 + self.rgb.len() * 4);
        bytes.extend_from_slice(&FRAMEBUFFER_MAGIC);
        for v in [self.width, self.height, self.spp] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        if cfg!(target_endian = "little") {
            // One copy of the whole image: the bytes are already little-endian f32s.
            bytes.extend_from_slice(bytemuck::cast_slice(&self.rgb));
        } else {
            bytes.extend(self.rgb.iter().flat_map(|v| v.to_le_bytes()));
        }
        bytes
    }

    /// Reads [`Image::to_bytes`]'s format; the error says what is wrong, without a name.
    pub fn from_bytes(bytes: &[u8]) -> Result<Image, String> {
        if bytes.len() < 20 || bytes[..8] != FRAMEBUFFER_MAGIC {
            return Err("not a framebuffer".into());
        }
        let u = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
        let (width, height, spp) = (u(8), u(12), u(16));
        let n = width as usize * height as usize * 3;
        if bytes.len() != 20 + n * 4 {
            return Err(format!(
                "a {width}x{height} framebuffer of {} bytes, not {}: truncated",
                bytes.len(),
                20 + n * 4
            ));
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

    /// Writes the framebuffer file (through a temporary sibling renamed into place).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let tmp = path.with_extension("partial");
        std::fs::write(&tmp, self.to_bytes())?;
        std::fs::rename(tmp, path)
    }

    /// Reads a framebuffer file.
    pub fn read(path: &Path) -> Result<Image, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Image::from_bytes(&bytes).map_err(|e| format!("{}: {e}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_image_round_trips_through_its_bytes_and_a_short_one_is_refused() {
        let image = Image {
            width: 2,
            height: 1,
            spp: 3,
            rgb: vec![0.5, -1.0, 1e-30, f32::MAX, 0.0, 7.25],
        };
        let bytes = image.to_bytes();
        assert_eq!(bytes.len(), 20 + 6 * 4);
        assert_eq!(&bytes[20..24], &0.5f32.to_le_bytes());
        assert_eq!(Image::from_bytes(&bytes).unwrap(), image);
        let e = Image::from_bytes(&bytes[..bytes.len() - 1]).unwrap_err();
        assert!(e.contains("truncated"), "{e}");
        assert!(Image::from_bytes(b"not an image at all!").is_err());
    }

    #[test]
    fn absorbing_adds_the_sums_and_clears_the_other_film() {
        let (main, slot) = (Film::new(2, 1), Film::new(2, 1));
        main.add(0, [1.0, 0.0, 2.0]);
        slot.add(0, [0.5, 0.25, 0.0]);
        slot.add(1, [3.0, 0.0, 0.0]);
        let expected: Vec<i64> = main
            .sums()
            .iter()
            .zip(slot.sums())
            .map(|(a, b)| a + b)
            .collect();
        main.absorb(&slot, true);
        assert_eq!(main.sums(), expected);
        assert!(slot.sums().iter().all(|&v| v == 0));
        assert!(expected.iter().filter(|&&v| v != 0).count() >= 4);
    }

    /// Pages of `film`'s sums resident in memory (mincore).
    fn resident_pages(film: &Film) -> usize {
        let pages = film.sums.mapped / 4096;
        let mut vec = vec![0u8; pages];
        // SAFETY: the film's whole mapping, page-aligned; `vec` has a byte per page.
        let r = unsafe {
            libc::mincore(
                film.sums.ptr.as_ptr().cast(),
                film.sums.mapped,
                vec.as_mut_ptr(),
            )
        };
        assert_eq!(r, 0, "mincore: {}", std::io::Error::last_os_error());
        vec.iter().filter(|&&b| b & 1 != 0).count()
    }

    #[test]
    fn an_absorbed_film_gives_its_memory_back_and_can_be_written_again() {
        // 256x256 pixels of 24 bytes: 384 pages.
        let (main, slot) = (Film::new(256, 256), Film::new(256, 256));
        assert_eq!(resident_pages(&slot), 0, "a new film holds no memory");
        for p in 0..256 * 256 {
            slot.add(p, [1.0, 0.5, 0.25]);
        }
        assert_eq!(resident_pages(&slot), 384);
        main.absorb(&slot, true);
        assert_eq!(resident_pages(&slot), 0, "absorbed: released");
        assert!(slot.sums().iter().all(|&v| v == 0));
        slot.add(7, [2.0, 0.0, 0.0]);
        main.absorb(&slot, true);
        let sums = main.sums();
        assert_eq!(sums[21], 3 * (1u64 << 32) as i64);
        assert_eq!(sums[3], 1 << 32);
    }

    #[test]
    fn a_film_absorbed_without_giving_back_keeps_its_pages_and_reads_zero() {
        let (kept, given_back) = (Film::new(256, 256), Film::new(256, 256));
        let slot = Film::new(256, 256);
        for round in 0..2 {
            for main in [&kept, &given_back] {
                for p in 0..256 * 256 {
                    slot.add(p, [1.0, 0.5 * (p % 3) as f32, 0.25 + round as f32]);
                }
                let give_back = std::ptr::eq(main, &given_back);
                main.absorb(&slot, give_back);
                let pages = if give_back { 0 } else { 384 };
                assert_eq!(resident_pages(&slot), pages, "round {round}, {give_back}");
                assert!(slot.sums().iter().all(|&v| v == 0), "round {round}");
            }
            assert_eq!(kept.sums(), given_back.sums(), "round {round}");
        }
        assert!(kept.sums().iter().step_by(3).all(|&v| v != 0));
    }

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
