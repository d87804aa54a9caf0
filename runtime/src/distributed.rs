//! `outcore render --mpi`: one render over several processes (built with `--features mpi`).
//!
//! Rank 0 is the master the paper's control kernel talks to: it hands out batches of sample
//! numbers on demand, so a slow node takes fewer, and finally sums every rank's exact
//! fixed-point film (an integer reduction) and writes the image. Ranks 1.. each run the
//! kernel pipeline, on their own copy of the scene, over the batches they are given. The
//! sample numbers are disjoint and every random number is keyed by them, so the image equals,
//! bit for bit, a single process's render of the same total spp.

use mpi::collective::SystemOperation;
use mpi::environment::Universe;
use mpi::traits::*;
use pt_common::film::{Checkpoint, Film, Image};
use std::path::Path;

/// The MPI world of this render.
pub struct Ranks {
    universe: Universe,
}

const REQUEST: u32 = 1;

impl Ranks {
    /// Starts MPI; a render needs rank 0 and at least one worker.
    pub fn init() -> Result<Ranks, String> {
        let universe = mpi::initialize().ok_or("MPI could not be initialised")?;
        if universe.world().size() < 2 {
            return Err("--mpi needs at least two ranks (rank 0 hands out work, the others render): run it under mpirun -np 2 or more".into());
        }
        Ok(Ranks { universe })
    }

    fn rank(&self) -> i32 {
        self.universe.world().rank()
    }

    /// Runs `f` on rank 0 first and on the other ranks after it (for the scene cache).
    pub fn in_turn<T>(&self, f: impl FnOnce() -> Result<T, String>) -> Result<T, String> {
        let world = self.universe.world();
        if self.rank() == 0 {
            let r = f();
            world.barrier();
            r
        } else {
            world.barrier();
            f()
        }
    }

    /// Renders `spp` samples of a `width` x `height` image. `batch(first, count, sums_file)`
    /// renders samples `first .. first + count` on this rank and leaves their exact sums in
    /// `sums_file` (a checkpoint). Rank 0 returns the image and the samples each rank took.
    pub fn render(
        &self,
        spp: u32,
        (width, height): (u32, u32),
        batch: impl Fn(u32, u32, &Path) -> Result<(), String>,
    ) -> Result<Option<(Image, Vec<u32>)>, String> {
        let world = self.universe.world();
        let size = world.size();
        let n = width as usize * height as usize * 3;
        let mut sums = vec![0i64; n];
        if self.rank() == 0 {
            let workers = (size - 1) as u32;
            let step = (spp / (4 * workers)).max(1);
            let (mut next, mut active) = (0u32, workers);
            let mut taken = vec![0u32; size as usize];
            while active > 0 {
                let (msg, status) = world.any_process().receive_vec::<u32>();
                let from = status.source_rank();
                if msg.first() != Some(&REQUEST) {
                    return Err(format!("rank {from} sent an unknown message"));
                }
                let count = step.min(spp - next);
                world.process_at_rank(from).send(&[next, count][..]);
                if count == 0 {
                    active -= 1;
                } else {
                    next += count;
                    taken[from as usize] += count;
                }
            }
            let mut total = vec![0i64; n];
            world.process_at_rank(0).reduce_into_root(
                &sums[..],
                &mut total[..],
                SystemOperation::sum(),
            );
            let film = Film::new(width, height);
            film.set_sums(&total)?;
            return Ok(Some((
                Image {
                    width,
                    height,
                    spp,
                    rgb: film.resolve(spp),
                },
                taken,
            )));
        }
        let file = std::env::temp_dir().join(format!(
            "outcore-mpi-{}-{}.ckpt",
            std::process::id(),
            self.rank()
        ));
        loop {
            world.process_at_rank(0).send(&[REQUEST][..]);
            let (reply, _) = world.process_at_rank(0).receive_vec::<u32>();
            let (first, count) = (reply[0], reply[1]);
            if count == 0 {
                break;
            }
            if let Err(e) = batch(first, count, &file)
                .and_then(|_| Checkpoint::read(&file))
                .map(|ck| {
                    for (s, v) in sums.iter_mut().zip(&ck.sums) {
                        *s += v;
                    }
                })
            {
                eprintln!(
                    "error: rank {}: samples {first}..{}: {e}",
                    self.rank(),
                    first + count
                );
                world.abort(1);
            }
        }
        let _ = std::fs::remove_file(&file);
        world
            .process_at_rank(0)
            .reduce_into(&sums[..], SystemOperation::sum());
        Ok(None)
    }
}
