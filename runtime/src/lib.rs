//! `outcore-runtime`: the generic out-of-core data-management runtime of Budge et al. 2009,
//! section 3. It knows kernels (plugins loaded through `outcore-kernel-api`), static data
//! (immutable chunks on disk, cached in RAM) and transient data (fixed-size opaque items);
//! it knows nothing about what the kernels compute.
//!
//! Entry points: [`Pipeline::load`] reads a pipeline JSON, [`Engine::build`] loads its plugins
//! and static data, [`Engine::run`] runs it. Module map:
//! - [`pipeline`]: the JSON schema, `--set` overrides, structural validation;
//! - [`plugin`]: library lookup, ABI checks, the safe host side of the entry points;
//! - [`static_data`]: the manifest and verified chunk reads;
//! - `chunk_memory`: the mapped, recycled buffers resident chunks live in;
//! - [`cache`]: the RAM tier of the static-data cache (budget, pins, eviction);
//! - [`memory_limit`]: the process's cgroup memory limit, and a warning for budgets near it;
//! - [`out_of_core`]: what a run raises for static data larger than the RAM cache;
//! - [`scheduler`]: tags, categories (Table 1) and the pick;
//! - [`engine`]: job buffer, queueing and execution threads, routing, termination;
//! - [`pool`]: transient buffers; `queue`: the per-(kernel, chunk) queues;
//! - [`stats`]: counters, the statistics document and the trace.

pub mod cache;
mod chunk_memory;
pub mod engine;
pub mod error;
pub mod gpu;
pub mod memory_limit;
pub mod out_of_core;
pub mod pipeline;
pub mod plugin;
pub mod pool;
mod queue;
pub mod scheduler;
mod spill;
pub mod static_data;
pub mod stats;

pub use engine::{Engine, RunOptions, RunReport};
pub use error::{Error, Result};
pub use outcore_stats::{self as stats_schema, RunStats};
pub use pipeline::Pipeline;
