//! Shading: emission (MIS-weighted against light sampling) and BSDF sampling, for any
//! number of hits at once (`shade_lanes`; the kernels take eight, `shade` one). Its WGSL twin
//! is `shade.wgsl` with `shading.wgsl` beside this file.
//!
//! Lambertian surfaces are sampled in lanes; Ashikhmin-Shirley, dielectric and conductor
//! ones lane by lane through [`Bsdf`], since their lobe choice and transcendental functions
//! do not vectorize; everything around the sample (frames, emission, the next ray) is in
//! lanes for all.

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
    /// The material is a dielectric or a conductor (it overrides `glossy`).
    pub(super) special: M<N>,
    /// The material's lobes are all delta lobes.
    pub(super) specular: M<N>,
    /// The material may transmit.
    pub(super) transmits: M<N>,
    /// The ray arrived from the outside: the side the geometric normal, turned to agree with
    /// the shading normal, points to.
    pub(super) front: M<N>,
    /// The material emits.
    pub(super) emits: M<N>,
    /// The diffuse reflectance: the texture's where it is set, else the material's.
    pub(super) albedo: V<N>,
    pub(super) wo: V<N>,
    /// The cosine between `wo` and the geometric normal as stored (its front side).
    pub(super) cos_wo: F<N>,
    /// The geometric normal on the side the ray came from.
    pub(super) ng: V<N>,
    pub(super) frame: Frame<N>,
    /// The hit position.
    pub(super) p: V<N>,
    /// The hit distance.
    pub(super) t_max: F<N>,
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
        // One pass over the lanes for everything read per hit and per material.
        let mut materials = [material_and_kind(s, &hits[0])?.0; N];
        let (mut reflects, mut glossy, mut emits) = ([false; N], [false; N], [false; N]);
        let (mut special, mut specular, mut transmits) = ([false; N], [false; N], [false; N]);
        let mut albedo = [Vec3::ZERO; N];
        let (mut org, mut dir, mut ng, mut ns) = (
            [Vec3::ZERO; N],
            [Vec3::ZERO; N],
            [Vec3::ZERO; N],
            [Vec3::ZERO; N],
        );
        let (mut tangent, mut throughput) = ([Vec3::ZERO; N], [Vec3::ZERO; N]);
        let mut t_max = [0.0; N];
        let (mut pixel, mut sample, mut depth) = ([0; N], [0; N], [0; N]);
        for l in 0..N {
            let h = &hits[l.min(hits.len() - 1)];
            let (m, kind) = material_and_kind(s, h)?;
            materials[l] = m;
            (reflects[l], glossy[l], emits[l]) = (kind.reflects, kind.glossy, kind.emits);
            (special[l], specular[l], transmits[l]) = (kind.special, kind.specular, kind.transmits);
            albedo[l] = Vec3::from(if h.flags & HIT_ALBEDO_SET != 0 {
                h.albedo
            } else {
                m.kd
            });
            (org[l], dir[l], t_max[l]) = (h.ray.org.into(), h.ray.dir.into(), h.ray.t_max);
            (ng[l], ns[l], tangent[l]) = (h.ng.into(), h.ns.into(), h.tangent.into());
            throughput[l] = h.path.throughput.into();
            (pixel[l], sample[l], depth[l]) = (h.path.pixel, h.path.sample, h.path.depth);
        }
        let v = |a: [Vec3; N]| V::from_fn(|l| a[l]);
        let dir = v(dir);
        let wo = -dir;
        let zero = F::splat(0.0);
        let (ng0, ns0) = (v(ng), v(ns));
        let cos_wo = ng0.dot(wo);
        let flip = cos_wo.lt(zero);
        let ng = flip.select3(-ng0, ng0);
        let ns = flip.select3(-ns0, ns0);
        let outward = ng0.dot(ns0).lt(zero).select3(-ng0, ng0);
        let front = outward.dot(wo).gt(zero);
        let ns = ns.dot(wo).le(zero).select3(ng, ns);
        Ok(SurfaceLanes {
            materials,
            reflects: M::of(reflects),
            glossy: M::of(glossy),
            emits: M::of(emits),
            special: M::of(special),
            specular: M::of(specular),
            transmits: M::of(transmits),
            front,
            albedo: v(albedo),
            wo,
            cos_wo,
            ng,
            frame: Frame::new(ns, v(tangent)),
            p: v(org) + dir * F(t_max),
            t_max: F(t_max),
            throughput: v(throughput),
            pixel: U(pixel),
            sample: U(sample),
            depth: U(depth),
        })
    }

    /// The lanes' pair of random numbers for `first` and `second` at their depth.
    #[inline(always)]
    pub(super) fn random_pair(&self, s: &Shading, first: Purpose, second: Purpose) -> (F<N>, F<N>) {
        uniform_pair_lanes(
            s.sampler,
            self.pixel,
            self.sample,
            self.depth,
            first,
            second,
        )
    }

    /// The lanes' random numbers for `purpose` at their depth.
    #[inline(always)]
    pub(super) fn random(&self, s: &Shading, purpose: Purpose) -> F<N> {
        uniform_lanes(s.sampler, self.pixel, self.sample, self.depth, purpose)
    }

    /// The lanes whose BSDF is sampled and evaluated lane by lane through [`Bsdf`].
    #[inline(always)]
    pub(super) fn per_lane(&self) -> M<N> {
        self.glossy | self.special
    }

    /// Lane `l`'s BSDF where [`SurfaceLanes::per_lane`] holds: Ashikhmin-Shirley, a
    /// dielectric (with the index relative to the side the ray came from) or a conductor.
    #[inline(always)]
    pub(super) fn lane_bsdf(&self, l: usize) -> Bsdf {
        let m = self.materials[l];
        let ggx = |alpha_x, alpha_y| Ggx { alpha_x, alpha_y };
        match m.surface {
            Surface::Standard => Bsdf::AshikhminShirley {
                rd: self.albedo.at(l),
                rs: Vec3::from(m.ks),
                nu: m.nu,
                nv: m.nv,
            },
            Surface::Dielectric {
                ior, thin: true, ..
            } => Bsdf::ThinDielectric { eta: ior },
            Surface::Dielectric {
                ior,
                alpha_x,
                alpha_y,
                ..
            } => Bsdf::Dielectric(Dielectric {
                eta: if self.front.at(l) { ior } else { 1.0 / ior },
                ggx: ggx(alpha_x, alpha_y),
            }),
            Surface::Conductor {
                eta,
                k,
                alpha_x,
                alpha_y,
            } => Bsdf::Conductor(Conductor {
                eta: eta.into(),
                k: k.into(),
                ggx: ggx(alpha_x, alpha_y),
            }),
        }
    }
}

/// Whether a hit needs a light sample (next-event estimation) from [`sample_light`].
pub fn wants_light_sample(h: &HitItem, s: &Shading) -> Result<bool, String> {
    let kind = material_and_kind(s, h)?.1;
    Ok(h.path.depth < s.max_depth && kind.reflects && !kind.specular)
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
    let zero = F::splat(0.0);

    // Emission, on the emitter's front side, weighted against the light sample that could
    // have found it (none for camera rays, whose pdf is zero). Most blocks have no emitter:
    // they skip the arithmetic.
    let emits = lanes.emits & lanes.cos_wo.gt(zero);
    let contribution = if emits.any() {
        emission(&lanes, hits, emits)
    } else {
        V::splat(Vec3::ZERO)
    };

    // The BSDF sample, for paths short of the depth cap on surfaces that reflect.
    let live = lanes.depth.lt(U::splat(s.max_depth)) & lanes.reflects;
    let (u1, u2) = lanes.random_pair(s, Purpose::BsdfU, Purpose::BsdfV);
    let wo_local = lanes.frame.to_local(lanes.wo);
    let (local, pdf, sampled) = lambert::sample(wo_local, u1, u2);
    let per_lane = lanes.per_lane() & live;
    let one = F::splat(1.0);
    let (local, pdf, sampled, sample_weight, eta_scale) = if per_lane.any() {
        let g = lane_samples(&lanes, s, per_lane, wo_local, u1, u2);
        (
            per_lane.select3(g.wi, local),
            per_lane.select(g.pdf, pdf),
            per_lane.select_mask(g.sampled, sampled),
            per_lane.select3(g.weight, lanes.albedo),
            per_lane.select(g.eta_scale, one),
        )
    } else {
        (local, pdf, sampled, lanes.albedo, one)
    };
    let wi = lanes.frame.to_world(local).normalize();
    // A refracted direction must leave through the other side, a reflected one through
    // the side the ray came from (the shading frame can disagree with the geometry).
    let side = wi.dot(lanes.ng);
    let refracted = local.z.lt(zero);
    let continues = live & sampled & refracted.select_mask(side.lt(zero), !side.le(zero));
    let wants_light = live & !lanes.specular;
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
        if wants_light.at(l) {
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
            o.next.path.eta_scale = h.path.eta_scale * eta_scale.0[l];
        }
    }
    Ok(())
}

/// The emission of the lanes `emits` (their emitters seen from the front), weighted against
/// the light sample that could have found it (none for camera rays, whose pdf is zero). Out
/// of line: most blocks have no emitter, and the stage's lanes stay in registers without it.
#[inline(never)]
fn emission<const N: usize>(lanes: &SurfaceLanes<'_, N>, hits: &[HitItem], emits: M<N>) -> V<N> {
    let h = |l: usize| &hits[l.min(hits.len() - 1)];
    let m = |l: usize| lanes.materials[l];
    let zero = F::splat(0.0);
    let light_pdf_area = F::from_fn(|l| m(l).light_pdf_area);
    let bsdf_pdf = F::from_fn(|l| h(l).path.bsdf_pdf);
    let t = lanes.t_max;
    let light_pdf = light_pdf_area * t * t / lanes.cos_wo;
    let weight = (bsdf_pdf.gt(zero) & light_pdf_area.gt(zero))
        .select(power_heuristic(bsdf_pdf, light_pdf), F::splat(1.0));
    let ke = V::from_fn(|l| Vec3::from(m(l).ke));
    emits.select3(lanes.throughput * ke * weight, V::splat(Vec3::ZERO))
}

/// Directions sampled from the BSDFs of the lanes sampled one by one.
struct LaneSamples<const N: usize> {
    wi: V<N>,
    weight: V<N>,
    pdf: F<N>,
    sampled: M<N>,
    /// The square of the relative index a refraction passed through (1 elsewhere).
    eta_scale: F<N>,
}

/// [`LaneSamples`] of the lanes `which`. Out of line, as [`emission`].
#[inline(never)]
fn lane_samples<const N: usize>(
    lanes: &SurfaceLanes<'_, N>,
    s: &Shading,
    which: M<N>,
    wo_local: V<N>,
    u1: F<N>,
    u2: F<N>,
) -> LaneSamples<N> {
    let u_lobe = lanes.random(s, Purpose::BsdfLobe);
    let mut out = LaneSamples {
        wi: V::splat(Vec3::ZERO),
        weight: V::splat(Vec3::ZERO),
        pdf: F::splat(0.0),
        sampled: M::of([false; N]),
        eta_scale: F::splat(1.0),
    };
    for l in 0..N {
        if !which.at(l) {
            continue;
        }
        let bsdf = lanes.lane_bsdf(l);
        if let Some(found) = bsdf.sample(wo_local.at(l), u_lobe.0[l], u1.0[l], u2.0[l]) {
            out.sampled.0[l] = u32::MAX;
            (out.wi.x.0[l], out.wi.y.0[l], out.wi.z.0[l]) = found.wi.into();
            (out.weight.x.0[l], out.weight.y.0[l], out.weight.z.0[l]) = found.weight.into();
            out.pdf.0[l] = found.pdf;
            if let (Bsdf::Dielectric(d), true) = (bsdf, found.wi.z < 0.0) {
                out.eta_scale.0[l] = d.eta * d.eta;
            }
        }
    }
    out
}
