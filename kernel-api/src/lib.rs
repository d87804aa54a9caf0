//! `outcore-kernel-api`: the only crate a kernel plugin depends on.
//!
//! A kernel plugin is a `cdylib` that exports one symbol, [`ROOT_SYMBOL`], returning a pointer
//! to a [`abi::KernelRoot`]: an ABI version, a layout hash and the paper's four entry points
//! (init, queue filter, execute, post filter) plus an optional `finish` report. Everything that
//! crosses the boundary is `#[repr(C)]` plain data, `(pointer, location, size)` descriptors
//! ([`abi::DataRef`]) and byte strings; no Rust type with a non-stable layout ever does.
//!
//! Plugin authors do not touch the raw ABI. They implement the safe [`Kernel`] trait and write
//! one line, [`export_kernel!`], which generates the root and wraps every entry point so that a
//! panic becomes an error status carrying the panic message instead of unwinding into the host.
//!
//! The [`chunk`] module defines the on-disk static-data chunk format (header with magic,
//! version, kind, length and checksum) shared by the runtime and every preprocessor.
//!
//! See the crate's README.md for the reference and a complete minimal plugin.
#![deny(missing_docs)]

pub mod abi;
pub mod chunk;
mod export;
mod kernel;
pub mod out_of_core;

pub use abi::{
    DataRef, ABI_VERSION, DISCARD, LAYOUT_HASH, LOCATION_CPU, LOCATION_GPU, MAX_PORTS,
    NO_STATIC_DATA, ROOT_SYMBOL,
};
pub use bytemuck::{Pod, Zeroable};
pub use export::__private;
pub use kernel::{
    Counter, GpuKernel, InitContext, Items, Kernel, KernelSpec, Outputs, Port, Preference,
    ProcessorKind, ProcessorSet, Results, Task,
};
pub use out_of_core::OutOfCore;

/// The plugin example of the crate's manual (README.md), compiled as a doc test so that it
/// stays true.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct AbiReference;
