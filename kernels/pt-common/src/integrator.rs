//! The path tracer's stages as plain functions of items: eye rays, hit records, shading with
//! emission and BSDF sampling, light sampling with multiple importance sampling, and path
//! continuation with Russian roulette.
//!
//! The kernels of Figure 3 call these, and so does the in-core baseline, so both do the same
//! float operations in the same order for the same path and produce the same image. The
//! kernels go through the eight-at-a-time versions (`eye_ray_lanes`, `make_hit_lanes`,
//! `shade_lanes`, `sample_light_lanes`, on [`crate::lanes`]), which do those operations lane
//! by lane.
//!
//! Conventions: `max_depth` counts path segments including the camera ray (1 = emitters seen
//! directly, 2 = plus direct light); surfaces scatter on both sides; emitters emit on their
//! counter-clockwise side only; MIS uses the power heuristic.

use crate::bsdf::{cos_sin_turn, Bsdf, Frame};
use crate::camera::Camera;
use crate::geometry::{GeometryChunk, Hit, ATTR_NORMALS, ATTR_UV};
use crate::items::*;
use crate::lanes::{F8, LANES, M8, U8, V8};
use crate::lights::{LightTable, LightTri};
use crate::rng::{uniform, uniform8, Purpose};
use crate::scene::Material;
use glam::{Vec2, Vec3};
use std::f32::consts::FRAC_1_PI;

/// Settings every shading stage shares.
#[derive(Clone, Debug)]
pub struct Shading {
    /// The scene's materials.
    pub materials: Vec<Material>,
    /// Maximum path segments including the camera ray.
    pub max_depth: u32,
    /// Seed of every random number.
    pub seed: u32,
}

/// Russian roulette applies to continuation rays of more than this many segments.
pub const RR_DEPTH: u32 = 3;

/// The hit position.
pub fn hit_point(h: &HitItem) -> Vec3 {
    Vec3::from(h.ray.org) + Vec3::from(h.ray.dir) * h.ray.t_max
}

/// A new ray origin near `p`, pushed off the surface to the side `w` leaves towards, by an
/// amount relative to the coordinates' magnitude (to clear the float error of `p`).
pub fn offset_origin(p: Vec3, ng: Vec3, w: Vec3) -> Vec3 {
    let n = if ng.dot(w) < 0.0 { -ng } else { ng };
    p + n * (1e-4 * (1.0 + p.abs().max_element()))
}

fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 {
        a2 / (a2 + b2)
    } else {
        0.0
    }
}

/// The camera rays of a tile request, one per pixel in scanline order, for its sample number.
pub fn eye_rays<'a>(
    req: &'a TileRequest,
    camera: &'a Camera,
    seed: u32,
) -> impl Iterator<Item = RayItem> + 'a {
    (req.y0..req.y0 + req.h).flat_map(move |y| {
        (req.x0..req.x0 + req.w).map(move |x| {
            let pixel = y * camera.width + x;
            let jx = uniform(seed, pixel, req.sample, 0, Purpose::PixelX);
            let jy = uniform(seed, pixel, req.sample, 0, Purpose::PixelY);
            let (org, dir) = camera.ray(x as f32 + jx, y as f32 + jy);
            RayItem {
                ray: Ray {
                    org: org.into(),
                    t_enter: 0.0,
                    dir: dir.into(),
                    t_max: f32::INFINITY,
                },
                path: PathState {
                    pixel,
                    sample: req.sample,
                    depth: 1,
                    flags: 0,
                    throughput: [1.0; 3],
                    bsdf_pdf: 0.0,
                },
            }
        })
    })
}

/// The camera rays of row `y` of a tile request from column `x` on, at most [`LANES`] of
/// them (to the tile's right edge): [`eye_rays`]' rays for those pixels, computed eight
/// lanes at once with the same float operations, so the same bits. Returns the rays and how
/// many there are.
pub fn eye_ray_lanes(
    req: &TileRequest,
    camera: &Camera,
    seed: u32,
    x: u32,
    y: u32,
) -> ([RayItem; LANES], usize) {
    let n = (req.x0 + req.w).saturating_sub(x).min(LANES as u32) as usize;
    let column = U8::from_fn(|l| x + l as u32);
    let pixel = U8::from_fn(|l| y * camera.width + x + l as u32);
    let (sample, bounce) = (U8::splat(req.sample), U8::splat(0));
    let jx = uniform8(seed, pixel, sample, bounce, Purpose::PixelX);
    let jy = uniform8(seed, pixel, sample, bounce, Purpose::PixelY);
    let dir = camera.ray_lanes(column.to_f32() + jx, F8::splat(y as f32) + jy);
    let org = camera.eye();
    let mut rays = [RayItem::default(); LANES];
    for (l, r) in rays.iter_mut().enumerate().take(n) {
        *r = RayItem {
            ray: Ray {
                org: org.into(),
                t_enter: 0.0,
                dir: dir.at(l).into(),
                t_max: f32::INFINITY,
            },
            path: PathState {
                pixel: pixel.0[l],
                sample: req.sample,
                depth: 1,
                flags: 0,
                throughput: [1.0; 3],
                bsdf_pdf: 0.0,
            },
        };
    }
    (rays, n)
}

/// The hit record of `hit` on `chunk`'s triangle for `item`.
pub fn make_hit(item: &RayItem, chunk: &GeometryChunk<'_>, hit: &Hit) -> HitItem {
    let c = chunk.hit_corners(hit.tri);
    let (e1, e2) = (c.e1, c.e2);
    let ng = e1.cross(e2).normalize_or_zero();
    let (b0, b1, b2) = (1.0 - hit.b1 - hit.b2, hit.b1, hit.b2);
    let mut ns = ng;
    let mut uv = [b1, b2];
    let mut dpdu = e1;
    if let Some(a) = chunk.attr(hit.tri) {
        if a.flags & ATTR_NORMALS != 0 {
            let n = Vec3::from(a.n[0]) * b0 + Vec3::from(a.n[1]) * b1 + Vec3::from(a.n[2]) * b2;
            if n.length_squared() > 0.0 {
                ns = n.normalize();
            }
        }
        if a.flags & ATTR_UV != 0 {
            let (t0, t1, t2) = (
                Vec2::from(a.uv[0]),
                Vec2::from(a.uv[1]),
                Vec2::from(a.uv[2]),
            );
            let uvp = t0 * b0 + t1 * b1 + t2 * b2;
            uv = [uvp.x, uvp.y];
            let (d1, d2) = (t1 - t0, t2 - t0);
            let det = d1.x * d2.y - d1.y * d2.x;
            if det.abs() > 1e-12 {
                dpdu = (e1 * d2.y - e2 * d1.y) / det;
            }
        }
    }
    let tangent = dpdu - ns * ns.dot(dpdu);
    let tangent = if tangent.length_squared() > 1e-20 {
        tangent.normalize()
    } else {
        ns.any_orthonormal_vector()
    };
    hit_record(item, hit, chunk.material(hit.tri), ng, ns, uv, tangent)
}

/// The hit record of `item`'s ray ending at `hit`, with its surface.
#[inline(always)]
fn hit_record(
    item: &RayItem,
    hit: &Hit,
    material: u32,
    ng: Vec3,
    ns: Vec3,
    uv: [f32; 2],
    tangent: Vec3,
) -> HitItem {
    let mut ray = item.ray;
    ray.t_max = hit.t;
    HitItem {
        ray,
        path: item.path,
        ng: ng.into(),
        material,
        ns: ns.into(),
        reserved4: 0,
        uv,
        flags: 0,
        reserved: 0,
        albedo: [0.0; 3],
        reserved2: 0,
        tangent: tangent.into(),
        reserved3: 0,
    }
}

/// [`make_hit`] for a block of up to [`LANES`] rays and their search results, in order:
/// `out[l]` becomes `make_hit(&items[l], chunk, hit)` for every lane `l` whose `hits[l]` is
/// a hit; the other lanes are left as they are. Triangles without texture coordinates (the
/// common case) are done eight lanes wide, each lane doing [`make_hit`]'s float operations
/// in its order, so the records are the same bits; the others one at a time.
pub fn make_hit_lanes(
    items: &[RayItem],
    chunk: &GeometryChunk<'_>,
    hits: &[Option<Hit>; LANES],
    out: &mut [HitItem; LANES],
) {
    let n = items.len().min(LANES);
    // A lane without a hit computes the first hit's record, and drops it.
    let Some(filler) = hits[..n].iter().flatten().next() else {
        return;
    };
    let hit = |l: usize| hits[l].as_ref().filter(|_| l < n).unwrap_or(filler);
    // Gathered straight into lanes: edges (e1 then e2, x, y, z), vertex normals (corner by
    // corner, x, y, z) and the barycentrics.
    let mut edges = [[0.0; LANES]; 6];
    let mut normals = [[0.0; LANES]; 9];
    let (mut b1, mut b2) = ([0.0; LANES], [0.0; LANES]);
    let (mut has_normals, mut has_uv) = ([false; LANES], [false; LANES]);
    for l in 0..LANES {
        let h = hit(l);
        (b1[l], b2[l]) = (h.b1, h.b2);
        let c = chunk.hit_corners(h.tri);
        for (d, v) in
            c.e1.to_array()
                .into_iter()
                .chain(c.e2.to_array())
                .enumerate()
        {
            edges[d][l] = v;
        }
        if let Some(a) = chunk.attr(h.tri) {
            has_uv[l] = a.flags & ATTR_UV != 0;
            has_normals[l] = a.flags & ATTR_NORMALS != 0;
            for (d, v) in a.n.as_flattened().iter().enumerate() {
                normals[d][l] = *v;
            }
        }
    }
    let lanes3 = |a: &[[f32; LANES]]| V8 {
        x: F8(a[0]),
        y: F8(a[1]),
        z: F8(a[2]),
    };
    let (e1, e2) = (lanes3(&edges[..3]), lanes3(&edges[3..]));
    let ng = e1.cross(e2).normalize_or_zero();
    let (b1, b2) = (F8(b1), F8(b2));
    let b0 = 1.0 - b1 - b2;
    let corner = |k: usize| lanes3(&normals[3 * k..]);
    let interpolated = corner(0) * b0 + corner(1) * b1 + corner(2) * b2;
    let smooth = M8::of(has_normals) & interpolated.length_squared().gt(F8::splat(0.0));
    let ns = smooth.select3(interpolated.normalize(), ng);
    // Without texture coordinates dpdu is the first edge.
    let tangent = e1 - ns * ns.dot(e1);
    let tangent_ok = tangent.length_squared().gt(F8::splat(1e-20));
    let tangent = tangent.normalize();
    let mut run = (0, 0, 0);
    for l in 0..n {
        let Some(h) = &hits[l] else { continue };
        let item = &items[l];
        if !(run.0..run.1).contains(&h.tri) {
            run = chunk.material_span(h.tri);
        }
        if has_uv[l] {
            out[l] = make_hit(item, chunk, h);
            continue;
        }
        let ns = ns.at(l);
        let tangent = if tangent_ok.at(l) {
            tangent.at(l)
        } else {
            ns.any_orthonormal_vector()
        };
        out[l] = hit_record(item, h, run.2, ng.at(l), ns, [h.b1, h.b2], tangent);
    }
}

/// The BSDF and shading frame at a hit, facing the side the ray came from, plus that side's
/// geometric normal. `None` when the material does not reflect.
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

fn material<'a>(s: &'a Shading, h: &HitItem) -> Result<&'a Material, String> {
    s.materials.get(h.material as usize).ok_or_else(|| {
        format!(
            "hit names material {}, the scene has {}",
            h.material,
            s.materials.len()
        )
    })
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
struct LambertLanes {
    wide: [bool; LANES],
    dir: V8,
    wo: V8,
    /// The geometric normal on the side the ray came from.
    ng: V8,
    /// The shading frame: tangent, bitangent, normal.
    frame: (V8, V8, V8),
    /// Lanes whose tangent is not along the normal (the others take `Frame::new`'s other
    /// branch, one at a time).
    frame_ok: M8,
    albedo: V8,
    pixel: U8,
    sample: U8,
    depth: U8,
}

impl LambertLanes {
    /// `None` when fewer than two lanes would be wide (or a material index is bad, which is
    /// the error).
    fn of(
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

/// Control's decision on a shaded path: the next ray after Russian roulette, or `None` when
/// the path ends.
pub fn continue_path(msg: &ControlMsg, max_depth: u32, seed: u32) -> Option<RayItem> {
    if msg.kind != MSG_SHADED || msg.flags & MSG_CONTINUE == 0 || msg.next.path.depth > max_depth {
        return None;
    }
    let mut next = msg.next;
    let depth = next.path.depth;
    if depth > RR_DEPTH {
        let t = Vec3::from(next.path.throughput);
        let q = t.max_element().min(0.95);
        if q <= 0.0
            || uniform(
                seed,
                next.path.pixel,
                next.path.sample,
                depth,
                Purpose::Roulette,
            ) >= q
        {
            return None;
        }
        next.path.throughput = (t / q).into();
    }
    Some(next)
}

/// The message for a ray that left the scene.
pub fn escaped(item: &RayItem) -> ControlMsg {
    ControlMsg {
        kind: MSG_ESCAPED,
        next: *item,
        ..Default::default()
    }
}

/// The message for a shadow ray: its contribution if unoccluded, else nothing.
pub fn shadow_result(s: &ShadowItem, occluded: bool) -> ControlMsg {
    let mut msg = ControlMsg {
        kind: if occluded { MSG_OCCLUDED } else { MSG_LIGHT },
        ..Default::default()
    };
    if !occluded {
        msg.contribution = s.contribution;
    }
    msg.next.path.pixel = s.pixel;
    msg.next.path.sample = s.sample;
    msg.next.path.depth = s.depth;
    msg
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lights::encode;
    use crate::rng::pcg;

    fn material(kd: [f32; 3], ks: [f32; 3], ke: [f32; 3]) -> Material {
        Material {
            name: String::new(),
            kd,
            ks,
            nu: 20.0,
            nv: 40.0,
            ke,
            texture: None,
            light_pdf_area: if ke[0] > 0.0 { 0.25 } else { 0.0 },
        }
    }

    /// Lambertian, glossy, black and emitting surfaces (materials 0 to 4).
    fn shading() -> Shading {
        Shading {
            materials: vec![
                material([0.7, 0.6, 0.5], [0.0; 3], [0.0; 3]),
                material([0.2, 0.8, 0.1], [0.0; 3], [0.0; 3]),
                material([0.3, 0.3, 0.3], [0.4, 0.4, 0.4], [0.0; 3]),
                material([0.0; 3], [0.0; 3], [0.0; 3]),
                material([0.5; 3], [0.0; 3], [4.0, 4.0, 3.0]),
            ],
            max_depth: 8,
            seed: 3,
        }
    }

    /// `n` hits of batch `round`: random geometry and materials, albedo from a texture on
    /// some, shading normals and tangents along the geometric normal on others, depths up to
    /// the cap.
    fn hits(u: &mut impl FnMut() -> f32, round: usize, n: usize, materials: u32) -> Vec<HitItem> {
        (0..n)
            .map(|i| {
                let mut v = || Vec3::new(4.0 * u() - 2.0, 4.0 * u() - 2.0, 4.0 * u() - 2.0);
                let ng = v().normalize();
                let ns = if i % 3 == 0 {
                    ng
                } else {
                    (ng + 0.3 * v()).normalize()
                };
                let tangent = if round.is_multiple_of(17) {
                    ns
                } else {
                    v().normalize()
                };
                let mut h = HitItem {
                    ray: Ray {
                        org: v().into(),
                        t_enter: 0.0,
                        dir: v().normalize().into(),
                        t_max: 2.0 * u(),
                    },
                    ng: ng.into(),
                    ns: ns.into(),
                    tangent: tangent.into(),
                    material: (u() * materials as f32) as u32 % materials,
                    ..Default::default()
                };
                h.path.pixel = (u() * 1e6) as u32;
                h.path.sample = round as u32;
                h.path.depth = 1 + (i + round) as u32 % 8;
                h.path.throughput = [u(), u(), u()];
                h.path.bsdf_pdf = if i % 2 == 0 { u() } else { 0.0 };
                if i % 4 == 1 {
                    h.flags = HIT_ALBEDO_SET;
                    h.albedo = [u(), u(), u()];
                }
                h
            })
            .collect()
    }

    fn uniforms(seed: u32) -> impl FnMut() -> f32 {
        let mut state = seed;
        move || {
            state = pcg(state);
            (state >> 8) as f32 / 16_777_216.0
        }
    }

    /// Eye rays eight at a time are [`eye_rays`]' rays, on tiles whose width is not a
    /// multiple of eight.
    #[test]
    fn eye_rays_in_lanes_are_the_one_at_a_time_rays() {
        let camera = Camera::new(&crate::scene::Camera {
            eye: [1.0, 2.0, -5.0],
            target: [0.5, 0.0, 0.0],
            up: [0.0, 1.0, 0.0],
            fov_y_deg: 50.0,
            width: 61,
            height: 37,
        })
        .unwrap();
        for (x0, y0, w, h, sample) in [(0, 0, 61, 37, 0), (3, 5, 13, 7, 9), (60, 36, 1, 1, 2)] {
            let req = TileRequest {
                x0,
                y0,
                w,
                h,
                sample,
                reserved: [0; 3],
            };
            let one: Vec<RayItem> = eye_rays(&req, &camera, 7).collect();
            let mut wide = Vec::new();
            for y in y0..y0 + h {
                for x in (x0..x0 + w).step_by(LANES) {
                    let (rays, n) = eye_ray_lanes(&req, &camera, 7, x, y);
                    wide.extend_from_slice(&rays[..n]);
                }
            }
            assert_eq!(
                bytemuck::cast_slice::<_, u8>(&one),
                bytemuck::cast_slice::<_, u8>(&wide)
            );
        }
    }

    /// A chunk of one leaf of `count` random triangles in the unit cube, every fifth with
    /// two corners the same and one with all three the same (no normal), in runs of three
    /// materials; with `attrs`, the triangles have vertex normals (every third zero, which
    /// leaves the geometric normal), texture coordinates, both or neither, by turns.
    fn chunk_payload(u: &mut impl FnMut() -> f32, count: u32, attrs: bool) -> Vec<u8> {
        use crate::geometry::*;
        let mut vertices: Vec<[f32; 3]> = (0..3 * count).map(|_| [u(), u(), u()]).collect();
        for t in (0..count as usize).step_by(5) {
            vertices[3 * t + 2] = vertices[3 * t + 1];
        }
        vertices[4] = vertices[3];
        vertices[5] = vertices[3];
        let tris: Vec<TriGeom> = (0..count)
            .map(|t| TriGeom::new([3 * t, 3 * t + 1, 3 * t + 2]))
            .collect();
        let frame = BvhFrame::around(Vec3::ZERO, Vec3::ONE);
        let (lo, hi) = frame.quantize(Vec3::ZERO, Vec3::ONE);
        let nodes = [BvhNode::new(lo, hi, 0, count)];
        let runs = material_runs((0..count).map(|t| t / 3 % 3));
        let attrs: Vec<TriAttr> = if attrs {
            (0..count)
                .map(|t| {
                    let mut v = || [u() - 0.5, u() - 0.5, u() - 0.5];
                    let n = if t % 3 == 0 {
                        [[0.0; 3]; 3]
                    } else {
                        [v(), v(), v()]
                    };
                    TriAttr {
                        n,
                        uv: [[u(), u()], [u(), u()], [u(), u()]],
                        flags: [0, ATTR_NORMALS, ATTR_UV, ATTR_NORMALS | ATTR_UV][t as usize % 4],
                        reserved: 0,
                    }
                })
                .collect()
        } else {
            Vec::new()
        };
        let header = GeomHeader {
            magic: GEOM_MAGIC,
            version: GEOM_VERSION,
            tri_count: count,
            attr_count: attrs.len() as u32,
            node_count: 1,
            vertex_count: vertices.len() as u32,
            material_run_count: runs.len() as u32,
            bvh_origin: frame.origin.into(),
            bvh_scale: frame.scale.into(),
            ..Default::default()
        };
        encode(&header, &nodes, &vertices, &tris, &runs, &[], &attrs)
    }

    /// Hit records eight at a time are [`make_hit`]'s, bit for bit, in blocks of 1 to 8 rays
    /// with some lanes missing, on chunks with and without vertex attributes of each kind; the lanes
    /// without a hit are left as they were.
    #[test]
    fn eight_hit_records_at_once_are_the_one_at_a_time_records() {
        let mut u = uniforms(43);
        let mut made = 0;
        for attrs in [false, true] {
            let payload = chunk_payload(&mut u, 13, attrs);
            let chunk = GeometryChunk::parse(&payload).unwrap();
            let untouched = HitItem {
                flags: 7,
                albedo: [f32::NAN; 3],
                ..Default::default()
            };
            let mut wide = [untouched; LANES];
            for round in 0..300 {
                let n = 1 + round % LANES;
                let items: Vec<RayItem> = hits(&mut u, round, n, 4)
                    .iter()
                    .map(|h| RayItem {
                        ray: h.ray,
                        path: h.path,
                    })
                    .collect();
                let found: [Option<Hit>; LANES] = std::array::from_fn(|l| {
                    (l < n && (round + l) % 5 != 0).then(|| Hit {
                        t: u(),
                        tri: (u() * 13.0) as u32 % 13,
                        b1: 0.5 * u(),
                        b2: 0.5 * u(),
                    })
                });
                wide.fill(untouched);
                make_hit_lanes(&items, &chunk, &found, &mut wide);
                for l in 0..LANES {
                    let want = match (&found[l], items.get(l)) {
                        (Some(hit), Some(item)) => {
                            made += 1;
                            make_hit(item, &chunk, hit)
                        }
                        _ => untouched,
                    };
                    assert_eq!(
                        bytemuck::bytes_of(&want),
                        bytemuck::bytes_of(&wide[l]),
                        "attributes {attrs}, round {round}, lane {l}"
                    );
                }
            }
        }
        assert!(made > 2000, "{made} records made");
    }

    /// Eight hits at a time give the bits one at a time gives, in batches of 1 to 8.
    #[test]
    fn eight_light_samples_at_once_are_the_one_at_a_time_samples() {
        let mut u = uniforms(11);
        let (payload, _) = encode(&[
            (
                [0.0, 2.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0],
                [5.0, 5.0, 4.0],
            ),
            (
                [-1.0, 1.9, -1.0],
                [0.0, 0.0, 0.5],
                [0.5, 0.0, 0.0],
                [1.0, 2.0, 3.0],
            ),
            (
                [2.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
                [0.5, 0.5, 0.5],
            ),
        ]);
        let table = LightTable::parse(&payload).unwrap();
        let s = shading();
        let (mut lit, mut wide_dark) = (0, 0);
        // One buffer for every round, as the kernel keeps it, starting with garbage: each
        // lane written must be written whole.
        let garbage = ShadowItem {
            contribution: [f32::NAN; 3],
            reserved: [7; 2],
            ..Default::default()
        };
        let mut wide = [Ok(garbage); LANES];
        for round in 0..400 {
            let hits = hits(&mut u, round, 1 + round % LANES, 4);
            sample_light_lanes(&hits, &table, &s, &mut wide).unwrap();
            for (l, h) in hits.iter().enumerate() {
                match (sample_light(h, &table, &s).unwrap(), wide[l]) {
                    (Ok(a), Ok(b)) => {
                        assert_eq!(
                            bytemuck::bytes_of(&a),
                            bytemuck::bytes_of(&b),
                            "{round}/{l}"
                        );
                        lit += 1;
                    }
                    (Err(a), Err(b)) => {
                        assert_eq!(
                            bytemuck::bytes_of(&a),
                            bytemuck::bytes_of(&b),
                            "{round}/{l}"
                        );
                        wide_dark += usize::from(h.material < 2);
                    }
                    (a, b) => panic!("{round}/{l}: one at a time {a:?}, eight {b:?}"),
                }
            }
        }
        assert!(lit > 300 && wide_dark > 300, "{lit} lit, {wide_dark} dark");
    }

    /// As for light samples: shading eight hits at a time gives the same messages.
    #[test]
    fn eight_hits_shaded_at_once_are_the_one_at_a_time_messages() {
        let mut u = uniforms(29);
        let s = shading();
        let mut continued = 0;
        // As for light samples, one buffer starting with garbage.
        let mut wide = [ControlMsg {
            reserved: [7; 2],
            contribution: [f32::NAN; 3],
            reserved2: 7,
            ..Default::default()
        }; LANES];
        for round in 0..400 {
            let hits = hits(&mut u, round, 1 + round % LANES, 5);
            shade_lanes(&hits, &s, &mut wide).unwrap();
            for (l, h) in hits.iter().enumerate() {
                let one = shade(h, &s).unwrap();
                // The shading kernel reads the light request off the message.
                let requested = one.flags & MSG_LIGHT_REQUESTED != 0;
                assert_eq!(requested, wants_light_sample(h, &s).unwrap(), "{round}/{l}");
                assert_eq!(
                    bytemuck::bytes_of(&one),
                    bytemuck::bytes_of(&wide[l]),
                    "{round}/{l}"
                );
                continued += usize::from(one.flags & MSG_CONTINUE != 0 && h.material < 2);
            }
        }
        assert!(continued > 300, "{continued} continued");
    }
}
