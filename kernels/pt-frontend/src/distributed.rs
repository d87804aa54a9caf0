//! `outcore render --mpi`: one render over several processes (built with `--features mpi`).
//!
//! Rank 0 is the master the paper's control kernel talks to: it hands out batches of sample
//! numbers on demand, so a slow node takes fewer, and finally sums every rank's exact
//! fixed-point film (an integer reduction) and writes the image and the merged statistics.
//! Every other rank runs the kernel pipeline once, for the whole render, on its own copy of
//! the scene; its control kernel asks for the next batch whenever it runs out of sample
//! numbers, through a Unix socket to this process's main thread, which relays the request to
//! rank 0 (only the main thread calls MPI). The sample numbers are disjoint and every random
//! number is keyed by them, so the image equals, bit for bit, a single process's render of
//! the same total spp.

use mpi::collective::SystemOperation;
use mpi::environment::Universe;
use mpi::traits::*;
use mpi::Threading;
use pt_common::film::{Checkpoint, Film, Image};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixListener;
use std::path::Path;

/// The MPI world of this render.
pub struct Ranks {
    universe: Universe,
}

const REQUEST: u32 = 1;

/// What rank 0 ends with.
pub struct Merged {
    /// The image of all ranks' samples.
    pub image: Image,
    /// Samples each rank rendered (rank 0: none).
    pub samples_per_rank: Vec<u32>,
    /// Each worker rank's statistics document.
    pub stats: Vec<serde_json::Value>,
}

impl Ranks {
    /// Starts MPI; a render needs rank 0 and at least one worker.
    pub fn init() -> Result<Ranks, String> {
        let (universe, _) = mpi::initialize_with_threading(Threading::Funneled)
            .ok_or("MPI could not be initialised")?;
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

    /// Renders `spp` samples of a `width` x `height` image. On a worker rank,
    /// `run(work_socket, sums_file)` runs the pipeline to completion, its control kernel
    /// asking `work_socket` for batches and leaving its exact sums in `sums_file` (a
    /// checkpoint), and returns the run's statistics. Rank 0 returns the merged result.
    pub fn render(
        &self,
        spp: u32,
        (width, height): (u32, u32),
        run: impl FnOnce(&Path, &Path) -> Result<serde_json::Value, String> + Send,
    ) -> Result<Option<Merged>, String> {
        let world = self.universe.world();
        let size = world.size();
        let n = width as usize * height as usize * 3;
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
                &vec![0i64; n][..],
                &mut total[..],
                SystemOperation::sum(),
            );
            let mut stats = Vec::new();
            for r in 1..size {
                let (bytes, _) = world.process_at_rank(r).receive_vec::<u8>();
                stats.push(serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null));
            }
            let film = Film::new(width, height);
            film.set_sums(&total)?;
            let image = Image {
                width,
                height,
                spp,
                rgb: film.resolve(spp),
            };
            return Ok(Some(Merged {
                image,
                samples_per_rank: taken,
                stats,
            }));
        }
        let base = std::env::temp_dir().join(format!(
            "outcore-mpi-{}-{}",
            std::process::id(),
            self.rank()
        ));
        let (socket, sums_file) = (base.with_extension("sock"), base.with_extension("ckpt"));
        let _ = std::fs::remove_file(&socket);
        let listener =
            UnixListener::bind(&socket).map_err(|e| format!("{}: {e}", socket.display()))?;
        let abort = |e: String| -> ! {
            eprintln!("error: rank {}: {e}", self.rank());
            world.abort(1)
        };
        let stats = std::thread::scope(|scope| {
            let engine = scope.spawn(|| run(&socket, &sums_file));
            // Relay the control kernel's requests until it has no more use for them.
            listener.set_nonblocking(true).map_err(|e| e.to_string())?;
            let stream = loop {
                match listener.accept() {
                    Ok((s, _)) => break Some(s),
                    Err(_) if engine.is_finished() => break None,
                    Err(_) => std::thread::sleep(std::time::Duration::from_millis(5)),
                }
            };
            if let Some(stream) = stream {
                stream.set_nonblocking(false).map_err(|e| e.to_string())?;
                let mut reader = BufReader::new(stream.try_clone().map_err(|e| e.to_string())?);
                let mut writer = stream;
                let mut line = String::new();
                loop {
                    line.clear();
                    if reader.read_line(&mut line).unwrap_or(0) == 0 {
                        break; // the control kernel is gone: its run has ended
                    }
                    world.process_at_rank(0).send(&[REQUEST][..]);
                    let (reply, _) = world.process_at_rank(0).receive_vec::<u32>();
                    if writeln!(writer, "{} {}", reply[0], reply[1]).is_err() || reply[1] == 0 {
                        break;
                    }
                }
            }
            engine
                .join()
                .map_err(|_| "the render thread panicked".to_string())?
        });
        let stats = stats.unwrap_or_else(|e| abort(e));
        let sums = Checkpoint::read(&sums_file)
            .unwrap_or_else(|e| abort(e))
            .sums;
        let _ = std::fs::remove_file(&socket);
        let _ = std::fs::remove_file(&sums_file);
        if sums.len() != n {
            abort(format!("film of {} channels, expected {n}", sums.len()));
        }
        world
            .process_at_rank(0)
            .reduce_into(&sums[..], SystemOperation::sum());
        world
            .process_at_rank(0)
            .send(&serde_json::to_vec(&stats).unwrap_or_default()[..]);
        Ok(None)
    }
}
