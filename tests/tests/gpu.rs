//! GPU processors: each GPU kernel against its CPU twin on random inputs, mixed CPU+GPU
//! renders, a device failing mid-frame, and the Mitsuba reference for the GPU image.
//!
//! These run on whatever adapter the machine has; CI installs Mesa's lavapipe (software
//! Vulkan), and with CI=true a missing adapter fails the tests instead of skipping them.

use outcore_kernel_api::NO_STATIC_DATA;
use outcore_tests::twin::{require_adapter, Twin};
use outcore_tests::{outcore, scratch, target_dir};
use pt_common::items::{ControlMsg, HitItem, PathState, Ray, RayItem, ShadowItem};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A small deterministic generator (the tests need no statistical quality).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
    fn dir(&mut self) -> [f32; 3] {
        let z = 1.0 - 2.0 * self.next();
        let r = (1.0 - z * z).max(0.0).sqrt();
        let phi = std::f32::consts::TAU * self.next();
        [r * phi.cos(), r * phi.sin(), z]
    }
    fn point(&mut self) -> [f32; 3] {
        // Inside the Cornell box (0..556 on each axis), a little margin off the walls.
        [
            5.0 + 546.0 * self.next(),
            5.0 + 540.0 * self.next(),
            5.0 + 550.0 * self.next(),
        ]
    }
}

/// The Cornell box with the bundled bunny, in small chunks so that rays cross several.
fn scene(dir: &Path) -> PathBuf {
    outcore_preprocess::assets::write_cornell(dir).unwrap();
    std::fs::write(dir.join("bunny.obj"), outcore_preprocess::assets::BUNNY_OBJ).unwrap();
    let scene = serde_json::json!({
        "camera": {"eye": [278, 273, -800], "target": [278, 273, 0], "up": [0, 1, 0], "fov_y_deg": 39.3, "width": 64, "height": 64},
        "models": [
            {"obj": "cornell.obj"},
            {"obj": "bunny.obj", "transform": {"translate": [300, -30, 250], "scale": 1800}}
        ]
    });
    let p = dir.join("scene.json");
    std::fs::write(&p, scene.to_string()).unwrap();
    let out = dir.join("static");
    let o = outcore(&[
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

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

fn close3(a: [f32; 3], b: [f32; 3], tol: f32) -> bool {
    (0..3).all(|i| close(a[i], b[i], tol))
}

/// Items of one port, keyed by the id the test stored in them.
fn keyed<T: bytemuck::Pod>(bytes: &[u8], id: impl Fn(&T) -> u32) -> HashMap<u32, T> {
    bytemuck::pod_collect_to_vec::<u8, T>(bytes)
        .into_iter()
        .map(|t| (id(&t), t))
        .collect()
}

/// Fraction of ids on which the two sides disagree about the port an item went to: rays
/// that graze an edge may fall either way under different rounding, nothing else may.
const MAX_DISAGREEMENT: f64 = 0.002;

#[test]
fn gpu_ray_trace_matches_its_cpu_twin_on_random_rays() {
    if !require_adapter("gpu_ray_trace_matches_its_cpu_twin_on_random_rays") {
        return;
    }
    let dir = scratch("gpu-twin-rays");
    let twin = Twin::new(&target_dir(), "pt_ray_trace", &scene(&dir), 64 << 20).unwrap();
    let mut rng = Lcg(7);
    let rays: Vec<RayItem> = (0..30_000u32)
        .map(|i| {
            // A tenth start outside the scene pointing away from it: no chunk at all.
            let outside = i % 10 == 0;
            let org = if outside {
                [-5000.0, 0.0, 0.0]
            } else {
                rng.point()
            };
            let dir = if outside { [-1.0, 0.0, 0.0] } else { rng.dir() };
            RayItem {
                ray: Ray {
                    org,
                    t_enter: 0.0,
                    dir,
                    t_max: f32::INFINITY,
                },
                path: PathState {
                    pixel: i,
                    sample: 3,
                    depth: 2,
                    flags: 0,
                    throughput: [0.5, 0.25, 1.0],
                    bsdf_pdf: 0.3,
                },
            }
        })
        .collect();
    let queues = twin.queue(bytemuck::cast_slice(&rays));
    assert!(queues.len() > 3, "rays should reach several chunks");
    assert!(queues.contains_key(&NO_STATIC_DATA));
    let (mut total, mut disagree, mut hits) = (0usize, 0usize, 0usize);
    for (&chunk, items) in &queues {
        let cpu = twin.cpu(chunk, items);
        let gpu = twin.gpu(chunk, items).unwrap();
        let n = items.len() / 64;
        total += n;
        let ch = keyed::<HitItem>(&cpu[0], |h| h.path.pixel);
        let gh = keyed::<HitItem>(&gpu[0], |h| h.path.pixel);
        let cc = keyed::<RayItem>(&cpu[1], |r| r.path.pixel);
        let gc = keyed::<RayItem>(&gpu[1], |r| r.path.pixel);
        let ce = keyed::<ControlMsg>(&cpu[2], |m| m.next.path.pixel);
        let ge = keyed::<ControlMsg>(&gpu[2], |m| m.next.path.pixel);
        assert_eq!(ch.len() + cc.len() + ce.len(), n);
        assert_eq!(
            gh.len() + gc.len() + ge.len(),
            n,
            "chunk {chunk}: one output per ray"
        );
        for (id, c) in &ch {
            let Some(g) = gh.get(id) else {
                disagree += 1;
                continue;
            };
            hits += 1;
            assert_eq!(c.path, g.path);
            assert_eq!(c.material, g.material, "ray {id}");
            assert_eq!(c.light_pdf_area, g.light_pdf_area, "ray {id}");
            assert_eq!((c.ray.org, c.ray.dir), (g.ray.org, g.ray.dir));
            assert!(
                close(c.ray.t_max, g.ray.t_max, 1e-4),
                "ray {id}: t {c:?} {g:?}"
            );
            assert!(
                close3(c.ng, g.ng, 1e-4),
                "ray {id}: ng {:?} {:?}",
                c.ng,
                g.ng
            );
            assert!(
                close3(c.ns, g.ns, 1e-3),
                "ray {id}: ns {:?} {:?}",
                c.ns,
                g.ns
            );
            assert!(close(c.uv[0], g.uv[0], 1e-3) && close(c.uv[1], g.uv[1], 1e-3));
            assert!(close3(c.tangent, g.tangent, 1e-3), "ray {id}: tangent");
            assert_eq!(
                (g.flags, g.reserved, g.reserved2, g.reserved3),
                (0, 0, 0, 0)
            );
        }
        for (id, c) in &cc {
            match gc.get(id) {
                Some(g) => {
                    assert_eq!(c.path, g.path);
                    assert!(close(c.ray.t_enter, g.ray.t_enter, 1e-5), "ray {id}");
                }
                None => disagree += 1,
            }
        }
        for (id, c) in &ce {
            match ge.get(id) {
                Some(g) => assert_eq!(bytemuck::bytes_of(c), bytemuck::bytes_of(g), "ray {id}"),
                None => disagree += 1,
            }
        }
    }
    assert_eq!(total, rays.len());
    assert!(hits > 10_000, "only {hits} hits compared");
    assert!(
        (disagree as f64) <= MAX_DISAGREEMENT * total as f64,
        "{disagree} of {total} rays went to another port on the GPU"
    );
}

#[test]
fn gpu_shadow_trace_matches_its_cpu_twin_on_random_segments() {
    if !require_adapter("gpu_shadow_trace_matches_its_cpu_twin_on_random_segments") {
        return;
    }
    let dir = scratch("gpu-twin-shadow");
    let twin = Twin::new(&target_dir(), "pt_shadow_trace", &scene(&dir), 64 << 20).unwrap();
    let mut rng = Lcg(11);
    let segments: Vec<ShadowItem> = (0..30_000u32)
        .map(|i| {
            let (a, b) = (rng.point(), rng.point());
            let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            ShadowItem {
                ray: Ray {
                    org: a,
                    t_enter: 0.0,
                    dir: [d[0] / len, d[1] / len, d[2] / len],
                    t_max: len * 0.999,
                },
                contribution: [1.0, 0.5, 0.25],
                pixel: i,
                sample: 1,
                depth: 2,
                reserved: [0; 2],
            }
        })
        .collect();
    let queues = twin.queue(bytemuck::cast_slice(&segments));
    let (mut total, mut disagree, mut occluded) = (0usize, 0usize, 0usize);
    for (&chunk, items) in &queues {
        let cpu = twin.cpu(chunk, items);
        let gpu = twin.gpu(chunk, items).unwrap();
        total += items.len() / 64;
        let cr = keyed::<ControlMsg>(&cpu[0], |m| m.next.path.pixel);
        let gr = keyed::<ControlMsg>(&gpu[0], |m| m.next.path.pixel);
        let cc = keyed::<ShadowItem>(&cpu[1], |s| s.pixel);
        let gc = keyed::<ShadowItem>(&gpu[1], |s| s.pixel);
        for (id, c) in &cr {
            match gr.get(id) {
                Some(g) => {
                    occluded += usize::from(c.kind == pt_common::items::MSG_OCCLUDED);
                    if bytemuck::bytes_of(c) != bytemuck::bytes_of(g) {
                        disagree += 1;
                    }
                }
                None => disagree += 1,
            }
        }
        for (id, c) in &cc {
            match gc.get(id) {
                Some(g) => assert!(close(c.ray.t_enter, g.ray.t_enter, 1e-5), "segment {id}"),
                None => disagree += 1,
            }
        }
    }
    assert_eq!(total, segments.len());
    assert!(
        occluded > 1000,
        "only {occluded} occluded segments compared"
    );
    assert!(
        (disagree as f64) <= MAX_DISAGREEMENT * total as f64,
        "{disagree} of {total} segments differ on the GPU"
    );
}
