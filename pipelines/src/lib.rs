//! The pipeline files of this folder, embedded: `outcore render` runs [`PATHTRACER`] unless
//! it is given another pipeline, from whatever directory it is started in.

/// `pathtracer.json`: the path tracer of Figure 3.
pub const PATHTRACER: &str = include_str!("../pathtracer.json");
