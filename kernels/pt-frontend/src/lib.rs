//! `pt-frontend`: the path tracer's front end, the code behind `outcore render`,
//! `outcore preprocess` and `outcore generate`. It knows the path tracer (its plugins, its
//! scene format, where the image comes from); the runtime it drives does not.
//!
//! - [`render`]: `outcore render`: resolve the scene, pick the pipeline, run it (or the
//!   in-core baseline) with a progress bar, write the EXR and PNG, checkpoints;
//! - [`resume`]: the settings a render's checkpoints store, so that `--resume F` alone
//!   continues it;
//! - [`outputs`]: the output files: checked first, written whole, published without
//!   replacing, rescued under another name where writing fails after the render;
//! - [`scene_cache`]: the cache of preprocessed scenes (fingerprint key, shared locks);
//! - [`batches`]: the sample batches of a distributed render and the union of its ranks'
//!   checkpoints;
//! - `distributed` (feature `mpi`): every rank renders; rank 0 hands out the batches, keeps the
//!   render's checkpoint and sums the ranks' films;
//! - [`scene_commands`]: `outcore preprocess` and `outcore generate`;
//! - [`progress`]: the progress bar on standard error.

pub mod batches;
#[cfg(feature = "mpi")]
mod distributed;
pub mod outputs;
pub mod progress;
pub mod render;
pub mod resume;
pub mod scene_cache;
pub mod scene_commands;

pub use render::{render, RenderArgs, INTERRUPTED, INTERRUPTED_FLAG};
pub use scene_commands::{GenerateArgs, PreprocessArgs};
