//! Hit records: what a traced ray found (position, normals, texture coordinates, material),
//! for any number of hits at once (`make_hit_lanes`; the kernels take eight, `make_hit` one).

#[allow(unused_imports)]
use super::*;

/// The hit record of `hit` on `chunk`'s triangle for `item`.
pub fn make_hit(item: &RayItem, chunk: &GeometryChunk<'_>, hit: &Hit) -> HitItem {
    let mut out = [HitItem::default()];
    make_hit_lanes(std::slice::from_ref(item), chunk, &[Some(*hit)], &mut out);
    out[0]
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

/// The hit records of a block of up to `N` rays and their search results, in order:
/// `out[l]` becomes the record of `hits[l]` on `chunk` for `items[l]`, for every lane `l`
/// whose `hits[l]` is a hit; the other lanes are left as they are.
#[inline]
pub fn make_hit_lanes<const N: usize>(
    items: &[RayItem],
    chunk: &GeometryChunk<'_>,
    hits: &[Option<Hit>; N],
    out: &mut [HitItem; N],
) {
    let n = items.len().min(N);
    // A lane without a hit computes the first hit's record, and drops it.
    let Some(filler) = hits[..n].iter().flatten().next() else {
        return;
    };
    let hit = |l: usize| hits[l].as_ref().filter(|_| l < n).unwrap_or(filler);
    // Gathered straight into lanes: edges (e1 then e2, x, y, z), vertex normals (corner by
    // corner, x, y, z) and the barycentrics.
    let mut edges = [[0.0; N]; 6];
    let mut normals = [[0.0; N]; 9];
    let (mut b1, mut b2) = ([0.0; N], [0.0; N]);
    let (mut has_normals, mut has_uv) = ([false; N], [false; N]);
    for l in 0..N {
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
    let lanes3 = |a: &[[f32; N]]| V {
        x: F(a[0]),
        y: F(a[1]),
        z: F(a[2]),
    };
    let (e1, e2) = (lanes3(&edges[..3]), lanes3(&edges[3..]));
    let ng = e1.cross(e2).normalize_or_zero();
    let (b1, b2) = (F(b1), F(b2));
    let b0 = 1.0 - b1 - b2;
    let corner = |k: usize| lanes3(&normals[3 * k..]);
    let interpolated = corner(0) * b0 + corner(1) * b1 + corner(2) * b2;
    let smooth = M::of(has_normals) & interpolated.length_squared().gt(F::splat(0.0));
    let ns = smooth.select3(interpolated.normalize(), ng);
    // dpdu is the first edge, or where there are texture coordinates (most blocks have
    // none) the direction in which u grows.
    let has_uv = M::of(has_uv);
    let (dpdu, u, v) = if has_uv.any() {
        texture_lanes(chunk, &hit, has_uv, (e1, e2), (b0, b1, b2))
    } else {
        (e1, b1, b2)
    };
    let tangent = dpdu - ns * ns.dot(dpdu);
    let tangent_ok = tangent.length_squared().gt(F::splat(1e-20));
    let tangent = if tangent_ok.all() {
        tangent.normalize()
    } else {
        tangent_ok.select3(tangent.normalize(), ns.any_orthonormal_vector())
    };
    let mut run = (0, 0, 0);
    for l in 0..n {
        let Some(h) = &hits[l] else { continue };
        if !(run.0..run.1).contains(&h.tri) {
            run = chunk.material_span(h.tri);
        }
        let uv = [u.0[l], v.0[l]];
        out[l] = hit_record(&items[l], h, run.2, ng.at(l), ns.at(l), uv, tangent.at(l));
    }
}

/// Where lanes `has_uv` hit triangles with texture coordinates: the coordinates at the hit
/// and dpdu from their differences (the first edge where they are degenerate); the other
/// lanes get the first edge and their barycentrics. Out of line, so that the common blocks
/// without texture coordinates keep their lanes in registers.
#[inline(never)]
fn texture_lanes<'h, const N: usize>(
    chunk: &GeometryChunk<'_>,
    hit: &impl Fn(usize) -> &'h Hit,
    has_uv: M<N>,
    (e1, e2): (V<N>, V<N>),
    (b0, b1, b2): (F<N>, F<N>, F<N>),
) -> (V<N>, F<N>, F<N>) {
    let mut uvs = [[0.0; N]; 6];
    for l in (0..N).filter(|&l| has_uv.at(l)) {
        if let Some(a) = chunk.attr(hit(l).tri) {
            for (d, v) in a.uv.as_flattened().iter().enumerate() {
                uvs[d][l] = *v;
            }
        }
    }
    let uv = |k: usize, a: usize| F(uvs[2 * k + a]);
    let at_hit = |a: usize| uv(0, a) * b0 + uv(1, a) * b1 + uv(2, a) * b2;
    let (d1, d2) = (
        (uv(1, 0) - uv(0, 0), uv(1, 1) - uv(0, 1)),
        (uv(2, 0) - uv(0, 0), uv(2, 1) - uv(0, 1)),
    );
    let det = d1.0 * d2.1 - d1.1 * d2.0;
    let mapped = has_uv & det.abs().gt(F::splat(1e-12));
    let dpdu = mapped.select3((e1 * d2.1 - e2 * d1.1) / det, e1);
    (
        dpdu,
        has_uv.select(at_hit(0), b1),
        has_uv.select(at_hit(1), b2),
    )
}
