//! The GPU tracing kernels against their CPU twins on random rays and segments: the WGSL
//! twins beside this file (`ray_trace.wgsl`, `shadow_trace.wgsl`, `geometry.wgsl`) find what
//! the searches here find. They run on whatever adapter the machine has; CI installs Mesa's
//! lavapipe, and with CI=true a missing adapter fails them instead of skipping them.

use crate::items::{ControlMsg, HitItem, PathState, Ray, RayItem, ShadowItem, MSG_OCCLUDED};
use outcore_kernel_api::NO_STATIC_DATA;
use outcore_tests::agreement::{close, close3, keyed, scene, Lcg, MAX_DISAGREEMENT};
use outcore_tests::twin::{require_adapter, Twin};
use outcore_tests::{scratch, target_dir};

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
                    eta_scale: 1.0,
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
            assert_eq!(c.reserved4, g.reserved4, "ray {id}");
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
                flags: 0,
                reserved: 0,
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
                    occluded += usize::from(c.kind == MSG_OCCLUDED);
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
