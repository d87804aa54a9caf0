//! Light sampling (next-event estimation): a light picked by power, a point on it by area,
//! and the MIS-weighted shadow ray, for any number of hits at once (`sample_light_lanes`;
//! the kernels take eight, `sample_light` one). Its WGSL twin is `light_sample.wgsl` beside
//! this file.

#[allow(unused_imports)]
use super::*;

/// Samples a point on a light for a hit: a shadow ray carrying its MIS-weighted contribution,
/// or an occluded message when the sample faces away or carries nothing.
pub fn sample_light(
    h: &HitItem,
    table: &LightTable<'_>,
    s: &Shading,
) -> Result<Result<ShadowItem, ControlMsg>, String> {
    let mut out = [Err(ControlMsg::default())];
    sample_light_lanes(std::slice::from_ref(h), table, s, &mut out)?;
    let [result] = out;
    Ok(result)
}

/// [`sample_light`] for up to `N` hits at once, in order, into the first `hits.len()` lanes
/// of `out` (as [`shade_lanes`]).
#[inline]
pub fn sample_light_lanes<const N: usize>(
    hits: &[HitItem],
    table: &LightTable<'_>,
    s: &Shading,
    out: &mut [Result<ShadowItem, ControlMsg>; N],
) -> Result<(), String> {
    if hits.is_empty() {
        return Ok(());
    }
    let lanes = SurfaceLanes::<N>::of(hits, s)?;
    let occluded = |h: &HitItem| {
        let mut occluded = ControlMsg {
            kind: MSG_OCCLUDED,
            ..Default::default()
        };
        occluded.next.path = h.path;
        Err(occluded)
    };
    let Some(first) = table.lights.first() else {
        for (h, o) in hits.iter().zip(out) {
            *o = occluded(h);
        }
        return Ok(());
    };
    let u_pick = lanes.random(s, Purpose::LightSelect);
    let mut picked = [first; N];
    let mut found = [false; N];
    for l in 0..N {
        if let Some(light) = table.pick(u_pick.0[l]) {
            (picked[l], found[l]) = (light, true);
        }
    }
    let lv = |f: fn(&LightTri) -> [f32; 3]| V::from_fn(|l| Vec3::from(f(picked[l])));
    let lf = |f: fn(&LightTri) -> f32| F::from_fn(|l| f(picked[l]));
    let (u, w) = (
        lanes.random(s, Purpose::LightU),
        lanes.random(s, Purpose::LightV),
    );
    let su = u.sqrt();
    let (b1, b2) = (su * (1.0 - w), su * w);
    let (e1, e2) = (lv(|l| l.e1), lv(|l| l.e2));
    let on_light = lv(|l| l.p0) + e1 * b1 + e2 * b2;
    let to_light = on_light - lanes.p;
    let dist2 = to_light.length_squared();
    let area = lf(|l| l.area);
    let zero = F::splat(0.0);
    let mut dark = !lanes.reflects | !M::of(found) | dist2.le(zero) | area.le(zero);
    let wi = to_light / dist2.sqrt();
    let cos_light = e1.cross(e2).normalize_or_zero().dot(-wi);
    // Only a transmitting surface sees lights behind it.
    let side = wi.dot(lanes.ng);
    let behind = lanes.transmits.select_mask(side.eq(zero), side.le(zero));
    dark = dark | cos_light.le(zero) | behind;
    let (wo_local, wi_local) = (lanes.frame.to_local(lanes.wo), lanes.frame.to_local(wi));
    let (mut f, mut bsdf_pdf) = (
        lambert::eval(lanes.albedo, wo_local, wi_local),
        lambert::pdf(wo_local, wi_local),
    );
    let per_lane = lanes.per_lane() & !dark;
    if per_lane.any() {
        let (lane_f, lane_pdf) = lane_eval(&lanes, per_lane, wo_local, wi_local);
        f = per_lane.select3(lane_f, f);
        bsdf_pdf = per_lane.select(lane_pdf, bsdf_pdf);
    }
    dark = dark | f.is_zero();
    let light_pdf = lf(|l| l.pmf) / area * dist2 / cos_light;
    let weight = power_heuristic(light_pdf, bsdf_pdf);
    let contribution = lanes.throughput * f * lv(|l| l.le) * (weight / light_pdf);
    let org = offset_origin(lanes.p, lanes.ng, wi);
    let t_max = (on_light - org).length() * (1.0 - 1e-3);
    for (l, (h, o)) in hits.iter().zip(out).enumerate() {
        *o = if dark.at(l) {
            occluded(h)
        } else {
            Ok(ShadowItem {
                ray: Ray {
                    org: org.at(l).into(),
                    t_enter: 0.0,
                    dir: wi.at(l).into(),
                    t_max: t_max.0[l],
                },
                contribution: contribution.at(l).into(),
                pixel: h.path.pixel,
                sample: h.path.sample,
                depth: h.path.depth,
                reserved: [0; 2],
            })
        };
    }
    Ok(())
}

/// `f * |cos|` and the pdf of the BSDFs of the lanes `which`, lane by lane. Out of line, so
/// that the stage's lanes stay in registers in the blocks without them.
#[inline(never)]
fn lane_eval<const N: usize>(
    lanes: &SurfaceLanes<'_, N>,
    which: M<N>,
    wo_local: V<N>,
    wi_local: V<N>,
) -> (V<N>, F<N>) {
    let (mut f, mut pdf) = (V::splat(Vec3::ZERO), F::splat(0.0));
    for l in 0..N {
        if which.at(l) {
            let bsdf = lanes.lane_bsdf(l);
            let (wo, wi) = (wo_local.at(l), wi_local.at(l));
            (f.x.0[l], f.y.0[l], f.z.0[l]) = bsdf.eval(wo, wi).into();
            pdf.0[l] = bsdf.pdf(wo, wi);
        }
    }
    (f, pdf)
}
