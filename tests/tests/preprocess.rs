//! Preprocessing: exact triangle-to-chunk assignment, BVH correctness, chunk sizes,
//! determinism, and one fixture per class of bad input.

use outcore_runtime::static_data::StaticData;
use outcore_tests::{outcore, scratch, workspace_root};
use pt_common::geometry::{intersect, GeometryChunk, SmallChunkTable, SMALL_CHUNK_TRIANGLES};
use pt_common::items::Ray;
use pt_common::scene::Scene;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

type Glam = pt_common::glam::Vec3;

/// A deterministic triangle soup on a 1/64 grid (exactly representable, so the triangles
/// read back bit for bit), small and large triangles mixed, as an OBJ plus a scene JSON.
fn soup(dir: &Path, n: usize) -> PathBuf {
    let mut x = 12345u32;
    let mut next = |scale: f32| {
        x = pt_common::rng::pcg(x);
        ((x % 1024) as f32 / 64.0) * scale / 16.0
    };
    let mut obj = String::new();
    for i in 0..n {
        let size = if i % 50 == 0 { 16.0 } else { 1.5 };
        let base = [next(16.0), next(16.0), next(16.0)];
        for _ in 0..3 {
            obj += &format!(
                "v {} {} {}\n",
                base[0] + next(size),
                base[1] + next(size),
                base[2] + next(size)
            );
        }
        obj += &format!("f {} {} {}\n", 3 * i + 1, 3 * i + 2, 3 * i + 3);
    }
    std::fs::write(dir.join("soup.obj"), obj).unwrap();
    let scene = serde_json::json!({
        "camera": {"eye": [8, 8, -30], "target": [8, 8, 8], "up": [0, 1, 0], "fov_y_deg": 40, "width": 64, "height": 64},
        "models": [{"obj": "soup.obj"}],
    });
    let p = dir.join("soup.json");
    std::fs::write(&p, scene.to_string()).unwrap();
    p
}

fn preprocess(input: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "preprocess",
        input.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    outcore(&args)
}

/// Closed triangle-box overlap by the separating axis theorem (Akenine-Möller), written
/// independently of the preprocessor's clipping.
fn overlaps(min: Glam, max: Glam, t: &[Glam; 3]) -> bool {
    let c = (min + max) * 0.5;
    let h = (max - min) * 0.5;
    let v = t.map(|p| p - c);
    let e = [v[1] - v[0], v[2] - v[1], v[0] - v[2]];
    let test = |axis: Glam| {
        let p = v.map(|q| axis.dot(q));
        let r = h.x * axis.x.abs() + h.y * axis.y.abs() + h.z * axis.z.abs();
        !(p.iter().cloned().fold(f32::MAX, f32::min) > r
            || p.iter().cloned().fold(f32::MIN, f32::max) < -r)
    };
    for u in [Glam::X, Glam::Y, Glam::Z] {
        if !test(u) {
            return false;
        }
        for edge in e {
            let a = u.cross(edge);
            if a.length_squared() > 0.0 && !test(a) {
                return false;
            }
        }
    }
    let n = e[0].cross(e[1]);
    test(n)
}

fn chunks(dir: &Path) -> (Scene, StaticData) {
    let data = StaticData::open(dir).unwrap();
    let scene = Scene::from_application_json(&data.application_json).unwrap();
    (scene, data)
}

#[test]
fn triangles_land_in_exactly_the_chunks_whose_cells_they_touch() {
    let dir = scratch("pre-exact");
    let input = soup(&dir, 4000);
    let out = dir.join("static");
    let r = preprocess(&input, &out, &["--chunk-mb", "0.02"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (scene, data) = chunks(&out);
    let limit = (0.02 * 1048576.0) as u64;
    let mut found: BTreeMap<[u32; 9], BTreeSet<u32>> = BTreeMap::new();
    let mut geometry = 0;
    for cell in &scene.top.cells {
        let Some(id) = cell.chunk else { continue };
        geometry += 1;
        let chunk = data.read(id).unwrap();
        assert!(
            chunk.payload().len() as u64 <= limit,
            "chunk {id} is {} bytes",
            chunk.payload().len()
        );
        let g = GeometryChunk::parse(chunk.payload()).unwrap();
        for t in g.tris {
            let key = t.v().map(|v| Glam::from(g.vertices[v as usize]));
            let bits: Vec<u32> = key
                .iter()
                .flat_map(|v| v.to_array())
                .map(f32::to_bits)
                .collect();
            found
                .entry(bits.try_into().unwrap())
                .or_default()
                .insert(id);
        }
    }
    assert!(
        geometry >= 8,
        "the soup should need several chunks, got {geometry}"
    );
    // Every input triangle, its corners exactly as the OBJ gives them.
    let text = std::fs::read_to_string(dir.join("soup.obj")).unwrap();
    let verts: Vec<Glam> = text
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let c: Vec<f32> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            Glam::new(c[0], c[1], c[2])
        })
        .collect();
    assert_eq!(
        found.len(),
        verts.len() / 3,
        "every triangle is stored at least once"
    );
    for tri in verts.chunks(3) {
        let key = [tri[0], tri[1], tri[2]];
        let bits: Vec<u32> = key
            .iter()
            .flat_map(|v| v.to_array())
            .map(f32::to_bits)
            .collect();
        let got = found
            .get(&<[u32; 9]>::try_from(bits).unwrap())
            .expect("triangle stored");
        let want: BTreeSet<u32> = scene
            .top
            .cells
            .iter()
            .filter(|c| {
                c.chunk.is_some()
                    && overlaps(
                        Glam::from(c.min),
                        Glam::from(c.max),
                        &[tri[0], tri[1], tri[2]],
                    )
            })
            .map(|c| c.chunk.unwrap())
            .collect();
        assert_eq!(got, &want, "triangle {tri:?}");
    }
}

/// The ray from `org` along `dir` (normalized, returned too) and where it leaves the cell
/// `min..max`: a chunk answers for the part of a ray inside its cell.
fn cell_ray(org: Glam, dir: Glam, min: Glam, max: Glam) -> (Ray, Glam, f32) {
    let dir = dir.normalize();
    let ray = Ray {
        org: org.into(),
        t_enter: 0.0,
        dir: dir.into(),
        t_max: f32::INFINITY,
    };
    let (_, t1) = pt_common::geometry::slab(min, max, org, Glam::ONE / dir);
    (ray, dir, t1)
}

/// Probe ray number `i` for chunk `g` in the cell `min..max`, as [`cell_ray`] gives it, plus
/// its origin: from a random point of the cell, one in eight with a zero direction
/// component, and most aimed at a random point of one of the chunk's triangles, so that
/// most rays hit and many hit near edges shared with a neighbour.
fn probe_ray(
    g: &GeometryChunk<'_>,
    i: usize,
    min: Glam,
    max: Glam,
    u: &mut impl FnMut() -> f32,
) -> (Ray, Glam, Glam, f32) {
    let org = min + (max - min) * Glam::new(u(), u(), u());
    let mut dir = Glam::new(u() - 0.5, u() - 0.5, u() - 0.5);
    match i % 8 {
        0 => dir.x = 0.0,
        1 => (dir.y, dir.z) = (-0.0, 0.0),
        2..=6 => {
            let c = g.corners(&g.tris[i % g.tris.len()]);
            let (a, b) = (u(), u());
            let (a, b) = if a + b > 1.0 {
                (1.0 - a, 1.0 - b)
            } else {
                (a, b)
            };
            dir = c.p0 + c.e1 * a + c.e2 * b - org;
        }
        _ => {}
    }
    let (ray, dir, t1) = cell_ray(org, dir, min, max);
    (ray, org, dir, t1)
}

#[test]
fn chunk_bvh_closest_hit_equals_brute_force() {
    let dir = scratch("pre-bvh");
    let input = soup(&dir, 3000);
    let out = dir.join("static");
    assert!(
        preprocess(&input, &out, &["--chunk-mb", "0.05", "--split", "median"])
            .status
            .success()
    );
    let (scene, data) = chunks(&out);
    let mut x = 7u32;
    let mut u = || {
        x = pt_common::rng::pcg(x);
        (x >> 8) as f32 / 16_777_216.0
    };
    let mut tested = 0;
    for cell in scene.top.cells.iter().filter(|c| c.chunk.is_some()) {
        let chunk = data.read(cell.chunk.unwrap()).unwrap();
        let g = GeometryChunk::parse(chunk.payload()).unwrap();
        let (min, max) = (Glam::from(cell.min), Glam::from(cell.max));
        for i in 0..400 {
            let org = min + (max - min) * Glam::new(u(), u(), u());
            let mut dir = Glam::new(u() - 0.5, u() - 0.5, u() - 0.5);
            // A quarter of the rays run parallel to one or two axes: box tests then meet
            // zero direction components.
            match i % 8 {
                0 => dir.x = 0.0,
                1 => (dir.y, dir.z) = (-0.0, 0.0),
                _ => {}
            }
            let (ray, dir, t1) = cell_ray(org, dir, min, max);
            let brute = g
                .tris
                .iter()
                .filter_map(|t| intersect(&g.corners(t), org, dir, t1).map(|h| h.0))
                .fold(f32::INFINITY, f32::min);
            let bvh = g.closest_hit(&ray, t1).map_or(f32::INFINITY, |h| h.t);
            assert_eq!(bvh, brute, "cell {:?} ray {org} {dir}", cell.chunk);
            assert_eq!(g.any_hit(&ray, t1.next_up()), brute.is_finite());
            tested += 1;
        }
    }
    assert!(tested > 1300);
}

#[test]
fn small_chunks_are_searched_by_their_table_with_the_bvh_s_hits_to_rounding() {
    let mut x = 11u32;
    let mut u = || {
        x = pt_common::rng::pcg(x);
        (x >> 8) as f32 / 16_777_216.0
    };
    for (name, triangles) in [("pre-small", 50), ("pre-not-small", 200)] {
        let dir = scratch(name);
        let input = soup(&dir, triangles);
        let out = dir.join("static");
        assert!(preprocess(&input, &out, &[]).status.success());
        let (scene, data) = chunks(&out);
        let mut small_chunks = 0;
        for cell in scene.top.cells.iter().filter(|c| c.chunk.is_some()) {
            let chunk = data.read(cell.chunk.unwrap()).unwrap();
            let g = GeometryChunk::parse(chunk.payload()).unwrap();
            let Some(table) = SmallChunkTable::of(&g) else {
                assert!(
                    g.tris.len() > SMALL_CHUNK_TRIANGLES,
                    "{} triangles",
                    g.tris.len()
                );
                continue;
            };
            assert!(g.tris.len() <= SMALL_CHUNK_TRIANGLES);
            small_chunks += 1;
            let small = g.with_table(Some(&table));
            let (min, max) = (Glam::from(cell.min), Glam::from(cell.max));
            let (mut hits, mut either_way) = (0, 0);
            for i in 0..4000 {
                let (ray, org, dir, t1) = probe_ray(&g, i, min, max, &mut u);
                let (bvh, table) = (g.closest_hit(&ray, t1), small.closest_hit(&ray, t1));
                // The table's plane-space test agrees with the BVH's Möller-Trumbore to
                // rounding: the same distance and, on the same triangle, the same barycentrics,
                // within 1e-4 over the cosine between ray and plane (both tests lose digits as
                // a ray grazes the plane); another triangle only at a near tie. A ray through
                // an edge, or ending at a surface, may fall either way; few do.
                match (bvh, table) {
                    (Some(b), Some(t)) => {
                        let c = g.corners(&g.tris[b.tri as usize]);
                        let graze = c.e1.cross(c.e2).normalize().dot(dir).abs().max(1e-4);
                        let close =
                            |x: f32, y: f32| (x - y).abs() <= 1e-4 * x.abs().max(1.0) / graze;
                        assert!(close(b.t, t.t), "ray {org} {dir}: {b:?} {t:?}");
                        if b.tri == t.tri {
                            assert!(close(b.b1, t.b1) && close(b.b2, t.b2), "{b:?} {t:?}");
                        }
                        hits += 1;
                    }
                    (None, None) => {}
                    _ => either_way += 1,
                }
                let hit_t = bvh.map_or(t1, |h| h.t);
                for limit in [t1, hit_t * (1.0 - 1e-3), hit_t * (1.0 + 1e-3)] {
                    if g.any_hit(&ray, limit) != small.any_hit(&ray, limit) {
                        either_way += 1;
                    }
                }
            }
            assert!(hits > 2000, "{hits} hits");
            assert!(either_way <= 8, "{either_way} rays fell either way");
        }
        assert_eq!(
            small_chunks > 0,
            triangles <= SMALL_CHUNK_TRIANGLES,
            "{name}"
        );
    }
}

/// The eight-wide BVH of a one-chunk scene finds the binary BVH's hits: the same distance
/// for every ray, the same triangle and barycentrics unless two triangles tie, and the same
/// answer to any-hit; and the checked view of a one-chunk scene searches through it.
#[test]
fn a_one_chunk_scene_is_searched_by_its_wide_bvh_with_the_binary_bvh_s_hits() {
    use pt_common::geometry::CheckedChunks;
    use pt_common::wide::WideBvh;
    let mut x = 29u32;
    let mut u = || {
        x = pt_common::rng::pcg(x);
        (x >> 8) as f32 / 16_777_216.0
    };
    let dir = scratch("pre-wide");
    // Large and small triangles mixed: leaves of several sizes and overlapping boxes.
    let input = soup(&dir, 3000);
    let out = dir.join("static");
    assert!(preprocess(&input, &out, &[]).status.success());
    let (scene, data) = chunks(&out);
    let cells: Vec<_> = scene
        .top
        .cells
        .iter()
        .filter(|c| c.chunk.is_some())
        .collect();
    assert_eq!(cells.len(), 1, "a scene of one geometry chunk");
    let (cell, id) = (cells[0], cells[0].chunk.unwrap());
    let chunk = data.read(id).unwrap();
    let g = GeometryChunk::parse(chunk.payload()).unwrap();
    assert!(g.tris.len() > SMALL_CHUNK_TRIANGLES && g.table.is_none() && g.wide.is_none());
    let wide = WideBvh::of(&g).expect("an inner root");
    let via = g.with_wide(Some(&wide));
    let (min, max) = (Glam::from(cell.min), Glam::from(cell.max));
    let (mut hits, mut ties) = (0, 0);
    for i in 0..6000 {
        let (ray, org, d, t1) = probe_ray(&g, i, min, max, &mut u);
        let (binary, wide) = (g.closest_hit(&ray, t1), via.closest_hit(&ray, t1));
        assert_eq!(binary.map(|h| h.t), wide.map(|h| h.t), "ray {org} {d}");
        if let (Some(b), Some(f)) = (binary, wide) {
            if b.tri == f.tri {
                assert_eq!(b, f);
            } else {
                ties += 1;
            }
            hits += 1;
        }
        for limit in [t1, t1.next_up(), binary.map_or(t1, |h| h.t), 0.5 * t1] {
            assert_eq!(
                g.any_hit(&ray, limit),
                via.any_hit(&ray, limit),
                "ray {org} {d}"
            );
        }
    }
    assert!(hits > 3000 && ties < hits / 100, "{hits} hits, {ties} ties");
    // The kernels' checked views: the wide tree in a one-chunk scene, never otherwise.
    let payload = chunk.payload();
    let one = CheckedChunks::new(id as usize + 1, true);
    assert!(one.view(id, payload).unwrap().wide.is_some());
    let many = CheckedChunks::new(id as usize + 1, false);
    assert!(many.view(id, payload).unwrap().wide.is_none());
}

/// Clusters of small triangles with empty space between them, on the same 1/64 grid.
fn clusters(dir: &Path, clusters: usize, per_cluster: usize) -> PathBuf {
    let mut x = 999u32;
    let mut next = |range: f32| {
        x = pt_common::rng::pcg(x);
        (x % 4096) as f32 / 4096.0 * range
    };
    let mut obj = String::new();
    let mut v = 0;
    for _ in 0..clusters {
        let centre = [next(64.0), next(64.0), next(64.0)];
        for _ in 0..per_cluster {
            for _ in 0..3 {
                let p: Vec<f32> = centre
                    .iter()
                    .map(|c| ((c + next(1.0)) * 64.0).round() / 64.0)
                    .collect();
                obj += &format!("v {} {} {}\n", p[0], p[1], p[2]);
            }
            obj += &format!("f {} {} {}\n", v + 1, v + 2, v + 3);
            v += 3;
        }
    }
    std::fs::write(dir.join("clusters.obj"), obj).unwrap();
    let scene = serde_json::json!({
        "camera": {"eye": [32, 32, -90], "target": [32, 32, 32], "up": [0, 1, 0], "fov_y_deg": 40, "width": 64, "height": 64},
        "models": [{"obj": "clusters.obj"}],
    });
    let p = dir.join("clusters.json");
    std::fs::write(&p, scene.to_string()).unwrap();
    p
}

/// Follows `ray` from chunk to chunk as the ray kernels do: the closest hit's distance and
/// the number of chunks searched.
fn walk(
    partition: &pt_common::toplevel::Partition,
    chunks: &BTreeMap<u32, GeometryChunk<'_>>,
    mut ray: Ray,
) -> (f32, usize) {
    let mut visits = 0;
    while let Some(step) = partition.next(&ray) {
        visits += 1;
        let hit = chunks[&step.chunk].closest_hit(&ray, step.t1.min(ray.t_max));
        if let Some(h) = hit {
            return (h.t, visits);
        }
        ray.t_enter = step.t1;
    }
    (f32::INFINITY, visits)
}

#[test]
fn rays_skip_cells_whose_geometry_they_miss_and_find_the_same_closest_hits() {
    let dir = scratch("pre-skip");
    let input = clusters(&dir, 120, 40);
    let out = dir.join("static");
    let r = preprocess(&input, &out, &["--chunk-mb", "0.01"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (scene, data) = chunks(&out);
    let loaded: Vec<_> = scene
        .top
        .cells
        .iter()
        .filter_map(|c| c.chunk)
        .map(|id| (id, data.read(id).unwrap()))
        .collect();
    let views: BTreeMap<u32, GeometryChunk<'_>> = loaded
        .iter()
        .map(|(id, c)| (*id, GeometryChunk::parse(c.payload()).unwrap()))
        .collect();
    assert!(views.len() > 20, "{} chunks", views.len());
    let skipping = pt_common::toplevel::Partition::for_geometry(&scene.top).unwrap();
    let mut top = scene.top.clone();
    assert!(top
        .cells
        .iter()
        .all(|c| c.chunk.is_some() != c.geometry.is_empty()));
    for c in &mut top.cells {
        c.geometry.clear();
    }
    let entering = pt_common::toplevel::Partition::for_geometry(&top).unwrap();
    let mut x = 5u32;
    let mut u = || {
        x = pt_common::rng::pcg(x);
        (x >> 8) as f32 / 16_777_216.0
    };
    let (mut hits, mut skipped_visits, mut entered_visits) = (0, 0, 0);
    let centroids: Vec<Glam> = views
        .values()
        .flat_map(|g| g.tris.iter().map(move |t| g.corners(t)))
        .map(|c| c.p0 + (c.e1 + c.e2) / 3.0)
        .collect();
    for i in 0..3000 {
        let org = Glam::new(u(), u(), u()) * 64.0;
        // Half the rays aim at a triangle, so that many hit; the rest go anywhere.
        let mut dir = if i % 2 == 0 {
            centroids[(u() * centroids.len() as f32) as usize % centroids.len()] - org
        } else {
            Glam::new(u() - 0.5, u() - 0.5, u() - 0.5)
        };
        if i % 8 == 1 {
            dir.y = 0.0;
        }
        let dir = dir.normalize();
        let ray = Ray {
            org: org.into(),
            t_enter: 0.0,
            dir: dir.into(),
            t_max: if i % 4 == 0 { 20.0 } else { f32::INFINITY },
        };
        let brute = views
            .values()
            .flat_map(|g| g.tris.iter().map(move |t| g.corners(t)))
            .filter_map(|c| intersect(&c, org, dir, ray.t_max).map(|h| h.0))
            .fold(f32::INFINITY, f32::min);
        let (t, visits) = walk(&skipping, &views, ray);
        let (t_entering, all_visits) = walk(&entering, &views, ray);
        assert_eq!(t, brute, "ray {i}: {org} {dir}");
        assert_eq!(t_entering, brute, "ray {i} without geometry boxes");
        hits += usize::from(brute.is_finite());
        skipped_visits += visits;
        entered_visits += all_visits;
    }
    assert!(hits > 300, "{hits} hits");
    assert!(
        2 * skipped_visits < entered_visits,
        "{skipped_visits} chunk searches with geometry boxes, {entered_visits} without"
    );
}

#[test]
fn the_same_input_gives_the_same_bytes() {
    let dir = scratch("pre-determinism");
    let input = soup(&dir, 1500);
    let (a, b) = (dir.join("a"), dir.join("b"));
    assert!(preprocess(&input, &a, &["--chunk-mb", "0.03"])
        .status
        .success());
    assert!(preprocess(&input, &b, &["--chunk-mb", "0.03"])
        .status
        .success());
    let files: Vec<_> = std::fs::read_dir(&a)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(files.len() > 3);
    for f in files {
        assert_eq!(
            std::fs::read(a.join(&f)).unwrap(),
            std::fs::read(b.join(&f)).unwrap(),
            "{f:?} differs"
        );
    }
}

#[test]
fn an_existing_output_is_refused_and_nothing_partial_is_left() {
    let dir = scratch("pre-refuse");
    let input = soup(&dir, 100);
    let out = dir.join("static");
    assert!(preprocess(&input, &out, &[]).status.success());
    let before = std::fs::read(out.join("manifest.json")).unwrap();
    let r = preprocess(&input, &out, &[]);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stderr).contains("already exists; pass --force"));
    assert_eq!(
        std::fs::read(out.join("manifest.json")).unwrap(),
        before,
        "untouched"
    );
    // A failing run (bad input) with --force leaves the old directory and no partial one.
    std::fs::write(dir.join("soup.obj"), "v 0 0 0\nv 1 0 0\nf 1 2 3\n").unwrap();
    assert_eq!(
        preprocess(&input, &out, &["--force"]).status.code(),
        Some(1)
    );
    assert_eq!(std::fs::read(out.join("manifest.json")).unwrap(), before);
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n.to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

/// One fixture per class of bad input under tests/fixtures/scenes/bad, with the message it must give.
const BAD: &[(&str, &[&str])] = &[
    ("missing-model.json", &["no-such-model.obj", "no such file"]),
    (
        "malformed-scene.json",
        &["malformed-scene.json", "malformed scene"],
    ),
    (
        "nan-vertex.obj",
        &["nan-vertex.obj", "line 3", "not finite"],
    ),
    (
        "index-out-of-range.obj",
        &[
            "index-out-of-range.obj",
            "line 5",
            "index out of range",
            "vertex 7",
        ],
    ),
    (
        "missing-texture.json",
        &["no-such-texture.png", "cannot read texture", "map_Kd"],
    ),
    (
        "unsupported-texture.json",
        &["texture.tga", "unsupported texture format"],
    ),
    ("empty.obj", &["empty.obj", "empty scene"]),
    ("empty-scene.json", &["empty-scene.json", "no models"]),
    ("zero-spp.json", &["zero-spp.json", "render.spp is 0"]),
    ("missing-mtl.obj", &["missing-mtl.obj", "no-such.mtl"]),
];

#[test]
fn every_bad_input_gives_its_own_clear_error() {
    let fixtures = workspace_root().join("tests/fixtures/scenes/bad");
    let dir = scratch("pre-bad");
    for (file, needles) in BAD {
        let out = dir.join(file.replace('.', "-"));
        let r = preprocess(&fixtures.join(file), &out, &[]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(1), "{file}: {err}");
        for n in *needles {
            assert!(err.contains(n), "{file}: expected {n:?} in {err}");
        }
        assert!(!out.exists(), "{file}: no output directory after a failure");
    }
}

#[test]
fn degenerate_triangles_are_dropped_and_counted() {
    let fixtures = workspace_root().join("tests/fixtures/scenes/bad");
    let dir = scratch("pre-degenerate");
    let r = preprocess(&fixtures.join("degenerate.obj"), &dir.join("out"), &[]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(err.contains("dropped 2 degenerate"), "{err}");
    let (scene, _) = chunks(&dir.join("out"));
    assert_eq!(scene.stats.degenerate_dropped, 2);
    assert_eq!(
        scene.stats.triangles_in,
        1 + 2,
        "one real triangle plus the default light's two"
    );
}

/// A face without `vn` in a file whose other faces have normals is shaded flat: tobj fills in
/// another face's normal for it, which must not reach the chunk.
#[test]
fn faces_without_normals_beside_faces_with_them_keep_none() {
    let dir = scratch("pre-mixed-normals");
    std::fs::write(
        dir.join("mixed.mtl"),
        "newmtl lit\nKd 0.5 0.5 0.5\nKe 1 1 1\nnewmtl plain\nKd 0.5 0.5 0.5\n",
    )
    .unwrap();
    // A triangle with a normal, then a quad and a triangle without (a quad is two triangles,
    // so the faces after it must still line up), then a triangle with normals again.
    std::fs::write(
        dir.join("mixed.obj"),
        "mtllib mixed.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nv 0 0 1\nv 1 0 1\nv 0 1 1\n\
         vn 0 0 1\nvn 1 0 0\nusemtl lit\nf 1//1 2//1 3//1\nusemtl plain\nf 1 2 4 3\n\
         f 5 6 7\nusemtl lit\nf 5//2 6//2 7//2\n",
    )
    .unwrap();
    let out = dir.join("static");
    let r = preprocess(&dir.join("mixed.obj"), &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (scene, data) = chunks(&out);
    let lit = scene
        .materials
        .iter()
        .position(|m| m.ke != [0.0; 3])
        .unwrap() as u32;
    let (mut with, mut without) = (Vec::new(), 0);
    for cell in &scene.top.cells {
        let Some(id) = cell.chunk else { continue };
        let chunk = data.read(id).unwrap();
        let g = GeometryChunk::parse(chunk.payload()).unwrap();
        for i in 0..g.tris.len() as u32 {
            let normals = g
                .attr(i)
                .filter(|a| a.flags & pt_common::geometry::ATTR_NORMALS != 0)
                .map(|a| a.n[0]);
            if g.material(i) == lit {
                with.push(normals.expect("a face with vn keeps its normals"));
            } else {
                assert_eq!(normals, None, "a face without vn got normals");
                without += 1;
            }
        }
    }
    with.sort_by(|a, b| a.partial_cmp(b).unwrap());
    assert_eq!(with, vec![[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]);
    assert_eq!(without, 3);
}

/// A cell whose triangles have more distinct corners than a chunk can index (2^21) is split,
/// however large the chunk size allows it to be.
#[test]
fn a_cell_with_more_corners_than_a_chunk_can_index_is_split() {
    use pt_common::geometry::MAX_VERTICES;
    let dir = scratch("pre-vertex-limit");
    let input = soup(&dir, 720_000);
    let out = dir.join("static");
    let r = preprocess(&input, &out, &["--chunk-mb", "256"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (scene, data) = chunks(&out);
    let mut vertices = Vec::new();
    for id in scene.top.cells.iter().filter_map(|c| c.chunk) {
        let chunk = data.read(id).unwrap();
        vertices.push(
            GeometryChunk::parse(chunk.payload())
                .unwrap()
                .vertices
                .len(),
        );
    }
    assert!(
        vertices.iter().sum::<usize>() > MAX_VERTICES,
        "the soup needs more vertices than one chunk holds: {vertices:?}"
    );
    assert!(vertices.len() >= 2, "{vertices:?}");
    assert!(vertices.iter().all(|&v| v <= MAX_VERTICES), "{vertices:?}");
}

#[test]
fn the_scene_reads_from_the_manifest_as_written_and_bad_sections_are_named() {
    let dir = scratch("pre-app");
    let input = soup(&dir, 500);
    let out = dir.join("static");
    let r = preprocess(&input, &out, &["--chunk-mb", "0.02"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (scene, data) = chunks(&out);
    let app: serde_json::Value = serde_json::from_str(&data.application_json).unwrap();
    // What the preprocessor wrote, field for field.
    let written: Scene = serde_json::from_value(app["pt"].clone()).unwrap();
    assert_eq!(scene, written);
    assert!(scene.top.cells.len() > 1, "{} cells", scene.top.cells.len());

    let with = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = app.clone();
        edit(&mut v);
        Scene::from_application_json(&v.to_string()).unwrap_err()
    };
    let old = with(&|v| v["pt"]["format"] = 1.into());
    assert!(
        old.contains("preprocessed as scene format 1") && old.contains("outcore preprocess"),
        "{old}"
    );
    let none = with(&|v| v["pt"]["format"] = serde_json::Value::Null);
    assert!(none.contains("scene format no"), "{none}");
    let other = with(&|v| {
        v.as_object_mut().unwrap().remove("pt");
    });
    assert!(other.contains("not a path-tracing scene"), "{other}");
    let missing = with(&|v| {
        v["pt"].as_object_mut().unwrap().remove("camera");
    });
    assert!(
        missing.starts_with("application.pt:") && missing.contains("camera"),
        "{missing}"
    );
    let garbled = Scene::from_application_json("{\"pt\": ").unwrap_err();
    assert!(garbled.starts_with("application JSON:"), "{garbled}");
}

/// What is wrong is what the message says: a triangle too large for f32 arithmetic is not
/// called flat, an eye beyond f32's range is not "eye equals target", a directory given as
/// a model is not "no such file"; and the camera's fields default one by one.
#[test]
fn messages_say_what_is_actually_wrong_and_camera_fields_default_alone() {
    let dir = scratch("pre-precise");
    std::fs::write(
        dir.join("far.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1e30 0 0\nv 0 1e30 0\nv 0 0 1e30\nf 1 2 3\nf 4 5 6\n",
    )
    .unwrap();
    let r = preprocess(&dir.join("far.obj"), &dir.join("far"), &[]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(
        err.contains("dropped 1 triangles too large to render") && !err.contains("zero-area"),
        "{err}"
    );

    let scene = |name: &str, camera: serde_json::Value, model: &str| {
        outcore_tests::write_json(
            &dir,
            name,
            &serde_json::json!({"camera": camera, "models": [{"file": model}]}),
        )
    };
    let far_eye = scene(
        "far-eye.json",
        serde_json::json!({"eye": [1e39, 0, 0]}),
        "far.obj",
    );
    let r = preprocess(&far_eye, &dir.join("far-eye"), &[]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(
        err.contains("far-eye.json") && err.contains("camera: eye") && err.contains("not finite"),
        "{err}"
    );

    std::fs::create_dir_all(dir.join("folder.obj")).unwrap();
    let folder = scene("folder.json", serde_json::json!({}), "folder.obj");
    let r = preprocess(&folder, &dir.join("folder"), &[]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("folder.obj: cannot read model: it is a directory"),
        "{err}"
    );

    // Only the image size given: the framing camera at that size.
    let sized = scene(
        "sized.json",
        serde_json::json!({"width": 40, "height": 20}),
        "far.obj",
    );
    let out = dir.join("sized");
    let r = preprocess(&sized, &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (s, _) = chunks(&out);
    assert_eq!(
        (s.camera.width, s.camera.height, s.camera.fov_y_deg),
        (40, 20, 40.0)
    );
    assert!(
        s.camera.eye[2] < s.camera.target[2],
        "framing from -z: {:?}",
        s.camera
    );
}

/// What a killed preprocess left beside its output (its spill and partial directories) is
/// removed by the next preprocess of that output; a live process's is kept.
#[test]
fn leftovers_of_a_killed_preprocess_are_removed_by_the_next() {
    let dir = scratch("pre-stale");
    outcore_preprocess::assets::write_cornell(&dir).unwrap();
    let out = dir.join("static");
    // No process has a pid this large (Linux's pid_max is at most 2^22).
    let stale = [
        dir.join(".static.spill-999999999"),
        dir.join(".static.partial-999999999"),
    ];
    let live = dir.join(format!(".static.spill-{}", std::process::id()));
    for d in stale.iter().chain([&live]) {
        std::fs::create_dir_all(d).unwrap();
        std::fs::write(d.join("triangles.bin"), vec![0u8; 4096]).unwrap();
    }
    let r = preprocess(&dir.join("cornell.json"), &out, &[]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for d in &stale {
        assert!(!d.exists(), "{} stayed", d.display());
    }
    assert!(
        live.exists(),
        "a live process's spill directory is not touched"
    );
}

/// The first SIGINT stops a preprocess between units of work and removes its spill files
/// and partial output; the process exits with 130 and says so.
#[test]
fn an_interrupted_preprocess_leaves_nothing_behind() {
    let dir = scratch("pre-sigint");
    let scene = dir.join("big.json");
    let g = outcore(&[
        "generate",
        "--triangles",
        "2000000",
        "--out",
        scene.to_str().unwrap(),
    ]);
    assert!(g.status.success(), "{}", String::from_utf8_lossy(&g.stderr));
    let out = dir.join("static");
    let child = std::process::Command::new(outcore_tests::outcore_bin())
        .args(["preprocess", scene.to_str().unwrap(), "--out"])
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let spill = dir.join(format!(".static.spill-{}", child.id()));
    let started = std::time::Instant::now();
    while !spill.join("triangles.bin").exists() {
        assert!(
            started.elapsed().as_secs() < 60,
            "no spill file appeared in {}",
            spill.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    let kill = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let r = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    let left: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(".static") || n == "static")
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}
