//! How many sample films the control kernel keeps, and the memory they take: shared by the
//! control kernel, which keeps them, and `outcore render`, which weighs them before it raises
//! the paths in flight of a scene larger than the RAM cache.

use crate::film::Film;

/// The control kernel's cap on paths under way when its config does not set one.
pub const DEFAULT_PATHS_IN_FLIGHT: u64 = 1 << 18;
/// Fewest sample numbers in progress at once (one film each).
pub const MIN_SLOTS: usize = 3;
/// Memory the slot films may take together, beyond [`MIN_SLOTS`] of them.
pub const SLOT_FILM_BYTES: u64 = 256 << 20;
/// Most sample numbers in progress at once, however small the image.
pub const MAX_SLOTS: usize = 1024;
/// Slots for each sample's worth of the cap on paths in flight. A sample holds its slot
/// until its last path ends, and out of core the last paths of a sample can wait long in
/// small queues; with one slot per sample of the cap, such samples held every slot and
/// admission stopped with the pipeline far below the cap (256 spp on the 220M-triangle
/// scene read 4.0 KB of chunks a ray; with four, 0.75 KB, and it took half the time:
/// docs/benchmarks.md, "Throughput against spp").
pub const SLOTS_PER_CAP_SAMPLE: u64 = 4;

/// Film slots for a `width` x `height` render with `cap` paths in flight.
pub fn slot_count(width: u32, height: u32, cap: u64) -> usize {
    let pixels = (width as u64 * height as u64).max(1);
    let wanted = cap.div_ceil(pixels) * SLOTS_PER_CAP_SAMPLE + 2;
    let affordable = SLOT_FILM_BYTES / (pixels * Film::BYTES_PER_PIXEL);
    wanted
        .min(affordable)
        .min(MAX_SLOTS as u64)
        .max(MIN_SLOTS as u64) as usize
}

/// The host RAM of the films of a `width` x `height` render with `slots` film slots: theirs
/// and the main film's (what the kernel declares to the runtime's memory-limit warning).
pub fn films_bytes(width: u32, height: u32, slots: usize) -> u64 {
    (slots as u64 + 1) * width as u64 * height as u64 * Film::BYTES_PER_PIXEL
}

#[cfg(test)]
mod tests {
    use super::{films_bytes, slot_count, MAX_SLOTS, MIN_SLOTS};

    #[test]
    fn the_declared_memory_is_every_slot_film_and_the_main_one() {
        // The scaling benchmark's 128x128 image with 262144 paths in flight: 66 slots.
        assert_eq!(films_bytes(128, 128, 66), 67 * 128 * 128 * 24);
        assert_eq!(films_bytes(1, 1, MAX_SLOTS), (MAX_SLOTS as u64 + 1) * 24);
    }

    #[test]
    fn slots_cover_the_paths_in_flight_within_the_film_budget() {
        // 262144 paths over 16384 pixels: 16 samples fill the cap; four times as many
        // slots, plus two.
        assert_eq!(slot_count(128, 128, 1 << 18), 66);
        // A large image: one sample covers the cap.
        assert_eq!(slot_count(512, 512, 1 << 18), 6);
        // An 8K image: the budget allows fewer than the minimum, which still holds.
        assert_eq!(slot_count(7680, 4320, 1 << 24), MIN_SLOTS);
        // A small image with a huge cap: bounded by the film budget (24 bytes a pixel)...
        assert_eq!(
            slot_count(128, 128, 1 << 40),
            (256 << 20) / (128 * 128 * 24)
        );
        // ... and a tiny one by the slot cap.
        assert_eq!(slot_count(1, 1, 1 << 40), MAX_SLOTS);
    }
}
