//! Loop subdivision of a triangle mesh (pbrt-v4's `loopsubdiv` shape): `levels` rounds of
//! splitting each triangle in four with Loop's weights, boundary edges kept as cubic
//! B-spline curves, then every vertex moved to its place on the limit surface. Shading
//! normals are the area-weighted normals of the refined triangles around each vertex, which
//! at the refinement pbrt scenes ask for are indistinguishable from the analytic limit
//! normals. An edge shared by more than two triangles is treated as a boundary (a crease),
//! so that a non-manifold control mesh refines instead of failing.

use super::shapes::Mesh;
use glam::Vec3;
use std::collections::HashMap;

/// The most triangles a refinement may produce: a control mesh refined too far would
/// otherwise exhaust memory before it is written.
const MAX_REFINED_TRIANGLES: u64 = 1 << 28;

/// Triangles `mesh` refines to at `levels`, or `Err` if over [`MAX_REFINED_TRIANGLES`].
fn refined_count(triangles: usize, levels: u32) -> Result<u64, String> {
    let n = (triangles as u64).saturating_mul(4u64.saturating_pow(levels));
    if n > MAX_REFINED_TRIANGLES {
        return Err(format!(
            "loopsubdiv: {levels} levels refine {triangles} triangles into {n}, more than \
             {MAX_REFINED_TRIANGLES}: lower \"levels\""
        ));
    }
    Ok(n)
}

/// What is known of one edge (its vertices in increasing order) during one round.
struct Edge {
    /// The vertex opposite it in each triangle that has it.
    opposite: Vec<u32>,
    /// Its new midpoint vertex.
    middle: u32,
}

fn key(a: u32, b: u32) -> (u32, u32) {
    (a.min(b), a.max(b))
}

/// Each edge of a mesh, by its vertices in increasing order.
type Edges = HashMap<(u32, u32), Edge>;

/// The edges of `tris` with the triangles' opposite vertices, and each vertex's neighbours.
fn topology(tris: &[[u32; 3]], vertices: usize) -> (Edges, Vec<Vec<u32>>) {
    let mut edges: Edges = HashMap::with_capacity(tris.len() * 3 / 2 + 1);
    let mut neighbours = vec![Vec::new(); vertices];
    for t in tris {
        for k in 0..3 {
            let (a, b, c) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
            let e = edges.entry(key(a, b)).or_insert_with(|| {
                neighbours[a as usize].push(b);
                neighbours[b as usize].push(a);
                Edge {
                    opposite: Vec::new(),
                    middle: 0,
                }
            });
            e.opposite.push(c);
        }
    }
    (edges, neighbours)
}

/// A vertex's neighbours across boundary edges (edges of one triangle, or of more than two).
fn boundary_neighbours(v: u32, around: &[u32], edges: &Edges) -> Vec<u32> {
    around
        .iter()
        .copied()
        .filter(|&w| edges[&key(v, w)].opposite.len() != 2)
        .collect()
}

/// Loop's weight of each neighbour of an interior vertex of valence `n`.
fn beta(n: usize) -> f32 {
    if n == 3 {
        3.0 / 16.0
    } else {
        3.0 / (8.0 * n as f32)
    }
}

/// One round: every triangle split in four.
fn refine(p: &[Vec3], tris: &[[u32; 3]]) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let (mut edges, neighbours) = topology(tris, p.len());
    let mut out: Vec<Vec3> = Vec::with_capacity(p.len() + edges.len());
    // The old vertices, smoothed.
    for (v, around) in neighbours.iter().enumerate() {
        let here = p[v];
        let boundary = boundary_neighbours(v as u32, around, &edges);
        out.push(match boundary.len() {
            0 if !around.is_empty() => {
                let b = beta(around.len());
                let sum: Vec3 = around.iter().map(|&w| p[w as usize]).sum();
                here * (1.0 - around.len() as f32 * b) + sum * b
            }
            2 => here * 0.75 + (p[boundary[0] as usize] + p[boundary[1] as usize]) * 0.125,
            // A corner of several boundaries, or a vertex no triangle uses: kept.
            _ => here,
        });
    }
    // The new edge vertices, in a fixed order so that the refinement is deterministic.
    let mut keys: Vec<(u32, u32)> = edges.keys().copied().collect();
    keys.sort_unstable();
    for k in keys {
        let e = edges.get_mut(&k).expect("listed");
        let (a, b) = (p[k.0 as usize], p[k.1 as usize]);
        e.middle = out.len() as u32;
        out.push(match e.opposite[..] {
            [c, d] => (a + b) * 0.375 + (p[c as usize] + p[d as usize]) * 0.125,
            _ => (a + b) * 0.5,
        });
    }
    let mut refined = Vec::with_capacity(tris.len() * 4);
    for &[a, b, c] in tris {
        let m = |x: u32, y: u32| edges[&key(x, y)].middle;
        let (ab, bc, ca) = (m(a, b), m(b, c), m(c, a));
        refined.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
    }
    (out, refined)
}

/// Every vertex moved to the limit surface.
fn limit(p: &[Vec3], tris: &[[u32; 3]]) -> Vec<Vec3> {
    let (edges, neighbours) = topology(tris, p.len());
    neighbours
        .iter()
        .enumerate()
        .map(|(v, around)| {
            let here = p[v];
            let boundary = boundary_neighbours(v as u32, around, &edges);
            match boundary.len() {
                0 if !around.is_empty() => {
                    let n = around.len() as f32;
                    let chi = 1.0 / (n + 3.0 / (8.0 * beta(around.len())));
                    let sum: Vec3 = around.iter().map(|&w| p[w as usize]).sum();
                    here * (1.0 - n * chi) + sum * chi
                }
                2 => here * 0.6 + (p[boundary[0] as usize] + p[boundary[1] as usize]) * 0.2,
                _ => here,
            }
        })
        .collect()
}

/// Area-weighted vertex normals, along the triangles' counter-clockwise side.
fn vertex_normals(p: &[Vec3], tris: &[[u32; 3]]) -> Vec<Vec3> {
    let mut n = vec![Vec3::ZERO; p.len()];
    for t in tris {
        let [a, b, c] = t.map(|i| p[i as usize]);
        let face = (b - a).cross(c - a);
        for &i in t {
            n[i as usize] += face;
        }
    }
    n.into_iter().map(Vec3::normalize_or_zero).collect()
}

/// `control` refined `levels` times, on its limit surface, with shading normals.
pub fn loop_subdivide(control: &Mesh, levels: u32) -> Result<Mesh, String> {
    refined_count(control.tris.len(), levels)?;
    let (mut p, mut tris) = (control.p.clone(), control.tris.clone());
    for _ in 0..levels {
        (p, tris) = refine(&p, &tris);
    }
    let p = if levels > 0 { limit(&p, &tris) } else { p };
    let n = vertex_normals(&p, &tris);
    Ok(Mesh {
        p,
        n: Some(n),
        uv: None,
        tris,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn octahedron() -> Mesh {
        let p = vec![Vec3::X, -Vec3::X, Vec3::Y, -Vec3::Y, Vec3::Z, -Vec3::Z];
        let tris = vec![
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        Mesh {
            p,
            n: None,
            uv: None,
            tris,
        }
    }

    #[test]
    fn a_closed_mesh_refines_towards_a_smooth_surface_facing_outward() {
        let o = octahedron();
        let m = loop_subdivide(&o, 3).unwrap();
        assert_eq!(m.tris.len(), 8 * 64);
        // Loop's surface lies well inside the control hull (an octahedron's vertices move
        // to 5/8 of their distance in the first round alone), near a sphere: the vertices
        // lie within a narrow shell.
        let r: Vec<f32> = m.p.iter().map(|p| p.length()).collect();
        let (lo, hi) = r
            .iter()
            .fold((f32::MAX, 0f32), |(lo, hi), &x| (lo.min(x), hi.max(x)));
        assert!(lo > 0.35 && hi < 0.65 && hi - lo < 0.12, "radii {lo}..{hi}");
        let n = m.n.as_ref().unwrap();
        for (p, n) in m.p.iter().zip(n) {
            assert!(p.normalize().dot(*n) > 0.9, "normal {n} at {p}");
        }
        for t in &m.tris {
            let [a, b, c] = t.map(|i| m.p[i as usize]);
            assert!((b - a).cross(c - a).dot(a + b + c) > 0.0, "wound outward");
        }
    }

    #[test]
    fn a_flat_patch_stays_flat_and_keeps_its_corners_near() {
        // Two triangles of a unit square: every edge but the diagonal is a boundary.
        let square = Mesh {
            p: vec![Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y],
            n: None,
            uv: None,
            tris: vec![[0, 1, 2], [0, 2, 3]],
        };
        let m = loop_subdivide(&square, 2).unwrap();
        assert_eq!(m.tris.len(), 32);
        assert!(m.p.iter().all(|p| p.z == 0.0));
        assert!(m
            .n
            .unwrap()
            .iter()
            .all(|n| n.x == 0.0 && n.y == 0.0 && (n.z - 1.0).abs() < 1e-6));
        assert!(m
            .p
            .iter()
            .all(|p| (0.0..=1.0).contains(&p.x) && (0.0..=1.0).contains(&p.y)));
    }

    #[test]
    fn levels_zero_is_the_control_mesh_and_too_many_are_refused() {
        let o = octahedron();
        let m = loop_subdivide(&o, 0).unwrap();
        assert_eq!((m.p, m.tris), (o.p.clone(), o.tris.clone()));
        let e = loop_subdivide(&o, 20).unwrap_err();
        assert!(e.contains("lower \"levels\""), "{e}");
    }
}
