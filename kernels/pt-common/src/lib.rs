//! `pt-common`: everything the path tracer's kernels share, and what the in-core baseline
//! reuses so that both compute the same image from the same float operations.
//!
//! - [`items`]: the transient item layouts that cross between the kernels of Figure 3;
//! - [`scene`]: the `application.pt` section of a preprocessed scene's manifest;
//! - [`parameters`]: the pipeline parameters every kernel shares (seed, spp, depth);
//! - [`geometry`], [`lights`], [`texture`], [`sky`]: the static-data chunk layouts and their
//!   readers;
//! - [`toplevel`]: the top-level spatial partition and the walk from chunk to chunk;
//! - [`wide`]: the eight-wide BVH that a scene of one geometry chunk is searched through;
//! - [`lanes`]: eight-lane vectors for stages that handle eight items at once;
//! - [`rng`], [`camera`], [`bsdf`], [`film`]: sampling, cameras, materials, accumulation;
//! - [`checkpoint`]: a render's completed samples and their exact sums, in a file;
//! - [`integrator`]: the stages of the path tracer as plain functions (eye rays, shading,
//!   light sampling, path continuation), called by the kernels and by the in-core engine.

pub mod bsdf;
pub mod camera;
pub mod checkpoint;
pub mod film;
pub mod film_slots;
pub mod geometry;
pub mod gpu;
pub mod integrator;
pub mod items;
pub mod lanes;
pub mod lights;
pub mod parameters;
pub mod rng;
pub mod scene;
pub mod sky;
#[cfg(test)]
mod testing;
pub mod texture;
pub mod toplevel;
/// The eight-wide BVH, a layer of [`geometry`].
pub use geometry::wide;

/// Chunk kind of a geometry chunk.
pub const KIND_GEOMETRY: u32 = 0x5054_0001;
/// Chunk kind of a texture tile.
pub const KIND_TEXTURE: u32 = 0x5054_0002;
/// Chunk kind of the light table.
pub const KIND_LIGHTS: u32 = 0x5054_0003;
/// Chunk kind of an environment image tile.
pub const KIND_SKY: u32 = 0x5054_0004;

/// Most items in one CPU task of a path-tracing stage. As large as the biggest jobs the
/// stages emit (a control task's continuation rays), so that a queued job is usually run as
/// it arrived rather than copied out piece by piece into smaller batches.
pub const CPU_BATCH_MAX: u32 = 65536;
/// The vector library the item and chunk types are built on.
pub use glam;
