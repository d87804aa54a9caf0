//! WGSL sources of the path tracer's GPU kernels. Each is the body the runtime wraps in its
//! binding prelude (`docs/abi.md`); the word offsets they use are the `#[repr(C)]` layouts of
//! [`crate::items`] and [`crate::geometry`], checked by the tests below.

/// Traversal of a geometry chunk (the twin of [`crate::geometry`]).
const GEOMETRY: &str = include_str!("wgsl/geometry.wgsl");

/// The ray-trace kernel's GPU body (ports: hits, continue, escaped).
pub fn ray_trace_wgsl() -> String {
    format!("{GEOMETRY}\n{}", include_str!("wgsl/ray_trace.wgsl"))
}

/// The shadow-trace kernel's GPU body (ports: results, continue).
pub fn shadow_trace_wgsl() -> String {
    format!("{GEOMETRY}\n{}", include_str!("wgsl/shadow_trace.wgsl"))
}

#[cfg(test)]
mod tests {
    use crate::geometry::{BvhNode, GeomHeader, TriAttr, TriGeom};
    use crate::items::{ControlMsg, HitItem, RayItem, ShadowItem};
    use std::mem::{offset_of, size_of};

    const fn words<T>() -> usize {
        size_of::<T>() / 4
    }

    /// The constants and offsets the WGSL hard-codes.
    #[test]
    fn wgsl_word_offsets_match_the_rust_layouts() {
        assert_eq!(words::<GeomHeader>(), 16);
        assert_eq!(offset_of!(GeomHeader, tri_count) / 4, 2);
        assert_eq!(offset_of!(GeomHeader, node_count) / 4, 4);
        assert_eq!(offset_of!(GeomHeader, cell_min) / 4, 8);
        assert_eq!(offset_of!(GeomHeader, cell_max) / 4, 12);
        assert_eq!(words::<BvhNode>(), 8);
        assert_eq!(offset_of!(BvhNode, prim_count) / 4, 3);
        assert_eq!(offset_of!(BvhNode, first) / 4, 7);
        assert_eq!(words::<TriGeom>(), 12);
        assert_eq!(offset_of!(TriGeom, material) / 4, 3);
        assert_eq!(offset_of!(TriGeom, light_pdf_area) / 4, 7);
        assert_eq!(offset_of!(TriGeom, attr) / 4, 11);
        assert_eq!(words::<TriAttr>(), 17);
        assert_eq!(offset_of!(TriAttr, uv) / 4, 9);
        assert_eq!(offset_of!(TriAttr, flags) / 4, 15);
        assert_eq!(words::<RayItem>(), 16);
        assert_eq!(words::<HitItem>(), 36);
        assert_eq!(offset_of!(HitItem, ng) / 4, 16);
        assert_eq!(offset_of!(HitItem, material) / 4, 19);
        assert_eq!(offset_of!(HitItem, ns) / 4, 20);
        assert_eq!(offset_of!(HitItem, light_pdf_area) / 4, 23);
        assert_eq!(offset_of!(HitItem, uv) / 4, 24);
        assert_eq!(offset_of!(HitItem, tangent) / 4, 32);
        assert_eq!(words::<ControlMsg>(), 24);
        assert_eq!(offset_of!(ControlMsg, contribution) / 4, 4);
        assert_eq!(offset_of!(ControlMsg, next) / 4, 8);
        assert_eq!(words::<ShadowItem>(), 16);
        assert_eq!(offset_of!(ShadowItem, contribution) / 4, 8);
        assert_eq!(offset_of!(ShadowItem, pixel) / 4, 11);
    }
}
