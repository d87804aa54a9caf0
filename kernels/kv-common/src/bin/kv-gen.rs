//! `kv-gen`: writes the key-value join example's data set.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

/// Write the sorted key/value chunks of the join example.
#[derive(Parser)]
struct Args {
    /// Output directory (manifest.json + chunk files).
    #[arg(long)]
    out: PathBuf,
    /// Keys 0..KEY_SPACE (about 6/7 of them present).
    #[arg(long, default_value_t = 4_000_000)]
    key_space: u64,
    /// Consecutive keys per chunk.
    #[arg(long, default_value_t = 250_000)]
    keys_per_chunk: u64,
    /// Replace an existing output directory.
    #[arg(long)]
    force: bool,
}

fn main() -> ExitCode {
    let a = Args::parse();
    match kv_common::generate(&a.out, a.key_space, a.keys_per_chunk, a.force) {
        Ok(n) => {
            eprintln!("wrote {n} chunks to {}", a.out.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
