//! pbrt-v4 shapes as triangle meshes in object space: `trianglemesh`, `bilinearmesh`,
//! `plymesh` (through [`crate::ply`]), `loopsubdiv`'s control mesh (refined by
//! [`super::subdivision`]), and `sphere`,
//! `disk` and `cylinder` tessellated finely enough that the facets do not show at the sizes
//! they are seen, with their analytic normals for shading.

use super::params::Params;
use crate::PreprocessError;
use glam::Vec3;
use std::path::Path;

/// A shape's triangles in object space.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub p: Vec<Vec3>,
    /// Vertex normals (for shading), where the shape has them.
    pub n: Option<Vec<Vec3>>,
    /// Texture coordinates, where the shape has them.
    pub uv: Option<Vec<[f32; 2]>>,
    /// Triangles, counter-clockwise about the side pbrt's surface normal points to.
    pub tris: Vec<[u32; 3]>,
}

/// Segments around a tessellated quadric's full turn.
const SEGMENTS: usize = 96;
/// Rings from pole to pole of a tessellated sphere.
const RINGS: usize = 48;

fn points(p: &Params, name: &str, what: &str) -> Result<Option<Vec<Vec3>>, String> {
    let Some(v) = p.nums(name)? else {
        return Ok(None);
    };
    if v.len() % 3 != 0 {
        return Err(format!(
            "{what}: {name:?} has {} numbers, not a multiple of 3",
            v.len()
        ));
    }
    Ok(Some(
        v.chunks_exact(3)
            .map(|c| Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32))
            .collect(),
    ))
}

/// The common parameters of the two mesh shapes: `P`, `indices` (groups of `corners`), `N`,
/// `uv`; `Err` names the problem.
fn mesh_params(p: &Params, what: &str, corners: usize) -> Result<(Mesh, Vec<u32>), String> {
    let positions = points(p, "P", what)?.ok_or_else(|| format!("{what} without \"P\""))?;
    let n = positions.len();
    let indices: Vec<u32> = match p.nums("indices")? {
        Some(v) => {
            if v.len() % corners != 0 {
                return Err(format!(
                    "{what}: {} indices, not a multiple of {corners}",
                    v.len()
                ));
            }
            let mut out = Vec::with_capacity(v.len());
            for (k, &i) in v.iter().enumerate() {
                if !(0.0..n as f64).contains(&i) {
                    return Err(format!(
                        "{what}: index {k} is {i}, but there are {n} points in \"P\""
                    ));
                }
                out.push(i as u32);
            }
            out
        }
        None if n == corners => (0..corners as u32).collect(),
        None => {
            return Err(format!(
                "{what} without \"indices\" (and not {corners} points)"
            ))
        }
    };
    let normals = points(p, "N", what)?;
    if let Some(nn) = &normals {
        if nn.len() != n {
            return Err(format!("{what}: {} normals for {n} points", nn.len()));
        }
    }
    let uv = match p.nums("uv")? {
        None => None,
        Some(v) if v.len() == 2 * n => Some(
            v.chunks_exact(2)
                .map(|c| [c[0] as f32, c[1] as f32])
                .collect(),
        ),
        Some(v) => return Err(format!("{what}: {} uv numbers for {n} points", v.len())),
    };
    Ok((
        Mesh {
            p: positions,
            n: normals,
            uv,
            tris: Vec::new(),
        },
        indices,
    ))
}

/// `trianglemesh` (and `loopsubdiv`'s control mesh, whose parameters are the same).
pub fn triangle_mesh(p: &Params, what: &str) -> Result<Mesh, String> {
    let (mut m, indices) = mesh_params(p, what, 3)?;
    m.tris = indices
        .chunks_exact(3)
        .map(|t| [t[0], t[1], t[2]])
        .collect();
    Ok(m)
}

/// `bilinearmesh`: each patch of four vertices (p00, p10, p01, p11) as two triangles, exact
/// for the planar patches real files hold.
pub fn bilinear_mesh(p: &Params) -> Result<Mesh, String> {
    let (mut m, indices) = mesh_params(p, "bilinearmesh", 4)?;
    for q in indices.chunks_exact(4) {
        m.tris.push([q[0], q[1], q[3]]);
        m.tris.push([q[0], q[3], q[2]]);
    }
    Ok(m)
}

/// `plymesh` at `path`.
pub fn ply_mesh(path: &Path) -> Result<Mesh, PreprocessError> {
    let mut tris = Vec::new();
    let (v, _) = crate::ply::read(path, |_, t| {
        tris.push(t);
        Ok(())
    })?;
    Ok(Mesh {
        p: v.positions,
        n: v.normals,
        uv: v.uvs,
        tris,
    })
}

/// A grid of `(cols + 1) x (rows + 1)` vertices from `at(u, v)` -> (position, normal), u and
/// v in [0, 1], as triangles counter-clockwise about the normal where `at`'s u and v turn
/// that way (u x v along the normal).
fn grid(cols: usize, rows: usize, at: impl Fn(f32, f32) -> (Vec3, Vec3)) -> Mesh {
    let mut m = Mesh {
        n: Some(Vec::new()),
        uv: Some(Vec::new()),
        ..Default::default()
    };
    for j in 0..=rows {
        for i in 0..=cols {
            let (u, v) = (i as f32 / cols as f32, j as f32 / rows as f32);
            let (p, n) = at(u, v);
            m.p.push(p);
            m.n.as_mut().expect("set").push(n);
            m.uv.as_mut().expect("set").push([u, v]);
        }
    }
    let id = |i: usize, j: usize| (j * (cols + 1) + i) as u32;
    for j in 0..rows {
        for i in 0..cols {
            m.tris.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            m.tris.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    m
}

fn phi_max(p: &Params) -> Result<f32, String> {
    Ok(p.float("phimax", 360.0)?.clamp(0.0, 360.0).to_radians())
}

fn turn(phi_max: f32) -> usize {
    ((SEGMENTS as f32 * phi_max / std::f32::consts::TAU).ceil() as usize).max(3)
}

/// `sphere`: radius, zmin, zmax, phimax; outward normals.
pub fn sphere(p: &Params) -> Result<Mesh, String> {
    let r = p.float("radius", 1.0)?;
    let z0 = p.float("zmin", -r)?.clamp(-r, r);
    let z1 = p.float("zmax", r)?.clamp(-r, r);
    let phi = phi_max(p)?;
    let (t0, t1) = (
        (z0.min(z1) / r).clamp(-1.0, 1.0).acos(),
        (z0.max(z1) / r).clamp(-1.0, 1.0).acos(),
    );
    let rows = ((RINGS as f32 * (t0 - t1).abs() / std::f32::consts::PI).ceil() as usize).max(2);
    // u around z, v from zmin up to zmax: u x v points outward.
    let mut m = grid(turn(phi), rows, |u, v| {
        let (cos, a) = ((t0 + (t1 - t0) * v).cos(), u * phi);
        // sin θ from cos θ, never negative: sin(π) in f32 is not zero, and a ring of
        // negative radius at a pole would face inward.
        let sin = (1.0 - cos * cos).max(0.0).sqrt();
        let n = Vec3::new(sin * a.cos(), sin * a.sin(), cos);
        (n * r, n)
    });
    m.tris.retain(|t| {
        let q = t.map(|i| m.p[i as usize]);
        (q[1] - q[0]).cross(q[2] - q[0]).length_squared() > 0.0
    });
    Ok(m)
}

/// `disk`: height, radius, innerradius, phimax; normal +z.
pub fn disk(p: &Params) -> Result<Mesh, String> {
    let h = p.float("height", 0.0)?;
    let r = p.float("radius", 1.0)?;
    let ri = p.float("innerradius", 0.0)?.clamp(0.0, r);
    let phi = phi_max(p)?;
    // u around z, v from the outer edge in: u x v points to +z.
    let mut m = grid(turn(phi), 1, |u, v| {
        let a = u * phi;
        let rad = r + (ri - r) * v;
        (Vec3::new(rad * a.cos(), rad * a.sin(), h), Vec3::Z)
    });
    m.tris.retain(|t| {
        let q = t.map(|i| m.p[i as usize]);
        (q[1] - q[0]).cross(q[2] - q[0]).length_squared() > 0.0
    });
    Ok(m)
}

/// `cylinder`: radius, zmin, zmax, phimax; outward normals.
pub fn cylinder(p: &Params) -> Result<Mesh, String> {
    let r = p.float("radius", 1.0)?;
    let z0 = p.float("zmin", -1.0)?;
    let z1 = p.float("zmax", 1.0)?;
    let phi = phi_max(p)?;
    Ok(grid(turn(phi), 1, |u, v| {
        let a = u * phi;
        let n = Vec3::new(a.cos(), a.sin(), 0.0);
        (
            Vec3::new(r * a.cos(), r * a.sin(), z0.min(z1) + (z0 - z1).abs() * v),
            n,
        )
    }))
}

#[cfg(test)]
mod tests {
    use super::super::tokens::Tokens;
    use super::*;

    fn params(text: &str) -> Params {
        Params::read(&mut Tokens::new(text.as_bytes())).unwrap()
    }

    fn area(m: &Mesh) -> f32 {
        m.tris
            .iter()
            .map(|t| {
                let q = t.map(|i| m.p[i as usize]);
                0.5 * (q[1] - q[0]).cross(q[2] - q[0]).length()
            })
            .sum()
    }

    /// Every triangle's winding agrees with the normals at its corners.
    fn faces_along_normals(m: &Mesh) -> bool {
        let n = m.n.as_ref().unwrap();
        m.tris.iter().all(|t| {
            let q = t.map(|i| m.p[i as usize]);
            let avg = t.iter().map(|&i| n[i as usize]).sum::<Vec3>();
            (q[1] - q[0]).cross(q[2] - q[0]).dot(avg) > 0.0
        })
    }

    #[test]
    fn quadrics_have_their_area_and_face_along_their_normals() {
        use std::f32::consts::PI;
        let s = sphere(&params("\"float radius\" 2")).unwrap();
        assert!(
            (area(&s) / (4.0 * PI * 4.0) - 1.0).abs() < 0.01,
            "{}",
            area(&s)
        );
        assert!(faces_along_normals(&s));
        let half = sphere(&params("\"float zmin\" 0")).unwrap();
        assert!((area(&half) / (2.0 * PI) - 1.0).abs() < 0.01);
        let d = disk(&params(
            "\"float radius\" 1 \"float innerradius\" 0.5 \"float height\" 3",
        ))
        .unwrap();
        assert!((area(&d) / (PI * 0.75) - 1.0).abs() < 0.01);
        assert!(faces_along_normals(&d) && d.p.iter().all(|p| p.z == 3.0));
        let c = cylinder(&params("\"float phimax\" 180")).unwrap();
        assert!((area(&c) / (PI * 2.0) - 1.0).abs() < 0.01);
        assert!(faces_along_normals(&c));
    }

    #[test]
    fn meshes_are_checked_against_their_points() {
        let m = triangle_mesh(&params("\"point3 P\" [0 0 0 1 0 0 0 1 0]"), "trianglemesh").unwrap();
        assert_eq!(m.tris, [[0, 1, 2]]);
        let b = bilinear_mesh(&params("\"point3 P\" [0 0 0 1 0 0 0 1 0 1 1 0]")).unwrap();
        assert_eq!(b.tris, [[0, 1, 3], [0, 3, 2]]);
        for (text, want) in [
            (
                "\"point3 P\" [0 0 0 1 0 0 0 1 0] \"integer indices\" [0 1 3]",
                "index 2 is 3, but there are 3 points",
            ),
            ("\"point3 P\" [0 0 0 1 0]", "5 numbers, not a multiple of 3"),
            ("\"integer indices\" [0 1 2]", "without \"P\""),
            (
                "\"point3 P\" [0 0 0 1 0 0 0 1 0 1 1 1] ",
                "without \"indices\"",
            ),
            (
                "\"point3 P\" [0 0 0 1 0 0 0 1 0] \"normal N\" [0 0 1]",
                "1 normals for 3 points",
            ),
            (
                "\"point3 P\" [0 0 0 1 0 0 0 1 0] \"point2 uv\" [0 0]",
                "2 uv numbers for 3 points",
            ),
        ] {
            let e = triangle_mesh(&params(text), "trianglemesh").unwrap_err();
            assert!(e.contains(want), "{text}: {e}");
        }
    }
}
