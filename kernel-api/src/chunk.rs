//! The on-disk static-data chunk format, shared by the runtime (which reads and verifies
//! chunks) and every preprocessor (which writes them).
//!
//! A chunk file is a 64-byte little-endian header followed by the payload:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `OCCHUNK\0` |
//! | 8 | 4 | format version ([`FORMAT_VERSION`]) |
//! | 12 | 4 | kind (application-defined) |
//! | 16 | 8 | payload length in bytes |
//! | 24 | 8 | payload checksum ([`checksum`]) |
//! | 32 | 4 | chunk id |
//! | 36 | 4 | reserved, zero |
//! | 40 | 8 | header checksum (over bytes 0..40) |
//! | 48 | 16 | reserved, zero |
//!
//! The payload starts at offset 64 so that a reader that loads the whole file into a
//! 16-byte-aligned buffer gets a 16-byte-aligned payload.

use std::fmt;
use std::io::{self, Write};

/// First eight bytes of every chunk file.
pub const MAGIC: [u8; 8] = *b"OCCHUNK\0";
/// Version of this header layout.
pub const FORMAT_VERSION: u32 = 1;
/// Size of the header in bytes.
pub const HEADER_LEN: usize = 64;

/// A decoded chunk header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChunkHeader {
    /// Application-defined kind.
    pub kind: u32,
    /// Payload length in bytes.
    pub payload_len: u64,
    /// Checksum of the payload.
    pub checksum: u64,
    /// The chunk's id.
    pub chunk_id: u32,
}

/// Why a chunk failed to verify.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ChunkError {
    /// The file is shorter than a header.
    TruncatedHeader {
        /// Bytes present.
        found: u64,
    },
    /// The magic bytes are wrong: not a chunk file.
    BadMagic,
    /// A header version this build cannot read.
    UnsupportedVersion {
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        expected: u32,
    },
    /// The header's own checksum does not match: the header is corrupt.
    HeaderChecksum,
    /// The payload is shorter or longer than the header says.
    PayloadLength {
        /// Length the header declares.
        expected: u64,
        /// Length present.
        found: u64,
    },
    /// The payload's checksum does not match the header's.
    PayloadChecksum {
        /// Checksum in the header.
        expected: u64,
        /// Checksum of the bytes present.
        found: u64,
    },
}

impl fmt::Display for ChunkError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ChunkError::TruncatedHeader { found } => {
                write!(
                    f,
                    "truncated: {found} bytes, shorter than the {HEADER_LEN}-byte header"
                )
            }
            ChunkError::BadMagic => write!(f, "not a chunk file (bad magic)"),
            ChunkError::UnsupportedVersion { found, expected } => {
                write!(
                    f,
                    "chunk format version {found}, this build reads version {expected}"
                )
            }
            ChunkError::HeaderChecksum => write!(f, "corrupt header (header checksum mismatch)"),
            ChunkError::PayloadLength { expected, found } => write!(
                f,
                "truncated or padded: header declares {expected} payload bytes, file has {found}"
            ),
            ChunkError::PayloadChecksum { expected, found } => write!(
                f,
                "corrupt payload: checksum {found:016x}, header says {expected:016x}"
            ),
        }
    }
}

impl std::error::Error for ChunkError {}

/// 64-bit checksum of `bytes`. Every step is a bijection of the running state, so any change
/// confined to one 8-byte word always changes the result; it is for corruption, not security.
pub fn checksum(bytes: &[u8]) -> u64 {
    Checksum::new().finish(bytes)
}

const MIX: u64 = 0x9e37_79b9_7f4a_7c15;

/// [`checksum`] computed piece by piece, so a reader can check the parts of a file it has
/// while it reads the rest: [`Checksum::blocks`] takes whole 32-byte blocks, in order, and
/// [`Checksum::finish`] the rest.
#[derive(Clone, Copy, Debug)]
pub struct Checksum {
    lanes: [u64; 4],
    len: u64,
}

impl Default for Checksum {
    fn default() -> Self {
        Checksum::new()
    }
}

impl Checksum {
    /// The state before any byte.
    pub fn new() -> Checksum {
        Checksum {
            lanes: [MIX, MIX ^ 1, MIX ^ 2, MIX ^ 3],
            len: 0,
        }
    }

    /// Feeds `bytes`, a whole number of 32-byte blocks (panics otherwise).
    #[inline]
    pub fn blocks(&mut self, bytes: &[u8]) {
        assert!(
            bytes.len().is_multiple_of(32),
            "Checksum::blocks takes whole 32-byte blocks"
        );
        // Four independent lanes keep the multiplier pipeline busy.
        for block in bytes.chunks_exact(32) {
            for (lane, word) in self.lanes.iter_mut().zip(block.chunks_exact(8)) {
                let w = u64::from_le_bytes(word.try_into().unwrap());
                *lane = (*lane ^ w).wrapping_mul(MIX);
                *lane ^= *lane >> 31;
            }
        }
        self.len += bytes.len() as u64;
    }

    /// Feeds the last bytes, any number, and returns the checksum of everything fed.
    pub fn finish(mut self, rest: &[u8]) -> u64 {
        let whole = rest.len() / 32 * 32;
        self.blocks(&rest[..whole]);
        let tail = &rest[whole..];
        let mut hash = self.len + tail.len() as u64;
        for lane in self.lanes {
            hash = (hash ^ lane).wrapping_mul(MIX);
            hash ^= hash >> 29;
        }
        for word in tail.chunks(8) {
            let mut padded = [0u8; 8];
            padded[..word.len()].copy_from_slice(word);
            hash = (hash ^ u64::from_le_bytes(padded)).wrapping_mul(MIX);
            hash ^= hash >> 29;
        }
        hash
    }
}

/// The header for `payload`.
pub fn encode_header(kind: u32, chunk_id: u32, payload: &[u8]) -> [u8; HEADER_LEN] {
    let mut h = [0u8; HEADER_LEN];
    h[0..8].copy_from_slice(&MAGIC);
    h[8..12].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    h[12..16].copy_from_slice(&kind.to_le_bytes());
    h[16..24].copy_from_slice(&(payload.len() as u64).to_le_bytes());
    h[24..32].copy_from_slice(&checksum(payload).to_le_bytes());
    h[32..36].copy_from_slice(&chunk_id.to_le_bytes());
    let header_sum = checksum(&h[0..40]);
    h[40..48].copy_from_slice(&header_sum.to_le_bytes());
    h
}

/// Writes a complete chunk (header then payload).
pub fn write_chunk(w: &mut impl Write, kind: u32, chunk_id: u32, payload: &[u8]) -> io::Result<()> {
    w.write_all(&encode_header(kind, chunk_id, payload))?;
    w.write_all(payload)
}

/// Decodes and checks a header (magic, version, header checksum).
pub fn decode_header(bytes: &[u8]) -> Result<ChunkHeader, ChunkError> {
    if bytes.len() < HEADER_LEN {
        return Err(ChunkError::TruncatedHeader {
            found: bytes.len() as u64,
        });
    }
    let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
    let u64_at = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().unwrap());
    if bytes[0..8] != MAGIC {
        return Err(ChunkError::BadMagic);
    }
    let version = u32_at(8);
    if version != FORMAT_VERSION {
        return Err(ChunkError::UnsupportedVersion {
            found: version,
            expected: FORMAT_VERSION,
        });
    }
    let reserved_zero = bytes[36..40].iter().chain(&bytes[48..64]).all(|&b| b == 0);
    if !reserved_zero || checksum(&bytes[0..40]) != u64_at(40) {
        return Err(ChunkError::HeaderChecksum);
    }
    Ok(ChunkHeader {
        kind: u32_at(12),
        payload_len: u64_at(16),
        checksum: u64_at(24),
        chunk_id: u32_at(32),
    })
}

/// Checks a payload against its header.
pub fn verify_payload(header: &ChunkHeader, payload: &[u8]) -> Result<(), ChunkError> {
    verify_payload_with(header, payload.len() as u64, || checksum(payload))
}

/// [`verify_payload`] for a payload of `len` bytes whose checksum `sum` gives (asked for only
/// when the length is right), for a reader that computed it piece by piece ([`Checksum`]).
pub fn verify_payload_with(
    header: &ChunkHeader,
    len: u64,
    sum: impl FnOnce() -> u64,
) -> Result<(), ChunkError> {
    if len != header.payload_len {
        return Err(ChunkError::PayloadLength {
            expected: header.payload_len,
            found: len,
        });
    }
    let found = sum();
    if found != header.checksum {
        return Err(ChunkError::PayloadChecksum {
            expected: header.checksum,
            found,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The checksum is part of the chunk format: existing files must keep verifying.
    #[test]
    fn checksum_is_stable_and_the_same_piece_by_piece() {
        let bytes: Vec<u8> = (0..1000u32).map(|i| (i * 7 % 251) as u8).collect();
        assert_eq!(checksum(&bytes), 0x6948_47bd_a881_7207);
        for split in [0, 32, 64, 96, 992] {
            let mut c = Checksum::new();
            c.blocks(&bytes[..split]);
            assert_eq!(
                c.finish(&bytes[split..]),
                checksum(&bytes),
                "split at {split}"
            );
        }
    }

    fn chunk(payload: &[u8]) -> Vec<u8> {
        let mut v = Vec::new();
        write_chunk(&mut v, 7, 3, payload).unwrap();
        v
    }

    #[test]
    fn round_trip() {
        let payload: Vec<u8> = (0..1000u32).map(|i| (i * 31) as u8).collect();
        let file = chunk(&payload);
        let h = decode_header(&file).unwrap();
        assert_eq!((h.kind, h.chunk_id, h.payload_len), (7, 3, 1000));
        verify_payload(&h, &file[HEADER_LEN..]).unwrap();
    }

    #[test]
    fn every_flipped_byte_is_detected() {
        let payload: Vec<u8> = (0..203u32).map(|i| (i * 7) as u8).collect();
        let file = chunk(&payload);
        for i in 0..file.len() {
            let mut bad = file.clone();
            bad[i] ^= 0x10;
            let ok = decode_header(&bad).and_then(|h| verify_payload(&h, &bad[HEADER_LEN..]));
            assert!(ok.is_err(), "flipped byte {i} went unnoticed");
        }
    }

    #[test]
    fn truncation_is_detected() {
        let file = chunk(&[1u8; 100]);
        assert_eq!(
            decode_header(&file[..10]),
            Err(ChunkError::TruncatedHeader { found: 10 })
        );
        let h = decode_header(&file).unwrap();
        assert_eq!(
            verify_payload(&h, &file[HEADER_LEN..HEADER_LEN + 50]),
            Err(ChunkError::PayloadLength {
                expected: 100,
                found: 50
            })
        );
    }
}
