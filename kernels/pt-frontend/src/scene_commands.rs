//! `outcore preprocess` (a scene JSON or a bare model into a chunked static-data directory)
//! and `outcore generate` (large procedural scenes for scale tests).

use crate::progress::Bar;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Split heuristic of the top-level partition.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum SplitArg {
    /// Surface area heuristic.
    Sah,
    /// Median split (the paper's).
    Median,
}

/// Everything `outcore preprocess` takes.
#[derive(Clone, clap::Args)]
pub struct PreprocessArgs {
    /// SCENE.json, SCENE.pbrt, MODEL.obj or MODEL.ply (or .ply.gz).
    pub input: PathBuf,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Largest geometry chunk in MiB.
    #[arg(long, default_value_t = 16.0)]
    pub chunk_mb: f64,
    /// Split heuristic of the top-level partition.
    #[arg(long, value_enum, default_value_t = SplitArg::Sah)]
    pub split: SplitArg,
    /// Texture and environment image tile edge in texels.
    #[arg(long, default_value_t = 256)]
    pub tile_px: u32,
    /// Replace an existing output directory.
    #[arg(long)]
    pub force: bool,
    /// Refuse a pbrt-v4 scene with anything outcore would render otherwise than pbrt-v4
    /// (instead of mapping it to the nearest it has, with a warning).
    #[arg(long)]
    pub strict: bool,
}

/// Runs `outcore preprocess`.
pub fn preprocess(a: PreprocessArgs) -> Result<(), String> {
    let options = outcore_preprocess::Options {
        chunk_bytes: (a.chunk_mb * 1048576.0) as u64,
        split: match a.split {
            SplitArg::Sah => outcore_preprocess::Split::Sah,
            SplitArg::Median => outcore_preprocess::Split::Median,
        },
        tile_px: a.tile_px,
        force: a.force,
        strict: a.strict,
        ..Default::default()
    };
    let summary = preprocess_interruptibly(&a.input, &a.out, options)?;
    for w in &summary.warnings {
        eprintln!("warning: {w}");
    }
    eprintln!(
        "{}: {} triangles ({} degenerate dropped), {} references in {} geometry chunks, {} texture tiles, {} lights, {:.1} MB in {:.2} s ({:.0} triangles/s)",
        a.out.display(),
        summary.triangles,
        summary.degenerate,
        summary.references,
        summary.geometry_chunks,
        summary.texture_chunks,
        summary.lights,
        summary.bytes as f64 / 1e6,
        summary.seconds,
        summary.triangles as f64 / summary.seconds.max(1e-9)
    );
    Ok(())
}

/// Preprocesses `input` into `out` with a progress bar. The first SIGINT or SIGTERM stops it
/// between units of work, its spill files and partial output removed, and sets
/// [`crate::INTERRUPTED_FLAG`] (the process then exits with [`crate::INTERRUPTED`]); a
/// second ends the process at once, for a stop that takes too long.
pub(crate) fn preprocess_interruptibly(
    input: &Path,
    out: &Path,
    mut options: outcore_preprocess::Options,
) -> Result<outcore_preprocess::Summary, String> {
    let interrupt = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // Registered in this order, the shutdown sees the flag only from the second signal.
        signal_hook::flag::register_conditional_shutdown(
            signal,
            crate::INTERRUPTED.into(),
            interrupt.clone(),
        )
        .and_then(|_| signal_hook::flag::register(signal, interrupt.clone()))
        .map_err(|e| format!("cannot handle signal {signal}: {e}"))?;
    }
    options.interrupt = Some(interrupt.clone());
    let bar = Bar::new("preprocess");
    let result = outcore_preprocess::preprocess(input, out, &options, &|stage, done, total| {
        bar.set(stage, done, total)
    });
    bar.finish();
    if interrupt.load(Ordering::Relaxed) {
        crate::INTERRUPTED_FLAG.store(true, Ordering::Relaxed);
    }
    result.map_err(|e| e.to_string())
}

/// Everything `outcore generate` takes.
#[derive(Clone, clap::Args)]
pub struct GenerateArgs {
    /// Approximate triangle count.
    #[arg(long)]
    pub triangles: u64,
    /// Scene JSON to write (its OBJ files go to a sibling NAME-models/ directory).
    #[arg(long)]
    pub out: PathBuf,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Replace existing files.
    #[arg(long)]
    pub force: bool,
}

/// Runs `outcore generate`.
pub fn generate(a: GenerateArgs) -> Result<(), String> {
    let g = outcore_preprocess::generate::generate(a.triangles, &a.out, a.seed, a.force)
        .map_err(|e| e.to_string())?;
    eprintln!(
        "{}: {} triangles ({} bunny copies), {:.1} MB of OBJ in {}",
        g.scene.display(),
        g.triangles,
        g.copies,
        g.bytes as f64 / 1e6,
        g.models.display()
    );
    Ok(())
}
