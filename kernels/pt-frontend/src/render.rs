//! `outcore render`: the path tracer's front end. Resolves the scene (bundled Cornell box, a
//! preprocessed directory, or a scene JSON / OBJ preprocessed into a cache on first use),
//! picks the pipeline, sets the shared settings on its kernels, runs it (or the in-core
//! baseline) with a progress bar, and writes the EXR and PNG.

use crate::outputs::{check_output, distinct_outputs, write_outputs};
use crate::progress::Bar;
use crate::resume::Recipe;
use crate::scene_cache;
use outcore_runtime::memory_limit::MachineMemory;
use outcore_runtime::{Engine, Pipeline, RunOptions, RunStats};
use pt_common::film::Image;
use std::path::{Path, PathBuf};

use outcore_pipelines::PATHTRACER;

/// Which engine renders.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EngineKind {
    /// The kernel pipeline on the out-of-core runtime.
    Pipeline,
    /// The paper's baseline: one monolithic loop over memory-mapped scene files.
    Incore,
}

/// Everything `outcore render` takes.
#[derive(Clone, clap::Args)]
pub struct RenderArgs {
    /// A preprocessed scene directory, a scene JSON, a pbrt-v4 file, or an OBJ or PLY model
    /// (preprocessed into a cache on first use); absent: the bundled Cornell box.
    pub scene: Option<PathBuf>,
    /// Pipeline file (default: the bundled pipelines/pathtracer.json).
    #[arg(long)]
    pub pipeline: Option<PathBuf>,
    /// `pipeline`: the kernel pipeline; `incore`: the monolithic baseline over mmapped files.
    #[arg(long, value_enum, default_value_t = EngineKind::Pipeline)]
    pub engine: EngineKind,
    /// Samples per pixel (default: the scene's).
    #[arg(long)]
    pub spp: Option<u32>,
    /// Path segments including the camera ray (default: the pipeline's, else the scene's).
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// CPU threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// GPU processors: a number (0 = none; software adapters count) or `auto` (every
    /// hardware adapter; the pipeline's default).
    #[arg(long, value_name = "N|auto")]
    pub gpus: Option<String>,
    /// RAM budget of the static-data cache in MiB [default: 40 % of the memory limit, or
    /// of the RAM without one].
    #[arg(long)]
    pub ram_cache_mb: Option<f64>,
    /// Cap chunk reads at this many MB/s in all (e.g. 220, the paper's RAID).
    #[arg(long, value_name = "MBPS")]
    pub storage_mbps: Option<f64>,
    /// Page-cache policy of chunk reads: auto (bypass when the scene is larger than the RAM
    /// cache, else use; the default), use, drop (fadvise) or bypass (O_DIRECT).
    #[arg(long, value_name = "auto|use|drop|bypass")]
    pub page_cache: Option<String>,
    /// Random seed [default: 0].
    #[arg(long)]
    pub seed: Option<u32>,
    /// How a pixel's samples draw their numbers: sobol (Owen-scrambled Sobol points, the
    /// default) or independent.
    #[arg(long, value_name = "sobol|independent")]
    pub sampler: Option<String>,
    /// Linear float EXR to write (default render.exr, which is overwritten silently).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// sRGB PNG to write (default: the EXR's name with .png).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Write run statistics as JSON.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// Write a Chrome trace-event JSON (open it in Perfetto).
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Override a pipeline value, e.g. `--set queueing_threads=2` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Write a checkpoint (completed samples and their exact sums) to FILE as samples complete.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Seconds between checkpoints (0: after every completed sample).
    #[arg(long, default_value_t = 60.0, value_name = "SECONDS")]
    pub checkpoint_every: f64,
    /// Continue the render saved in FILE: its scene, settings and outputs come from FILE
    /// (flags given must agree with them); it keeps checkpointing there unless --checkpoint
    /// names another file.
    #[arg(long, value_name = "FILE")]
    pub resume: Option<PathBuf>,
    /// Distribute over MPI ranks (`mpirun -np K outcore render --mpi ...`): every rank
    /// renders, rank 0 hands out sample batches on demand and writes the image (and the
    /// checkpoint); needs a build with `--features mpi`.
    #[arg(long)]
    pub mpi: bool,
    /// Overwrite existing output files.
    #[arg(long)]
    pub force: bool,
    /// Refuse a pbrt-v4 scene with anything outcore would render otherwise than pbrt-v4
    /// (instead of mapping it to the nearest it has, with a warning).
    #[arg(long)]
    pub strict: bool,
    /// Where the control kernel asks for batches (set for the ranks of an MPI render).
    #[arg(skip)]
    pub work_socket: Option<PathBuf>,
    /// The recipe the checkpoints store (JSON of [`crate::resume::Recipe`]).
    #[arg(skip)]
    pub recipe: Option<String>,
}

/// Set when the render was interrupted and saved what it had; `main` exits with [`INTERRUPTED`].
pub static INTERRUPTED_FLAG: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);

/// Exit status after an interruption (SIGINT or SIGTERM) that saved its work.
pub const INTERRUPTED: u8 = 130;

/// Keys of the control kernel's config that do not change the image.
const NOT_IN_KEY: &[&str] = &[
    "output",
    "checkpoint",
    "checkpoint_every",
    "resume",
    "checkpoint_key",
    "checkpoint_recipe",
    "work_socket",
];

/// Refuses an image whose film and resolved pixels alone would not fit this process's
/// memory (its limit, or the machine's RAM), before anything is allocated for it.
fn check_film_fits(dir: &Path, width: u32, height: u32) -> Result<(), String> {
    let per_pixel = pt_common::film::Film::BYTES_PER_PIXEL + 3 * 4;
    let bytes = (u64::from(width) * u64::from(height)).checked_mul(per_pixel);
    let Some(memory) = MachineMemory::of_this_process() else {
        return Ok(());
    };
    match bytes {
        Some(bytes) if bytes <= memory.bytes => Ok(()),
        _ => Err(format!(
            "{}: a {width}x{height} image needs {} GiB for its film and pixels, more than \
             this process's {} GiB ({}); render a smaller image",
            dir.display(),
            bytes.map_or(u64::MAX, |b| b >> 30),
            memory.bytes >> 30,
            if memory.limited {
                "its memory limit"
            } else {
                "the machine's memory"
            }
        )),
    }
}

/// The checkpoint key: a hash of the scene's manifest, the pipeline's parameters (spp,
/// depth, seed) and every kernel's plugin and configuration, less the keys that name files.
fn checkpoint_key(manifest: &str, pipeline: &serde_json::Value) -> u64 {
    let mut h = crate::scene_cache::fnv(manifest.as_bytes(), 0xcbf2_9ce4_8422_2325);
    h = crate::scene_cache::fnv(pipeline["parameters"].to_string().as_bytes(), h);
    for k in pipeline["kernels"].as_array().into_iter().flatten() {
        // No config and one of only file names are the same settings.
        let mut config = match &k["config"] {
            serde_json::Value::Null => serde_json::json!({}),
            given => given.clone(),
        };
        if let Some(map) = config.as_object_mut() {
            for key in NOT_IN_KEY {
                map.remove(*key);
            }
        }
        h = crate::scene_cache::fnv(k["name"].to_string().as_bytes(), h);
        h = crate::scene_cache::fnv(k["plugin"].to_string().as_bytes(), h);
        h = crate::scene_cache::fnv(config.to_string().as_bytes(), h);
    }
    h
}

/// Runs `outcore render`.
pub fn render(mut a: RenderArgs) -> Result<(), String> {
    let resumed = match a.resume.clone() {
        Some(file) => {
            let recipe = Recipe::read(&file)?;
            recipe.fill(&mut a, &file)?;
            Some(recipe)
        }
        None => None,
    };
    if a.spp == Some(0) {
        return Err("--spp must be at least 1".into());
    }
    if let Some(n) = a
        .threads
        .filter(|&n| n > outcore_runtime::pipeline::MAX_THREADS)
    {
        return Err(format!(
            "--threads {n} is more than {}, the most a render starts",
            outcore_runtime::pipeline::MAX_THREADS
        ));
    }
    if a.max_depth == Some(0) {
        return Err("--max-depth must be at least 1".into());
    }
    let exr = a.out.clone().unwrap_or_else(|| PathBuf::from("render.exr"));
    if exr.extension().and_then(|e| e.to_str()) != Some("exr") {
        return Err(format!(
            "{}: --out names the OpenEXR image, so it must end in .exr (the PNG goes to --png, by default beside it)",
            exr.display()
        ));
    }
    let png = a.png.clone().unwrap_or_else(|| exr.with_extension("png"));
    // An output the user named is theirs: refused if it exists, never replaced, unless
    // --force; the default names may be.
    // So are the images of the render being resumed, as far as it got: continuing it
    // finishes them.
    let own = |p: &Path| resumed.as_ref().is_some_and(|r| r.owns(p));
    let (exr_named, png_named) = (
        a.out.is_some() && !own(&exr),
        (a.png.is_some() || a.out.is_some()) && !own(&png),
    );
    check_output(&exr, exr_named, a.force)?;
    check_output(&png, png_named, a.force)?;
    let (replace_exr, replace_png) = (a.force || !exr_named, a.force || !png_named);
    for p in [&a.stats, &a.trace].into_iter().flatten() {
        check_output(p, true, a.force)?;
    }
    // A checkpoint that continues the one it resumes replaces it as it goes; any other
    // existing file is the user's.
    if let Some(c) = a
        .checkpoint
        .as_ref()
        .filter(|&c| Some(c) != a.resume.as_ref())
    {
        check_output(c, true, a.force)?;
    }
    let named = [
        ("--out", Some(&exr)),
        ("--png", Some(&png)),
        ("--stats", a.stats.as_ref()),
        ("--trace", a.trace.as_ref()),
        ("--checkpoint", a.checkpoint.as_ref()),
    ];
    distinct_outputs(&named)?;
    #[cfg(not(feature = "mpi"))]
    if a.mpi {
        return Err("this outcore was built without MPI: rebuild it with `cargo build --release --features outcore-cli/mpi`".into());
    }
    #[cfg(feature = "mpi")]
    let distributed = if a.mpi {
        Some(crate::distributed::Ranks::init()?)
    } else {
        None
    };
    #[cfg(feature = "mpi")]
    let scene_dir = match &distributed {
        // Rank 0 preprocesses (or finds the cache) first, so ranks never race on the cache.
        Some(ranks) => ranks.in_turn(|| scene_cache::resolve(a.scene.as_deref(), a.strict))?,
        None => scene_cache::resolve(a.scene.as_deref(), a.strict)?,
    };
    #[cfg(not(feature = "mpi"))]
    let scene_dir = scene_cache::resolve(a.scene.as_deref(), a.strict)?;
    let dir = scene_dir
        .dir
        .canonicalize()
        .map_err(|e| format!("{}: {e}", scene_dir.dir.display()))?;
    let manifest = std::fs::read_to_string(dir.join("manifest.json"))
        .map_err(|e| format!("{}: {e}", dir.display()))?;
    let parsed = outcore_runtime::static_data::Manifest::parse(&manifest)
        .map_err(|e| format!("{}/manifest.json: {e}", dir.display()))?;
    let scene = pt_common::scene::Scene::from_application_json(&parsed.application.to_string())
        .map_err(|e| format!("{}: {e}", dir.display()))?;
    // The top level names its geometry chunks by id; one past the manifest's table is an
    // entry lost from it, which the runtime's id check cannot see when it was the last.
    let listed = parsed.chunks.len();
    if let Some(id) = scene
        .top
        .cells
        .iter()
        .filter_map(|c| c.chunk)
        .find(|&id| id as usize >= listed)
    {
        return Err(format!(
            "{}/manifest.json: the scene's top level names chunk {id}, and the manifest lists \
             {listed} chunks (entries removed from its table?)",
            dir.display()
        ));
    }
    check_film_fits(&dir, scene.camera.width, scene.camera.height)?;
    if scene.lights.is_none() && scene.environment.is_none() {
        eprintln!("warning: the scene has no lights; the image will be black");
    }
    let spp = a.spp.unwrap_or(scene.render.spp);
    a.recipe =
        Some(serde_json::to_string(&Recipe::of(&a, spp, &exr, &png)).expect("a recipe serializes"));
    let max_depth = a.max_depth.unwrap_or(scene.render.max_depth);
    let pipeline_depth = a
        .max_depth
        .is_none()
        .then(|| pipeline_max_depth(&a))
        .flatten();
    #[cfg(feature = "mpi")]
    if let Some(ranks) = distributed {
        if a.engine != EngineKind::Pipeline {
            return Err("--mpi renders with --engine pipeline".into());
        }
        let dims = (scene.camera.width, scene.camera.height);
        // Rank 0 keeps the render's checkpoint; each rank's control kernel its own.
        let checkpointing = a
            .checkpoint
            .clone()
            .or_else(|| a.resume.clone())
            .map(|file| crate::distributed::Checkpointing {
                file,
                every: a.checkpoint_every,
            });
        let done = ranks.render(
            spp,
            dims,
            a.resume.as_deref(),
            checkpointing.as_ref(),
            |own| {
                let mut rank = a.clone();
                rank.checkpoint = Some(own.sums_file.to_owned());
                rank.resume = own.resume.map(Path::to_owned);
                rank.checkpoint_every = own.checkpoint_every;
                rank.stats = None;
                rank.trace = None;
                rank.work_socket = Some(own.work_socket.to_owned());
                let run = run_pipeline(&rank, &dir, &manifest, spp, 0, a.max_depth)?;
                // The sums file is how a rank's samples reach rank 0: not written, they
                // are lost.
                match run.checkpoint_error {
                    Some(e) => Err(e),
                    None => Ok(run.stats_json),
                }
            },
        )?;
        if let Some(merged) = done {
            let image = &merged.image;
            write_outputs(image, (&exr, replace_exr), (&png, replace_png))?;
            if let Some(p) = &a.stats {
                let ranks: Vec<RunStats> = merged
                    .stats
                    .iter()
                    .map(|v| RunStats::from_json(v.clone()).unwrap_or_default())
                    .collect();
                let stats = serde_json::json!({
                    "engine": "pipeline",
                    "mpi_ranks": merged.samples_per_rank.len(),
                    "samples_per_rank": merged.samples_per_rank,
                    "rays": ranks.iter().map(rays_traced).sum::<u64>(),
                    "wall_seconds": ranks.iter().map(|s| s.wall_seconds).fold(0.0, f64::max),
                    "storage_bytes_read": ranks.iter().map(|s| s.cache.storage_bytes_read).sum::<u64>(),
                    "ranks": merged.stats,
                });
                std::fs::write(p, serde_json::to_string_pretty(&stats).unwrap() + "\n")
                    .map_err(|e| format!("{}: {e}", p.display()))?;
            }
            eprintln!(
                "{}x{} at {} spp over {} MPI ranks (samples per rank {:?}); wrote {} and {}",
                image.width,
                image.height,
                image.spp,
                merged.samples_per_rank.len(),
                merged.samples_per_rank,
                exr.display(),
                png.display()
            );
            if image.spp < spp {
                INTERRUPTED_FLAG.store(true, std::sync::atomic::Ordering::Relaxed);
                report_interrupted(&a, image.spp, spp);
            }
        }
        return Ok(());
    }
    let run = match a.engine {
        EngineKind::Incore if a.checkpoint.is_some() || a.resume.is_some() => {
            return Err("--checkpoint and --resume need --engine pipeline".into());
        }
        EngineKind::Incore => {
            let bar = Bar::new("render");
            let settings = pt_incore::Settings {
                spp,
                first_sample: 0,
                max_depth,
                seed: a.seed.unwrap_or(0),
                sampler: sampler_kind(&a)?,
                threads: a.threads.unwrap_or(0),
            };
            let (image, counts) =
                pt_incore::render(&dir, &settings, &|d, t| bar.set("paths", d, t))?;
            bar.finish();
            let rays_per_s = counts.rays as f64 / counts.seconds.max(1e-9);
            let stats = serde_json::json!({"engine": "incore", "wall_seconds": counts.seconds, "paths": counts.paths, "rays": counts.rays, "rays_per_second": rays_per_s});
            let summary = format!(
                "{:.2} s, {:.2} Mrays/s (in-core baseline)",
                counts.seconds,
                rays_per_s * 1e-6
            );
            PipelineRun {
                image,
                summary,
                stats_json: stats,
                trace: None,
                checkpoint_error: None,
            }
        }
        EngineKind::Pipeline => run_pipeline(&a, &dir, &manifest, spp, 0, a.max_depth)?,
    };
    let max_depth = pipeline_depth.unwrap_or(max_depth);
    // The image first: whatever fails after it, the render is not lost.
    write_outputs(&run.image, (&exr, replace_exr), (&png, replace_png))?;
    let written = format!("{} and {} are written", exr.display(), png.display());
    let json = |p: &Path, v: &serde_json::Value| {
        std::fs::write(p, serde_json::to_string_pretty(v).unwrap() + "\n")
            .map_err(|e| format!("{}: cannot write: {e}; {written}", p.display()))
    };
    if let Some(p) = &a.stats {
        json(p, &run.stats_json)?;
    }
    if let (Some(p), Some(t)) = (&a.trace, &run.trace) {
        json(p, t)?;
    }
    if let Some(e) = &run.checkpoint_error {
        return Err(format!("{e}; {written}"));
    }
    let (image, summary) = (&run.image, &run.summary);
    eprintln!(
        "{}x{} at {} spp, max depth {max_depth}: {summary}; wrote {} and {}",
        image.width,
        image.height,
        image.spp,
        exr.display(),
        png.display()
    );
    if INTERRUPTED_FLAG.load(std::sync::atomic::Ordering::Relaxed) {
        report_interrupted(&a, image.spp, spp);
    }
    Ok(())
}

/// Says how much of an interrupted render the image holds, and how to continue it.
fn report_interrupted(a: &RenderArgs, completed: u32, spp: u32) {
    let saved = a.checkpoint.as_ref().or(a.resume.as_ref());
    eprintln!(
        "interrupted: the image holds the {completed} of {spp} samples completed{}",
        saved.map_or(String::new(), |c| format!(
            "; continue with `outcore render --resume {}`",
            c.display()
        ))
    );
}

/// The `max_depth` the pipeline file's parameters give, if any.
fn pipeline_max_depth(a: &RenderArgs) -> Option<u32> {
    let v = match &a.pipeline {
        Some(p) => outcore_runtime::pipeline::read_pipeline_json(p).ok()?,
        None => serde_json::from_str(PATHTRACER).ok()?,
    };
    v["parameters"]["max_depth"].as_u64().map(|d| d as u32)
}

fn run_pipeline(
    a: &RenderArgs,
    dir: &Path,
    manifest: &str,
    spp: u32,
    first_sample: u32,
    max_depth: Option<u32>,
) -> Result<PipelineRun, String> {
    let (mut value, path): (serde_json::Value, PathBuf) = match &a.pipeline {
        Some(p) => (
            outcore_runtime::pipeline::read_pipeline_json(p).map_err(|e| e.to_string())?,
            p.clone(),
        ),
        None => (
            serde_json::from_str(PATHTRACER).expect("bundled pipeline is valid"),
            PathBuf::from("<bundled pathtracer.json>"),
        ),
    };
    let mut sets = vec![format!(
        "static_data={}",
        serde_json::Value::String(dir.display().to_string())
    )];
    if let Some(n) = a.threads {
        sets.push(format!("processors.cpu_threads={n}"));
    }
    if let Some(g) = &a.gpus {
        sets.push(format!("processors.gpus={g}"));
    }
    if let Some(mb) = a.ram_cache_mb {
        sets.push(format!("cache.ram_bytes={}", (mb * 1048576.0) as u64));
    }
    if let Some(r) = a.storage_mbps {
        sets.push(format!("storage.mbps={r}"));
    }
    if let Some(p) = &a.page_cache {
        sets.push(format!("storage.page_cache={p}"));
    }
    // The settings every kernel shares are the pipeline's parameters.
    sets.push(format!("parameters.spp={spp}"));
    sets.push(format!("parameters.first_sample={first_sample}"));
    sets.push(format!("parameters.seed={}", a.seed.unwrap_or(0)));
    sets.push(format!(
        "parameters.sampler=\"{}\"",
        sampler_name(sampler_kind(a)?)
    ));
    if let Some(d) = max_depth {
        sets.push(format!("parameters.max_depth={d}"));
    }
    if let Some(ws) = &a.work_socket {
        let control = control_kernel(&value)?;
        let ws = serde_json::Value::String(ws.display().to_string());
        sets.push(format!("kernels.{control}.config.work_socket={ws}"));
    }
    sets.extend(a.set.iter().cloned());
    for s in &sets {
        outcore_runtime::pipeline::apply_override(&mut value, s)
            .map_err(|e| format!("{}: --set: {e}", path.display()))?;
    }
    let checkpoint = a.checkpoint.clone().or_else(|| a.resume.clone());
    if checkpoint.is_some() {
        let key = checkpoint_key(manifest, &value);
        let control = control_kernel(&value)?;
        let file = |p: &Path| serde_json::Value::String(p.display().to_string());
        let mut more = vec![format!(
            "kernels.{control}.config.checkpoint_key=\"{key:016x}\""
        )];
        if let Some(recipe) = &a.recipe {
            more.push(format!(
                "kernels.{control}.config.checkpoint_recipe={}",
                serde_json::Value::String(recipe.clone())
            ));
        }
        if let Some(c) = &checkpoint {
            more.push(format!("kernels.{control}.config.checkpoint={}", file(c)));
            more.push(format!(
                "kernels.{control}.config.checkpoint_every={}",
                a.checkpoint_every
            ));
        }
        if let Some(r) = &a.resume {
            more.push(format!("kernels.{control}.config.resume={}", file(r)));
        }
        for s in &more {
            outcore_runtime::pipeline::apply_override(&mut value, s)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
    }
    let mut pipeline = Pipeline::from_value(value, &path).map_err(|e| e.to_string())?;
    if let Some(p) = &a.pipeline {
        pipeline.base_dir = p.parent().map(Path::to_owned).unwrap_or_default();
        pipeline.source_path = p.clone();
    } else {
        pipeline.source_path = path.clone();
    }
    let engine = Engine::build(pipeline).map_err(|e| e.to_string())?;
    let control = engine
        .kernel_names()
        .iter()
        .position(|n| engine.plugin_of(n) == Some("pt_control"))
        .ok_or("the pipeline has no pt_control kernel, so there is no image to write")?;
    let progress = engine.progress();
    let cancel = engine.canceller();
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, cancel.clone())
            .map_err(|e| format!("cannot handle signal {signal}: {e}"))?;
    }
    let bar = Bar::new("render");
    let done = std::sync::atomic::AtomicBool::new(false);
    let report = std::thread::scope(|s| {
        s.spawn(|| {
            while !done.load(std::sync::atomic::Ordering::Relaxed) {
                let (d, t) = progress.get(control);
                bar.set("paths", d, t);
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
        });
        let r = engine.run(RunOptions {
            trace: a.trace.is_some(),
        });
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        r
    });
    bar.finish();
    let report = report.map_err(|e| e.to_string())?;
    let image = report
        .results
        .get("image")
        .ok_or_else(|| {
            "the pipeline's kernels gave no result called \"image\": is pt_control in it?"
                .to_owned()
        })
        .and_then(|bytes| Image::from_bytes(bytes).map_err(|e| format!("the image: {e}")))?;
    if report.cancelled {
        INTERRUPTED_FLAG.store(true, std::sync::atomic::Ordering::Relaxed);
    }
    let checkpoint_error = report
        .stats
        .kernels
        .get(engine.kernel_names()[control])
        .and_then(|k| k.report["checkpoint_error"].as_str())
        .map(str::to_owned);
    let s = &report.stats;
    let rays = rays_traced(s);
    let wall = s.wall_seconds;
    let mut summary = format!(
        "{wall:.2} s, {:.2} Mrays/s, storage read {:.1} MB, cache hits {} misses {}",
        rays as f64 / wall.max(1e-9) * 1e-6,
        s.cache.storage_bytes_read as f64 / 1e6,
        s.cache.hits,
        s.cache.misses
    );
    if let Some(paths) = s.out_of_core.parameters.get("max_paths_in_flight") {
        // Said where every render says what it did, since the spill file takes disk space.
        summary += &format!(
            ", {paths} paths in flight spilling to disk (the scene is larger than the RAM cache)"
        );
    }
    Ok(PipelineRun {
        image,
        summary,
        stats_json: report.stats.to_json(),
        trace: report.trace,
        checkpoint_error,
    })
}

/// What a render gives besides its image: the line that sums it up, its statistics, its
/// trace if asked for, and why its checkpoint could not be written, if it could not.
struct PipelineRun {
    image: Image,
    summary: String,
    stats_json: serde_json::Value,
    trace: Option<serde_json::Value>,
    checkpoint_error: Option<String>,
}

/// Path and shadow rays traced (each once, however many chunks it crossed): the counter
/// "rays" that the tracing kernels declare, summed over every kernel that declares it.
pub fn rays_traced(stats: &RunStats) -> u64 {
    stats.counter("rays")
}

/// The name of the pipeline's control kernel (the one pt_control plugin), which takes the
/// settings that only it has: the work socket and the checkpoints.
fn control_kernel(pipeline: &serde_json::Value) -> Result<String, String> {
    let mut controls = pipeline["kernels"]
        .as_array()
        .into_iter()
        .flatten()
        .filter(|k| k["plugin"] == "pt_control")
        .filter_map(|k| k["name"].as_str());
    match (controls.next(), controls.next()) {
        (Some(name), None) => Ok(name.to_owned()),
        (None, _) => Err("the pipeline has no pt_control kernel".into()),
        (Some(_), Some(_)) => Err("the pipeline has more than one pt_control kernel".into()),
    }
}

/// The sampler `--sampler` names (Sobol where it names none).
fn sampler_kind(a: &RenderArgs) -> Result<pt_common::rng::SamplerKind, String> {
    match a.sampler.as_deref() {
        None => Ok(Default::default()),
        Some(name) => serde_json::from_value(serde_json::Value::from(name))
            .map_err(|_| format!("--sampler {name:?}: it is sobol or independent")),
    }
}

/// The name of `kind` as the pipeline's parameters spell it.
fn sampler_name(kind: pt_common::rng::SamplerKind) -> String {
    serde_json::to_value(kind)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .expect("a sampler kind serializes to its name")
}
