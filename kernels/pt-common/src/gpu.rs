//! WGSL sources of the path tracer's GPU kernels. Each is the body the runtime wraps in its
//! binding prelude (`kernel-api/README.md`); the word offsets they use are the `#[repr(C)]` layouts of
//! [`crate::items`] and [`crate::geometry`], checked by the tests below.

/// Word access to items and glam's vector helpers, shared by every body.
const IO: &str = include_str!("wgsl/io.wgsl");
/// Traversal of a geometry chunk (the twin of [`crate::geometry`]).
const GEOMETRY: &str = include_str!("geometry/geometry.wgsl");

/// The ray-trace kernel's GPU body (ports: hits, continue, escaped).
pub fn ray_trace_wgsl() -> String {
    format!(
        "{IO}\n{GEOMETRY}\n{}",
        include_str!("geometry/ray_trace.wgsl")
    )
}

/// The shadow-trace kernel's GPU body (ports: results, continue).
pub fn shadow_trace_wgsl() -> String {
    format!(
        "{IO}\n{GEOMETRY}\n{}",
        include_str!("geometry/shadow_trace.wgsl")
    )
}

/// Material, RNG and BSDF code of the shading kernels.
const SHADING: &str = include_str!("integrator/shading.wgsl");

/// The shading kernel's GPU body (ports: results, light_requests).
pub fn shade_wgsl() -> String {
    format!("{IO}\n{SHADING}\n{}", include_str!("integrator/shade.wgsl"))
}

/// The light-sampling kernel's GPU body (ports: shadow_rays, occluded).
pub fn light_sample_wgsl() -> String {
    format!(
        "{IO}\n{SHADING}\n{}",
        include_str!("integrator/light_sample.wgsl")
    )
}

/// The `params` words of the shading kernels: `[max_depth, seed, materials, sampler]` (0
/// Sobol, 1 independent), then per
/// material `kd, flags, ks, nu, ke, nv, light_pdf_area, surface, alpha_x, alpha_y, eta, k`
/// and two zero words (flags: 1 emissive, 2 glossy, 4 reflects, 8 special surface, 16
/// specular, 32 transmits; surface: 0 standard, 1 dielectric, 2 thin dielectric, 3
/// conductor, whose `eta` and `k` are RGB; a dielectric's index is `eta`'s first word).
pub fn shading_params(s: &crate::integrator::Shading) -> Vec<u32> {
    use crate::scene::Surface;
    let sampler = match s.sampler.kind {
        crate::rng::SamplerKind::Sobol => 0,
        crate::rng::SamplerKind::Independent => 1,
    };
    let mut w = vec![
        s.max_depth,
        s.sampler.seed,
        s.materials().len() as u32,
        sampler,
    ];
    for m in s.materials() {
        let flags = u32::from(m.is_emissive())
            | (u32::from(m.is_glossy()) << 1)
            | (u32::from(m.reflects()) << 2)
            | (u32::from(!m.surface.is_standard()) << 3)
            | (u32::from(m.surface.is_specular()) << 4)
            | (u32::from(m.surface.transmits()) << 5);
        let f = |v: f32| v.to_bits();
        w.extend(m.kd.map(f));
        w.push(flags);
        w.extend(m.ks.map(f));
        w.push(f(m.nu));
        w.extend(m.ke.map(f));
        w.push(f(m.nv));
        w.push(f(m.light_pdf_area));
        let (surface, alpha_x, alpha_y, eta, k) = match m.surface {
            Surface::Standard => (0, 0.0, 0.0, [0.0; 3], [0.0; 3]),
            Surface::Dielectric {
                ior,
                alpha_x,
                alpha_y,
                thin,
            } => (
                if thin { 2 } else { 1 },
                alpha_x,
                alpha_y,
                [ior, 0.0, 0.0],
                [0.0; 3],
            ),
            Surface::Conductor {
                eta,
                k,
                alpha_x,
                alpha_y,
            } => (3, alpha_x, alpha_y, eta, k),
        };
        w.extend([surface, f(alpha_x), f(alpha_y)]);
        w.extend(eta.map(f));
        w.extend(k.map(f));
        w.extend([0; 2]);
    }
    w
}

#[cfg(test)]
mod tests {
    use crate::geometry::{BvhNode, GeomHeader, MaterialRun, TriAttr, TriGeom};
    use crate::items::{ControlMsg, HitItem, RayItem, ShadowItem};
    use std::mem::{offset_of, size_of};

    const fn words<T>() -> usize {
        size_of::<T>() / 4
    }

    /// The constants and offsets the WGSL hard-codes.
    #[test]
    fn wgsl_word_offsets_match_the_rust_layouts() {
        assert_eq!(words::<GeomHeader>(), 24);
        assert_eq!(offset_of!(GeomHeader, bvh_origin) / 4, 16);
        assert_eq!(offset_of!(GeomHeader, bvh_scale) / 4, 20);
        assert_eq!(offset_of!(GeomHeader, tri_count) / 4, 2);
        assert_eq!(offset_of!(GeomHeader, node_count) / 4, 4);
        assert_eq!(offset_of!(GeomHeader, cell_min) / 4, 8);
        assert_eq!(offset_of!(GeomHeader, cell_max) / 4, 12);
        assert_eq!(words::<BvhNode>(), 4);
        assert_eq!(offset_of!(BvhNode, qmin), 0);
        assert_eq!(offset_of!(BvhNode, qmax), 6);
        assert_eq!(offset_of!(BvhNode, link) / 4, 3);
        assert_eq!(offset_of!(GeomHeader, vertex_count) / 4, 5);
        assert_eq!(words::<[f32; 3]>(), 3);
        assert_eq!(words::<TriGeom>(), 2);
        assert_eq!(words::<MaterialRun>(), 2);
        assert_eq!(offset_of!(MaterialRun, material) / 4, 1);
        assert_eq!(offset_of!(GeomHeader, material_run_count) / 4, 7);
        assert_eq!(offset_of!(GeomHeader, attr_count) / 4, 3);
        assert_eq!(offset_of!(GeomHeader, attr_index_count) / 4, 6);
        assert_eq!(words::<TriAttr>(), 17);
        assert_eq!(offset_of!(TriAttr, uv) / 4, 9);
        assert_eq!(offset_of!(TriAttr, flags) / 4, 15);
        assert_eq!(words::<RayItem>(), 16);
        assert_eq!(words::<HitItem>(), 36);
        assert_eq!(offset_of!(HitItem, ng) / 4, 16);
        assert_eq!(offset_of!(HitItem, material) / 4, 19);
        assert_eq!(offset_of!(HitItem, ns) / 4, 20);
        assert_eq!(offset_of!(HitItem, reserved4) / 4, 23);
        assert_eq!(offset_of!(HitItem, uv) / 4, 24);
        assert_eq!(offset_of!(HitItem, tangent) / 4, 32);
        assert_eq!(words::<ControlMsg>(), 24);
        assert_eq!(offset_of!(ControlMsg, contribution) / 4, 4);
        assert_eq!(offset_of!(ControlMsg, next) / 4, 8);
        assert_eq!(words::<ShadowItem>(), 16);
        assert_eq!(offset_of!(ShadowItem, contribution) / 4, 8);
        assert_eq!(offset_of!(ShadowItem, pixel) / 4, 11);
        use crate::lights::{LightHeader, LightTri};
        assert_eq!(words::<LightHeader>(), 4);
        assert_eq!(words::<LightTri>(), 16);
        assert_eq!(offset_of!(LightTri, area) / 4, 3);
        assert_eq!(offset_of!(LightTri, cdf) / 4, 7);
        assert_eq!(offset_of!(LightTri, pmf) / 4, 11);
        assert_eq!(offset_of!(LightTri, le) / 4, 12);
        assert_eq!(offset_of!(HitItem, flags) / 4, 26);
        assert_eq!(offset_of!(HitItem, albedo) / 4, 28);
    }
}
