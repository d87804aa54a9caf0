//! The `outcore` command: runs pipelines (`outcore run`).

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
}

fn main() -> ExitCode {
    init_logging();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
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
        Command::Run {
            pipeline,
            mut set,
            threads,
            stats,
            trace,
            force,
        } => {
            check_output(&stats, force)?;
            check_output(&trace, force)?;
            if let Some(n) = threads {
                set.push(format!("processors.cpu_threads={n}"));
            }
            let pipeline = Pipeline::load(&pipeline, &set).map_err(|e| e.to_string())?;
            let engine = Engine::build(pipeline).map_err(|e| e.to_string())?;
            let report = engine
                .run(RunOptions {
                    trace: trace.is_some(),
                })
                .map_err(|e| e.to_string())?;
            for (name, entry) in report.stats["kernels"].as_object().into_iter().flatten() {
                if !entry["report"].is_null() {
                    println!("{name}: {}", entry["report"]);
                }
            }
            eprintln!(
                "done in {:.3} s; storage read {} bytes ({:.3} per data byte), cache hits {} misses {}",
                report.stats["wall_seconds"].as_f64().unwrap_or(0.0),
                report.stats["cache"]["storage_bytes_read"],
                report.stats["static_data"]["storage_bytes_read_per_data_byte"].as_f64().unwrap_or(0.0),
                report.stats["cache"]["hits"],
                report.stats["cache"]["misses"],
            );
            if let Some(path) = &stats {
                write_json(path, &report.stats)?;
            }
            if let (Some(path), Some(doc)) = (&trace, &report.trace) {
                write_json(path, doc)?;
            }
            Ok(())
        }
    }
}
