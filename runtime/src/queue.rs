//! A per-(kernel, chunk) queue: the items waiting for one kernel that need one static chunk,
//! stored as the blocks their jobs arrived in, so that queueing rarely copies. Blocks behind
//! the front may be spilled to disk ([`crate::spill`]) and come back when they reach it.

use crate::pool::{Buf, Pool};
use crate::spill::{PendingRead, SpillFile};
use std::collections::VecDeque;
use std::sync::Arc;

/// A queued block: in RAM (with the offset of its first unconsumed byte), on its way to the
/// spill file, or spilled.
enum Block {
    Ram(Buf, usize),
    /// Being written to the spill file at `offset` by the thread that spilled it, which
    /// holds the other reference to `buf`. Items taken meanwhile are copied from `buf`, from
    /// byte `taken` on.
    Writing {
        buf: Arc<Buf>,
        taken: usize,
        offset: u64,
    },
    Disk {
        offset: u64,
        len: usize,
    },
}

/// Jobs up to this size are copied into the queue's last block when it has room (so queues
/// do not fragment into tiny blocks); larger ones are queued as they are, without a copy.
const MERGE_BYTES: usize = 16 << 10;

/// Items of one kernel waiting for one chunk.
#[derive(Default)]
pub(crate) struct Queue {
    /// Blocks of packed items.
    blocks: VecDeque<Block>,
    /// Items queued.
    pub(crate) items: u64,
    /// Bytes of the blocks held in RAM.
    pub(crate) ram_bytes: usize,
}

impl Queue {
    /// Appends a job's `n` items.
    pub(crate) fn push(&mut self, buf: Buf, n: u64) {
        self.ram_bytes += buf.len();
        match self.blocks.back_mut() {
            Some(Block::Ram(last, _))
                if buf.len() <= MERGE_BYTES && last.capacity() - last.len() >= buf.len() =>
            {
                last.extend_from_slice(buf.as_slice())
            }
            _ => self.blocks.push_back(Block::Ram(buf, 0)),
        }
        self.items += n;
    }

    /// Bytes [`Queue::spill`] would move: those of the RAM blocks behind the front one.
    pub(crate) fn spillable_bytes(&self) -> usize {
        match self.blocks.front() {
            Some(Block::Ram(front, _)) => self.ram_bytes - front.len(),
            _ => self.ram_bytes,
        }
    }

    /// Starts moving every RAM block but the front one to `spill`: reserves their place in
    /// the file and returns each offset with the block, for the caller to write
    /// ([`crate::spill::SpillIo::write`]) and then report with [`Queue::wrote`]. The blocks
    /// no longer count in `ram_bytes`.
    pub(crate) fn spill(&mut self, spill: &mut SpillFile) -> Vec<(u64, Arc<Buf>)> {
        let mut writes = Vec::new();
        for block in self.blocks.iter_mut().skip(1) {
            if !matches!(block, Block::Ram(_, 0)) {
                continue;
            }
            let moving = std::mem::replace(block, Block::Disk { offset: 0, len: 0 });
            let Block::Ram(buf, _) = moving else {
                unreachable!("matched above")
            };
            let buf = Arc::new(buf);
            let offset = spill.reserve(buf.len() as u64);
            self.ram_bytes -= buf.len();
            writes.push((offset, buf.clone()));
            *block = Block::Writing {
                buf,
                taken: 0,
                offset,
            };
        }
        writes
    }

    /// Records the block being written at `offset` as on disk; returns how many of its
    /// bytes were taken from memory meanwhile (which the file will never be asked for), or
    /// `None` when all of them were and the block is gone.
    pub(crate) fn wrote(&mut self, offset: u64) -> Option<usize> {
        let block = self
            .blocks
            .iter_mut()
            .find(|b| matches!(b, Block::Writing { offset: o, .. } if *o == offset))?;
        let Block::Writing { buf, taken, .. } = block else {
            unreachable!("found above")
        };
        let taken = *taken;
        *block = Block::Disk {
            offset: offset + taken as u64,
            len: buf.len() - taken,
        };
        Some(taken)
    }

    /// Takes at most `most` items (of `size` bytes) from the front as one contiguous buffer,
    /// their count, and the spilled ranges still to be read into it (the caller reads them
    /// outside the engine's lock: [`crate::spill::SpillReader`]). A whole front block in RAM
    /// of `whole` to `most` items is handed over as it is; otherwise items are copied
    /// together from the front blocks, up to the next block that could go whole (which is
    /// left for the next take rather than split, so that one small block does not make every
    /// later take a copy). The caller lowers `items`.
    pub(crate) fn take(
        &mut self,
        pool: &Pool,
        most: usize,
        whole: usize,
        size: usize,
    ) -> (Buf, usize, Vec<PendingRead>) {
        if let Some(Block::Ram(front, 0)) = self.blocks.front() {
            let k = front.len() / size;
            if k <= most && k >= whole {
                let Some(Block::Ram(buf, _)) = self.blocks.pop_front() else {
                    unreachable!("front checked above")
                };
                self.ram_bytes -= buf.len();
                return (buf, k, Vec::new());
            }
        }
        let want = most * size;
        let mut out = pool.get(want);
        let mut reads = Vec::new();
        while out.len() < want {
            match self.blocks.front_mut() {
                Some(Block::Ram(block, 0))
                    if !out.is_empty() && (whole..=most).contains(&(block.len() / size)) =>
                {
                    break
                }
                Some(Block::Ram(block, offset)) => {
                    let take = (block.len() - *offset).min(want - out.len());
                    out.extend_from_slice(&block.as_slice()[*offset..*offset + take]);
                    *offset += take;
                    if *offset == block.len() {
                        self.ram_bytes -= block.len();
                        self.blocks.pop_front();
                    }
                }
                Some(Block::Writing { buf, taken, .. }) => {
                    let take = (buf.len() - *taken).min(want - out.len());
                    out.extend_from_slice(&buf.as_slice()[*taken..*taken + take]);
                    *taken += take;
                    if *taken == buf.len() {
                        self.blocks.pop_front();
                    }
                }
                Some(Block::Disk { offset, len }) => {
                    // Whole items: the block and the batch are both multiples of `size`.
                    let take = (*len).min(want - out.len());
                    let at = out.len();
                    out.extend_uninit(take);
                    reads.push(PendingRead {
                        at,
                        offset: *offset,
                        len: take,
                    });
                    *offset += take as u64;
                    *len -= take;
                    if *len == 0 {
                        self.blocks.pop_front();
                    }
                }
                None => panic!("queue holds the counted items"),
            }
        }
        let n = out.len() / size;
        (out, n, reads)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block(pool: &Pool, values: std::ops::Range<u32>) -> Buf {
        let mut b = pool.get(4 * values.len());
        for v in values {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b
    }

    fn values(b: &Buf) -> Vec<u32> {
        b.as_slice()
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    #[test]
    fn items_come_out_in_order_across_blocks() {
        let pool = Pool::new(1 << 24);
        let mut q = Queue::default();
        q.push(block(&pool, 0..10), 10);
        q.push(block(&pool, 10..20_000), 19_990);
        q.push(block(&pool, 20_000..20_005), 5);
        let mut seen = Vec::new();
        while q.items > 0 {
            let (b, n, reads) = q.take(&pool, 7000.min(q.items as usize), 3500, 4);
            assert!(reads.is_empty());
            assert_eq!(values(&b).len(), n);
            q.items -= n as u64;
            seen.extend(values(&b));
        }
        assert_eq!(seen, (0..20_005).collect::<Vec<_>>());
    }

    #[test]
    fn a_front_block_of_whole_to_most_items_is_handed_over_without_a_copy() {
        let pool = Pool::new(1 << 24);
        let mut q = Queue::default();
        let first = block(&pool, 0..5000);
        let first_at = first.as_slice().as_ptr();
        q.push(first, 5000);
        q.push(block(&pool, 5000..10_000), 5000);
        let second = match q.blocks.back() {
            Some(Block::Ram(b, 0)) => b.as_slice().as_ptr(),
            _ => unreachable!("pushed in RAM"),
        };
        // 5000 items, within [whole, most]: the block itself.
        let (b, n, _) = q.take(&pool, 7000, 4000, 4);
        assert_eq!(b.as_slice().as_ptr(), first_at, "handed over, not copied");
        assert_eq!((n, values(&b)), (5000, (0..5000).collect::<Vec<_>>()));
        q.items -= n as u64;
        // Below `whole`: copied into a batch of `most` (here all that is left).
        let (b, n, _) = q.take(&pool, 5000, 6000, 4);
        assert_eq!(n, 5000);
        assert_ne!(b.as_slice().as_ptr(), second, "copied, not handed over");
        assert_eq!(values(&b), (5000..10_000).collect::<Vec<_>>());
    }

    /// A small front block is copied into a batch that stops short of the next block that
    /// could go whole, which then goes whole, instead of being split (and every take after it
    /// copied).
    #[test]
    fn a_copied_batch_stops_before_a_block_that_can_go_whole() {
        let pool = Pool::new(1 << 24);
        let mut q = Queue::default();
        // Above MERGE_BYTES each, so not merged into the block before.
        q.push(block(&pool, 0..5000), 5000);
        q.push(block(&pool, 5000..13_000), 8000);
        q.push(block(&pool, 13_000..21_000), 8000);
        let third = match q.blocks.back() {
            Some(Block::Ram(b, 0)) => b.as_slice().as_ptr(),
            _ => unreachable!("pushed in RAM"),
        };
        // 5000 is below `whole` (6000): copied, and the batch ends there.
        let (b, n, _) = q.take(&pool, 10_000, 6000, 4);
        assert_eq!((n, values(&b)), (5000, (0..5000).collect::<Vec<_>>()));
        q.items -= n as u64;
        let (b, n, _) = q.take(&pool, 10_000, 6000, 4);
        assert_eq!((n, values(&b)), (8000, (5000..13_000).collect::<Vec<_>>()));
        q.items -= n as u64;
        let (b, n, _) = q.take(&pool, 10_000, 6000, 4);
        assert_eq!(
            b.as_slice().as_ptr(),
            third,
            "the last block went whole too"
        );
        assert_eq!(n, 8000);
    }

    /// Writes what `q.spill` handed out and reports it, as the engine does.
    fn spill_all(q: &mut Queue, spill: &mut SpillFile) -> usize {
        let writes = q.spill(spill);
        let io = spill.io();
        for (offset, buf) in &writes {
            io.write(buf.as_slice(), *offset).unwrap();
            io.settle(&spill.wrote(*offset, buf.len() as u64));
            match q.wrote(*offset) {
                Some(taken) => spill.discard(taken as u64),
                None => spill.discard(buf.len() as u64),
            }
        }
        writes.iter().map(|(_, b)| b.len()).sum()
    }

    #[test]
    fn spilled_blocks_come_back_in_order_and_free_their_ram() {
        let pool = Pool::new(1 << 24);
        let mut spill = SpillFile::create(&std::env::temp_dir(), 0).unwrap();
        let mut q = Queue::default();
        for i in 0..20u32 {
            q.push(block(&pool, i * 5000..(i + 1) * 5000), 5000);
        }
        let before = q.ram_bytes;
        let freed = spill_all(&mut q, &mut spill);
        assert!(
            freed >= before * 9 / 10,
            "{freed} of {before} bytes spilled"
        );
        assert_eq!(q.ram_bytes, before - freed);
        assert!(
            pool.in_use() <= (before - freed + (64 << 10)) as u64,
            "the spilled blocks' memory is back in the pool"
        );
        let mut seen = Vec::new();
        let io = spill.io();
        let (mut ranges, mut calls) = (0, 0);
        while q.items > 0 {
            let (mut b, n, reads) = q.take(&pool, 7000.min(q.items as usize), 3500, 4);
            // The blocks were spilled together, so one batch's ranges lie end to end in the
            // file as in the batch: one read each.
            let issued = io.read_all_into(&mut b, &reads).unwrap();
            assert_eq!(issued, u64::from(!reads.is_empty()), "{reads:?}");
            for r in &reads {
                spill.finish_read(r);
            }
            ranges += reads.len();
            calls += issued;
            q.items -= n as u64;
            seen.extend(values(&b));
        }
        assert!(ranges as u64 > calls, "{ranges} ranges in {calls} reads");
        assert_eq!(seen, (0..100_000).collect::<Vec<_>>());
        assert_eq!(q.ram_bytes, 0);
        assert_eq!(spill.read, spill.written);
    }

    #[test]
    fn only_the_blocks_behind_the_front_one_can_be_spilled() {
        let pool = Pool::new(1 << 24);
        let mut spill = SpillFile::create(&std::env::temp_dir(), 0).unwrap();
        let mut q = Queue::default();
        q.push(block(&pool, 0..5000), 5000);
        assert_eq!(q.spillable_bytes(), 0, "a lone front block stays");
        q.push(block(&pool, 5000..10_000), 5000);
        q.push(block(&pool, 10_000..15_000), 5000);
        assert_eq!(q.spillable_bytes(), 2 * 20_000);
        assert_eq!(spill_all(&mut q, &mut spill), 2 * 20_000);
        assert_eq!(q.spillable_bytes(), 0);
        // Part of the front taken: the rest of it still stays.
        let (_, n, reads) = q.take(&pool, 100, 5000, 4);
        assert!(reads.is_empty());
        q.items -= n as u64;
        q.push(block(&pool, 15_000..15_010), 10);
        assert_eq!(q.spillable_bytes(), 40);
    }

    #[test]
    fn items_taken_while_their_block_is_being_written_come_from_memory() {
        let pool = Pool::new(1 << 24);
        let mut spill = SpillFile::create(&std::env::temp_dir(), 0).unwrap();
        let mut q = Queue::default();
        for i in 0..4u32 {
            q.push(block(&pool, i * 5000..(i + 1) * 5000), 5000);
        }
        // Blocks 1 to 3 are on their way to the file: nothing written yet.
        let writes = q.spill(&mut spill);
        assert_eq!(writes.len(), 3);
        // The front block and half of block 1, all from memory.
        let (b, n, reads) = q.take(&pool, 7500, 100_000, 4);
        assert!(
            reads.is_empty(),
            "nothing is read from a block not yet written"
        );
        assert_eq!(values(&b), (0..7500).collect::<Vec<_>>());
        q.items -= n as u64;
        // Block 1 is taken whole before its write is reported.
        let (b, n, reads) = q.take(&pool, 2500, 100_000, 4);
        assert!(reads.is_empty());
        assert_eq!(values(&b), (7500..10_000).collect::<Vec<_>>());
        q.items -= n as u64;
        let io = spill.io();
        for (offset, buf) in &writes {
            io.write(buf.as_slice(), *offset).unwrap();
            spill.wrote(*offset, buf.len() as u64);
        }
        assert_eq!(q.wrote(writes[0].0), None, "block 1 is gone");
        spill.discard(writes[0].1.len() as u64);
        assert_eq!(q.wrote(writes[1].0), Some(0));
        // Half of block 2, then the rest of it and block 3, from the file.
        let mut seen = Vec::new();
        for most in [2500, 7500] {
            let (mut b, n, reads) = q.take(&pool, most, 100_000, 4);
            for r in &reads {
                io.read_into(&mut b, r).unwrap();
                spill.finish_read(r);
            }
            q.items -= n as u64;
            seen.extend(values(&b));
            if most == 2500 {
                // Block 3 is reported written after part of block 2 was read back.
                assert_eq!(q.wrote(writes[2].0), Some(0));
            }
        }
        assert_eq!(seen, (10_000..20_000).collect::<Vec<_>>());
        assert_eq!(q.items, 0);
        assert_eq!(spill.read + writes[0].1.len() as u64, spill.written);
    }
}
