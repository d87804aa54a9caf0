//! How a distributed render shares its samples out (`outcore render --mpi`, in
//! `distributed.rs`): the batches rank 0 hands out, and the union of the ranks' checkpoints.
//! Kept apart from MPI, so that it is built and tested without it.

use pt_common::checkpoint::Checkpoint;

/// The sample numbers still to hand out, in batches of a quarter of each rank's even
/// share, so that a slow rank simply takes fewer.
pub struct Batches {
    /// Per sample number: still to hand out.
    todo: Vec<bool>,
    cursor: usize,
    step: usize,
    /// Samples handed to each rank.
    pub taken: Vec<u32>,
}

impl Batches {
    /// Batches of the samples not `done`, for `ranks` ranks.
    pub fn new(done: &[bool], ranks: usize) -> Batches {
        let left = done.iter().filter(|&&d| !d).count();
        Batches {
            todo: done.iter().map(|&d| !d).collect(),
            cursor: 0,
            step: (left / (4 * ranks)).max(1),
            taken: vec![0; ranks],
        }
    }

    /// The next run of consecutive sample numbers still to do, at most a step long, for
    /// `rank`; `(0, 0)` when none is left.
    pub fn next(&mut self, rank: usize) -> (u32, u32) {
        while self.cursor < self.todo.len() && !self.todo[self.cursor] {
            self.cursor += 1;
        }
        let first = self.cursor;
        while self.cursor < self.todo.len()
            && self.todo[self.cursor]
            && self.cursor - first < self.step
        {
            self.todo[self.cursor] = false;
            self.cursor += 1;
        }
        let count = (self.cursor - first) as u32;
        self.taken[rank] += count;
        if count == 0 {
            (0, 0)
        } else {
            (first as u32, count)
        }
    }
}

/// The union of checkpoints of disjoint samples of one render: the samples any completed,
/// and the sum of their sums. `None`: none given.
pub fn union<'a>(
    parts: impl IntoIterator<Item = &'a Checkpoint>,
) -> Result<Option<Checkpoint>, String> {
    let mut merged: Option<Checkpoint> = None;
    for part in parts {
        let Some(m) = &mut merged else {
            merged = Some(part.clone());
            continue;
        };
        if (m.completed.len(), m.sums.len()) != (part.completed.len(), part.sums.len()) {
            return Err("the ranks' checkpoints are of different renders".into());
        }
        for (i, (a, &b)) in m.completed.iter_mut().zip(&part.completed).enumerate() {
            if *a && b {
                return Err(format!("sample {i} was completed by two ranks"));
            }
            *a |= b;
        }
        for (a, &b) in m.sums.iter_mut().zip(&part.sums) {
            *a = a.wrapping_add(b);
        }
    }
    Ok(merged)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_cover_the_missing_samples_once_in_runs() {
        let mut done = vec![false; 40];
        for d in done.iter_mut().skip(5).take(10) {
            *d = true;
        }
        done[30] = true;
        let mut b = Batches::new(&done, 2);
        assert_eq!(b.step, 3);
        let mut seen = [false; 40];
        loop {
            let (first, count) = b.next(1);
            if count == 0 {
                break;
            }
            assert!(count as usize <= b.step);
            for s in first..first + count {
                assert!(!done[s as usize] && !seen[s as usize]);
                seen[s as usize] = true;
            }
        }
        assert!(seen.iter().zip(&done).all(|(&s, &d)| s != d));
        assert_eq!(b.taken, vec![0, 29]);
    }

    #[test]
    fn the_union_of_disjoint_checkpoints_is_one_render_s() {
        let ck = |completed: Vec<bool>, sums: Vec<i64>| Checkpoint {
            key: 1,
            width: 1,
            height: 1,
            first_sample: 0,
            completed,
            sums,
            recipe: String::new(),
        };
        let a = ck(vec![true, false, false], vec![1, 2, 3]);
        let b = ck(vec![false, false, true], vec![10, 20, 30]);
        let u = union([&a, &b]).unwrap().unwrap();
        assert_eq!(u.completed, vec![true, false, true]);
        assert_eq!(u.sums, vec![11, 22, 33]);
        let e = union([&a, &a]).unwrap_err();
        assert!(e.contains("sample 0"), "{e}");
    }
}
