//! `outcore-preprocess`: turns scenes into the static data the runtime reads.
//!
//! - [`scene_file`]: the scene JSON (camera, models with transforms and material overrides);
//! - [`model`]: a scene's model file, whatever its format;
//! - [`obj`]: OBJ/MTL loading through tobj, with validation that names file and line;
//! - [`ply`]: PLY meshes (ASCII, binary, gzipped), read in one pass;
//! - [`polygon`]: faces of more than three corners split into well-shaped triangles;
//! - [`pbrt`]: pbrt-v4 scene files, their directives, shapes and the mapping of their
//!   materials and lights;
//! - [`partition`]: the top-level kd-tree (SAH or median) and exact triangle-cell clipping;
//! - [`chunks`]: per-cell BVH (obvhs) and geometry chunk payloads;
//! - [`texture_source`]: where a texture's encoded image is (a file, a range of one, bytes);
//! - [`sky`]: the environment, a constant sky or an image stored as tiles with its
//!   sampling distribution;
//! - `spill`: the spill files between passes;
//! - [`build`]: the passes (read and spill, distribute to cells, build chunks) in bounded memory;
//! - [`generate`]: the procedural large-scene generator;
//! - [`assets`]: the bundled Cornell box and Stanford bunny.
//!
//! Entry point: [`build::preprocess`].

pub mod assets;
pub mod build;
pub mod chunks;
pub mod generate;
pub mod gltf;
pub mod model;
pub mod obj;
pub mod partition;
pub mod pbrt;
pub mod ply;
pub mod polygon;
pub mod scene_file;
pub mod sky;
mod spill;
#[cfg(test)]
mod testing;
pub mod texture_source;

pub use build::{preprocess, Options, Split, Summary, INTERRUPTED};
pub use spill::remove_stale;

/// Changes whenever the same input would be preprocessed into different chunks (a new BVH
/// builder setting, a layout change): caches of preprocessed scenes key on it, so they are
/// rebuilt rather than reused. (They key on [`SCENE_FORMAT`] as well, so a format change
/// alone is enough.)
pub const OUTPUT_REVISION: u32 = 12;

/// A preprocessing failure, naming the file at fault (chunk directories are written by
/// `outcore_static_data`, whose error this is).
pub use outcore_static_data::FileError as PreprocessError;
pub use pt_common::scene::SCENE_FORMAT;
