//! A per-(kernel, chunk) queue: the items waiting for one kernel that need one static chunk,
//! stored as the blocks their jobs arrived in, so that queueing rarely copies.

use crate::pool::{Buf, Pool};
use std::collections::VecDeque;

/// Jobs up to this size are copied into the queue's last block when it has room (so queues
/// do not fragment into tiny blocks); larger ones are queued as they are, without a copy.
const MERGE_BYTES: usize = 16 << 10;

/// Items of one kernel waiting for one chunk.
#[derive(Default)]
pub(crate) struct Queue {
    /// Blocks of packed items, with the offset of the first unconsumed byte of each.
    blocks: VecDeque<(Buf, usize)>,
    /// Items queued.
    pub(crate) items: u64,
}

impl Queue {
    /// Appends a job's `n` items.
    pub(crate) fn push(&mut self, buf: Buf, n: u64) {
        match self.blocks.back_mut() {
            Some((last, _))
                if buf.len() <= MERGE_BYTES && last.capacity() - last.len() >= buf.len() =>
            {
                last.extend_from_slice(buf.as_slice())
            }
            _ => self.blocks.push_back((buf, 0)),
        }
        self.items += n;
    }

    /// Takes at most `most` items (of `size` bytes) from the front as one contiguous buffer,
    /// and their count. A whole front block that holds at least half of that is handed over
    /// as it is; otherwise items are copied together from the front blocks. The caller
    /// lowers `items`.
    pub(crate) fn take(&mut self, pool: &Pool, most: usize, size: usize) -> (Buf, usize) {
        if let Some((front, 0)) = self.blocks.front() {
            let k = front.len() / size;
            if k <= most && 2 * k >= most {
                return (self.blocks.pop_front().expect("front").0, k);
            }
        }
        let want = most * size;
        let mut out = pool.get(want);
        while out.len() < want {
            let (block, offset) = self
                .blocks
                .front_mut()
                .expect("queue holds the counted items");
            let take = (block.len() - *offset).min(want - out.len());
            out.extend_from_slice(&block.as_slice()[*offset..*offset + take]);
            *offset += take;
            if *offset == block.len() {
                self.blocks.pop_front();
            }
        }
        (out, most)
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
            let (b, n) = q.take(&pool, 7000.min(q.items as usize), 4);
            assert_eq!(values(&b).len(), n);
            q.items -= n as u64;
            seen.extend(values(&b));
        }
        assert_eq!(seen, (0..20_005).collect::<Vec<_>>());
    }
}
