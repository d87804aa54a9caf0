//! How many sample films the control kernel keeps, and the memory they take: what it declares
//! in `init`, and in its out-of-core ask for more paths in flight, for the runtime to weigh.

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
/// admission stopped with the pipeline far below the cap, so that each chunk read served
/// fewer rays (docs/benchmarks.md, "Throughput against spp (Figure 8)").
pub const SLOTS_PER_CAP_SAMPLE: u64 = 4;

/// Memory the slot films may keep resident together between samples. Past it, a finished
/// sample's film goes back to the system when it is folded into the main film; within it,
/// its pages stay and are cleared, which saves faulting them in again for every sample
/// (a 512x512 film is 1,536 pages, faulted in again 64 times in a 64-sample render).
pub const RESIDENT_SLOT_FILM_BYTES: u64 = 64 << 20;

/// Whether the slot films of a `width` x `height` render with `slots` slots give their
/// memory back when their sample is folded in (see [`RESIDENT_SLOT_FILM_BYTES`]).
pub fn slot_films_give_back(width: u32, height: u32, slots: usize) -> bool {
    slots as u64 * width as u64 * height as u64 * Film::BYTES_PER_PIXEL > RESIDENT_SLOT_FILM_BYTES
}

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
    fn slot_films_stay_resident_only_within_their_budget() {
        use super::{slot_films_give_back, RESIDENT_SLOT_FILM_BYTES};
        // The peer scenes: six 512x512 films, 36 MiB.
        assert!(!slot_films_give_back(512, 512, 6));
        // 2048x2048 with the minimum of three slots: 288 MiB.
        assert!(slot_films_give_back(2048, 2048, MIN_SLOTS));
        // 128x128 with a million paths in flight: 258 slots, 99 MiB.
        assert!(slot_films_give_back(128, 128, 258));
        let per_film = 128 * 128 * 24;
        let most = (RESIDENT_SLOT_FILM_BYTES / per_film) as usize;
        assert!(!slot_films_give_back(128, 128, most));
        assert!(slot_films_give_back(128, 128, most + 1));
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
