//! A per-(kernel, chunk) queue: the items waiting for one kernel that need one static chunk,
//! stored as the blocks their jobs arrived in, so that queueing rarely copies. Blocks behind
//! the front may be spilled to disk ([`crate::spill`]) and come back when they reach it.

use crate::error::Result;
use crate::pool::{Buf, Pool};
use crate::spill::{PendingRead, SpillFile};
use std::collections::VecDeque;

/// A queued block: in RAM (with the offset of its first unconsumed byte) or spilled.
enum Block {
    Ram(Buf, usize),
    Disk { offset: u64, len: usize },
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

    /// Moves every RAM block but the front one to `spill`; returns the bytes freed.
    pub(crate) fn spill(&mut self, spill: &mut SpillFile) -> Result<usize> {
        let mut freed = 0;
        for block in self.blocks.iter_mut().skip(1) {
            if let Block::Ram(buf, 0) = block {
                let len = buf.len();
                let offset = spill.write(buf.as_slice())?;
                *block = Block::Disk { offset, len };
                freed += len;
            }
        }
        self.ram_bytes -= freed;
        Ok(freed)
    }

    /// Takes at most `most` items (of `size` bytes) from the front as one contiguous buffer,
    /// their count, and the spilled ranges still to be read into it (the caller reads them
    /// outside the engine's lock: [`crate::spill::SpillReader`]). A whole front block in RAM
    /// of `whole` to `most` items is handed over as it is; otherwise items are copied
    /// together from the front blocks. The caller lowers `items`.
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
                Some(Block::Ram(block, offset)) => {
                    let take = (block.len() - *offset).min(want - out.len());
                    out.extend_from_slice(&block.as_slice()[*offset..*offset + take]);
                    *offset += take;
                    if *offset == block.len() {
                        self.ram_bytes -= block.len();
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
        (out, most, reads)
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

    #[test]
    fn spilled_blocks_come_back_in_order_and_free_their_ram() {
        let pool = Pool::new(1 << 24);
        let mut spill = SpillFile::create(&std::env::temp_dir(), 0).unwrap();
        let mut q = Queue::default();
        for i in 0..20u32 {
            q.push(block(&pool, i * 5000..(i + 1) * 5000), 5000);
        }
        let before = q.ram_bytes;
        let freed = q.spill(&mut spill).unwrap();
        assert!(
            freed >= before * 9 / 10,
            "{freed} of {before} bytes spilled"
        );
        assert_eq!(q.ram_bytes, before - freed);
        let mut seen = Vec::new();
        let reader = spill.reader();
        while q.items > 0 {
            let (mut b, n, reads) = q.take(&pool, 7000.min(q.items as usize), 3500, 4);
            for r in &reads {
                reader.read_into(&mut b, r).unwrap();
                spill.finish_read(r);
            }
            q.items -= n as u64;
            seen.extend(values(&b));
        }
        assert_eq!(seen, (0..100_000).collect::<Vec<_>>());
        assert_eq!(q.ram_bytes, 0);
        assert_eq!(spill.read, spill.written);
    }
}
