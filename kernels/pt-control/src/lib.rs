//! `pt_control`: the path tracer's control kernel (CPU only), source and sink of all
//! transient data (paper section 4).
//!
//! As a source it emits image-sample requests in compact sub-image form (a tile and a sample
//! number) on port `tiles`, sample-major so the image converges evenly, while no more than
//! `max_paths_in_flight` paths are under way (it waits for results otherwise). It receives
//! every stage's [`ControlMsg`]: it adds contributions to a fixed-point film (exact and
//! order-independent), gives escaped rays a constant sky's light (and sends them on port
//! `sky`, to the sky stage that reads the environment image's tiles, where the environment
//! is an image: they come back with its light), applies Russian roulette and the depth cap
//! to shaded paths and sends survivors' continuation rays on port `rays`.
//!
//! Each sample number in progress has its own film slot ([`pt_common::film_slots`] says how
//! many): enough for four times as many samples as `max_paths_in_flight` paths make, plus
//! two (so new samples start while the last paths of older ones finish), within a film
//! budget and a slot cap. On a small image many samples are under way at once, which is
//! what keeps chunk batches large out of core. The films (24 bytes a pixel each) are the
//! kernel's own memory, declared to the runtime's memory-limit warning ([`films_bytes`]):
//! `max_paths_in_flight` sizes them. That is an upper bound: where the slot films together
//! pass 64 MiB (`film_slots::RESIDENT_SLOT_FILM_BYTES`), a slot's film holds memory only
//! while its sample is in progress, and gives it back when the sample is folded into the
//! main film (`Film::absorb`); within it, the pages stay for the next sample. A
//! sample is complete when all its paths have ended and every light sample it asked for has
//! come back; its slot is then folded into the main film. Checkpoints hold the main film and
//! the set of complete samples, so a resumed render computes exactly the missing samples and
//! ends with the same sums as an uninterrupted one. At the end (or when the run is
//! cancelled) it hands the image, averaging the complete samples, to the host as the result
//! `image` (`pt_common::film::Image::to_bytes`), and writes it to the file `output` names, if
//! any.
//!
//! Out of core (static data larger than the RAM cache), a chunk read serves the rays queued
//! for it, and those grow with the paths in flight: with the default cap, each wave of
//! paths reads the scene again. So the kernel asks the runtime (`Kernel::out_of_core`) to
//! raise `max_paths_in_flight` to [`OUT_OF_CORE_PATHS`], with the films that cap sizes as its
//! memory and [`SPILL_BYTES_PER_PATH`] of disk per path for the queues that then spill. It
//! asks only where the frame is at least [`FRAME_CAPS`] raised caps long: a frame of one
//! cap's paths is under way all at once, and its drain, not the cap, sets the reads
//! (docs/benchmarks.md, "More paths in flight out of core"). The image does not change.
//!
//! It reads `spp`, `first_sample`, `max_depth`, `seed`, `sampler` and `max_paths_in_flight` from the
//! pipeline's parameters ([`pt_common::parameters`]); its own config:
//!
//! | key | type | meaning | default |
//! |---|---|---|---|
//! | `output` | string | framebuffer file to write (`pt_common::film::Image` format) as well | none |
//! | `tile` | integer > 0 | tile edge in pixels | 16 |
//! | `checkpoint` | string | checkpoint file to write as samples complete | none |
//! | `checkpoint_every` | number | seconds between checkpoints (0: at every completed sample) | 60 |
//! | `resume` | string | checkpoint file to continue from | none |
//! | `work_socket` | string | Unix socket to ask for batches of sample numbers (`next` -> `FIRST COUNT`, `0 0` = no more), instead of rendering all `spp`: how a rank of a distributed render talks to its master | none |
//! | `checkpoint_key` | string | hex hash of scene, pipeline and settings, stored in checkpoints and required to match on resume | `"0"` |
//! | `checkpoint_recipe` | string | stored in checkpoints as it is: how the render was asked for, for its front end to read back on resume | `""` |
//!
//! A checkpoint that cannot be written does not stop the render, whose image is worth more:
//! the next one tries again, and where the last (at the end) fails too, the kernel's report
//! says why in `checkpoint_error` (null otherwise), beside the image it still gives.
//!
//! ```json
//! {"name": "control", "plugin": "pt_control", "config": {"output": "frame.ocfb"}}
//! ```

use outcore_kernel_api::out_of_core::Raise;
use outcore_kernel_api::{
    export_kernel, InitContext, Kernel, KernelSpec, OutOfCore, Outputs, Results, Task,
};
use pt_common::checkpoint::Checkpoint;
use pt_common::film::{Film, Image};
use pt_common::film_slots::{films_bytes, slot_count, slot_films_give_back};
use pt_common::integrator::{continue_path, environment_light};
use pt_common::items::{
    ControlMsg, RayItem, TileRequest, MSG_ESCAPED, MSG_LIGHT, MSG_LIGHT_REQUESTED, MSG_OCCLUDED,
    MSG_SHADED, MSG_SKY,
};
use pt_common::parameters::Settings;
use pt_common::scene::{parse_config, Scene};
use serde::Deserialize;
use std::sync::atomic::{AtomicI64, AtomicU32, AtomicU64, Ordering::Relaxed, Ordering::SeqCst};
use std::sync::Mutex;
use std::time::Instant;

const FREE: u32 = u32::MAX;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {
    output: Option<String>,
    #[serde(default = "default_tile")]
    tile: u32,
    checkpoint: Option<String>,
    #[serde(default = "default_every")]
    checkpoint_every: f64,
    resume: Option<String>,
    #[serde(default = "default_key")]
    checkpoint_key: String,
    #[serde(default)]
    checkpoint_recipe: String,
    work_socket: Option<String>,
}

fn default_tile() -> u32 {
    16
}
fn default_every() -> f64 {
    60.0
}
fn default_key() -> String {
    "0".into()
}

/// The film and counters of one sample number in progress.
struct Slot {
    /// Index (0-based within this render) of the sample using the slot, or `FREE`.
    sample: AtomicU32,
    film: Film,
    finished_paths: AtomicU64,
    /// Light samples asked for minus light results received.
    pending_lights: AtomicI64,
}

struct Completion {
    completed: Vec<bool>,
    count: u32,
    last_checkpoint: Instant,
    /// Why the last checkpoint could not be written, if it could not. The render goes on
    /// (its image is worth more than a checkpoint), tries again at the next one, and reports
    /// it at the end where the last try fails too.
    checkpoint_error: Option<String>,
}

struct Control {
    output: Option<String>,
    /// Light that paths leaving the scene gather.
    environment: Option<pt_common::scene::Environment>,
    width: u32,
    height: u32,
    spp: u32,
    first_sample: u32,
    max_depth: u32,
    sampler: pt_common::rng::Sampler,
    tile: u32,
    tiles_x: u32,
    tiles_per_sample: u64,
    cap: u64,
    checkpoint: Option<String>,
    checkpoint_every: f64,
    checkpoint_recipe: String,
    key: u64,
    /// Sample indices to render, in order (grows as batches arrive from `work`).
    todo: Mutex<Vec<u32>>,
    /// Where further batches come from, if anywhere.
    work: Option<Mutex<std::io::BufReader<std::os::unix::net::UnixStream>>>,
    /// No more sample indices will be added to `todo`.
    exhausted: std::sync::atomic::AtomicBool,
    next_request: AtomicU64,
    in_flight: AtomicU64,
    finished: AtomicU64,
    slots: Vec<Slot>,
    /// Whether a folded-in slot film gives its memory back ([`slot_films_give_back`]).
    give_back: bool,
    main: Film,
    completion: Mutex<Completion>,
}

impl Control {
    fn paths_per_sample(&self) -> u64 {
        self.width as u64 * self.height as u64
    }

    /// The sample index of request `r`, and the number of requests known so far.
    fn sample_of(&self, r: u64) -> (Option<u32>, u64) {
        let todo = self.todo.lock().expect("todo lock");
        (
            todo.get((r / self.tiles_per_sample) as usize).copied(),
            todo.len() as u64 * self.tiles_per_sample,
        )
    }

    /// Asks the work socket for the next batch; false when there is none.
    fn fetch_batch(&self) -> Result<bool, String> {
        use std::io::{BufRead, Write};
        let Some(work) = &self.work else {
            return Ok(false);
        };
        let mut stream = work.lock().map_err(|_| "work socket lock poisoned")?;
        if self.exhausted.load(SeqCst) {
            return Ok(false);
        }
        // Another pump may have fetched a batch while this one waited for the socket.
        if self.next_request.load(SeqCst) < self.sample_of(0).1 {
            return Ok(true);
        }
        stream
            .get_mut()
            .write_all(b"next\n")
            .map_err(|e| format!("work socket: {e}"))?;
        let mut line = String::new();
        stream
            .read_line(&mut line)
            .map_err(|e| format!("work socket: {e}"))?;
        let mut words = line.split_whitespace().map(str::parse::<u32>);
        let (Some(Ok(first)), Some(Ok(count))) = (words.next(), words.next()) else {
            return Err(format!("work socket sent {line:?}, expected two numbers"));
        };
        if count == 0 {
            self.exhausted.store(true, SeqCst);
            return Ok(false);
        }
        if first < self.first_sample || first + count > self.first_sample + self.spp {
            return Err(format!(
                "work socket gave samples {first}..{}, outside this render's",
                first + count
            ));
        }
        self.todo
            .lock()
            .map_err(|_| "todo lock poisoned")?
            .extend((first - self.first_sample)..(first - self.first_sample + count));
        Ok(true)
    }

    fn request(&self, r: u64) -> TileRequest {
        let sample = self.sample_of(r).0.expect("known request") + self.first_sample;
        let t = (r % self.tiles_per_sample) as u32;
        let (x0, y0) = (
            (t % self.tiles_x) * self.tile,
            (t / self.tiles_x) * self.tile,
        );
        TileRequest {
            x0,
            y0,
            w: self.tile.min(self.width - x0),
            h: self.tile.min(self.height - y0),
            sample,
            reserved: [0; 3],
        }
    }

    /// Claims the slot of sample index `idx`, or false while an older sample holds it.
    fn claim(&self, idx: u32) -> bool {
        let slot = &self.slots[idx as usize % self.slots.len()];
        match slot.sample.compare_exchange(FREE, idx, SeqCst, SeqCst) {
            Ok(_) => true,
            Err(current) => current == idx,
        }
    }

    fn pump(&self, out: &mut Outputs<'_>) -> Result<(), String> {
        let tile_paths = (self.tile * self.tile) as u64;
        let mut tiles = Vec::new();
        while tiles.len() < 256 {
            let r = self.next_request.load(SeqCst);
            let (sample, known) = self.sample_of(r);
            let Some(sample) = sample else {
                if r >= known && self.fetch_batch()? {
                    continue;
                }
                break;
            };
            if !self.claim(sample) {
                break;
            }
            // Reserve a full tile's paths under the cap atomically (pumps may run at once);
            // an empty pipeline always takes one tile, however small the cap.
            let cap = self.cap;
            let reserved = self.in_flight.fetch_update(SeqCst, SeqCst, |f| {
                (f == 0 || f + tile_paths <= cap).then_some(f + tile_paths)
            });
            if reserved.is_err() {
                break;
            }
            if self
                .next_request
                .compare_exchange(r, r + 1, SeqCst, SeqCst)
                .is_err()
            {
                // Another pump took this request; try the next one.
                self.in_flight.fetch_sub(tile_paths, SeqCst);
                continue;
            }
            let req = self.request(r);
            // Edge tiles are smaller: give back what they do not use.
            self.in_flight
                .fetch_sub(tile_paths - (req.w * req.h) as u64, SeqCst);
            tiles.push(req);
        }
        out.extend(0, &tiles)?;
        let (_, known) = self.sample_of(0);
        if self.exhausted.load(SeqCst) && self.next_request.load(SeqCst) >= known {
            out.source_done();
        } else if tiles.is_empty() {
            out.source_wait();
        }
        Ok(())
    }

    fn slot_of(&self, sample: u32) -> Result<(u32, &Slot), String> {
        let idx = sample
            .checked_sub(self.first_sample)
            .filter(|&i| i < self.spp)
            .ok_or_else(|| format!("message for sample {sample}, outside this render's samples"))?;
        let slot = &self.slots[idx as usize % self.slots.len()];
        if slot.sample.load(SeqCst) != idx {
            return Err(format!(
                "message for sample {sample}, which is not in progress"
            ));
        }
        Ok((idx, slot))
    }

    /// Folds sample `idx`'s slot into the main film if the sample is complete.
    fn try_complete(&self, idx: u32) -> Result<(), String> {
        let slot = &self.slots[idx as usize % self.slots.len()];
        if slot.finished_paths.load(SeqCst) != self.paths_per_sample()
            || slot.pending_lights.load(SeqCst) != 0
        {
            return Ok(());
        }
        let mut c = self
            .completion
            .lock()
            .map_err(|_| "completion lock poisoned")?;
        if slot.sample.load(SeqCst) != idx || c.completed[idx as usize] {
            return Ok(());
        }
        self.main.absorb(&slot.film, self.give_back);
        slot.finished_paths.store(0, SeqCst);
        slot.pending_lights.store(0, SeqCst);
        c.completed[idx as usize] = true;
        c.count += 1;
        slot.sample.store(FREE, SeqCst);
        if self.checkpoint.is_some()
            && c.last_checkpoint.elapsed().as_secs_f64() >= self.checkpoint_every
        {
            c.checkpoint_error = self.write_checkpoint(&c).err();
            c.last_checkpoint = Instant::now();
        }
        Ok(())
    }

    fn write_checkpoint(&self, c: &Completion) -> Result<(), String> {
        let Some(path) = &self.checkpoint else {
            return Ok(());
        };
        let ck = Checkpoint {
            key: self.key,
            width: self.width,
            height: self.height,
            first_sample: self.first_sample,
            completed: c.completed.clone(),
            sums: self.main.sums(),
            recipe: self.checkpoint_recipe.clone(),
        };
        ck.write(std::path::Path::new(path))
            .map_err(|e| format!("cannot write checkpoint {path}: {e}"))
    }
}

/// The cap on paths in flight the kernel asks for out of core. Half of it does not pay for
/// its memory, so there is no step between it and the default.
pub const OUT_OF_CORE_PATHS: u64 = 1 << 20;

/// Disk the spilled queues may take per path in flight (what the spill directory must have
/// free for the raise), with room over what such renders' spill files peak at.
pub const SPILL_BYTES_PER_PATH: u64 = 4096;

/// A frame must be at least this many raised caps long for the kernel to ask for the raise.
pub const FRAME_CAPS: u64 = 4;

impl Kernel for Control {
    fn out_of_core(ctx: &InitContext<'_>) -> Result<OutOfCore, String> {
        let scene = Scene::from_application_json(ctx.application_json)?;
        let settings = Settings::parse(ctx.parameters_json, &scene)?;
        let (width, height) = (scene.camera.width, scene.camera.height);
        let frame = width as u64 * height as u64 * settings.spp as u64;
        if frame < FRAME_CAPS * OUT_OF_CORE_PATHS {
            return Ok(OutOfCore::Keep(format!(
                "the frame is {frame} paths, fewer than {FRAME_CAPS} times {OUT_OF_CORE_PATHS}"
            )));
        }
        let slots = slot_count(width, height, OUT_OF_CORE_PATHS);
        Ok(OutOfCore::Raise(Raise {
            parameter: "max_paths_in_flight".into(),
            value: OUT_OF_CORE_PATHS,
            host_memory_bytes: films_bytes(width, height, slots),
            spill_bytes_per_unit: SPILL_BYTES_PER_PATH,
        }))
    }

    fn init(ctx: &InitContext<'_>) -> Result<(Self, KernelSpec), String> {
        let c: Config = parse_config(ctx.config_json)?;
        let scene = Scene::from_application_json(ctx.application_json)?;
        let (width, height) = (scene.camera.width, scene.camera.height);
        let settings = Settings::parse(ctx.parameters_json, &scene)?;
        let (spp, max_depth) = (settings.spp, settings.max_depth);
        if c.tile == 0 {
            return Err("config: tile must be positive".into());
        }
        let key = u64::from_str_radix(&c.checkpoint_key, 16).map_err(|_| {
            format!(
                "config: checkpoint_key {:?} is not hexadecimal",
                c.checkpoint_key
            )
        })?;
        let main = Film::new(width, height);
        let mut completed = vec![false; spp as usize];
        if let Some(path) = &c.resume {
            let ck = Checkpoint::read(std::path::Path::new(path))?;
            if ck.key != key
                || (ck.width, ck.height, ck.first_sample, ck.completed.len())
                    != (width, height, settings.first_sample, spp as usize)
            {
                return Err(format!(
                    "{path} was made for another scene, pipeline or settings (checkpoint key {:016x}, this render {key:016x}); refusing to resume from it",
                    ck.key
                ));
            }
            main.set_sums(&ck.sums)?;
            completed = ck.completed;
        }
        let count = completed.iter().filter(|&&d| d).count() as u32;
        let work = match &c.work_socket {
            Some(path) => Some(Mutex::new(std::io::BufReader::new(
                std::os::unix::net::UnixStream::connect(path)
                    .map_err(|e| format!("work socket {path}: {e}"))?,
            ))),
            None => None,
        };
        // Without a work socket every missing sample is this render's to do.
        let todo: Vec<u32> = if work.is_some() {
            Vec::new()
        } else {
            (0..spp).filter(|&i| !completed[i as usize]).collect()
        };
        let exhausted = std::sync::atomic::AtomicBool::new(work.is_none());
        let tiles_x = width.div_ceil(c.tile);
        let tiles_per_sample = tiles_x as u64 * height.div_ceil(c.tile) as u64;
        let slot_count = slot_count(width, height, settings.max_paths_in_flight);
        let spec = KernelSpec::new(std::mem::size_of::<ControlMsg>() as u32)
            .port_at_most("tiles", std::mem::size_of::<TileRequest>() as u32, 0)
            .port_at_most("rays", std::mem::size_of::<RayItem>() as u32, 1)
            .port_at_most("sky", std::mem::size_of::<ControlMsg>() as u32, 1)
            .source()
            .host_memory(films_bytes(width, height, slot_count));
        let slots = (0..slot_count)
            .map(|_| Slot {
                sample: AtomicU32::new(FREE),
                film: Film::new(width, height),
                finished_paths: AtomicU64::new(0),
                pending_lights: AtomicI64::new(0),
            })
            .collect();
        let control = Control {
            output: c.output,
            environment: scene.environment.clone(),
            width,
            height,
            spp,
            first_sample: settings.first_sample,
            max_depth,
            sampler: settings.sampler,
            tile: c.tile,
            tiles_x,
            tiles_per_sample,
            cap: settings.max_paths_in_flight,
            checkpoint: c.checkpoint,
            checkpoint_every: c.checkpoint_every.max(0.0),
            checkpoint_recipe: c.checkpoint_recipe,
            key,
            todo: Mutex::new(todo),
            work,
            exhausted,
            next_request: AtomicU64::new(0),
            in_flight: AtomicU64::new(0),
            finished: AtomicU64::new(count as u64 * width as u64 * height as u64),
            give_back: slot_films_give_back(width, height, slot_count),
            slots,
            main,
            completion: Mutex::new(Completion {
                completed,
                count,
                last_checkpoint: Instant::now(),
                checkpoint_error: None,
            }),
        };
        Ok((control, spec))
    }

    fn execute(&self, task: &Task<'_>, out: &mut Outputs<'_>) -> Result<(), String> {
        if task.pump {
            return self.pump(out);
        }
        let pixels = self.width * self.height;
        let mut finished = 0u64;
        // Per sample touched: (index, light requests minus results, paths ended). Summed
        // here and applied once per task: two shared atomics per message cost more than
        // the rest of the bookkeeping.
        let mut touched: Vec<(u32, i64, u64)> = Vec::new();
        // The last message's sample and its slot: a task's messages come in runs of one
        // sample, and finding the slot costs a division. A slot touched here cannot be
        // recycled before this task's counts are applied below.
        let mut last: Option<(u32, u32, &Slot)> = None;
        for msg in task.items.cast::<ControlMsg>()? {
            let pixel = msg.next.path.pixel;
            if pixel >= pixels {
                return Err(format!("message for pixel {pixel}, the image has {pixels}"));
            }
            let sample = msg.next.path.sample;
            let (idx, slot) = match last {
                Some((s, idx, slot)) if s == sample => (idx, slot),
                _ => {
                    let (idx, slot) = self.slot_of(sample)?;
                    last = Some((sample, idx, slot));
                    (idx, slot)
                }
            };
            if touched.last().is_none_or(|t| t.0 != idx) {
                touched.push((idx, 0, 0));
            }
            let counts = touched.last_mut().expect("pushed above");
            slot.film.add(pixel, msg.contribution);
            let ended = match msg.kind {
                MSG_ESCAPED => match &self.environment {
                    Some(sky) if sky.image.is_some() => {
                        out.push(2, msg)?;
                        false
                    }
                    Some(sky) => {
                        slot.film
                            .add(pixel, environment_light(&msg.next, sky, None)?);
                        true
                    }
                    None => true,
                },
                // An escaped ray back from the sky stage with the image's light.
                MSG_SKY => true,
                MSG_SHADED => {
                    if msg.flags & MSG_LIGHT_REQUESTED != 0 {
                        counts.1 += 1;
                    }
                    match continue_path(msg, self.max_depth, self.sampler) {
                        Some(ray) => {
                            out.push(1, &ray)?;
                            false
                        }
                        None => true,
                    }
                }
                MSG_LIGHT | MSG_OCCLUDED => {
                    counts.1 -= 1;
                    false
                }
                other => return Err(format!("unknown message kind {other}")),
            };
            if ended {
                counts.2 += 1;
                finished += 1;
            }
        }
        self.in_flight.fetch_sub(finished, Relaxed);
        touched.sort_unstable_by_key(|t| t.0);
        touched.dedup_by(|later, kept| {
            let same = later.0 == kept.0;
            if same {
                kept.1 += later.1;
                kept.2 += later.2;
            }
            same
        });
        for &(idx, lights, ended) in &touched {
            let slot = &self.slots[idx as usize % self.slots.len()];
            // Lights first: a sample whose last path ending is seen complete must already
            // count the light requests of the messages that ended it.
            if lights != 0 {
                slot.pending_lights.fetch_add(lights, SeqCst);
            }
            if ended != 0 {
                slot.finished_paths.fetch_add(ended, SeqCst);
            }
        }
        for &(idx, _, _) in &touched {
            self.try_complete(idx)?;
        }
        let done = self.finished.fetch_add(finished, Relaxed) + finished;
        out.progress(done, self.paths_per_sample() * self.spp as u64);
        Ok(())
    }

    fn finish(&self, results: &mut Results<'_>) -> Result<Option<String>, String> {
        let mut c = self
            .completion
            .lock()
            .map_err(|_| "completion lock poisoned")?;
        c.checkpoint_error = self.write_checkpoint(&c).err();
        let image = Image {
            width: self.width,
            height: self.height,
            spp: c.count,
            rgb: self.main.resolve(c.count),
        };
        results.put("image", &image.to_bytes())?;
        if let Some(output) = &self.output {
            image
                .write(std::path::Path::new(output))
                .map_err(|e| format!("cannot write {output}: {e}"))?;
        }
        Ok(Some(format!(
            r#"{{"samples_completed": {}, "paths": {}, "clamped_channels": {}, "output": {}, "checkpoint_error": {}}}"#,
            c.count,
            self.finished.load(Relaxed),
            self.main.clamped() + self.slots.iter().map(|s| s.film.clamped()).sum::<u64>(),
            serde_json::json!(self.output),
            serde_json::json!(c.checkpoint_error)
        )))
    }
}

export_kernel!(Control);
