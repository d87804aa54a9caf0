//! `outcore preprocess` (a scene JSON or a bare model into a chunked static-data directory)
//! and `outcore generate` (large procedural scenes for scale tests).

use crate::progress::Bar;
use std::path::PathBuf;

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
    /// Texture tile edge in texels.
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
    let bar = Bar::new("preprocess");
    let summary =
        outcore_preprocess::preprocess(&a.input, &a.out, &options, &|stage, done, total| {
            bar.set(stage, done, total)
        })
        .map_err(|e| e.to_string())?;
    bar.finish();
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
