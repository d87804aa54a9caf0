//! The out-of-core key-value join example, shared parts: the item layouts that cross between
//! its three kernels (`kv_source` -> `kv_lookup` -> `kv_sink`), the deterministic key stream,
//! the data set (sorted key/value chunks) and its generator, and an independent computation
//! of the checksum the pipeline must produce.
//!
//! The data set covers keys `0..key_space`; a key `k` is present unless `k % 7 == 3`, and its
//! value is [`value_of`]`(k)`. Chunk `i` holds the present keys of `[lo_i, hi_i)` as sorted
//! `(key, value)` pairs of `u64`; the manifest's `application.kv.ranges` lists the ranges.

use outcore_kernel_api::{Pod, Zeroable};
use outcore_static_data::{FileError, StaticDataWriter};
use serde_json::json;
use std::path::Path;

/// Chunk kind of a key/value chunk.
pub const CHUNK_KIND_KV: u32 = 0x4b56_0001;

/// A key to look up, and its position in the stream.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
pub struct KeyItem {
    /// The key.
    pub key: u64,
    /// Index in the source's stream.
    pub index: u64,
}

/// The result of one lookup.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
pub struct ResultItem {
    /// Index in the source's stream.
    pub index: u64,
    /// The key.
    pub key: u64,
    /// The value, 0 when missing.
    pub value: u64,
    /// 1 when the key was found.
    pub found: u64,
}

/// SplitMix64's finaliser: a bijective 64-bit mix.
pub fn mix64(mut x: u64) -> u64 {
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// The `index`-th key of the stream with `seed`, uniform over `0..key_space`.
pub fn key_at(seed: u64, index: u64, key_space: u64) -> u64 {
    mix64(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ mix64(index)) % key_space
}

/// Whether the data set holds `key`.
pub fn key_present(key: u64) -> bool {
    key % 7 != 3
}

/// The value stored for `key`.
pub fn value_of(key: u64) -> u64 {
    mix64(key ^ 0x5bd1_e995_0000_0001)
}

/// One result's contribution to the order-independent checksum (summed with wrapping adds).
pub fn fold(r: &ResultItem) -> u64 {
    mix64(r.index ^ mix64(r.key.wrapping_add(r.value) ^ (r.found << 63)))
}

/// Items, found items and checksum that a correct join of `keys` keys must produce,
/// computed directly, without the runtime.
pub fn expected(seed: u64, keys: u64, key_space: u64) -> (u64, u64, u64) {
    let (mut found, mut sum) = (0u64, 0u64);
    for index in 0..keys {
        let key = key_at(seed, index, key_space);
        let present = key_present(key);
        let r = ResultItem {
            index,
            key,
            value: if present { value_of(key) } else { 0 },
            found: present as u64,
        };
        found += present as u64;
        sum = sum.wrapping_add(fold(&r));
    }
    (keys, found, sum)
}

/// Writes the data set: keys `0..key_space` in chunks of `keys_per_chunk` consecutive keys.
/// Returns the number of chunks.
pub fn generate(
    out: &Path,
    key_space: u64,
    keys_per_chunk: u64,
    force: bool,
) -> Result<usize, FileError> {
    if key_space == 0 || keys_per_chunk == 0 {
        return Err(FileError::new(
            out,
            "key space and keys per chunk must be positive",
        ));
    }
    let mut writer = StaticDataWriter::create(out, force)?;
    let mut ranges = Vec::new();
    let mut lo = 0;
    while lo < key_space {
        let hi = (lo + keys_per_chunk).min(key_space);
        let mut payload = Vec::with_capacity(((hi - lo) * 16) as usize);
        for key in (lo..hi).filter(|&k| key_present(k)) {
            payload.extend_from_slice(&key.to_le_bytes());
            payload.extend_from_slice(&value_of(key).to_le_bytes());
        }
        writer.add_chunk(CHUNK_KIND_KV, &payload)?;
        ranges.push([lo, hi]);
        lo = hi;
    }
    let n = ranges.len();
    writer.finish(json!({"kv": {"key_space": key_space, "ranges": ranges}}))?;
    Ok(n)
}
