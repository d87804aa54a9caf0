//! Model formats end to end through `outcore render`: the same mesh written as OBJ and as
//! PLY (ASCII, binary of both byte orders, gzipped) renders the same image bit for bit; PLY
//! files written by other tools render; a face of hundreds of corners renders, the same from
//! both; a damaged PLY is refused naming the file, and no image is written.

use outcore_tests::compare::read_exr;
use outcore_tests::scenes::{assert_refused, outcore_ok};
use outcore_tests::{scratch, workspace_root};
use std::fmt::Write as _;
use std::path::Path;

/// Positions, normals, texture coordinates and triangles.
struct Mesh(Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<[f32; 2]>, Vec<[u32; 3]>);

/// A bumpy square grid of `n` x `n` cells (two triangles each) facing +y, with analytic
/// normals and texture coordinates.
fn grid(n: usize) -> Mesh {
    let (mut p, mut nrm, mut uv, mut tris) = (vec![], vec![], vec![], vec![]);
    for j in 0..=n {
        for i in 0..=n {
            let (u, v) = (i as f32 / n as f32, j as f32 / n as f32);
            let (x, y) = (u * 4.0 - 2.0, v * 4.0 - 2.0);
            let z = 0.3 * (2.0 * x).sin() * (1.5 * y).cos();
            let (dx, dy) = (
                0.6 * (2.0 * x).cos() * (1.5 * y).cos(),
                -0.45 * (2.0 * x).sin() * (1.5 * y).sin(),
            );
            let l = (dx * dx + dy * dy + 1.0).sqrt();
            p.push([x, z, y]);
            nrm.push([-dx / l, 1.0 / l, -dy / l]);
            uv.push([u, v]);
        }
    }
    let at = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    for j in 0..n {
        for i in 0..n {
            tris.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
            tris.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
    Mesh(p, nrm, uv, tris)
}

fn obj_text(m: &Mesh) -> String {
    let mut s = String::new();
    for v in &m.0 {
        writeln!(s, "v {:?} {:?} {:?}", v[0], v[1], v[2]).unwrap();
    }
    for t in &m.2 {
        writeln!(s, "vt {:?} {:?}", t[0], t[1]).unwrap();
    }
    for n in &m.1 {
        writeln!(s, "vn {:?} {:?} {:?}", n[0], n[1], n[2]).unwrap();
    }
    for t in &m.3 {
        let [a, b, c] = t.map(|i| i + 1);
        writeln!(s, "f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}").unwrap();
    }
    s
}

fn ply_header(format: &str, vertices: usize, faces: usize) -> String {
    format!(
        "ply\nformat {format} 1.0\ncomment a grid\nelement vertex {vertices}\nproperty float x\n\
         property float y\nproperty float z\nproperty float nx\nproperty float ny\n\
         property float nz\nproperty float u\nproperty float v\nelement face {faces}\n\
         property list uchar int vertex_indices\nend_header\n"
    )
}

fn ply_ascii(m: &Mesh) -> Vec<u8> {
    let mut s = ply_header("ascii", m.0.len(), m.3.len());
    for k in 0..m.0.len() {
        let (p, n, t) = (m.0[k], m.1[k], m.2[k]);
        writeln!(
            s,
            "{:?} {:?} {:?} {:?} {:?} {:?} {:?} {:?}",
            p[0], p[1], p[2], n[0], n[1], n[2], t[0], t[1]
        )
        .unwrap();
    }
    for t in &m.3 {
        writeln!(s, "3 {} {} {}", t[0], t[1], t[2]).unwrap();
    }
    s.into_bytes()
}

fn ply_binary(m: &Mesh, big: bool) -> Vec<u8> {
    let format = if big {
        "binary_big_endian"
    } else {
        "binary_little_endian"
    };
    let mut out = ply_header(format, m.0.len(), m.3.len()).into_bytes();
    let word = |out: &mut Vec<u8>, b: [u8; 4]| {
        out.extend(if big {
            b.iter().rev().copied().collect::<Vec<_>>()
        } else {
            b.to_vec()
        })
    };
    for k in 0..m.0.len() {
        for v in m.0[k].iter().chain(&m.1[k]).chain(&m.2[k]) {
            word(&mut out, v.to_le_bytes());
        }
    }
    for t in &m.3 {
        out.push(3);
        for i in t {
            word(&mut out, (*i as i32).to_le_bytes());
        }
    }
    out
}

fn render(model: &Path, exr: &Path) -> Vec<u32> {
    outcore_ok(&[
        "render",
        model.to_str().unwrap(),
        "--spp",
        "4",
        "--threads",
        "2",
        "--out",
        exr.to_str().unwrap(),
    ]);
    read_exr(exr)
        .unwrap()
        .data
        .iter()
        .map(|v| v.to_bits())
        .collect()
}

#[test]
fn the_same_mesh_as_obj_and_as_ply_renders_the_same_image() {
    let dir = scratch("model-formats");
    let mesh = grid(24);
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let obj = write("grid.obj", obj_text(&mesh).as_bytes());
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    std::io::Write::write_all(&mut gz, &ply_binary(&mesh, false)).unwrap();
    let plys = [
        write("grid-ascii.ply", &ply_ascii(&mesh)),
        write("grid-le.ply", &ply_binary(&mesh, false)),
        write("grid-be.ply", &ply_binary(&mesh, true)),
        write("grid.ply.gz", &gz.finish().unwrap()),
    ];
    // A scene JSON rather than the bare model, for a small image, seen from under the
    // default light (which hangs above the model as large as its footprint).
    let scene = |model: &Path| {
        let json = serde_json::json!({
            "camera": {"eye": [0.0, 0.9, -3.5], "target": [0, -0.4, 0], "up": [0, 1, 0],
                       "fov_y_deg": 45, "width": 48, "height": 48},
            "models": [{"file": model.file_name().unwrap().to_str().unwrap(),
                        "material": {"kd": [0.7, 0.5, 0.3]}}],
            "default_light": true
        });
        let name = model.file_name().unwrap().to_str().unwrap();
        outcore_tests::write_json(&dir, &format!("{name}.json"), &json)
    };
    let want = render(&scene(&obj), &dir.join("obj.exr"));
    let lit = want.iter().filter(|&&b| f32::from_bits(b) > 0.0).count();
    assert!(
        lit > want.len() / 4,
        "the grid is lit ({lit} of {} values)",
        want.len()
    );
    for ply in &plys {
        let exr = dir.join(format!(
            "{}.exr",
            ply.file_name().unwrap().to_str().unwrap()
        ));
        let got = render(&scene(ply), &exr);
        assert!(
            got == want,
            "{} renders otherwise than the OBJ",
            ply.display()
        );
    }
}

#[test]
fn ply_files_written_by_other_tools_render() {
    let fixtures = workspace_root().join("tests/fixtures/models");
    let dir = scratch("model-formats-foreign");
    for (name, vertices, attributes) in [("cube.ply", 8, false), ("cube_uv.ply", 24, true)] {
        let mut triangles = 0;
        let (v, counts) = outcore_preprocess::ply::read(&fixtures.join(name), |_, _| {
            triangles += 1;
            Ok(())
        })
        .unwrap();
        assert_eq!(
            (v.positions.len(), counts.faces, triangles),
            (vertices, 6, 12),
            "{name}"
        );
        assert_eq!(
            (v.normals.is_some(), v.uvs.is_some()),
            (attributes, attributes),
            "{name}"
        );
        let exr = dir.join(format!("{name}.exr"));
        let json = serde_json::json!({
            "camera": {"eye": [3.0, 2.5, -4.0], "target": [0.3, 0.3, 0.3], "up": [0, 1, 0],
                       "fov_y_deg": 40, "width": 32, "height": 32},
            "models": [{"file": fixtures.join(name).to_str().unwrap()}],
            "default_light": true
        });
        let scene = outcore_tests::write_json(&dir, &format!("{name}.json"), &json);
        outcore_ok(&[
            "render",
            scene.to_str().unwrap(),
            "--spp",
            "2",
            "--out",
            exr.to_str().unwrap(),
        ]);
        let px = read_exr(&exr).unwrap().data;
        let mean = px.iter().sum::<f32>() / px.len() as f32;
        assert!(mean > 0.01 && mean.is_finite(), "{name}: mean {mean}");
    }
}

#[test]
fn a_damaged_ply_is_refused_naming_the_file_and_no_image_is_written() {
    let dir = scratch("model-formats-bad");
    let whole = ply_binary(&grid(4), false);
    let cases: [(&str, Vec<u8>, &str); 3] = [
        ("cut.ply", whole[..whole.len() - 7].to_vec(), "face 31 of 32: the file ends early"),
        ("header.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n".to_vec(), "line 4: the file ends inside the header"),
        (
            "index.ply",
            b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n".to_vec(),
            "face 0 of 1: refers to vertex 7, but there are 3 vertices",
        ),
    ];
    for (name, bytes, want) in cases {
        let model = dir.join(name);
        std::fs::write(&model, bytes).unwrap();
        assert_refused(&model, model.to_str().unwrap(), want);
    }
}

#[test]
fn a_face_of_600_corners_renders_the_same_from_obj_and_from_ply() {
    let dir = scratch("model-formats-polygon");
    let rim: Vec<[f32; 3]> = (0..600)
        .map(|i| {
            let a = std::f32::consts::TAU * i as f32 / 600.0;
            [2.0 * a.cos(), 0.0, -2.0 * a.sin()]
        })
        .collect();
    let mut obj = String::new();
    for v in &rim {
        writeln!(obj, "v {:?} {:?} {:?}", v[0], v[1], v[2]).unwrap();
    }
    let corners: Vec<String> = (1..=rim.len()).map(|i| i.to_string()).collect();
    writeln!(obj, "f {}", corners.join(" ")).unwrap();
    let mut ply = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\n\
         property float z\nelement face 1\nproperty list ushort int vertex_indices\nend_header\n",
        rim.len()
    );
    for v in &rim {
        writeln!(ply, "{:?} {:?} {:?}", v[0], v[1], v[2]).unwrap();
    }
    let indices: Vec<String> = (0..rim.len()).map(|i| i.to_string()).collect();
    writeln!(ply, "{} {}", rim.len(), indices.join(" ")).unwrap();
    let mut images = Vec::new();
    for (name, text) in [("disk.obj", obj), ("disk.ply", ply)] {
        std::fs::write(dir.join(name), text).unwrap();
        let json = serde_json::json!({
            // Below the default light, which covers the disk from above.
            "camera": {"eye": [0.0, 0.3, -3.0], "target": [0, -0.6, 0], "up": [0, 1, 0],
                       "fov_y_deg": 60, "width": 32, "height": 32},
            "models": [{"file": name}],
            "default_light": true
        });
        let scene = outcore_tests::write_json(&dir, &format!("{name}.json"), &json);
        images.push(render(&scene, &dir.join(format!("{name}.exr"))));
    }
    // Fanned from one corner, the polygon's slivers made a BVH too deep to trace.
    let lit = images[0]
        .iter()
        .filter(|&&b| f32::from_bits(b) > 0.0)
        .count();
    assert!(lit > images[0].len() / 4, "the disk is lit ({lit} values)");
    assert!(images[0] == images[1], "the PLY face renders otherwise");
}
