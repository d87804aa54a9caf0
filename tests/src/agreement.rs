//! What the CPU/GPU agreement tests beside each GPU stage share (`pt-common`'s
//! `geometry/gpu_agreement.rs` and `integrator/gpu_agreement.rs`): the scene both sides
//! search, random rays, tolerant comparisons and items keyed by the id a test stored in them.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A small deterministic generator (the tests need no statistical quality).
pub struct Lcg(pub u64);

impl Lcg {
    /// A uniform number in `[0, 1)`.
    pub fn uniform(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
    /// A uniform direction.
    pub fn dir(&mut self) -> [f32; 3] {
        let z = 1.0 - 2.0 * self.uniform();
        let r = (1.0 - z * z).max(0.0).sqrt();
        let phi = std::f32::consts::TAU * self.uniform();
        [r * phi.cos(), r * phi.sin(), z]
    }
    /// A point inside the scene of [`scene`].
    pub fn point(&mut self) -> [f32; 3] {
        // Inside the Cornell box (0..556 on each axis), a little margin off the walls.
        [
            5.0 + 546.0 * self.uniform(),
            5.0 + 540.0 * self.uniform(),
            5.0 + 550.0 * self.uniform(),
        ]
    }
}

/// The Cornell box, its red wall a rough conductor and its green wall smooth glass, with the
/// bundled bunny four times (glossy Ashikhmin-Shirley, rough glass, a thin dielectric, a
/// smooth conductor), in small chunks so that rays cross several, lit by its own light and a
/// point, a spot and a distant light: every surface model and light the shading stages have.
pub fn scene(dir: &Path) -> PathBuf {
    outcore_preprocess::assets::write_cornell(dir).unwrap();
    std::fs::write(dir.join("bunny.obj"), outcore_preprocess::assets::BUNNY_OBJ).unwrap();
    std::fs::copy(
        crate::workspace_root().join("tests/fixtures/references/sky.exr"),
        dir.join("sky.exr"),
    )
    .unwrap();
    let scene = serde_json::json!({
        "camera": {"eye": [278, 273, -800], "target": [278, 273, 0], "up": [0, 1, 0], "fov_y_deg": 39.3, "width": 64, "height": 64},
        "models": [
            {"obj": "cornell.obj", "materials": {
                "red": {"surface": {"type": "conductor", "eta": [0.166, 0.421, 1.373],
                                    "k": [3.15, 2.34, 1.80], "alpha_x": 0.2, "alpha_y": 0.35}},
                "green": {"surface": {"type": "dielectric", "ior": 1.5}}}},
            {"obj": "bunny.obj", "transform": {"translate": [300, -30, 250], "scale": 1800},
             "material": {"kd": [0.3, 0.35, 0.5], "ks": [0.4, 0.4, 0.4], "nu": 80, "nv": 10}},
            {"obj": "bunny.obj", "transform": {"translate": [120, -30, 150], "scale": 1500},
             "material": {"surface": {"type": "dielectric", "ior": 1.5, "alpha_x": 0.3, "alpha_y": 0.3}}},
            {"obj": "bunny.obj", "transform": {"translate": [420, 250, 300], "scale": 1200},
             "material": {"surface": {"type": "dielectric", "ior": 1.33, "thin": true}}},
            {"obj": "bunny.obj", "transform": {"translate": [200, 300, 400], "scale": 1200},
             "material": {"surface": {"type": "conductor", "eta": [0.2, 0.9, 1.1], "k": [3.9, 2.4, 2.2]}}}
        ],
        "lights": [
            {"type": "point", "position": [278, 420, 280], "intensity": [1e5, 0.9e5, 0.7e5]},
            {"type": "spot", "position": [450, 520, 80], "target": [185, 165, 169],
             "intensity": [2e5, 2.5e5, 3e5], "cone_angle_deg": 25, "cone_delta_deg": 10},
            {"type": "distant", "direction": [-0.3, -0.4, 1.0], "irradiance": [1.2, 1.1, 0.9]}
        ],
        "environment": {"file": "sky.exr", "scale": 0.3}
    });
    let p = dir.join("scene.json");
    std::fs::write(&p, scene.to_string()).unwrap();
    let out = dir.join("static");
    let o = crate::outcore(&[
        "preprocess",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--chunk-mb",
        "0.1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// `a` and `b` within `tol` relative to the larger.
pub fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

/// [`close`] for each component.
pub fn close3(a: [f32; 3], b: [f32; 3], tol: f32) -> bool {
    (0..3).all(|i| close(a[i], b[i], tol))
}

/// Items of one port, keyed by the id the test stored in them.
pub fn keyed<T: bytemuck::Pod>(bytes: &[u8], id: impl Fn(&T) -> u32) -> HashMap<u32, T> {
    bytemuck::pod_collect_to_vec::<u8, T>(bytes)
        .into_iter()
        .map(|t| (id(&t), t))
        .collect()
}

/// Fraction of ids on which the two sides disagree about the port an item went to: rays
/// that graze an edge may fall either way under different rounding, nothing else may.
pub const MAX_DISAGREEMENT: f64 = 0.002;
