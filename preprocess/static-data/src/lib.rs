//! `outcore-static-data`: the on-disk form of static data, for any application.
//!
//! A static-data directory holds `manifest.json` and one file per chunk (each with the chunk
//! header of `outcore_kernel_api::chunk`). This crate is what both sides agree on:
//! - [`manifest`]: the manifest's schema ([`Manifest`]), read and written with serde;
//! - [`writer`]: [`StaticDataWriter`], the one way such a directory is made, atomically.
//!
//! The runtime reads directories through [`Manifest`]; preprocessors (the path tracer's scene
//! preprocessor, the key-value example's data generator) write them through
//! [`StaticDataWriter`]. Neither side needs the other.

pub mod manifest;
pub mod writer;

pub use manifest::{Manifest, ManifestChunk, MANIFEST_VERSION};
pub use writer::{FileError, StaticDataWriter};
