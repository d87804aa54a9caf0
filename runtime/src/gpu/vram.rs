//! The static-data cache's VRAM tier for one device: chunk buffers under a byte budget,
//! evicted least recently used first. Which device holds a chunk is also published in the
//! RAM tier's residency table (the scheduler's G and O tags), and a chunk is in at most one
//! device's tier.

use std::collections::HashMap;

/// One device's resident chunks.
pub struct VramTier {
    budget: u64,
    max_chunk: u64,
    used: u64,
    clock: u64,
    chunks: HashMap<u32, (wgpu::Buffer, u64, u64)>,
    /// Chunks evicted over the run.
    pub evictions: u64,
    /// Largest `used` seen.
    pub peak_bytes: u64,
}

impl VramTier {
    /// An empty tier of `budget` bytes whose chunks may be at most `max_chunk` bytes.
    pub fn new(budget: u64, max_chunk: u64) -> VramTier {
        VramTier {
            budget,
            max_chunk,
            used: 0,
            clock: 0,
            chunks: HashMap::new(),
            evictions: 0,
            peak_bytes: 0,
        }
    }

    /// Whether chunk `id` is resident.
    pub fn contains(&self, id: u32) -> bool {
        self.chunks.contains_key(&id)
    }

    /// The buffer of chunk `id`, marking it used.
    pub fn get(&mut self, id: u32) -> Option<wgpu::Buffer> {
        self.clock += 1;
        let clock = self.clock;
        self.chunks.get_mut(&id).map(|(b, _, last)| {
            *last = clock;
            b.clone()
        })
    }

    /// Whether a chunk of `size` bytes can ever be resident here.
    pub fn fits(&self, size: u64) -> bool {
        size <= self.budget && size <= self.max_chunk
    }

    /// Evicts least recently used chunks until `size` more bytes fit; returns their ids.
    pub fn make_room(&mut self, size: u64) -> Vec<u32> {
        let mut gone = Vec::new();
        while self.used + size > self.budget {
            let Some((&victim, _)) = self.chunks.iter().min_by_key(|(_, (_, _, last))| *last)
            else {
                break;
            };
            gone.push(victim);
            self.remove(victim);
            self.evictions += 1;
        }
        gone
    }

    /// Adds a chunk buffer of `size` bytes.
    pub fn insert(&mut self, id: u32, buffer: wgpu::Buffer, size: u64) {
        self.clock += 1;
        if let Some((_, old, _)) = self.chunks.insert(id, (buffer, size, self.clock)) {
            self.used -= old;
        }
        self.used += size;
        self.peak_bytes = self.peak_bytes.max(self.used);
    }

    /// Drops chunk `id` (another device takes it, or eviction); true if it was here.
    pub fn remove(&mut self, id: u32) -> bool {
        match self.chunks.remove(&id) {
            Some((_, size, _)) => {
                self.used -= size;
                true
            }
            None => false,
        }
    }

    /// Drops every chunk (a new run starts with an empty tier).
    pub fn clear(&mut self) {
        self.chunks.clear();
        self.used = 0;
    }

    /// Bytes resident now.
    pub fn used(&self) -> u64 {
        self.used
    }
}
