//! Shading: emission (MIS-weighted against light sampling) and BSDF sampling, for any
//! number of hits at once (`shade_lanes`; the kernels take eight, `shade` one). Its WGSL twin
//! is `shade.wgsl` with `shading.wgsl` beside this file.
//!
//! Lambertian surfaces are sampled in lanes; Ashikhmin-Shirley ones lane by lane through
//! [`Bsdf`], since their lobe choice and `powf` do not vectorize; everything around the
//! sample (frames, emission, the next ray) is in lanes for both.

#[allow(unused_imports)]
use super::*;

/// What both shading stages read from up to `N` hits, in lanes: each hit's material, its
/// shading frame and geometric normal facing the side the ray came from, and the keys of its
/// random numbers. Lanes past the hits repeat the last one.
pub(super) struct SurfaceLanes<'a, const N: usize> {
    pub(super) materials: [&'a Material; N],
    /// The material reflects (has a BSDF).
    pub(super) reflects: M<N>,
    /// The material is Ashikhmin-Shirley, the others Lambertian.
    pub(super) glossy: M<N>,
    /// The diffuse reflectance: the texture's where it is set, else the material's.
    pub(super) albedo: V<N>,
    pub(super) wo: V<N>,
    /// The geometric normal on the side the ray came from.
    pub(super) ng: V<N>,
    pub(super) frame: Frame<N>,
    /// The hit position.
    pub(super) p: V<N>,
    pub(super) throughput: V<N>,
    pub(super) pixel: U<N>,
    pub(super) sample: U<N>,
    pub(super) depth: U<N>,
}

impl<'a, const N: usize> SurfaceLanes<'a, N> {
    /// The lanes of `hits` (one to `N` of them); an error when a hit names a material the
    /// scene does not have.
    #[inline(always)]
    pub(super) fn of(hits: &[HitItem], s: &'a Shading) -> Result<SurfaceLanes<'a, N>, String> {
        assert!(
            !hits.is_empty() && hits.len() <= N,
            "one to {N} hits at once"
        );
        for h in hits {
            material(s, h)?;
        }
        let h = |l: usize| &hits[l.min(hits.len() - 1)];
        let materials: [&Material; N] =
            std::array::from_fn(|l| &s.materials[h(l).material as usize]);
        let v = |f: fn(&HitItem) -> [f32; 3]| V::from_fn(|l| Vec3::from(f(h(l))));
        let albedo = V::from_fn(|l| {
            if h(l).flags & HIT_ALBEDO_SET != 0 {
                Vec3::from(h(l).albedo)
            } else {
                Vec3::from(materials[l].kd)
            }
        });
        let dir = v(|h| h.ray.dir);
        let wo = -dir;
        let zero = F::splat(0.0);
        let (ng0, ns0) = (v(|h| h.ng), v(|h| h.ns));
        let flip = ng0.dot(wo).lt(zero);
        let ng = flip.select3(-ng0, ng0);
        let ns = flip.select3(-ns0, ns0);
        let ns = ns.dot(wo).le(zero).select3(ng, ns);
        let path = |f: fn(&PathState) -> u32| U::from_fn(|l| f(&h(l).path));
        Ok(SurfaceLanes {
            reflects: M::of(std::array::from_fn(|l| materials[l].reflects())),
            glossy: M::of(std::array::from_fn(|l| materials[l].is_glossy())),
            materials,
            albedo,
            wo,
            ng,
            frame: Frame::new(ns, v(|h| h.tangent)),
            p: v(|h| h.ray.org) + dir * F::from_fn(|l| h(l).ray.t_max),
            throughput: v(|h| h.path.throughput),
            pixel: path(|p| p.pixel),
            sample: path(|p| p.sample),
            depth: path(|p| p.depth),
        })
    }

    /// Lane `l`'s Ashikhmin-Shirley BSDF (meaningful where `glossy` holds).
    #[inline(always)]
    pub(super) fn glossy_bsdf(&self, l: usize) -> Bsdf {
        let m = self.materials[l];
        Bsdf::AshikhminShirley {
            rd: self.albedo.at(l),
            rs: Vec3::from(m.ks),
            nu: m.nu,
            nv: m.nv,
        }
    }
}

/// Whether a hit needs a light sample (next-event estimation) from [`sample_light`].
pub fn wants_light_sample(h: &HitItem, s: &Shading) -> Result<bool, String> {
    Ok(h.path.depth < s.max_depth && material(s, h)?.reflects())
}

/// Shades a hit: emission (weighted against light sampling by MIS) and a BSDF-sampled
/// continuation proposal. The result goes to control.
pub fn shade(h: &HitItem, s: &Shading) -> Result<ControlMsg, String> {
    let mut out = [ControlMsg::default()];
    shade_lanes(std::slice::from_ref(h), s, &mut out)?;
    Ok(out[0])
}

/// [`shade`] for up to `N` hits at once, in order, into the first `hits.len()` lanes of
/// `out` (a buffer the caller keeps across blocks; every lane written is written whole).
#[inline]
pub fn shade_lanes<const N: usize>(
    hits: &[HitItem],
    s: &Shading,
    out: &mut [ControlMsg; N],
) -> Result<(), String> {
    if hits.is_empty() {
        return Ok(());
    }
    let lanes = SurfaceLanes::<N>::of(hits, s)?;
    let h = |l: usize| &hits[l.min(hits.len() - 1)];
    let m = |l: usize| lanes.materials[l];
    let zero = F::splat(0.0);

    // Emission, on the emitter's front side, weighted against the light sample that could
    // have found it (none for camera rays, whose pdf is zero).
    let cos_light = V::from_fn(|l| Vec3::from(h(l).ng)).dot(lanes.wo);
    let emits = M::of(std::array::from_fn(|l| m(l).is_emissive())) & cos_light.gt(zero);
    let light_pdf_area = F::from_fn(|l| m(l).light_pdf_area);
    let bsdf_pdf = F::from_fn(|l| h(l).path.bsdf_pdf);
    let t = F::from_fn(|l| h(l).ray.t_max);
    let light_pdf = light_pdf_area * t * t / cos_light;
    let weight = (bsdf_pdf.gt(zero) & light_pdf_area.gt(zero))
        .select(power_heuristic(bsdf_pdf, light_pdf), F::splat(1.0));
    let ke = V::from_fn(|l| Vec3::from(m(l).ke));
    let contribution = emits.select3(lanes.throughput * ke * weight, V::splat(Vec3::ZERO));

    // The BSDF sample, for paths short of the depth cap on surfaces that reflect.
    let live = lanes.depth.lt(U::splat(s.max_depth)) & lanes.reflects;
    let key = |purpose| uniform_lanes(s.seed, lanes.pixel, lanes.sample, lanes.depth, purpose);
    let (u_lobe, u1, u2) = (
        key(Purpose::BsdfLobe),
        key(Purpose::BsdfU),
        key(Purpose::BsdfV),
    );
    let wo_local = lanes.frame.to_local(lanes.wo);
    let (mut local, mut pdf, mut sampled) = lambert::sample(wo_local, u1, u2);
    let mut sample_weight = lanes.albedo;
    for l in 0..N {
        if !(lanes.glossy.at(l) && live.at(l)) {
            continue;
        }
        let bsdf = lanes.glossy_bsdf(l);
        let found = bsdf.sample(wo_local.at(l), u_lobe.0[l], u1.0[l], u2.0[l]);
        sampled.0[l] = if found.is_some() { u32::MAX } else { 0 };
        let found = found.unwrap_or(Sample {
            wi: Vec3::ZERO,
            weight: Vec3::ZERO,
            pdf: 0.0,
        });
        (local.x.0[l], local.y.0[l], local.z.0[l]) = found.wi.into();
        (
            sample_weight.x.0[l],
            sample_weight.y.0[l],
            sample_weight.z.0[l],
        ) = found.weight.into();
        pdf.0[l] = found.pdf;
    }
    let wi = lanes.frame.to_world(local).normalize();
    let continues = live & sampled & !wi.dot(lanes.ng).le(zero);
    let org = offset_origin(lanes.p, lanes.ng, wi);
    let throughput = lanes.throughput * sample_weight;

    for (l, (h, o)) in hits.iter().zip(out).enumerate() {
        *o = ControlMsg {
            kind: MSG_SHADED,
            contribution: contribution.at(l).into(),
            next: RayItem {
                ray: Ray::default(),
                path: h.path,
            },
            ..Default::default()
        };
        if live.at(l) {
            o.flags |= MSG_LIGHT_REQUESTED;
        }
        if continues.at(l) {
            o.flags |= MSG_CONTINUE;
            o.next.ray = Ray {
                org: org.at(l).into(),
                t_enter: 0.0,
                dir: wi.at(l).into(),
                t_max: f32::INFINITY,
            };
            o.next.path.depth = h.path.depth + 1;
            o.next.path.throughput = throughput.at(l).into();
            o.next.path.bsdf_pdf = pdf.0[l];
        }
    }
    Ok(())
}
