//! `outcore generate`: a large procedural scene for scale tests, made of real triangles.
//!
//! A field of randomly rotated, scaled and jittered copies of the bundled Stanford bunny,
//! each flattened into world-space triangles (not instances), on a ground plane lit by
//! several area lights, with a camera overlooking it. The copies are written as OBJ files of
//! at most about one million triangles each (so that preprocessing reads one bounded file at
//! a time) next to the scene JSON. The same seed gives the same bytes.

use crate::assets::BUNNY_OBJ;
use crate::PreprocessError;
use glam::{Mat4, Vec3};
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};

/// What was generated.
#[derive(Clone, Debug)]
pub struct Generated {
    /// The scene JSON.
    pub scene: PathBuf,
    /// Its model directory.
    pub models: PathBuf,
    /// Triangles in the scene.
    pub triangles: u64,
    /// Bunny copies.
    pub copies: u64,
    /// Bytes of OBJ written.
    pub bytes: u64,
}

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32) / (1u64 << 24) as f32
    }
}

fn bunny() -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut v = Vec::new();
    let mut f = Vec::new();
    for line in BUNNY_OBJ.lines() {
        let mut w = line.split_whitespace();
        match w.next() {
            Some("v") => {
                let c: Vec<f32> = w
                    .take(3)
                    .map(|x| x.parse().expect("bundled bunny parses"))
                    .collect();
                v.push(Vec3::new(c[0], c[1], c[2]));
            }
            Some("f") => {
                let i: Vec<u32> = w
                    .take(3)
                    .map(|x| x.split('/').next().unwrap().parse::<u32>().unwrap() - 1)
                    .collect();
                f.push([i[0], i[1], i[2]]);
            }
            _ => {}
        }
    }
    // Normalise: base at y = 0, centred on x/z, height 1.
    let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
    for p in &v {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let s = 1.0 / (hi.y - lo.y);
    let c = Vec3::new((lo.x + hi.x) * 0.5, lo.y, (lo.z + hi.z) * 0.5);
    (v.into_iter().map(|p| (p - c) * s).collect(), f)
}

const MTL: &str = "newmtl bunny_matte\nKd 0.65 0.6 0.55\n\nnewmtl bunny_glossy\nKd 0.25 0.3 0.45\nKs 0.3 0.3 0.3\nNs 60\nas_nu 120\nas_nv 20\n\nnewmtl ground\nKd 0.5 0.5 0.5\n\nnewmtl light\nKd 0 0 0\nKe 12 11 10\n";

fn create(path: &Path, force: bool) -> Result<std::io::BufWriter<std::fs::File>, PreprocessError> {
    if path.exists() && !force {
        return Err(PreprocessError::new(
            path,
            "already exists; pass --force to replace it",
        ));
    }
    std::fs::File::create(path)
        .map(|f| std::io::BufWriter::with_capacity(1 << 20, f))
        .map_err(|e| PreprocessError::new(path, format!("cannot create: {e}")))
}

/// Writes a scene of about `triangles` triangles to `scene` (plus a sibling `NAME-models/`).
pub fn generate(
    triangles: u64,
    scene: &Path,
    seed: u64,
    force: bool,
) -> Result<Generated, PreprocessError> {
    let (verts, faces) = bunny();
    let per_copy = faces.len() as u64;
    let copies = triangles.saturating_sub(10).div_ceil(per_copy).max(1);
    let stem = scene
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    let dir = scene
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_owned();
    let models = dir.join(format!("{stem}-models"));
    if scene.exists() && !force {
        return Err(PreprocessError::new(
            scene,
            "already exists; pass --force to replace it",
        ));
    }
    std::fs::create_dir_all(&models)
        .map_err(|e| PreprocessError::new(&models, format!("cannot create: {e}")))?;
    let mut rng = Rng(seed ^ 0x9e37_79b9_7f4a_7c15);
    let side = (copies as f64).sqrt().ceil() as u64;
    let spacing = 1.6f32;
    let extent = side as f32 * spacing;
    let per_file = (1_000_000 / per_copy).max(1);
    let mut bytes = 0u64;
    let mut obj_files = Vec::new();
    let mut line = String::with_capacity(64);
    let mut copy = 0u64;
    while copy < copies {
        let name = format!("field-{:05}.obj", obj_files.len());
        let path = models.join(&name);
        let mut w = create(&path, force)?;
        let mut text = String::with_capacity(1 << 22);
        text.push_str("mtllib scene.mtl\n");
        let mut base = 0u32;
        for _ in 0..per_file.min(copies - copy) {
            let (gx, gz) = ((copy % side) as f32, (copy / side) as f32);
            let pos = Vec3::new(
                (gx + 0.5) * spacing - extent * 0.5 + (rng.next() - 0.5) * 0.5,
                0.0,
                (gz + 0.5) * spacing - extent * 0.5 + (rng.next() - 0.5) * 0.5,
            );
            let scale = 0.6 + 0.8 * rng.next();
            let m = Mat4::from_translation(pos)
                * Mat4::from_rotation_y(rng.next() * std::f32::consts::TAU)
                * Mat4::from_rotation_x((rng.next() - 0.5) * 0.3)
                * Mat4::from_scale(Vec3::splat(scale));
            let _ = writeln!(
                text,
                "o bunny_{copy}\nusemtl {}",
                if rng.next() < 0.5 {
                    "bunny_matte"
                } else {
                    "bunny_glossy"
                }
            );
            for v in &verts {
                let p = m.transform_point3(*v);
                line.clear();
                let _ = writeln!(line, "v {:.5} {:.5} {:.5}", p.x, p.y, p.z);
                text.push_str(&line);
            }
            for f in &faces {
                line.clear();
                let _ = writeln!(
                    line,
                    "f {} {} {}",
                    base + f[0] + 1,
                    base + f[1] + 1,
                    base + f[2] + 1
                );
                text.push_str(&line);
            }
            base += verts.len() as u32;
            copy += 1;
            if text.len() > 1 << 22 {
                w.write_all(text.as_bytes())
                    .map_err(|e| PreprocessError::new(&path, format!("cannot write: {e}")))?;
                bytes += text.len() as u64;
                text.clear();
            }
        }
        w.write_all(text.as_bytes())
            .and_then(|_| w.flush())
            .map_err(|e| PreprocessError::new(&path, format!("cannot write: {e}")))?;
        bytes += text.len() as u64;
        obj_files.push(name);
    }
    // Ground and lights.
    let h = extent * 0.5 + spacing;
    let ly = 3.0 + extent * 0.15;
    let mut env = format!(
        "mtllib scene.mtl\no ground\nusemtl ground\nv {a} 0 {a}\nv {b} 0 {a}\nv {b} 0 {b}\nv {a} 0 {b}\nf 1 3 2\nf 1 4 3\n",
        a = -h,
        b = h
    );
    env.push_str("o lights\nusemtl light\n");
    let mut base = 4;
    for (cx, cz) in [(-0.5f32, -0.5f32), (0.5, -0.5), (-0.5, 0.5), (0.5, 0.5)] {
        let (x, z, s) = (
            cx * extent * 0.5,
            cz * extent * 0.5,
            (extent * 0.08).max(0.5),
        );
        let _ = write!(
            env,
            "v {} {ly} {}\nv {} {ly} {}\nv {} {ly} {}\nv {} {ly} {}\n",
            x - s,
            z - s,
            x + s,
            z - s,
            x + s,
            z + s,
            x - s,
            z + s
        );
        // Counter-clockwise seen from below: the lights face down.
        let _ = writeln!(
            env,
            "f {} {} {}\nf {} {} {}",
            base + 1,
            base + 2,
            base + 3,
            base + 1,
            base + 3,
            base + 4
        );
        base += 4;
    }
    for (name, text) in [("environment.obj", env.as_str()), ("scene.mtl", MTL)] {
        let path = models.join(name);
        let mut w = create(&path, force)?;
        w.write_all(text.as_bytes())
            .and_then(|_| w.flush())
            .map_err(|e| PreprocessError::new(&path, format!("cannot write: {e}")))?;
        bytes += text.len() as u64;
    }
    obj_files.push("environment.obj".into());
    let rel = format!("{stem}-models");
    let eye = [extent * 0.55, 1.5 + extent * 0.25, -extent * 0.55];
    let scene_json = serde_json::json!({
        "camera": {"eye": eye, "target": [0.0, 0.3, 0.0], "up": [0.0, 1.0, 0.0], "fov_y_deg": 45.0, "width": 512, "height": 512},
        "models": obj_files.iter().map(|f| serde_json::json!({"obj": format!("{rel}/{f}")})).collect::<Vec<_>>(),
        "render": {"spp": 16, "max_depth": 6},
    });
    let mut w = create(scene, force)?;
    w.write_all(
        (serde_json::to_string_pretty(&scene_json).expect("serializable") + "\n").as_bytes(),
    )
    .and_then(|_| w.flush())
    .map_err(|e| PreprocessError::new(scene, format!("cannot write: {e}")))?;
    Ok(Generated {
        scene: scene.to_owned(),
        models,
        triangles: copies * per_copy + 10,
        copies,
        bytes,
    })
}
