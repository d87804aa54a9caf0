//! The PLY reader on files written here in every encoding, on malformed files, and on many
//! mutations of valid ones.

use super::*;
use crate::testing::Lcg;

/// A unit square as a quad (two triangles) and one more triangle, with normals and texture
/// coordinates, an extra vertex property, an element the reader skips, and an extra face
/// property.
const ASCII: &str = "ply
format ascii 1.0
comment written by hand
element vertex 5
property float x
property float y
property float z
property float nx
property float ny
property float nz
property uchar red
property float u
property float v
element edge 1
property int vertex1
property int vertex2
element face 2
property list uchar int vertex_indices
property int material
end_header
0 0 0 0 0 1 255 0 0
1 0 0 0 0 1 255 1 0
1 1 0 0 0 1 255 1 1
0 1 0 0 0 1 255 0 1
0.5 0.5 1 0 1 0 7 0.5 0.5

0 1
4 0 1 2 3 5
3 0 1 4 6
";

/// The same mesh in binary, little- or big-endian.
fn binary(big: bool) -> Vec<u8> {
    let header = ASCII.split("end_header\n").next().unwrap().replace(
        "format ascii 1.0",
        if big {
            "format binary_big_endian 1.0"
        } else {
            "format binary_little_endian 1.0"
        },
    );
    let mut out = (header + "end_header\n").into_bytes();
    let f = |out: &mut Vec<u8>, v: f32| {
        out.extend(if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        })
    };
    let i = |out: &mut Vec<u8>, v: i32| {
        out.extend(if big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        })
    };
    let body = ASCII.split("end_header\n").nth(1).unwrap();
    let rows: Vec<Vec<f32>> = body
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(|w| w.parse().unwrap()).collect())
        .collect();
    for r in &rows[..5] {
        for (k, v) in r.iter().enumerate() {
            if k == 6 {
                out.push(*v as u8);
            } else {
                f(&mut out, *v);
            }
        }
    }
    for v in &rows[5] {
        i(&mut out, *v as i32);
    }
    for r in &rows[6..] {
        out.push(r[0] as u8);
        for v in &r[1..] {
            i(&mut out, *v as i32);
        }
    }
    out
}

fn parse(bytes: &[u8]) -> Result<(Vertices, PlyCounts, Vec<[u32; 3]>), String> {
    let mut triangles = Vec::new();
    let mut each = |_: &Vertices, t: [u32; 3]| {
        triangles.push(t);
        Ok(())
    };
    match read_from(std::io::Cursor::new(bytes), &mut each) {
        Ok((v, c)) => Ok((v, c, triangles)),
        Err(ReadError::Parse(m)) => Err(m),
        Err(ReadError::Emit(e)) => Err(e.to_string()),
    }
}

fn err(text: &str) -> String {
    parse(text.as_bytes()).expect_err("malformed")
}

#[test]
fn every_encoding_reads_the_same_mesh() {
    let (v, counts, tris) = parse(ASCII.as_bytes()).unwrap();
    assert_eq!(v.positions.len(), 5);
    assert_eq!(v.positions[4], Vec3::new(0.5, 0.5, 1.0));
    assert_eq!(v.normals.as_ref().unwrap()[4], Vec3::Y);
    assert_eq!(v.uvs.as_ref().unwrap()[2], [1.0, 1.0]);
    // The quad is a fan from its first vertex.
    assert_eq!(tris, [[0, 1, 2], [0, 2, 3], [0, 1, 4]]);
    assert_eq!(
        counts,
        PlyCounts {
            faces: 2,
            triangles: 3,
            short_faces: 0
        }
    );
    for big in [false, true] {
        let (bv, bc, bt) = parse(&binary(big)).unwrap();
        assert_eq!((&bv, bc, &bt), (&v, counts, &tris), "big-endian: {big}");
    }
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    std::io::Write::write_all(&mut gz, &binary(false)).unwrap();
    let dir = std::env::temp_dir().join(format!("outcore-ply-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("mesh.ply.gz");
    std::fs::write(&file, gz.finish().unwrap()).unwrap();
    let mut from_file = Vec::new();
    let (fv, fc) = read(&file, |_, t| {
        from_file.push(t);
        Ok(())
    })
    .unwrap();
    assert_eq!((&fv, fc, &from_file), (&v, counts, &tris));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_mesh_without_normals_or_uvs_has_none_and_short_faces_are_counted() {
    let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\nproperty double y\n\
                property double z\nproperty float s\nelement face 2\n\
                property list uchar uint vertex_index\nend_header\n\
                0 0 0 0\n1 0 0 0\n0 1 0 0\n3 0 1 2\n2 0 1\n";
    let (v, counts, tris) = parse(text.as_bytes()).unwrap();
    assert_eq!(
        (v.normals, v.uvs),
        (None, None),
        "s without t is no texture coordinate"
    );
    assert_eq!(tris, [[0, 1, 2]]);
    assert_eq!(counts.short_faces, 1);
}

#[test]
fn malformed_files_say_what_and_where() {
    let cases: &[(&str, &str)] = &[
        ("plx\n", "line 1: not a PLY file"),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\n",
            "ends inside the header",
        ),
        (
            "ply\nformat ascii 2.0\nend_header\n",
            "line 2: format version \"2.0\"",
        ),
        (
            "ply\nformat text 1.0\nend_header\n",
            "line 2: unknown format \"text\"",
        ),
        (
            "ply\nformat ascii 1.0\nproperty float x\nend_header\n",
            "line 3: property before any element",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n",
            "line 4: unknown property type \"quad\"",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nelement face 0\n\
          property list uchar int vertex_indices\nend_header\n",
            "no \"y\"",
        ),
        (
            "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n",
            "no face element",
        ),
        (
            "ply\nformat ascii 1.0\nbogus\nend_header\n",
            "line 3: unknown header keyword \"bogus\"",
        ),
    ];
    for (text, want) in cases {
        let e = err(text);
        assert!(e.contains(want), "{text:?}: {e}");
    }
    let header = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                  property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
    let body = |b: &str| err(&format!("{header}{b}"));
    let e = body("0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n");
    assert!(
        e.contains("face 0 of 1: refers to vertex 3, but there are 3 vertices"),
        "{e}"
    );
    let e = body("0 0 0\n1 0 zero\n");
    assert!(
        e.contains("vertex 1 of 3: line 11: \"zero\" is not a number"),
        "{e}"
    );
    let e = body("0 0 0\n1 0 0 9\n");
    assert!(e.contains("line 11: 1 values more"), "{e}");
    let e = body("0 0 0\n1 0 0\n");
    assert!(e.contains("vertex 2 of 3: the file ends early"), "{e}");
    let e = body("0 0 0\n1 0 nan\n0 1 0\n3 0 1 2\n");
    assert!(
        e.contains("vertex 1 of 3: position") && e.contains("not finite"),
        "{e}"
    );
    let e = body("0 0 0\n1 0 0\n0 1 0\n3 0 1.5 2\n");
    assert!(e.contains("\"1.5\" is not an integer"), "{e}");
    // A binary file cut anywhere in its body says that it ends early.
    let full = binary(false);
    let body_start = full.len() - (5 * 33 + 8 + 1 + 4 * 5 + 1 + 4 * 4);
    for cut in [body_start + 1, body_start + 100, full.len() - 1] {
        let e = parse(&full[..cut]).expect_err("truncated");
        assert!(e.contains("the file ends early"), "cut at {cut}: {e}");
    }
}

/// Thousands of damaged files (bytes changed, inserted, removed, the file cut short) never
/// panic and never hand out a triangle that refers to a vertex the file does not have.
#[test]
fn mutated_files_are_read_or_refused_without_panicking() {
    let seeds = [ASCII.as_bytes().to_vec(), binary(false), binary(true)];
    let mut rng = Lcg(7);
    let mut refused = 0;
    for round in 0..6000 {
        let mut bytes = seeds[round % seeds.len()].clone();
        for _ in 0..1 + rng.below(4) {
            let at = rng.below(bytes.len());
            match rng.below(4) {
                0 => bytes[at] = rng.below(256) as u8,
                1 => bytes.insert(at, b"0123456789 \n-.e"[rng.below(15)]),
                2 => {
                    bytes.remove(at);
                }
                _ => bytes.truncate(at),
            }
            if bytes.is_empty() {
                break;
            }
        }
        let mut bad = None;
        let mut each = |v: &Vertices, t: [u32; 3]| {
            if t.iter().any(|&i| i as usize >= v.positions.len()) {
                bad = Some(t);
            }
            Ok(())
        };
        match read_from(std::io::Cursor::new(&bytes), &mut each) {
            Ok((v, _)) => {
                let n = v.positions.len();
                assert!(v.normals.as_ref().is_none_or(|x| x.len() == n));
                assert!(v.uvs.as_ref().is_none_or(|x| x.len() == n));
                assert!(v.positions.iter().all(|p| p.is_finite()));
            }
            Err(ReadError::Parse(m)) => {
                assert!(!m.is_empty());
                refused += 1;
            }
            Err(ReadError::Emit(_)) => unreachable!("the callback never fails"),
        }
        assert_eq!(bad, None, "round {round}: a triangle past the vertices");
    }
    assert!(refused > 1000, "most damaged files are refused ({refused})");
}
