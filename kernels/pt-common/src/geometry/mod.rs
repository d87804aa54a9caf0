//! The geometry chunk, by layer: [`format`] (the payload's records and how they are written),
//! [`primitives`] (ray-box and ray-triangle tests, one triangle or eight in lanes),
//! [`small_table`] (a small chunk searched without its BVH), [`wide`] (the eight-wide BVH of
//! a one-chunk scene), [`view`] (a payload viewed in place, with the accelerators it is
//! searched through) and [`traversal`] (the searches). Each layer uses only those before it.

pub mod format;
pub mod primitives;
pub mod small_table;
mod traversal;
pub mod view;
pub mod wide;

pub use format::*;
pub use primitives::*;
pub use small_table::*;
pub use view::*;

#[cfg(test)]
mod gpu_agreement;
#[cfg(test)]
mod tests;
