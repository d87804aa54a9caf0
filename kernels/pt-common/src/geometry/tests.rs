//! Tests of the geometry layers together.

use super::format::*;
use super::primitives::*;
use super::small_table::*;
use super::view::*;
use crate::items::Ray;
use glam::Vec3;

#[test]
fn searches_to_t_max_take_each_ray_to_its_own_end() {
    let rays: Vec<Ray> = (0..5)
        .map(|i| Ray {
            org: [i as f32, 0.0, 0.0],
            t_enter: 0.5,
            dir: [0.0, 1.0, 0.0],
            t_max: 2.0 + i as f32,
        })
        .collect();
    let (search, n) = searches_to_t_max(&rays);
    assert_eq!(n, 5);
    for (r, (s, t)) in rays.iter().zip(&search[..n]) {
        assert_eq!((s.org, s.t_max, *t), (r.org, r.t_max, r.t_max));
    }
}

/// Quantized boxes contain the exact ones, rounded once (a fused multiply-add, as GPUs
/// may evaluate the WGSL) or twice (as the CPU does), on ordinary, tiny, offset and flat
/// frames.
#[test]
fn quantized_boxes_contain_the_exact_boxes() {
    let mut state = 7u32;
    let mut next = move || {
        state = crate::rng::pcg(state);
        (state >> 8) as f32 / (1u32 << 24) as f32
    };
    let frames = [
        (Vec3::new(-1.0, -2.0, -3.0), Vec3::new(1.0, 2.0, 3.0)),
        (Vec3::splat(1000.0), Vec3::splat(1000.001)),
        (Vec3::new(-5e4, 3.0, 0.0), Vec3::new(7e4, 3.0, 1e-3)),
    ];
    for (root_min, root_max) in frames {
        let frame = BvhFrame::around(root_min, root_max);
        let whole = frame.quantize(root_min, root_max);
        for a in 0..3 {
            let top = frame.origin[a] + f32::from(whole.1[a]) * frame.scale[a];
            assert!(top >= root_max[a], "axis {a}: {top} < {}", root_max[a]);
        }
        for _ in 0..20000 {
            let mut pick = || {
                Vec3::from(std::array::from_fn::<f32, 3, _>(|a| {
                    root_min[a] + (root_max[a] - root_min[a]) * next()
                }))
            };
            let (p, q) = (pick(), pick());
            let (min, max) = (p.min(q).max(root_min), p.max(q).min(root_max));
            let (qmin, qmax) = frame.quantize(min, max);
            let node = BvhNode::new(qmin, qmax, 0, 1);
            let (lo, hi) = frame.dequantize(&node);
            assert!(
                lo.cmple(min).all() && hi.cmpge(max).all(),
                "{min} {max}: {lo} {hi}"
            );
            for a in 0..3 {
                let (o, s) = (frame.origin[a], frame.scale[a]);
                let fused_lo = f32::from(qmin[a]).mul_add(s, o);
                let fused_hi = f32::from(qmax[a]).mul_add(s, o);
                assert!(fused_lo <= min[a] && fused_hi >= max[a], "axis {a}, fused");
            }
        }
    }
}

/// A chunk of two triangles under a root and two leaves, then the same with one index
/// broken at a time: each is refused, naming the entry.
#[test]
fn a_chunk_with_an_index_out_of_range_is_refused_naming_it() {
    let header = GeomHeader {
        magic: GEOM_MAGIC,
        version: GEOM_VERSION,
        tri_count: 2,
        attr_count: 1,
        node_count: 3,
        vertex_count: 4,
        attr_index_count: 2,
        material_run_count: 1,
        bvh_scale: [1e-4; 3],
        ..Default::default()
    };
    let runs = [MaterialRun::default()];
    let nodes = [
        BvhNode::new([0; 3], [9; 3], 1, 0),
        BvhNode::new([0; 3], [9; 3], 0, 1),
        BvhNode::new([0; 3], [9; 3], 1, 1),
    ];
    let vertices = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [1.0, 1.0, 0.0],
    ];
    let tri = TriGeom::new;
    let tris = [tri([0, 1, 2]), tri([1, 3, 2])];
    let attr_index = [NO_ATTR, 0];
    let attrs = [TriAttr::default()];
    let parse_with = |nodes: &[BvhNode], tris: &[TriGeom], attr_index: &[u32]| {
        GeometryChunk::parse(&encode(
            &header, nodes, &vertices, tris, &runs, attr_index, &attrs,
        ))
        .map(|_| ())
    };
    let parse = |nodes: &[BvhNode], tris: &[TriGeom]| parse_with(nodes, tris, &attr_index);
    parse(&nodes, &tris).unwrap();
    let mut backwards = nodes;
    backwards[2] = BvhNode::new([0; 3], [9; 3], 0, 0);
    assert_eq!(
        parse(&backwards, &tris).unwrap_err(),
        "geometry chunk BVH node 2 points out of range"
    );
    let mut past_the_end = nodes;
    past_the_end[1] = BvhNode::new([0; 3], [9; 3], 1, 2);
    assert!(parse(&past_the_end, &tris).unwrap_err().contains("node 1"));
    // At the boundaries: children 2 and 3 of three nodes, vertex 4 of four.
    let mut one_past = nodes;
    one_past[0] = BvhNode::new([0; 3], [9; 3], 2, 0);
    assert!(parse(&one_past, &tris).unwrap_err().contains("node 0"));
    assert!(parse(&nodes, &[tris[0], tri([4, 1, 2])])
        .unwrap_err()
        .contains("vertex index 4 out of range"));
    let bad_vertex = [tris[0], tri([1, 7, 2])];
    assert_eq!(
        parse(&nodes, &bad_vertex).unwrap_err(),
        "geometry chunk triangle vertex index 7 out of range (4 vertices)"
    );
    assert_eq!(
        parse_with(&nodes, &tris, &[3, 0]).unwrap_err(),
        "geometry chunk triangle attribute index 3 out of range"
    );
    // Without an index, one record per triangle or none.
    let unindexed = |attr_count: u32, attrs: &[TriAttr]| {
        let header = GeomHeader {
            attr_index_count: 0,
            attr_count,
            ..header
        };
        GeometryChunk::parse(&encode(
            &header,
            &nodes,
            &vertices,
            &tris,
            &runs,
            &[],
            attrs,
        ))
        .map(|g| (0..2).map(|t| g.attr(t).is_some()).collect::<Vec<_>>())
    };
    assert_eq!(unindexed(0, &[]).unwrap(), [false, false]);
    let two = [TriAttr::default(); 2];
    assert_eq!(unindexed(2, &two).unwrap(), [true, true]);
    assert!(unindexed(1, &attrs)
        .unwrap_err()
        .contains("0 attribute index entries and 1 attribute records"));
}

/// Each triangle finds its own record, by the index or by its position.
#[test]
fn a_triangle_finds_its_attributes_by_the_index_or_its_position() {
    let record = |flags: u32| TriAttr {
        flags,
        ..TriAttr::default()
    };
    let header = |attr_index_count, attr_count| GeomHeader {
        magic: GEOM_MAGIC,
        version: GEOM_VERSION,
        tri_count: 3,
        attr_count,
        node_count: 1,
        vertex_count: 3,
        attr_index_count,
        material_run_count: 1,
        bvh_scale: [1e-4; 3],
        ..Default::default()
    };
    let runs = [MaterialRun::default()];
    let nodes = [BvhNode::new([0; 3], [9; 3], 0, 3)];
    let vertices = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let tris = [TriGeom::new([0, 1, 2]); 3];
    let flags = |payload: &[u8]| {
        let g = GeometryChunk::parse(payload).unwrap();
        (0..3)
            .map(|t| g.attr(t).map(|a| a.flags))
            .collect::<Vec<_>>()
    };
    let indexed = encode(
        &header(3, 2),
        &nodes,
        &vertices,
        &tris,
        &runs,
        &[1, NO_ATTR, 0],
        &[record(5), record(6)],
    );
    assert_eq!(flags(&indexed), [Some(6), None, Some(5)]);
    let by_position = encode(
        &header(0, 3),
        &nodes,
        &vertices,
        &tris,
        &runs,
        &[],
        &[record(1), record(2), record(3)],
    );
    assert_eq!(flags(&by_position), [Some(1), Some(2), Some(3)]);
}

/// One random number in `[0, 1)` after another.
fn uniforms(seed: u32) -> impl FnMut() -> f32 {
    let mut state = seed;
    move || {
        state = crate::rng::pcg(state);
        (state >> 8) as f32 / (1u32 << 24) as f32
    }
}

/// An inner node's two children give the same entry distances tested together
/// ([`BoxRay::enter_pair`]) as one at a time, over random boxes (flat ones among them),
/// rays with zero direction components of both signs, and limits of zero, finite and
/// infinite.
#[test]
fn a_child_pair_is_entered_as_each_child_alone() {
    let mut u = uniforms(11);
    let frame = BvhFrame::around(Vec3::new(-2.0, 0.0, 5.0), Vec3::new(3.0, 0.5, 9.0));
    let mut q = || (u() * 65536.0) as u16;
    let mut nodes = Vec::new();
    for i in 0..400 {
        // Lower bounds in the frame's lower half, upper ones in its upper half: boxes
        // large enough that about half the rays meet them.
        let mut lo = [q() / 2, q() / 2, q() / 2];
        let hi = [32768 + q() / 2, 32768 + q() / 2, 32768 + q() / 2];
        if i % 5 == 0 {
            lo[i % 3] = hi[i % 3];
        }
        nodes.push(BvhNode::new(lo, hi, 0, 1));
    }
    let mut u = uniforms(12);
    let mut met = [0; 2];
    for i in 0..4000 {
        // From in and around the frame towards a point in it.
        let at = |u: &mut dyn FnMut() -> f32, grow: f32| {
            Vec3::new(u(), u(), u()) * (1.0 + 2.0 * grow) - grow
        };
        let (size, low) = (Vec3::new(5.0, 0.5, 4.0), Vec3::new(-2.0, 0.0, 5.0));
        let org = low + size * at(&mut u, 0.5);
        let mut dir = low + size * at(&mut u, 0.0) - org;
        match i % 6 {
            0 => dir.x = 0.0,
            1 => (dir.y, dir.z) = (-0.0, 0.0),
            _ => {}
        }
        let t_max = [f32::INFINITY, 0.0, 20.0 * u()][i % 3];
        let br = BoxRay::new(org, dir, &frame);
        let pair: &[BvhNode; 2] = nodes[i % 399..i % 399 + 2].try_into().unwrap();
        let alone = (br.enter(&pair[0], t_max), br.enter(&pair[1], t_max));
        assert_eq!(
            br.enter_pair(pair, t_max),
            alone,
            "ray {org} {dir} to {t_max}"
        );
        met[usize::from(alone.0.is_some())] += 1;
    }
    assert!(met[0] > 500 && met[1] > 500, "{met:?}");
}

/// The closest hit with `0 < t <= t_max` found by testing every triangle of `g` in
/// chunk order, the first on a tie: what every search must find.
fn closest_in_order(g: &GeometryChunk<'_>, org: Vec3, dir: Vec3, t_max: f32) -> Option<Hit> {
    let mut want: Option<Hit> = None;
    for (t, tri) in g.tris.iter().enumerate() {
        // The early-exit one-triangle test: the lane searches are held to it.
        if let Some((d, b1, b2)) = intersect(&g.corners(tri), org, dir, t_max) {
            if want.is_none_or(|w| d < w.t) {
                want = Some(Hit {
                    t: d,
                    tri: t as u32,
                    b1,
                    b2,
                });
            }
        }
    }
    want
}

/// Leaves of one to fifteen triangles, searched in lanes or one by one
/// ([`LEAF_LANES_FROM`]), find what a search of every triangle in order finds: the
/// nearest hit within the limit, the first of two equally near (a leaf repeats some of
/// its triangles), with the same distance and barycentrics; and any hit just when there
/// is one short of the limit.
#[test]
fn leaves_of_any_size_find_what_every_triangle_in_order_finds() {
    let mut u = uniforms(21);
    let mut hits = 0;
    for (n1, n2) in [(1, 2), (3, 8), (8, 15), (15, 4), (7, 7), (9, 1), (2, 6)] {
        let count = n1 + n2;
        let vertices: Vec<[f32; 3]> = (0..3 * count).map(|_| [u(), u(), u()]).collect();
        let tris: Vec<TriGeom> = (0..count)
            .map(|t| {
                // Every fourth triangle repeats the one before it: a tie.
                let c = if t % 4 == 3 { t - 1 } else { t };
                TriGeom::new([3 * c, 3 * c + 1, 3 * c + 2])
            })
            .collect();
        let frame = BvhFrame::around(Vec3::ZERO, Vec3::ONE);
        let (lo, hi) = frame.quantize(Vec3::ZERO, Vec3::ONE);
        let nodes = [
            BvhNode::new(lo, hi, 1, 0),
            BvhNode::new(lo, hi, 0, n1),
            BvhNode::new(lo, hi, n1, n2),
        ];
        let header = GeomHeader {
            magic: GEOM_MAGIC,
            version: GEOM_VERSION,
            tri_count: count,
            node_count: 3,
            vertex_count: vertices.len() as u32,
            material_run_count: 1,
            bvh_origin: frame.origin.into(),
            bvh_scale: frame.scale.into(),
            ..Default::default()
        };
        let runs = [MaterialRun::default()];
        let payload = encode(&header, &nodes, &vertices, &tris, &runs, &[], &[]);
        let g = GeometryChunk::parse(&payload).unwrap();
        for i in 0..600 {
            let org = Vec3::new(3.0 * u() - 1.0, 3.0 * u() - 1.0, 3.0 * u() - 1.0);
            let mut dir = (Vec3::new(u(), u(), u()) - org).normalize();
            if i % 7 == 0 {
                dir.y = 0.0;
            }
            let t_max = if i % 2 == 0 { f32::INFINITY } else { 2.0 * u() };
            let want = closest_in_order(&g, org, dir, t_max);
            let ray = Ray {
                org: org.into(),
                t_enter: 0.0,
                dir: dir.into(),
                t_max,
            };
            assert_eq!(
                g.closest_hit(&ray, t_max),
                want,
                "leaves {n1}, {n2}: ray {i}"
            );
            let short = want.is_some_and(|w| w.t < t_max);
            assert_eq!(g.any_hit(&ray, t_max), short, "leaves {n1}, {n2}: ray {i}");
            hits += usize::from(want.is_some());
        }
    }
    assert!(hits > 1000, "{hits} hits");
}

/// A small chunk's table finds what testing every triangle in order by Möller-Trumbore
/// finds, to rounding: the same triangle, distance and barycentrics within 1e-4, except
/// for rays that pass within 1e-4 of an edge or meet two triangles at nearly the same
/// distance. Ties (a triangle repeated in another group and lane) go to the first in chunk
/// order. Eight rays at once find exactly what each finds alone.
#[test]
fn a_small_chunk_table_finds_what_every_triangle_in_order_finds() {
    let mut u = uniforms(5);
    let (mut hits, mut borderline_rays) = (0, 0);
    for count in [1u32, 7, 8, 9, 23, SMALL_CHUNK_TRIANGLES as u32] {
        let vertices: Vec<[f32; 3]> = (0..3 * count).map(|_| [u(), u(), u()]).collect();
        let tris: Vec<TriGeom> = (0..count)
            .map(|t| {
                // Every fifth triangle repeats one eleven before it: a tie across groups
                // and lanes.
                let c = if t % 5 == 4 && t >= 11 { t - 11 } else { t };
                TriGeom::new([3 * c, 3 * c + 1, 3 * c + 2])
            })
            .collect();
        let frame = BvhFrame::around(Vec3::ZERO, Vec3::ONE);
        let (lo, hi) = frame.quantize(Vec3::ZERO, Vec3::ONE);
        // Any valid tree will do (the table ignores it): leaves of up to eight.
        let mut nodes = vec![BvhNode::new(lo, hi, 0, 0)];
        let mut todo = vec![(0, 0, count)];
        while let Some((at, first, end)) = todo.pop() {
            if end - first <= 8 {
                nodes[at] = BvhNode::new(lo, hi, first, end - first);
            } else {
                let child = nodes.len();
                nodes[at] = BvhNode::new(lo, hi, child as u32, 0);
                nodes.extend([nodes[at]; 2]);
                let mid = (first + end) / 2;
                todo.extend([(child, first, mid), (child + 1, mid, end)]);
            }
        }
        let header = GeomHeader {
            magic: GEOM_MAGIC,
            version: GEOM_VERSION,
            tri_count: count,
            node_count: nodes.len() as u32,
            vertex_count: vertices.len() as u32,
            material_run_count: 1,
            bvh_origin: frame.origin.into(),
            bvh_scale: frame.scale.into(),
            ..Default::default()
        };
        let payload = encode(
            &header,
            &nodes,
            &vertices,
            &tris,
            &[MaterialRun::default()],
            &[],
            &[],
        );
        let g = GeometryChunk::parse(&payload).unwrap();
        let table = SmallChunkTable::of(&g).expect("a small chunk");
        let mut batch = Vec::new();
        for i in 0..800 {
            let org = Vec3::new(3.0 * u() - 1.0, 3.0 * u() - 1.0, 3.0 * u() - 1.0);
            let dir = (Vec3::new(u(), u(), u()) - org).normalize();
            let t_max = if i % 2 == 0 { f32::INFINITY } else { 2.0 * u() };
            let exact = closest_in_order(&g, org, dir, t_max);
            let want = table.closest_hit(org, dir, t_max);
            let short = table.any_hit(org, dir, t_max);
            if !agrees(want, exact) {
                let near = [want, exact]
                    .iter()
                    .flatten()
                    .any(|h| borderline(&g.corners(&g.tris[h.tri as usize]), org, dir, t_max));
                assert!(
                    near,
                    "{count}: ray {i}: table {want:?}, Möller-Trumbore {exact:?}"
                );
                borderline_rays += 1;
            } else {
                assert_eq!(short, want.is_some_and(|w| w.t < t_max), "{count}: ray {i}");
            }
            assert!(
                want.is_none_or(|w| {
                    let first = tris.iter().position(|t| *t == tris[w.tri as usize]);
                    first == Some(w.tri as usize)
                }),
                "{count}: ray {i}: a repeated triangle goes to its first copy"
            );
            hits += usize::from(want.is_some());
            batch.push((org, dir, t_max, want, short));
            // Batches of 1 to 8 rays: each lane finds what its ray finds alone.
            if batch.len() == 1 + i % RAY_LANES {
                let lanes = RayLanes::of(batch.iter().map(|b| (b.0, b.1, b.2)));
                let (found, occluded) = (table.closest_hits(&lanes), table.any_hits(&lanes));
                for l in 0..RAY_LANES {
                    let (want, short) = batch.get(l).map_or((None, false), |b| (b.3, b.4));
                    assert_eq!(found[l], want, "{count}: ray {i}, lane {l}");
                    assert_eq!(occluded[l], short, "{count}: ray {i}, lane {l}");
                }
                batch.clear();
            }
        }
    }
    assert!(hits > 1000, "{hits} hits");
    assert!(borderline_rays <= 4, "{borderline_rays} rays on an edge");
}

/// The same triangle at the same distance and barycentrics within 1e-4 (relative for the
/// distance), or no hit for either.
fn agrees(a: Option<Hit>, b: Option<Hit>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => {
            a.tri == b.tri
                && (a.t - b.t).abs() <= 1e-4 * b.t.max(1.0)
                && (a.b1 - b.b1).abs() <= 1e-4
                && (a.b2 - b.b2).abs() <= 1e-4
        }
        _ => false,
    }
}

/// Whether the ray meets triangle `c`'s plane within 1e-4 (in barycentrics, or relative
/// distance) of the triangle's edges or of the search's ends, where two correct tests may
/// disagree; or whether another triangle lies at nearly the same distance.
fn borderline(c: &Corners, org: Vec3, dir: Vec3, t_max: f32) -> bool {
    let p = dir.cross(c.e2);
    let inv = 1.0 / c.e1.dot(p);
    let s = org - c.p0;
    let q = s.cross(c.e1);
    let (b1, b2, t) = (s.dot(p) * inv, dir.dot(q) * inv, c.e2.dot(q) * inv);
    let eps = 1e-4;
    b1.abs() < eps
        || b2.abs() < eps
        || (1.0 - b1 - b2).abs() < eps
        || t.abs() < eps
        || (t_max.is_finite() && (t - t_max).abs() < eps * t_max.max(1.0))
}

/// A triangle's plane-space map takes its corners to the origin and the unit points, and
/// a triangle without area to the map that never hits.
#[test]
fn plane_space_maps_the_corners_to_the_unit_triangle() {
    let apply =
        |m: &PlaneSpace, p: Vec3| m.rows.map(|r| r[0] * p.x + r[1] * p.y + r[2] * p.z + r[3]);
    let mut u = uniforms(9);
    for _ in 0..100 {
        let p = [(); 3].map(|_| Vec3::new(500.0 * u(), 500.0 * u(), 500.0 * u()));
        let c = Corners {
            p0: p[0],
            e1: p[1] - p[0],
            e2: p[2] - p[0],
        };
        let m = PlaneSpace::of(&c);
        let n = c.e1.cross(c.e2);
        for (point, want) in [
            (p[0], [0.0, 0.0, 0.0]),
            (p[1], [1.0, 0.0, 0.0]),
            (p[2], [0.0, 1.0, 0.0]),
            (p[0] + n, [0.0, 0.0, 1.0]),
        ] {
            let got = apply(&m, point);
            for a in 0..3 {
                assert!((got[a] - want[a]).abs() < 1e-3, "{c:?}: {point} -> {got:?}");
            }
        }
        // A ray from above the centroid straight down meets it at a third, a third.
        let centroid = p[0] + (c.e1 + c.e2) / 3.0;
        let up = n.normalize();
        let (hit, t, b1, b2) = plane_test_one(&m.rows, centroid + up * 2.0, -up, 10.0);
        assert!(hit && (t - 2.0).abs() < 1e-3, "{c:?}: {t}");
        assert!((b1 - 1.0 / 3.0).abs() < 1e-4 && (b2 - 1.0 / 3.0).abs() < 1e-4);
        // Parallel to the plane, it misses.
        let along = c.e1.normalize();
        assert!(!plane_test_one(&m.rows, centroid + up - along * 900.0, along, f32::INFINITY).0);
    }
    let flat = Corners {
        p0: Vec3::ONE,
        e1: Vec3::X,
        e2: Vec3::X * 2.0,
    };
    let m = PlaneSpace::of(&flat);
    assert_eq!(m.rows, [[0.0; 4]; 3]);
    assert!(!plane_test_one(&m.rows, Vec3::ZERO, Vec3::X, f32::INFINITY).0);
}

/// [`plane_space_test`] one lane wide, for one triangle and one ray.
fn plane_test_one(rows: &[[f32; 4]; 3], org: Vec3, dir: Vec3, t_max: f32) -> (bool, f32, f32, f32) {
    let rows = rows.map(|r| r.map(|x| crate::lanes::F([x])));
    let (org, dir) = (crate::lanes::V::splat(org), crate::lanes::V::splat(dir));
    let (hit, t, b1, b2) = plane_space_test(&rows, org, dir, crate::lanes::F([t_max]));
    (hit.at(0), t.0[0], b1.0[0], b2.0[0])
}

#[test]
fn node_links_round_trip() {
    for (first, prims) in [
        (0, 0),
        (1, 2),
        (MAX_LINK_INDEX, MAX_LEAF_TRIANGLES),
        (12345, 0),
    ] {
        let n = BvhNode::new([1, 2, 3], [4, 5, 6], first, prims);
        assert_eq!((n.first(), n.prim_count()), (first, prims));
    }
}

#[test]
fn packed_vertex_indices_round_trip() {
    let top = MAX_VERTICES as u32 - 1;
    for v in [
        [0, 0, 0],
        [1, 2, 3],
        [top, 0, top],
        [0, top, 0],
        [top; 3],
        [2047, 2048, 1 << 20],
    ] {
        let t = TriGeom::new(v);
        assert_eq!(t.v(), v);
        assert_eq!(t.packed[1] >> 31, 0, "{v:?}: the spare bit is zero");
    }
}

/// A triangle takes the material of the last run starting at or before it; runs that do
/// not start at triangle 0, do not ascend or start past the last triangle are refused.
#[test]
fn a_triangle_finds_its_material_in_the_runs() {
    let runs = material_runs([4, 4, 7, 7, 7, 4, 9]);
    let first = |r: &[MaterialRun]| r.iter().map(|r| (r.first, r.material)).collect::<Vec<_>>();
    assert_eq!(first(&runs), [(0, 4), (2, 7), (5, 4), (6, 9)]);
    let tris = [TriGeom::new([0, 1, 2]); 7];
    let nodes = [BvhNode::new([0; 3], [9; 3], 0, 7)];
    let vertices = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let chunk = |runs: &[MaterialRun]| {
        let header = GeomHeader {
            magic: GEOM_MAGIC,
            version: GEOM_VERSION,
            tri_count: 7,
            node_count: 1,
            vertex_count: 3,
            material_run_count: runs.len() as u32,
            bvh_scale: [1e-4; 3],
            ..Default::default()
        };
        encode(&header, &nodes, &vertices, &tris, runs, &[], &[])
    };
    let payload = chunk(&runs);
    let g = GeometryChunk::parse(&payload).unwrap();
    let materials: Vec<u32> = (0..7).map(|t| g.material(t)).collect();
    assert_eq!(materials, [4, 4, 7, 7, 7, 4, 9]);
    let run = |first, material| MaterialRun { first, material };
    for bad in [
        vec![],
        vec![run(1, 4)],
        vec![run(0, 4), run(3, 5), run(3, 6)],
        vec![run(0, 4), run(7, 5)],
    ] {
        let err = GeometryChunk::parse(&chunk(&bad)).unwrap_err();
        assert!(err.contains("material runs"), "{bad:?}: {err}");
    }
}
