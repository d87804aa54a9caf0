//! Shading: emission (MIS-weighted against light sampling) and BSDF sampling, one hit at a
//! time or eight (`shade_lanes`). Its WGSL twin is `shade.wgsl` with `shading.wgsl` beside
//! this file.

#[allow(unused_imports)]
use super::*;

/// The BSDF and shading frame at a hit, facing the side the ray came from, plus that side's
/// geometric normal. `None` when the material does not reflect.
#[inline]
pub fn bsdf_at(h: &HitItem, m: &Material) -> Option<(Bsdf, Frame, Vec3)> {
    if !m.reflects() {
        return None;
    }
    let wo = -Vec3::from(h.ray.dir);
    let (mut ng, mut ns) = (Vec3::from(h.ng), Vec3::from(h.ns));
    if ng.dot(wo) < 0.0 {
        ng = -ng;
        ns = -ns;
    }
    if ns.dot(wo) <= 0.0 {
        ns = ng;
    }
    let albedo = if h.flags & HIT_ALBEDO_SET != 0 {
        Vec3::from(h.albedo)
    } else {
        Vec3::from(m.kd)
    };
    let bsdf = if m.is_glossy() {
        Bsdf::AshikhminShirley {
            rd: albedo,
            rs: Vec3::from(m.ks),
            nu: m.nu,
            nv: m.nv,
        }
    } else {
        Bsdf::Lambert { albedo }
    };
    Some((bsdf, Frame::new(ns, Vec3::from(h.tangent)), ng))
}

/// Whether a hit needs a light sample (next-event estimation) from [`sample_light`].
pub fn wants_light_sample(h: &HitItem, s: &Shading) -> Result<bool, String> {
    Ok(h.path.depth < s.max_depth && material(s, h)?.reflects())
}

/// Shades a hit: emission (weighted against light sampling by MIS) and a BSDF-sampled
/// continuation proposal. The result goes to control.
pub fn shade(h: &HitItem, s: &Shading) -> Result<ControlMsg, String> {
    let m = material(s, h)?;
    let dir = Vec3::from(h.ray.dir);
    let wo = -dir;
    let mut contribution = Vec3::ZERO;
    let throughput = Vec3::from(h.path.throughput);
    let cos_light = Vec3::from(h.ng).dot(wo);
    if m.is_emissive() && cos_light > 0.0 {
        let weight = if h.path.bsdf_pdf > 0.0 && m.light_pdf_area > 0.0 {
            let t = h.ray.t_max;
            let light_pdf = m.light_pdf_area * t * t / cos_light;
            power_heuristic(h.path.bsdf_pdf, light_pdf)
        } else {
            1.0
        };
        contribution = throughput * Vec3::from(m.ke) * weight;
    }
    let mut msg = ControlMsg {
        kind: MSG_SHADED,
        contribution: contribution.into(),
        ..Default::default()
    };
    msg.next.path = h.path;
    if wants_light_sample(h, s)? {
        msg.flags |= MSG_LIGHT_REQUESTED;
    }
    if h.path.depth >= s.max_depth {
        return Ok(msg);
    }
    let Some((bsdf, frame, ng)) = bsdf_at(h, m) else {
        return Ok(msg);
    };
    let (pixel, sample, depth) = (h.path.pixel, h.path.sample, h.path.depth);
    let u_lobe = uniform(s.seed, pixel, sample, depth, Purpose::BsdfLobe);
    let u1 = uniform(s.seed, pixel, sample, depth, Purpose::BsdfU);
    let u2 = uniform(s.seed, pixel, sample, depth, Purpose::BsdfV);
    let Some(sampled) = bsdf.sample(frame.to_local(wo), u_lobe, u1, u2) else {
        return Ok(msg);
    };
    let wi = frame.to_world(sampled.wi).normalize();
    if wi.dot(ng) <= 0.0 {
        return Ok(msg);
    }
    let p = hit_point(h);
    msg.flags |= MSG_CONTINUE;
    msg.next.ray = Ray {
        org: offset_origin(p, ng, wi).into(),
        t_enter: 0.0,
        dir: wi.into(),
        t_max: f32::INFINITY,
    };
    msg.next.path.depth = depth + 1;
    msg.next.path.throughput = (throughput * sampled.weight).into();
    msg.next.path.bsdf_pdf = sampled.pdf;
    Ok(msg)
}

/// What both eight-at-a-time stages read from up to [`LANES`] hits: [`bsdf_at`] in lanes for
/// the hits on Lambertian surfaces that `takes` also accepts (the `wide` lanes), and the keys
/// of their random numbers. Lanes past the hits repeat the last one.
pub(super) struct LambertLanes {
    pub(super) wide: [bool; LANES],
    pub(super) dir: V8,
    pub(super) wo: V8,
    /// The geometric normal on the side the ray came from.
    pub(super) ng: V8,
    /// The shading frame: tangent, bitangent, normal.
    pub(super) frame: (V8, V8, V8),
    /// Lanes whose tangent is not along the normal (the others take `Frame::new`'s other
    /// branch, one at a time).
    pub(super) frame_ok: M8,
    pub(super) albedo: V8,
    pub(super) pixel: U8,
    pub(super) sample: U8,
    pub(super) depth: U8,
}

impl LambertLanes {
    /// `None` when fewer than two lanes would be wide (or a material index is bad, which is
    /// the error).
    #[inline]
    pub(super) fn of(
        hits: &[HitItem],
        s: &Shading,
        takes: impl Fn(&Material, &HitItem) -> bool,
    ) -> Result<Option<LambertLanes>, String> {
        assert!(hits.len() <= LANES, "at most {LANES} hits at once");
        let mut wide = [false; LANES];
        let mut albedo = [Vec3::ZERO; LANES];
        for (l, h) in hits.iter().enumerate() {
            let m = material(s, h)?;
            wide[l] = m.reflects() && !m.is_glossy() && takes(m, h);
            albedo[l] = if h.flags & HIT_ALBEDO_SET != 0 {
                Vec3::from(h.albedo)
            } else {
                Vec3::from(m.kd)
            };
        }
        if wide.iter().filter(|&&w| w).count() < 2 {
            return Ok(None);
        }
        let h = |l: usize| &hits[l.min(hits.len() - 1)];
        let v = |f: fn(&HitItem) -> [f32; 3]| V8::from_fn(|l| Vec3::from(f(h(l))));
        let dir = v(|h| h.ray.dir);
        let wo = -dir;
        let zero = F8::splat(0.0);
        let (ng0, ns0) = (v(|h| h.ng), v(|h| h.ns));
        let flip = ng0.dot(wo).lt(zero);
        let ng = flip.select3(-ng0, ng0);
        let ns = flip.select3(-ns0, ns0);
        let ns = ns.dot(wo).le(zero).select3(ng, ns);
        // Frame::new(ns, tangent)
        let tangent = v(|h| h.tangent);
        let t = tangent - ns * ns.dot(tangent);
        let frame_ok = t.length_squared().gt(F8::splat(1e-12));
        let t = t.normalize();
        let path = |f: fn(&PathState) -> u32| U8::from_fn(|l| f(&h(l).path));
        Ok(Some(LambertLanes {
            wide,
            dir,
            wo,
            ng,
            frame: (t, ns.cross(t), ns),
            frame_ok,
            albedo: V8::from_fn(|l| albedo[l]),
            pixel: path(|p| p.pixel),
            sample: path(|p| p.sample),
            depth: path(|p| p.depth),
        }))
    }
}

/// [`shade`] for up to [`LANES`] hits at once, in order, into the first `hits.len()` lanes of
/// `out` (a buffer the caller keeps across blocks; every lane written is written whole):
/// hits on Lambertian surfaces that do not emit, short of the depth cap, eight lanes wide;
/// the others one at a time. Each lane does [`shade`]'s float operations in its order, so
/// the messages are the same bits.
pub fn shade_lanes(
    hits: &[HitItem],
    s: &Shading,
    out: &mut [ControlMsg; LANES],
) -> Result<(), String> {
    let takes = |m: &Material, h: &HitItem| !m.is_emissive() && h.path.depth < s.max_depth;
    let Some(lanes) = LambertLanes::of(hits, s, takes)? else {
        for (h, o) in hits.iter().zip(out) {
            *o = shade(h, s)?;
        }
        return Ok(());
    };
    let LambertLanes {
        wide,
        dir,
        wo,
        ng,
        frame: (ft, fb, fn_),
        frame_ok,
        albedo,
        pixel,
        sample,
        depth,
    } = lanes;
    let h = |l: usize| &hits[l.min(hits.len() - 1)];
    let v = |f: fn(&HitItem) -> [f32; 3]| V8::from_fn(|l| Vec3::from(f(h(l))));
    let zero = F8::splat(0.0);
    let wo_l = V8 {
        x: wo.dot(ft),
        y: wo.dot(fb),
        z: wo.dot(fn_),
    };
    let u1 = uniform8(s.seed, pixel, sample, depth, Purpose::BsdfU);
    let u2 = uniform8(s.seed, pixel, sample, depth, Purpose::BsdfV);
    // Lambert's sample: a cosine-weighted direction.
    let r = u1.sqrt();
    let (mut cos, mut sin) = (F8::splat(0.0), F8::splat(0.0));
    for l in 0..LANES {
        (cos.0[l], sin.0[l]) = cos_sin_turn(u2.0[l]);
    }
    let local = V8 {
        x: r * cos,
        y: r * sin,
        z: (1.0 - u1).max(zero).sqrt(),
    };
    let sampled = !wo_l.z.le(zero) & !local.z.le(zero);
    let pdf = local.z * FRAC_1_PI;
    let wi = (ft * local.x + fb * local.y + fn_ * local.z).normalize();
    let continues = sampled & !wi.dot(ng).le(zero);
    let p = v(|h| h.ray.org) + dir * F8::from_fn(|l| h(l).ray.t_max);
    let n = ng.dot(wi).lt(zero).select3(-ng, ng);
    let org = p + n * (1e-4 * (1.0 + p.abs().max_element()));
    let throughput = v(|h| h.path.throughput) * albedo;
    for (l, (h, o)) in hits.iter().zip(out).enumerate() {
        if !wide[l] || !frame_ok.at(l) {
            *o = shade(h, s)?;
            continue;
        }
        *o = ControlMsg {
            kind: MSG_SHADED,
            flags: MSG_LIGHT_REQUESTED,
            next: RayItem {
                ray: Ray::default(),
                path: h.path,
            },
            ..Default::default()
        };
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
