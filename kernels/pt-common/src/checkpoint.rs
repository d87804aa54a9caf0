//! Checkpoints of a render: which samples are complete and the exact fixed-point sums of
//! their contributions, in a file that ends in a checksum, with the settings the render was
//! asked for (opaque here) so that it can be continued from the file alone.

use std::io::Write;
use std::path::Path;

/// Magic of a checkpoint file (its last two bytes are the format's version).
pub const CHECKPOINT_MAGIC: [u8; 8] = *b"OCCKPT03";

/// FNV-1a over `bytes`, eight at a time: the checksum that ends a checkpoint file, so that a
/// flipped byte is refused rather than resumed into a wrong image.
fn checkpoint_checksum(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut words = bytes.chunks_exact(8);
    for w in &mut words {
        h ^= u64::from_le_bytes(w.try_into().expect("eight bytes"));
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    for &b in words.remainder() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// A render's progress at a point in time: which samples are complete and the exact sums of
/// their contributions. Resuming from it and finishing gives the same sums, bit for bit, as
/// an uninterrupted render, because each sample's contributions are a pure function of the
/// sample and integer sums do not depend on order.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    /// Hash of the scene, pipeline and settings it belongs to.
    pub key: u64,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Number of the first sample of the render.
    pub first_sample: u32,
    /// Per sample of the render (`spp` of them): complete or not.
    pub completed: Vec<bool>,
    /// Fixed-point sums of the completed samples' contributions.
    pub sums: Vec<i64>,
    /// How the render was asked for, as its front end wrote it (for `outcore render`, a JSON
    /// object of its settings, so that `--resume` alone can continue it); opaque here.
    pub recipe: String,
}

impl Checkpoint {
    /// The checkpoint as its file holds it, ending in the checksum of everything before it.
    pub fn to_bytes(&self) -> Vec<u8> {
        let n = self.completed.len() + self.sums.len() * 8;
        let mut bytes = Vec::with_capacity(44 + self.recipe.len() + n);
        bytes.extend_from_slice(&CHECKPOINT_MAGIC);
        bytes.extend_from_slice(&self.key.to_le_bytes());
        for v in [
            self.width,
            self.height,
            self.first_sample,
            self.completed.len() as u32,
            self.recipe.len() as u32,
        ] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.extend_from_slice(self.recipe.as_bytes());
        bytes.extend(self.completed.iter().map(|&c| c as u8));
        for v in &self.sums {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        let sum = checkpoint_checksum(&bytes);
        bytes.extend_from_slice(&sum.to_le_bytes());
        bytes
    }

    /// Writes the checkpoint atomically (a temporary file renamed over `path`).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let tmp = path.with_extension("partial");
        {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&self.to_bytes())?;
            f.sync_all()?;
        }
        std::fs::rename(tmp, path)
    }

    /// Reads a checkpoint file, checking its format, size and checksum.
    pub fn read(path: &Path) -> Result<Checkpoint, String> {
        let bytes = std::fs::read(path)
            .map_err(|e| format!("{}: cannot read checkpoint: {e}", path.display()))?;
        Checkpoint::from_bytes(&bytes).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// A checkpoint from the bytes of its file, checking their format, size and checksum.
    pub fn from_bytes(bytes: &[u8]) -> Result<Checkpoint, String> {
        let bad = || "not a checkpoint file, or truncated".to_owned();
        if bytes.len() >= 8 && bytes[..6] == CHECKPOINT_MAGIC[..6] && bytes[..8] != CHECKPOINT_MAGIC
        {
            return Err(format!(
                "a checkpoint of format {}, this build reads format {}; render again without --resume",
                String::from_utf8_lossy(&bytes[6..8]),
                String::from_utf8_lossy(&CHECKPOINT_MAGIC[6..8])
            ));
        }
        if bytes.len() < 44 || bytes[..8] != CHECKPOINT_MAGIC {
            return Err(bad());
        }
        let (body, sum) = bytes.split_at(bytes.len() - 8);
        if checkpoint_checksum(body) != u64::from_le_bytes(sum.try_into().unwrap()) {
            return Err(
                "the checkpoint's checksum does not match its contents (the file is damaged); refusing to resume from it"
                    .to_owned(),
            );
        }
        let bytes = body;
        let u = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
        let key = u64::from_le_bytes(bytes[8..16].try_into().unwrap());
        let (width, height, first_sample, spp) = (u(16), u(20), u(24), u(28) as usize);
        let recipe_len = u(32) as usize;
        let n = width as u64 * height as u64 * 3;
        if bytes.len() as u64 != 36 + recipe_len as u64 + spp as u64 + n * 8 {
            return Err(bad());
        }
        let (recipe, rest) = bytes[36..].split_at(recipe_len);
        let recipe = String::from_utf8(recipe.to_vec()).map_err(|_| bad())?;
        let completed = rest[..spp].iter().map(|&b| b != 0).collect();
        let sums = rest[spp..]
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
            .collect();
        Ok(Checkpoint {
            key,
            width,
            height,
            first_sample,
            completed,
            sums,
            recipe,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoints_round_trip() {
        let d = std::env::temp_dir().join(format!("outcore-ckpt-{}", std::process::id()));
        let c = Checkpoint {
            key: 7,
            width: 2,
            height: 1,
            first_sample: 3,
            completed: vec![true, false, true],
            sums: vec![1, -2, 3, 4, 5, 6],
            recipe: r#"{"spp": 3}"#.into(),
        };
        c.write(&d).unwrap();
        assert_eq!(Checkpoint::read(&d).unwrap(), c);
        // Any one flipped byte, in the header, the recipe, the sample list or the sums, is
        // refused.
        let good = std::fs::read(&d).unwrap();
        for at in [9, 20, 33, 38, 47, 50, good.len() - 1] {
            let mut bad = good.clone();
            bad[at] ^= 0x10;
            std::fs::write(&d, &bad).unwrap();
            let e = Checkpoint::read(&d).unwrap_err();
            assert!(e.contains("checksum does not match"), "byte {at}: {e}");
        }
        std::fs::write(&d, b"OCCKPT03short").unwrap();
        assert!(Checkpoint::read(&d)
            .unwrap_err()
            .contains("not a checkpoint"));
        std::fs::write(&d, b"OCCKPT02 an older checkpoint").unwrap();
        let e = Checkpoint::read(&d).unwrap_err();
        assert!(e.contains("format 02") && e.contains("format 03"), "{e}");
        std::fs::remove_file(&d).unwrap();
    }
}
