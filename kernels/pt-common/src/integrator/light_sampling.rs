//! Light sampling (next-event estimation): a light picked by power, a point on it by area,
//! and the MIS-weighted shadow ray, one hit at a time or eight (`sample_light_lanes`). Its
//! WGSL twin is `light_sample.wgsl` beside this file.

#[allow(unused_imports)]
use super::*;

/// Samples a point on a light for a hit: a shadow ray carrying its MIS-weighted contribution,
/// or an occluded message when the sample faces away or carries nothing.
pub fn sample_light(
    h: &HitItem,
    table: &LightTable<'_>,
    s: &Shading,
) -> Result<Result<ShadowItem, ControlMsg>, String> {
    let m = material(s, h)?;
    let mut occluded = ControlMsg {
        kind: MSG_OCCLUDED,
        ..Default::default()
    };
    occluded.next.path = h.path;
    let Some((bsdf, frame, ng)) = bsdf_at(h, m) else {
        return Ok(Err(occluded));
    };
    let (pixel, sample, depth) = (h.path.pixel, h.path.sample, h.path.depth);
    let Some(light) = table.pick(uniform(s.seed, pixel, sample, depth, Purpose::LightSelect))
    else {
        return Ok(Err(occluded));
    };
    let u = uniform(s.seed, pixel, sample, depth, Purpose::LightU);
    let v = uniform(s.seed, pixel, sample, depth, Purpose::LightV);
    let su = u.sqrt();
    let (b1, b2) = (su * (1.0 - v), su * v);
    let (e1, e2) = (Vec3::from(light.e1), Vec3::from(light.e2));
    let on_light = Vec3::from(light.p0) + e1 * b1 + e2 * b2;
    let p = hit_point(h);
    let to_light = on_light - p;
    let dist2 = to_light.length_squared();
    if dist2 <= 0.0 || light.area <= 0.0 {
        return Ok(Err(occluded));
    }
    let wi = to_light / dist2.sqrt();
    let cos_light = e1.cross(e2).normalize_or_zero().dot(-wi);
    if cos_light <= 0.0 || wi.dot(ng) <= 0.0 {
        return Ok(Err(occluded));
    }
    let wo = -Vec3::from(h.ray.dir);
    let (wo_l, wi_l) = (frame.to_local(wo), frame.to_local(wi));
    let f = bsdf.eval(wo_l, wi_l);
    if f == Vec3::ZERO {
        return Ok(Err(occluded));
    }
    let light_pdf = light.pmf / light.area * dist2 / cos_light;
    let weight = power_heuristic(light_pdf, bsdf.pdf(wo_l, wi_l));
    let contribution =
        Vec3::from(h.path.throughput) * f * Vec3::from(light.le) * (weight / light_pdf);
    let org = offset_origin(p, ng, wi);
    let t_max = (on_light - org).length() * (1.0 - 1e-3);
    Ok(Ok(ShadowItem {
        ray: Ray {
            org: org.into(),
            t_enter: 0.0,
            dir: wi.into(),
            t_max,
        },
        contribution: contribution.into(),
        pixel,
        sample,
        depth,
        reserved: [0; 2],
    }))
}

/// [`sample_light`] for up to [`LANES`] hits at once, in order, into the first `hits.len()`
/// lanes of `out` (as [`shade_lanes`]): the Lambertian ones (the common case) eight lanes
/// wide, the others one at a time. Each lane does [`sample_light`]'s float operations in its
/// order, so the results are the same bits.
pub fn sample_light_lanes(
    hits: &[HitItem],
    table: &LightTable<'_>,
    s: &Shading,
    out: &mut [Result<ShadowItem, ControlMsg>; LANES],
) -> Result<(), String> {
    let lanes = if table.lights.is_empty() {
        None
    } else {
        LambertLanes::of(hits, s, |_, _| true)?
    };
    let Some(lanes) = lanes else {
        for (h, o) in hits.iter().zip(out) {
            *o = sample_light(h, table, s)?;
        }
        return Ok(());
    };
    let LambertLanes {
        wide,
        dir,
        wo,
        ng,
        frame,
        frame_ok,
        albedo,
        pixel,
        sample,
        depth,
    } = lanes;
    let h = |l: usize| &hits[l.min(hits.len() - 1)];
    let v = |f: fn(&HitItem) -> [f32; 3]| V8::from_fn(|l| Vec3::from(f(h(l))));
    let to_local = |w: V8| V8 {
        x: w.dot(frame.0),
        y: w.dot(frame.1),
        z: w.dot(frame.2),
    };
    let u_pick = uniform8(s.seed, pixel, sample, depth, Purpose::LightSelect);
    let first = &table.lights[0];
    let mut picked = [first; LANES];
    for (l, p) in picked.iter_mut().enumerate() {
        *p = table.pick(u_pick.0[l]).unwrap_or(first);
    }
    let lv = |f: fn(&LightTri) -> [f32; 3]| V8::from_fn(|l| Vec3::from(f(picked[l])));
    let lf = |f: fn(&LightTri) -> f32| F8::from_fn(|l| f(picked[l]));
    let u = uniform8(s.seed, pixel, sample, depth, Purpose::LightU);
    let w = uniform8(s.seed, pixel, sample, depth, Purpose::LightV);
    let su = u.sqrt();
    let (b1, b2) = (su * (1.0 - w), su * w);
    let (e1, e2) = (lv(|l| l.e1), lv(|l| l.e2));
    let on_light = lv(|l| l.p0) + e1 * b1 + e2 * b2;
    let p = v(|h| h.ray.org) + dir * F8::from_fn(|l| h(l).ray.t_max);
    let to_light = on_light - p;
    let dist2 = to_light.length_squared();
    let area = lf(|l| l.area);
    let zero = F8::splat(0.0);
    let mut dark = dist2.le(zero) | area.le(zero);
    let wi = to_light / dist2.sqrt();
    let cos_light = e1.cross(e2).normalize_or_zero().dot(-wi);
    dark = dark | cos_light.le(zero) | wi.dot(ng).le(zero);
    let (wo_l, wi_l) = (to_local(wo), to_local(wi));
    // Lambert's eval and pdf.
    let below = wo_l.z.le(zero) | wi_l.z.le(zero);
    let f = below.select3(V8::splat(Vec3::ZERO), albedo * (FRAC_1_PI * wi_l.z));
    dark = dark | f.is_zero();
    let bsdf_pdf = below.select(zero, wi_l.z * FRAC_1_PI);
    let light_pdf = lf(|l| l.pmf) / area * dist2 / cos_light;
    let (a2, b2) = (light_pdf * light_pdf, bsdf_pdf * bsdf_pdf);
    let weight = (a2 + b2).gt(zero).select(a2 / (a2 + b2), zero);
    let throughput = V8::from_fn(|l| Vec3::from(h(l).path.throughput));
    let contribution = throughput * f * lv(|l| l.le) * (weight / light_pdf);
    // offset_origin
    let n = ng.dot(wi).lt(zero).select3(-ng, ng);
    let org = p + n * (1e-4 * (1.0 + p.abs().max_element()));
    let t_max = (on_light - org).length() * (1.0 - 1e-3);
    for (l, (h, o)) in hits.iter().zip(out).enumerate() {
        *o = if !wide[l] || !frame_ok.at(l) {
            sample_light(h, table, s)?
        } else if dark.at(l) {
            let mut occluded = ControlMsg {
                kind: MSG_OCCLUDED,
                ..Default::default()
            };
            occluded.next.path = h.path;
            Err(occluded)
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
