//! Faces of more than three corners (OBJ and PLY polygons) split into triangles.
//!
//! A fan from the first corner, the usual split, turns a large convex polygon (a disk, a
//! cylinder cap) into hundreds of slivers that all share one corner and overlap one
//! another's bounds, which no BVH can separate. Here a convex polygon is split by balanced
//! bisection instead: one triangle across its middle, then each remaining side chain the same
//! way, so that triangles nest by size like the levels of a tree. A polygon that is not
//! convex is split by ear clipping, taking at every step the best-shaped ear, so that the
//! triangles stay inside it. Quads are split on the diagonal from their first corner (as a
//! fan splits them) unless that diagonal lies outside a concave quad.

use glam::{Vec2, Vec3};

/// Non-convex polygons of more corners than this are refused: ear clipping costs the square
/// of the corner count, and a face this large is a mistake rather than a model.
pub const MAX_NON_CONVEX_CORNERS: usize = 1 << 14;

/// The triangles (corner indices, counter-clockwise as the polygon's corners run) that cover
/// the polygon with these corners: `corners.len() - 2` of them, or an error for a non-convex
/// polygon above [`MAX_NON_CONVEX_CORNERS`]. Polygons too degenerate to have a plane
/// (collinear or repeated corners) come back as a fan; its triangles are of zero area and
/// dropped, and counted, as such triangles are.
pub fn triangulate(corners: &[Vec3]) -> Result<Vec<[u32; 3]>, String> {
    let n = corners.len();
    if n < 3 {
        return Ok(Vec::new());
    }
    if n == 3 {
        return Ok(vec![[0, 1, 2]]);
    }
    let Some(flat) = project(corners) else {
        return Ok(fan(n));
    };
    if n == 4 {
        return Ok(quad(&flat));
    }
    if is_convex(&flat) {
        return Ok(bisect(n));
    }
    if n > MAX_NON_CONVEX_CORNERS {
        return Err(format!(
            "a non-convex face of {n} corners (at most {MAX_NON_CONVEX_CORNERS})"
        ));
    }
    Ok(clip_ears(&flat))
}

fn fan(n: usize) -> Vec<[u32; 3]> {
    (1..n as u32 - 1).map(|j| [0, j, j + 1]).collect()
}

/// The corners in 2D coordinates of the polygon's plane (its Newell normal), oriented so
/// that the polygon runs counter-clockwise; `None` where it has no plane.
fn project(corners: &[Vec3]) -> Option<Vec<Vec2>> {
    let centre = corners.iter().copied().sum::<Vec3>() / corners.len() as f32;
    let mut normal = Vec3::ZERO;
    for (i, &a) in corners.iter().enumerate() {
        let b = corners[(i + 1) % corners.len()];
        normal += (a - centre).cross(b - centre);
    }
    let normal = normal.try_normalize()?;
    let u = normal.any_orthonormal_vector();
    let v = normal.cross(u);
    Some(
        corners
            .iter()
            .map(|&p| Vec2::new((p - centre).dot(u), (p - centre).dot(v)))
            .collect(),
    )
}

fn turn(a: Vec2, b: Vec2, c: Vec2) -> f32 {
    (b - a).perp_dot(c - b)
}

fn is_convex(p: &[Vec2]) -> bool {
    let n = p.len();
    (0..n).all(|i| turn(p[(i + n - 1) % n], p[i], p[(i + 1) % n]) >= 0.0)
}

fn quad(p: &[Vec2]) -> Vec<[u32; 3]> {
    // The diagonal 0-2 lies inside unless corner 1 or 3 is the concave one.
    if turn(p[0], p[1], p[2]) >= 0.0 && turn(p[2], p[3], p[0]) >= 0.0 {
        vec![[0, 1, 2], [0, 2, 3]]
    } else {
        vec![[1, 2, 3], [1, 3, 0]]
    }
}

/// Balanced split of a convex polygon of `n` corners: the triangle of corners 0, n/3 and
/// 2n/3, then each of the three side chains by the triangle from its ends to its middle.
fn bisect(n: usize) -> Vec<[u32; 3]> {
    let mut out = Vec::with_capacity(n - 2);
    let (a, b) = (n / 3, 2 * n / 3);
    out.push([0, a as u32, b as u32]);
    let mut chains = vec![(0, a), (a, b), (b, n)];
    while let Some((i, j)) = chains.pop() {
        if j - i < 2 {
            continue;
        }
        let m = (i + j) / 2;
        out.push([i as u32, m as u32, (j % n) as u32]);
        chains.push((i, m));
        chains.push((m, j));
    }
    out
}

/// How close to equilateral a triangle is: 1 for equilateral, 0 for one of no area.
fn shape(a: Vec2, b: Vec2, c: Vec2) -> f32 {
    let edges = (b - a).length_squared() + (c - b).length_squared() + (a - c).length_squared();
    if edges > 0.0 {
        2.0 * 3f32.sqrt() * turn(a, b, c) / edges
    } else {
        0.0
    }
}

fn inside(p: Vec2, a: Vec2, b: Vec2, c: Vec2) -> bool {
    turn(a, b, p) >= 0.0 && turn(b, c, p) >= 0.0 && turn(c, a, p) >= 0.0
}

/// Whether `b` is a straight corner between `a` and `c` (a triangle of them has no area).
fn straight(a: Vec2, b: Vec2, c: Vec2) -> bool {
    turn(a, b, c).abs() <= 1e-6 * (b - a).length() * (c - b).length()
}

/// Ear clipping of a simple polygon in counter-clockwise order, best-shaped ear first,
/// passing over ears whose removal leaves a straight corner (which could then only be cut
/// off as a triangle of no area). A polygon that crosses itself may run out of ears; then
/// the corner of the best-shaped triangle is cut regardless, so that the split always ends
/// with `n - 2` triangles.
fn clip_ears(p: &[Vec2]) -> Vec<[u32; 3]> {
    let n = p.len();
    let mut prev: Vec<usize> = (0..n).map(|i| (i + n - 1) % n).collect();
    let mut next: Vec<usize> = (0..n).map(|i| (i + 1) % n).collect();
    let mut alive = vec![true; n];
    // Only a concave corner can lie inside an ear.
    let mut concave: Vec<usize> = (0..n)
        .filter(|&i| turn(p[prev[i]], p[i], p[next[i]]) < 0.0)
        .collect();
    // The order in which corners are cut: ears first, then those that leave no straight
    // corner, then the best shaped.
    let rank = |i: usize, prev: &[usize], next: &[usize], concave: &[usize]| {
        let (a, b, c) = (prev[i], i, next[i]);
        let shaped = shape(p[a], p[b], p[c]);
        let leaves_straight = straight(p[prev[a]], p[a], p[c]) || straight(p[a], p[c], p[next[c]]);
        let ear = turn(p[a], p[b], p[c]) > 0.0
            && !concave.iter().any(|&k| {
                k != a
                    && k != b
                    && k != c
                    && p[k] != p[a]
                    && p[k] != p[b]
                    && p[k] != p[c]
                    && inside(p[k], p[a], p[b], p[c])
            });
        (ear, !leaves_straight, shaped)
    };
    let mut ranks: Vec<_> = (0..n).map(|i| rank(i, &prev, &next, &concave)).collect();
    let mut out = Vec::with_capacity(n - 2);
    for left in (4..=n).rev() {
        let best = (0..n)
            .filter(|&i| alive[i])
            .max_by(|&x, &y| {
                let (rx, ry) = (ranks[x], ranks[y]);
                (rx.0, rx.1).cmp(&(ry.0, ry.1)).then(rx.2.total_cmp(&ry.2))
            })
            .expect("a polygon of three or more corners has a live corner");
        let (a, c) = (prev[best], next[best]);
        out.push([a as u32, best as u32, c as u32]);
        alive[best] = false;
        next[a] = c;
        prev[c] = a;
        concave.retain(|&k| k != best);
        if left == 4 {
            break;
        }
        for k in [a, c] {
            if turn(p[prev[k]], p[k], p[next[k]]) >= 0.0 {
                concave.retain(|&q| q != k);
            }
        }
        // A corner's rank depends on its neighbours and theirs.
        for k in [prev[a], a, c, next[c]] {
            ranks[k] = rank(k, &prev, &next, &concave);
        }
    }
    let last = (0..n).find(|&i| alive[i]).expect("three corners remain");
    out.push([prev[last] as u32, last as u32, next[last] as u32]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::TAU;

    fn area(corners: &[Vec3], tris: &[[u32; 3]]) -> f32 {
        tris.iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| corners[i as usize]);
                (b - a).cross(c - a).length() / 2.0
            })
            .sum()
    }

    fn circle(n: usize) -> Vec<Vec3> {
        (0..n)
            .map(|i| {
                let a = TAU * i as f32 / n as f32;
                Vec3::new(a.cos(), a.sin(), 0.0)
            })
            .collect()
    }

    fn uses_each_corner_and_covers(corners: &[Vec3], tris: &[[u32; 3]], expected_area: f32) {
        assert_eq!(tris.len(), corners.len() - 2);
        let mut used = vec![false; corners.len()];
        for t in tris {
            for &i in t {
                used[i as usize] = true;
            }
            let [a, b, c] = t.map(|i| corners[i as usize]);
            assert!(
                (b - a).cross(c - a).z > 0.0,
                "triangle {t:?} is flipped or flat"
            );
        }
        assert!(used.iter().all(|&u| u));
        let got = area(corners, tris);
        assert!(
            (got - expected_area).abs() < 1e-4 * expected_area,
            "area {got}, expected {expected_area}"
        );
    }

    #[test]
    fn small_faces_keep_the_fan_split() {
        let square = [Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y];
        assert_eq!(triangulate(&square).unwrap(), vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(triangulate(&square[..3]).unwrap(), vec![[0, 1, 2]]);
        assert!(triangulate(&square[..2]).unwrap().is_empty());
    }

    #[test]
    fn a_concave_quad_is_split_on_its_inner_diagonal() {
        // A dart: corner 1 is concave, so the diagonal 0-2 runs outside.
        let dart = [
            Vec3::ZERO,
            Vec3::new(1.0, 0.4, 0.0),
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(1.0, 2.0, 0.0),
        ];
        let tris = triangulate(&dart).unwrap();
        assert_eq!(tris, vec![[1, 2, 3], [1, 3, 0]]);
        uses_each_corner_and_covers(&dart, &tris, 1.6);
    }

    #[test]
    fn a_large_convex_polygon_has_no_corner_shared_by_most_triangles() {
        let corners = circle(600);
        let tris = triangulate(&corners).unwrap();
        let exact = 600.0 / 2.0 * (TAU / 600.0).sin();
        uses_each_corner_and_covers(&corners, &tris, exact);
        let mut uses = vec![0usize; corners.len()];
        for t in &tris {
            for &i in t {
                uses[i as usize] += 1;
            }
        }
        // A fan puts every triangle on corner 0; bisection, about log2(n) on any corner.
        assert!(*uses.iter().max().unwrap() < 24, "{:?}", uses.iter().max());
    }

    #[test]
    fn a_concave_polygon_is_covered_without_leaving_it() {
        // A comb: teeth along the top edge, in the plane z = 0 seen from +z.
        let mut corners = vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(10.0, 0.0, 0.0)];
        for t in (0..5).rev() {
            let x = 2.0 * t as f32;
            corners.push(Vec3::new(x + 2.0, 3.0, 0.0));
            corners.push(Vec3::new(x + 1.0, 1.0, 0.0));
        }
        corners.push(Vec3::new(0.0, 3.0, 0.0));
        let shoelace: f32 = (0..corners.len())
            .map(|i| {
                let (a, b) = (corners[i], corners[(i + 1) % corners.len()]);
                a.x * b.y - b.x * a.y
            })
            .sum::<f32>()
            / 2.0;
        let tris = triangulate(&corners).unwrap();
        uses_each_corner_and_covers(&corners, &tris, shoelace);
    }

    #[test]
    fn a_polygon_facing_away_keeps_its_winding() {
        let mut corners = circle(7);
        corners.reverse();
        for t in triangulate(&corners).unwrap() {
            let [a, b, c] = t.map(|i| corners[i as usize]);
            assert!((b - a).cross(c - a).z < 0.0);
        }
    }

    #[test]
    fn degenerate_polygons_come_back_as_a_fan() {
        let line: Vec<Vec3> = (0..6).map(|i| Vec3::X * i as f32).collect();
        assert_eq!(triangulate(&line).unwrap(), fan(6));
    }
}
