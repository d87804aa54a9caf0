//! The `outcore` command: runs any pipeline (`outcore run`) and draws reports (`outcore
//! report`); with the `pathtracer` feature (the default) it also renders (`outcore render`),
//! preprocesses scenes (`outcore preprocess`) and generates large test scenes (`outcore
//! generate`) through the path tracer's front end, `pt-frontend`.

use clap::{Parser, Subcommand};
use outcore_runtime::{Engine, Pipeline, RunOptions};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "outcore",
    version,
    about = "Out-of-core streaming runtime for CPU/GPU kernels"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene with the path tracer (default: the bundled Cornell box).
    #[cfg(feature = "pathtracer")]
    Render(Box<pt_frontend::RenderArgs>),
    /// Run any pipeline JSON to completion.
    Run {
        /// The pipeline file.
        pipeline: PathBuf,
        /// Override a pipeline value, e.g. `--set processors.cpu_threads=2` or
        /// `--set kernels.source.config.keys=1000` (repeatable; the value is JSON or a string).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Shorthand for `--set processors.cpu_threads=N`.
        #[arg(long)]
        threads: Option<usize>,
        /// Shorthand for `--set processors.gpus=N` (`auto`: every hardware adapter).
        #[arg(long, value_name = "N|auto")]
        gpus: Option<String>,
        /// Write run statistics as JSON.
        #[arg(long, value_name = "FILE")]
        stats: Option<PathBuf>,
        /// Write a Chrome trace-event JSON (open it in Perfetto or chrome://tracing).
        #[arg(long, value_name = "FILE")]
        trace: Option<PathBuf>,
        /// Overwrite output files that already exist.
        #[arg(long)]
        force: bool,
    },
    /// Preprocess a scene (JSON) or a bare OBJ into a chunked static-data directory.
    #[cfg(feature = "pathtracer")]
    Preprocess(pt_frontend::PreprocessArgs),
    /// Draw the paper's figures from a run's statistics, trace and benchmark results into one
    /// self-contained HTML page.
    Report {
        /// Statistics of a run (`--stats` of `render` or `run`).
        stats: PathBuf,
        /// Its trace (`--trace`): for the over-time figures.
        #[arg(long, value_name = "TRACE.json")]
        trace: Option<PathBuf>,
        /// Results of `tests/bench/scaling.py`: for the scaling and throughput figures.
        #[arg(long, value_name = "RESULTS.json")]
        bench: Option<PathBuf>,
        /// The page to write.
        #[arg(long)]
        out: PathBuf,
        /// Also write each drawn figure as DIR/ID.svg (for documents).
        #[arg(long, value_name = "DIR")]
        svg_dir: Option<PathBuf>,
        /// Overwrite `--out` (and the SVG files) if they exist.
        #[arg(long)]
        force: bool,
    },
    /// Write a large procedural scene (bunnies on a plane under area lights) for scale tests.
    #[cfg(feature = "pathtracer")]
    Generate(pt_frontend::GenerateArgs),
}

/// Serves allocations of 1 MiB and more (transient buffers of big batches) from mappings of
/// their own, returned to the system when freed. glibc otherwise raises this threshold
/// after the first such free and keeps later ones in its heap, where freed memory is not
/// given back: an out-of-core run's resident size then creeps past its budgets.
fn fixed_mmap_threshold() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator tuning; called before any thread starts.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
    }
}

/// Gives the process a runtime directory when its environment names none. Mesa's Vulkan
/// driver loads libwayland, which prints "error: XDG_RUNTIME_DIR is invalid or not set" on
/// standard error whenever the variable is unset (containers and batch jobs often have no
/// login session to set it), although nothing is wrong with the run. Set here, before any
/// thread starts, to a private directory of this user's.
fn runtime_dir_for_gpu_drivers() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    // SAFETY: getuid cannot fail.
    let uid = unsafe { libc::getuid() };
    let dir = std::env::temp_dir().join(format!("outcore-runtime-{uid}"));
    let made = {
        use std::os::unix::fs::DirBuilderExt;
        std::fs::DirBuilder::new().mode(0o700).create(&dir).is_ok() || dir.is_dir()
    };
    if made {
        // SAFETY: called first thing in main, before any other thread exists.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
    }
}

/// Set when `outcore run` was cancelled by a signal: it then exits with status 130.
static RUN_INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

fn main() -> ExitCode {
    runtime_dir_for_gpu_drivers();
    fixed_mmap_threshold();
    init_logging();
    let cli = Cli::parse();
    match run(cli) {
        #[cfg(feature = "pathtracer")]
        Ok(()) if pt_frontend::INTERRUPTED_FLAG.load(std::sync::atomic::Ordering::Relaxed) => {
            ExitCode::from(pt_frontend::INTERRUPTED)
        }
        Ok(()) if RUN_INTERRUPTED.load(std::sync::atomic::Ordering::Relaxed) => ExitCode::from(130),
        Ok(()) => ExitCode::SUCCESS,
        #[cfg(feature = "pathtracer")]
        Err(message)
            if pt_frontend::INTERRUPTED_FLAG.load(std::sync::atomic::Ordering::Relaxed) =>
        {
            eprintln!("{message}");
            ExitCode::from(pt_frontend::INTERRUPTED)
        }
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}

/// Refuses to replace an existing file unless `force`.
fn check_output(path: &Option<PathBuf>, force: bool) -> Result<(), String> {
    match path {
        Some(p) if p.exists() && !force => Err(format!(
            "{}: already exists; pass --force to overwrite it",
            p.display()
        )),
        _ => Ok(()),
    }
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), String> {
    let text = serde_json::to_string_pretty(value).expect("JSON values serialize");
    std::fs::write(path, text + "\n").map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        #[cfg(feature = "pathtracer")]
        Command::Render(args) => pt_frontend::render(*args),
        Command::Run {
            pipeline,
            mut set,
            threads,
            gpus,
            stats,
            trace,
            force,
        } => {
            check_output(&stats, force)?;
            check_output(&trace, force)?;
            if let Some(n) = threads {
                set.push(format!("processors.cpu_threads={n}"));
            }
            if let Some(g) = gpus {
                set.push(format!("processors.gpus={g}"));
            }
            let pipeline = Pipeline::load(&pipeline, &set).map_err(|e| e.to_string())?;
            let engine = Engine::build(pipeline).map_err(|e| e.to_string())?;
            // The first signal cancels the run (tasks under way finish, every kernel's
            // finish runs); a second ends the process at once.
            let cancel = engine.canceller();
            for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                signal_hook::flag::register_conditional_shutdown(signal, 130, cancel.clone())
                    .and_then(|_| signal_hook::flag::register(signal, cancel.clone()))
                    .map_err(|e| format!("cannot handle signal {signal}: {e}"))?;
            }
            let report = engine
                .run(RunOptions {
                    trace: trace.is_some(),
                })
                .map_err(|e| e.to_string())?;
            if report.cancelled {
                RUN_INTERRUPTED.store(true, std::sync::atomic::Ordering::Relaxed);
                eprintln!("interrupted: the run was cancelled; work still queued is abandoned");
            }
            let s = &report.stats;
            for (name, entry) in &s.kernels {
                if !entry.report.is_null() {
                    println!("{name}: {}", entry.report);
                }
            }
            eprintln!(
                "done in {:.3} s; storage read {} bytes ({:.3} per data byte), cache hits {} misses {}",
                s.wall_seconds,
                s.cache.storage_bytes_read,
                s.static_data.storage_bytes_read_per_data_byte,
                s.cache.hits,
                s.cache.misses,
            );
            if let Some(path) = &stats {
                write_json(path, &report.stats.to_json())?;
            }
            if let (Some(path), Some(doc)) = (&trace, &report.trace) {
                write_json(path, doc)?;
            }
            Ok(())
        }
        #[cfg(feature = "pathtracer")]
        Command::Preprocess(args) => pt_frontend::scene_commands::preprocess(args),
        Command::Report {
            stats,
            trace,
            bench,
            out,
            svg_dir,
            force,
        } => {
            check_output(&Some(out.clone()), force)?;
            let read = |p: &Path| -> Result<serde_json::Value, String> {
                let text = std::fs::read_to_string(p)
                    .map_err(|e| format!("{}: cannot read: {e}", p.display()))?;
                serde_json::from_str(&text)
                    .map_err(|e| format!("{}: not valid JSON: {e}", p.display()))
            };
            let stats = outcore_runtime::RunStats::from_json(read(&stats)?)
                .map_err(|e| format!("{}: {e}", stats.display()))?;
            let trace = trace.as_deref().map(read).transpose()?;
            let bench = bench.as_deref().map(read).transpose()?;
            let inputs = outcore_report::Inputs {
                stats: &stats,
                trace: trace.as_ref(),
                bench: bench.as_ref(),
            };
            let page = outcore_report::html(&inputs)?;
            if let Some(dir) = svg_dir {
                std::fs::create_dir_all(&dir)
                    .map_err(|e| format!("{}: cannot create: {e}", dir.display()))?;
                for f in outcore_report::figures(&inputs)? {
                    let Ok(svg) = f.svg else { continue };
                    let path = dir.join(format!("{}.svg", f.id));
                    check_output(&Some(path.clone()), force)?;
                    std::fs::write(&path, svg)
                        .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
                }
            }
            std::fs::write(&out, page)
                .map_err(|e| format!("{}: cannot write: {e}", out.display()))?;
            eprintln!("wrote {}", out.display());
            Ok(())
        }
        #[cfg(feature = "pathtracer")]
        Command::Generate(args) => pt_frontend::scene_commands::generate(args),
    }
}
