//! `outcore render --mpi`: one render over several processes (built with `--features mpi`).
//!
//! Every rank, rank 0 included, runs the kernel pipeline once, for the whole render, on its
//! own copy of the scene; its control kernel asks for the next batch of sample numbers
//! whenever it runs out, through a Unix socket to its own process. Rank 0 hands the batches
//! out on demand ([`Batches`]), so a slow rank takes fewer: its own control kernel's
//! requests are answered by a thread of its own, the other ranks' come over MPI to its main
//! thread (only that thread calls MPI). At the end every rank sends rank 0 its exact
//! fixed-point sums, which it adds (an integer sum, so order does not matter) and writes as
//! the image. The sample numbers are disjoint and every random number is keyed by them, so
//! the image equals, bit for bit, a single process's render of the same total spp.
//!
//! Rank 0 waits without spinning: it probes for messages and sleeps between probes (up to
//! [`MAX_NAP`]), rather than sitting in a blocking MPI call, which MPI implementations spin
//! in, on a core its own render needs. Everything else waits in blocking system calls.
//!
//! With a checkpoint, every rank's control kernel keeps its own checkpoint as samples
//! complete; the other ranks send theirs to rank 0 as they change, and rank 0 writes their
//! union (which samples are complete, the sum of their sums: exactly a single process's
//! checkpoint of the same samples) to the file named. Resuming from it, under MPI or not,
//! hands out only the samples it lacks.

use crate::batches::{union, Batches};
use mpi::environment::Universe;
use mpi::traits::*;
use mpi::{Tag, Threading};
use pt_common::checkpoint::Checkpoint;
use pt_common::film::{Film, Image};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant, SystemTime};

/// The MPI world of this render.
pub struct Ranks {
    universe: Universe,
}

/// A rank asks for its next batch (no payload to speak of).
const TAG_REQUEST: Tag = 1;
/// Rank 0's answer: `[first, count]` sample numbers; a count of 0 means no more.
const TAG_BATCH: Tag = 2;
/// A rank's latest checkpoint, mid-render.
const TAG_PARTIAL: Tag = 3;
/// A rank's final checkpoint.
const TAG_RESULT: Tag = 4;
/// A rank's statistics document (JSON), sent after its result.
const TAG_STATS: Tag = 5;

/// The longest rank 0 sleeps between probes for messages: a batch request waits at most
/// this long, against batches that take seconds.
const MAX_NAP: Duration = Duration::from_millis(2);

/// What a rank's pipeline run is given.
pub struct RankRun<'a> {
    /// Where its control kernel asks for batches.
    pub work_socket: &'a Path,
    /// Where its control kernel keeps its checkpoint (its exact sums).
    pub sums_file: &'a Path,
    /// The checkpoint it continues (rank 0, when the render is resumed).
    pub resume: Option<&'a Path>,
    /// Seconds between its checkpoints.
    pub checkpoint_every: f64,
}

/// The render's checkpoint, which rank 0 keeps.
pub struct Checkpointing {
    /// The file.
    pub file: PathBuf,
    /// Seconds between writes (0: whenever a rank's samples complete).
    pub every: f64,
}

/// What rank 0 ends with.
pub struct Merged {
    /// The image of all ranks' completed samples.
    pub image: Image,
    /// Samples handed to each rank.
    pub samples_per_rank: Vec<u32>,
    /// Each rank's statistics document, rank 0 first.
    pub stats: Vec<serde_json::Value>,
}

/// `path`'s modification time, if it exists.
fn modified(path: &Path) -> Option<SystemTime> {
    std::fs::metadata(path).and_then(|m| m.modified()).ok()
}

/// Where rank `rank`'s control kernel connects, and where it keeps its sums.
fn rank_files(rank: i32) -> (PathBuf, PathBuf) {
    let base = std::env::temp_dir().join(format!("outcore-mpi-{}-{rank}", std::process::id()));
    (base.with_extension("sock"), base.with_extension("ckpt"))
}

/// Waits for a run's control kernel to connect to `listener`; `None` when the run ended
/// (`ended` says so) without connecting: it failed before asking for work.
fn accept_control(
    listener: &UnixListener,
    ended: impl Fn() -> bool,
) -> Result<Option<UnixStream>, String> {
    listener.set_nonblocking(true).map_err(|e| e.to_string())?;
    loop {
        match listener.accept() {
            Ok((stream, _)) => {
                stream.set_nonblocking(false).map_err(|e| e.to_string())?;
                return Ok(Some(stream));
            }
            Err(_) if ended() => return Ok(None),
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
}

impl Ranks {
    /// Starts MPI.
    pub fn init() -> Result<Ranks, String> {
        let (universe, _) = mpi::initialize_with_threading(Threading::Funneled)
            .ok_or("MPI could not be initialised")?;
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

    /// Ends the whole job after an error on this rank, which the others would wait for.
    fn abort(&self, e: String) -> ! {
        eprintln!("error: rank {}: {e}", self.rank());
        self.universe.world().abort(1)
    }

    /// Renders `spp` samples of a `width` x `height` image: `run` runs this rank's
    /// pipeline to completion and returns its statistics. `resume` is the checkpoint the
    /// render continues (rank 0's control kernel takes its sums; only its missing samples
    /// are handed out). Rank 0 returns the merged result, and keeps `checkpointing`'s file.
    pub fn render(
        &self,
        spp: u32,
        (width, height): (u32, u32),
        resume: Option<&Path>,
        checkpointing: Option<&Checkpointing>,
        run: impl FnOnce(RankRun<'_>) -> Result<serde_json::Value, String> + Send,
    ) -> Result<Option<Merged>, String> {
        let (socket, sums_file) = rank_files(self.rank());
        let _ = std::fs::remove_file(&socket);
        let listener =
            UnixListener::bind(&socket).map_err(|e| format!("{}: {e}", socket.display()))?;
        let own = RankRun {
            work_socket: &socket,
            sums_file: &sums_file,
            // Only rank 0 continues the checkpoint: its sums would count once per rank.
            resume: resume.filter(|_| self.rank() == 0),
            checkpoint_every: checkpointing.map_or(1e9, |c| c.every),
        };
        let result = if self.rank() == 0 {
            let done = match resume {
                Some(file) => Checkpoint::read(file)?.completed,
                None => vec![false; spp as usize],
            };
            self.master(&done, (width, height), &listener, checkpointing, own, run)
                .map(Some)
        } else {
            self.worker(&listener, checkpointing.map(|c| c.every), own, run)
                .map(|()| None)
        };
        let _ = std::fs::remove_file(&socket);
        let _ = std::fs::remove_file(&sums_file);
        result
    }

    /// Rank 0: renders its share, hands out batches, gathers the ranks' checkpoints
    /// (writing their union where asked) and finally their sums.
    fn master(
        &self,
        done: &[bool],
        (width, height): (u32, u32),
        listener: &UnixListener,
        checkpointing: Option<&Checkpointing>,
        own: RankRun<'_>,
        run: impl FnOnce(RankRun<'_>) -> Result<serde_json::Value, String> + Send,
    ) -> Result<Merged, String> {
        let world = self.universe.world();
        let size = world.size() as usize;
        let batches = Mutex::new(Batches::new(done, size));
        let own_sums = own.sums_file.to_owned();
        let (mut finals, mut partials) = (vec![None; size], vec![None; size]);
        let mut stats = vec![serde_json::Value::Null; size];
        let ended = AtomicBool::new(false);
        let own_stats = std::thread::scope(|scope| {
            let engine = scope.spawn(|| {
                let stats = run(own);
                ended.store(true, Ordering::Relaxed);
                stats
            });
            // This rank's own control kernel is answered here, without MPI.
            let local = scope.spawn(|| -> Result<(), String> {
                let Some(stream) = accept_control(listener, || ended.load(Ordering::Relaxed))?
                else {
                    return Ok(());
                };
                let mut reader = BufReader::new(stream.try_clone().map_err(|e| e.to_string())?);
                let mut writer = stream;
                let mut line = String::new();
                while reader.read_line(&mut line).unwrap_or(0) > 0 {
                    line.clear();
                    let (first, count) = batches.lock().expect("batches lock").next(0);
                    if writeln!(writer, "{first} {count}").is_err() || count == 0 {
                        break;
                    }
                }
                Ok(())
            });
            let mut waiting = size - 1;
            let mut nap = Duration::from_micros(50);
            let mut written: Option<(Instant, Option<SystemTime>)> = None;
            let mut fresh = false;
            while waiting > 0 || !engine.is_finished() {
                if let Some(c) = checkpointing {
                    let due = written.is_none_or(|(at, _)| at.elapsed().as_secs_f64() >= c.every);
                    if due && (fresh || written.is_none_or(|(_, m)| m != modified(&own_sums))) {
                        let parts =
                            (1..size).filter_map(|r| finals[r].as_ref().or(partials[r].as_ref()));
                        if let Err(e) = write_union(&c.file, &own_sums, parts) {
                            tracing::warn!("{e}");
                        }
                        written = Some((Instant::now(), modified(&own_sums)));
                        fresh = false;
                    }
                }
                let Some(probed) = world.any_process().immediate_matched_probe() else {
                    std::thread::sleep(nap);
                    nap = (nap * 2).min(MAX_NAP);
                    continue;
                };
                nap = Duration::from_micros(50);
                let (bytes, status) = probed.matched_receive_vec::<u8>();
                let from = status.source_rank() as usize;
                match status.tag() {
                    TAG_REQUEST => {
                        let (first, count) = batches.lock().expect("batches lock").next(from);
                        world
                            .process_at_rank(from as i32)
                            .send_with_tag(&[first, count][..], TAG_BATCH);
                    }
                    TAG_PARTIAL | TAG_RESULT => {
                        let ck = Checkpoint::from_bytes(&bytes)
                            .unwrap_or_else(|e| self.abort(format!("rank {from}'s sums: {e}")));
                        let slot = if status.tag() == TAG_RESULT {
                            &mut finals
                        } else {
                            &mut partials
                        };
                        slot[from] = Some(ck);
                        fresh = true;
                    }
                    TAG_STATS => {
                        stats[from] = serde_json::from_slice(&bytes).unwrap_or_default();
                        waiting -= 1;
                    }
                    other => self.abort(format!("rank {from} sent a message of tag {other}")),
                }
            }
            local
                .join()
                .map_err(|_| "the batch thread panicked".to_string())??;
            engine
                .join()
                .map_err(|_| "the render thread panicked".to_string())?
        });
        let own_stats = own_stats.unwrap_or_else(|e| self.abort(e));
        stats[0] = own_stats;
        let own_ck = Checkpoint::read(&own_sums).unwrap_or_else(|e| self.abort(e));
        let workers: Vec<Checkpoint> = finals
            .into_iter()
            .skip(1)
            .map(|f| f.unwrap_or_else(|| self.abort("a rank sent no result".into())))
            .collect();
        let all = union(std::iter::once(&own_ck).chain(&workers))?
            .expect("rank 0's own checkpoint at least");
        if let Some(c) = checkpointing {
            all.write(&c.file)
                .map_err(|e| format!("cannot write checkpoint {}: {e}", c.file.display()))?;
        }
        let count = all.completed.iter().filter(|&&d| d).count() as u32;
        let film = Film::new(width, height);
        film.set_sums(&all.sums)?;
        let image = Image {
            width,
            height,
            spp: count,
            rgb: film.resolve(count),
        };
        Ok(Merged {
            image,
            samples_per_rank: batches.into_inner().expect("batches lock").taken,
            stats,
        })
    }

    /// Every other rank: renders what rank 0 hands out, relaying its control kernel's
    /// requests; sends rank 0 its checkpoint as it changes (every `every` seconds, where the
    /// render keeps one), and at the end its sums and statistics.
    fn worker(
        &self,
        listener: &UnixListener,
        every: Option<f64>,
        own: RankRun<'_>,
        run: impl FnOnce(RankRun<'_>) -> Result<serde_json::Value, String> + Send,
    ) -> Result<(), String> {
        let world = self.universe.world();
        let master = world.process_at_rank(0);
        let sums_file = own.sums_file.to_owned();
        let mut sent: Option<(Instant, Option<SystemTime>)> = None;
        let mut send_partial = |force: bool| {
            let Some(every) = every else { return };
            let due = force || sent.is_none_or(|(at, _)| at.elapsed().as_secs_f64() >= every);
            let now = modified(&sums_file);
            if due && now.is_some() && sent.is_none_or(|(_, m)| m != now) {
                if let Ok(bytes) = std::fs::read(&sums_file) {
                    master.send_with_tag(&bytes[..], TAG_PARTIAL);
                }
                sent = Some((Instant::now(), now));
            }
        };
        let stats = std::thread::scope(|scope| {
            let engine = scope.spawn(|| run(own));
            if let Some(stream) = accept_control(listener, || engine.is_finished())? {
                let nap = Duration::from_secs_f64(every.unwrap_or(1.0).clamp(0.05, 1.0));
                stream
                    .set_read_timeout(Some(nap))
                    .map_err(|e| e.to_string())?;
                let mut reader = BufReader::new(stream.try_clone().map_err(|e| e.to_string())?);
                let mut writer = stream;
                let mut line = String::new();
                let mut more = true;
                loop {
                    match reader.read_line(&mut line) {
                        Ok(0) => break, // the control kernel is gone: its run has ended
                        Ok(_) if line.ends_with('\n') => {
                            line.clear();
                            let (first, count) = if more {
                                master.send_with_tag(&[0u8][..], TAG_REQUEST);
                                let (reply, _) = master.receive_vec_with_tag::<u32>(TAG_BATCH);
                                (reply[0], reply[1])
                            } else {
                                (0, 0)
                            };
                            more = count > 0;
                            if writeln!(writer, "{first} {count}").is_err() {
                                break;
                            }
                        }
                        Ok(_) => {}
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                            ) => {}
                        Err(_) => break,
                    }
                    send_partial(false);
                }
            }
            engine
                .join()
                .map_err(|_| "the render thread panicked".to_string())?
        });
        let stats = stats.unwrap_or_else(|e| self.abort(e));
        let sums = std::fs::read(&sums_file)
            .unwrap_or_else(|e| self.abort(format!("{}: {e}", sums_file.display())));
        master.send_with_tag(&sums[..], TAG_RESULT);
        let stats = serde_json::to_vec(&stats).unwrap_or_default();
        master.send_with_tag(&stats[..], TAG_STATS);
        Ok(())
    }
}

/// Writes to `file` the union of rank 0's own checkpoint (`own`, whose key and recipe it
/// takes) and the other ranks' `parts`; nothing before rank 0 has one.
fn write_union<'a>(
    file: &Path,
    own: &Path,
    parts: impl Iterator<Item = &'a Checkpoint>,
) -> Result<(), String> {
    let Ok(own) = Checkpoint::read(own) else {
        return Ok(());
    };
    let parts: Vec<&Checkpoint> = parts.collect();
    let all = union(std::iter::once(&own).chain(parts))?.expect("rank 0's own at least");
    all.write(file)
        .map_err(|e| format!("cannot write checkpoint {}: {e}", file.display()))
}
