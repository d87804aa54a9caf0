//! Hit records: what a traced ray found (position, normals, texture coordinates, material),
//! one at a time or eight (`make_hit_lanes`).

#[allow(unused_imports)]
use super::*;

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
pub(super) fn hit_record(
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
