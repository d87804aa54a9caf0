//! Light sampling (next-event estimation): a light picked by power, a point on it by area
//! (an emissive triangle), a direction (an environment image: from its distribution) or the
//! light itself (a point, spot or distant
//! light), and the shadow ray with its contribution, MIS-weighted against BSDF sampling where
//! the light has area or solid angle, for any number of hits at once (`sample_light_lanes`; the kernels take eight,
//! `sample_light` one). Its WGSL twin is `light_sample.wgsl` beside this file.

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
    let (u, w) = lanes.random_pair(s, Purpose::LightU, Purpose::LightV);
    let su = u.sqrt();
    let (b1, b2) = (su * (1.0 - w), su * w);
    let (e1, e2) = (lv(|l| l.e1), lv(|l| l.e2));
    let on_light = lv(|l| l.p0) + e1 * b1 + e2 * b2;
    let to_light = on_light - lanes.p;
    let dist2 = to_light.length_squared();
    let area = lf(|l| l.area);
    let zero = F::splat(0.0);
    let mut dark = !lanes.reflects | !M::of(found);
    let mut wi = to_light / dist2.sqrt();
    let cos_light = e1.cross(e2).normalize_or_zero().dot(-wi);
    let mut on_light = on_light;
    let mut le = lv(|l| l.le);
    let mut light_pdf = lf(|l| l.pmf) / area * dist2 / cos_light;
    let kind = |k: u32| M::of(std::array::from_fn(|l| picked[l].kind == k));
    let punctual = !kind(LIGHT_TRIANGLE);
    let sky = kind(LIGHT_ENVIRONMENT);
    let triangle_dark = dist2.le(zero) | area.le(zero) | cos_light.le(zero);
    if punctual.any() {
        let p = punctual_lanes(&picked, lanes.p, punctual, table, (u, w));
        wi = punctual.select3(p.wi, wi);
        on_light = punctual.select3(p.end, on_light);
        le = punctual.select3(p.li, le);
        light_pdf = punctual.select(lf(|l| l.pmf) * p.pdf, light_pdf);
        dark = dark | punctual.select_mask(p.li.is_zero() | p.pdf.le(zero), triangle_dark);
    } else {
        dark = dark | triangle_dark;
    }
    // Only a transmitting surface sees lights behind it.
    let side = wi.dot(lanes.ng);
    let behind = lanes.transmits.select_mask(side.eq(zero), side.le(zero));
    dark = dark | behind;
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
    // A punctual light has no area for BSDF sampling to find: its sample is the only way.
    let weight = power_heuristic(light_pdf, bsdf_pdf);
    let delta = punctual & !sky;
    let weight = if delta.any() {
        delta.select(F::splat(1.0), weight)
    } else {
        weight
    };
    let contribution = lanes.throughput * f * le * (weight / light_pdf);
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
                flags: if sky.at(l) { SHADOW_SKY } else { 0 },
                reserved: 0,
            })
        };
    }
    Ok(())
}

/// What the lights other than triangles of the lanes `which` give their shading points `p`.
struct PunctualLanes<const N: usize> {
    /// The direction to the light.
    wi: V<N>,
    /// Where the shadow ray ends: at the light, or past the scene for a distant one or the
    /// environment.
    end: V<N>,
    /// The radiance-like factor of the estimate: intensity (with a spotlight's falloff) over
    /// the squared distance, a distant light's irradiance, or the environment's radiance (an
    /// image's scale, the image's own radiance applied by the sky stage).
    li: V<N>,
    /// The solid-angle density of the environment's direction; 1 for the delta lights.
    pdf: F<N>,
}

/// [`PunctualLanes`] of the lanes `which`, lane by lane, the environment's directions drawn
/// with the light's random pair `u`. Out of line, as [`lane_eval`].
#[inline(never)]
fn punctual_lanes<const N: usize>(
    picked: &[&LightTri; N],
    p: V<N>,
    which: M<N>,
    table: &LightTable<'_>,
    u: (F<N>, F<N>),
) -> PunctualLanes<N> {
    let mut out = PunctualLanes {
        wi: V::splat(Vec3::Z),
        end: p,
        li: V::splat(Vec3::ZERO),
        pdf: F::splat(1.0),
    };
    for (l, light) in picked.iter().enumerate() {
        if !which.at(l) {
            continue;
        }
        let at = p.at(l);
        let (wi, end, li) = match light.kind {
            LIGHT_DISTANT => {
                let wi = Vec3::from(light.e1);
                (wi, at + wi * light.e2[0], Vec3::from(light.le))
            }
            LIGHT_ENVIRONMENT => {
                let (wi, pdf) = environment_direction(table, [u.0 .0[l], u.1 .0[l]]);
                out.pdf.0[l] = pdf;
                (wi, at + wi * light.e2[0], Vec3::from(light.le))
            }
            kind => {
                let to = Vec3::from(light.p0) - at;
                let d2 = to.length_squared();
                if d2 <= 0.0 {
                    continue;
                }
                let wi = to / d2.sqrt();
                let mut li = Vec3::from(light.le) / d2;
                if kind == LIGHT_SPOT {
                    li *= smoothstep(light.e2[1], light.e2[0], -wi.dot(Vec3::from(light.e1)));
                }
                (wi, Vec3::from(light.p0), li)
            }
        };
        (out.wi.x.0[l], out.wi.y.0[l], out.wi.z.0[l]) = wi.into();
        (out.end.x.0[l], out.end.y.0[l], out.end.z.0[l]) = end.into();
        (out.li.x.0[l], out.li.y.0[l], out.li.z.0[l]) = li.into();
    }
    out
}

/// A direction towards the environment image drawn with `u` from the table's distribution,
/// and its solid-angle density (0 where there is none to draw).
pub fn environment_direction(table: &LightTable<'_>, u: [f32; 2]) -> (Vec3, f32) {
    let Some(dist) = &table.sky else {
        return (Vec3::Z, 0.0);
    };
    let (uv, pdf_uv) = dist.sample(u);
    let (wi, sin_theta) = crate::sky::uv_to_direction(uv);
    (wi, crate::sky::solid_angle_pdf(pdf_uv, sin_theta))
}

/// pbrt-v4's `SmoothStep`: 0 below `a`, 1 above `b`, Hermite between (a step where they
/// meet).
pub fn smoothstep(a: f32, b: f32, x: f32) -> f32 {
    if a == b {
        return if x < a { 0.0 } else { 1.0 };
    }
    let t = ((x - a) / (b - a)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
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
            let (value, density) = bsdf.eval_pdf(wo, wi);
            (f.x.0[l], f.y.0[l], f.z.0[l]) = value.into();
            pdf.0[l] = density;
        }
    }
    (f, pdf)
}
