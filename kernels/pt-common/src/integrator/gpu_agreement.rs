//! The GPU shading and light-sampling kernels against their CPU twins on random hits: the
//! WGSL twins beside this file (`shade.wgsl`, `light_sample.wgsl`, `shading.wgsl`) compute
//! what the stages here compute, to the last bits of the transcendental functions. They run
//! on whatever adapter the machine has; CI installs Mesa's lavapipe, and with CI=true a
//! missing adapter fails them instead of skipping them.

use crate::items::{
    ControlMsg, HitItem, PathState, Ray, RayItem, ShadowItem, HIT_ALBEDO_SET, MSG_CONTINUE,
};
use outcore_kernel_api::NO_STATIC_DATA;
use outcore_tests::agreement::{close, close3, keyed, scene, Lcg};
use outcore_tests::twin::{require_adapter, Twin};
use outcore_tests::{scratch, target_dir};
use std::path::Path;

/// Hits on the twin scene, with varied path states: the CPU ray tracer's output for random
/// rays, a quarter of them carrying a texture albedo.
fn random_hits(dir: &Path, static_dir: &Path) -> Vec<HitItem> {
    let _ = dir;
    let tracer = Twin::new(&target_dir(), "pt_ray_trace", static_dir, 16 << 20).unwrap();
    let mut rng = Lcg(23);
    let rays: Vec<RayItem> = (0..20_000u32)
        .map(|i| RayItem {
            ray: Ray {
                org: rng.point(),
                t_enter: 0.0,
                dir: rng.dir(),
                t_max: f32::INFINITY,
            },
            path: PathState {
                pixel: i,
                sample: i % 7,
                depth: 1 + i % 8,
                eta_scale: 1.0 + (i % 3) as f32,
                throughput: [rng.uniform(), rng.uniform(), rng.uniform()],
                bsdf_pdf: if i % 3 == 0 { 0.0 } else { 0.1 + rng.uniform() },
            },
        })
        .collect();
    let mut hits = Vec::new();
    for (&chunk, items) in &tracer.queue(bytemuck::cast_slice(&rays)) {
        if chunk != NO_STATIC_DATA {
            hits.extend(bytemuck::pod_collect_to_vec::<u8, HitItem>(
                &tracer.cpu(chunk, items)[0],
            ));
        }
    }
    for (i, h) in hits.iter_mut().enumerate() {
        if i % 4 == 0 {
            h.flags = HIT_ALBEDO_SET;
            h.albedo = [rng.uniform(), rng.uniform(), rng.uniform()];
        }
    }
    hits
}

fn close_msg(c: &ControlMsg, g: &ControlMsg, tol: f32) -> bool {
    c.kind == g.kind
        && c.flags == g.flags
        && close3(c.contribution, g.contribution, tol)
        && c.next.path.pixel == g.next.path.pixel
        && c.next.path.sample == g.next.path.sample
        && c.next.path.depth == g.next.path.depth
        && close3(c.next.path.throughput, g.next.path.throughput, tol)
        && close(c.next.path.bsdf_pdf, g.next.path.bsdf_pdf, tol)
        && close(c.next.path.eta_scale, g.next.path.eta_scale, tol)
        && close3(c.next.ray.org, g.next.ray.org, tol)
        && close3(c.next.ray.dir, g.next.ray.dir, tol)
        && (c.next.ray.t_max == g.next.ray.t_max)
}

#[test]
fn gpu_shading_and_light_sampling_match_their_cpu_twins_on_random_hits() {
    if !require_adapter("gpu_shading_and_light_sampling_match_their_cpu_twins_on_random_hits") {
        return;
    }
    let dir = scratch("gpu-twin-shading");
    let static_dir = scene(&dir);
    let hits = random_hits(&dir, &static_dir);
    assert!(hits.len() > 10_000, "{} hits", hits.len());
    let bytes: &[u8] = bytemuck::cast_slice(&hits);
    // Tolerance: transcendental functions (sin, cos, tan, atan, pow) differ in the last bits
    // between the CPU's libm and a GPU's; a direction off by 1e-3 changes nothing visible.
    let tol = 2e-3;

    let by_pixel: std::collections::HashMap<u32, &HitItem> =
        hits.iter().map(|h| (h.path.pixel, h)).collect();
    let dot = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let shade = Twin::new(&target_dir(), "pt_shade", &static_dir, 64 << 20).unwrap();
    let (mut total, mut off, mut continued) = (0usize, 0usize, 0usize);
    let (mut refracted, mut delta) = (0usize, 0usize);
    for (&chunk, items) in &shade.queue(bytes) {
        let cpu = shade.cpu(chunk, items);
        let gpu = shade.gpu(chunk, items).unwrap();
        let cr = keyed::<ControlMsg>(&cpu[0], |m| m.next.path.pixel);
        let gr = keyed::<ControlMsg>(&gpu[0], |m| m.next.path.pixel);
        assert_eq!(cr.len(), items.len() / 144);
        assert_eq!(gr.len(), cr.len(), "one result per hit");
        assert_eq!(
            cpu[1], gpu[1],
            "the same hits ask for a light sample, unchanged"
        );
        for (id, c) in &cr {
            total += 1;
            if c.flags & MSG_CONTINUE != 0 {
                continued += 1;
                let h = by_pixel[id];
                let back = dot(h.ray.dir, h.ng) * dot(c.next.ray.dir, h.ng) > 0.0;
                refracted += usize::from(back);
                delta += usize::from(c.next.path.bsdf_pdf == 0.0);
            }
            if !close_msg(c, &gr[id], tol) {
                off += 1;
            }
        }
    }
    assert!(continued > 5_000, "only {continued} continuations compared");
    // The dielectrics and conductors of the twin scene are among them.
    assert!(refracted > 300, "only {refracted} refractions compared");
    assert!(delta > 300, "only {delta} delta-lobe samples compared");
    assert!(
        off as f64 <= 0.002 * total as f64,
        "{off} of {total} shading results differ"
    );

    let lights = Twin::new(&target_dir(), "pt_light_sample", &static_dir, 64 << 20).unwrap();
    let (mut total, mut off, mut shadows, mut towards_the_sun) = (0usize, 0usize, 0usize, 0usize);
    let mut towards_the_sky = 0usize;
    for (&chunk, items) in &lights.queue(bytes) {
        assert_ne!(chunk, NO_STATIC_DATA, "the scene has lights");
        let cpu = lights.cpu(chunk, items);
        let gpu = lights.gpu(chunk, items).unwrap();
        // Shadow rays on port 0, those towards the environment image on port 2.
        let both = |out: &[Vec<u8>]| [&out[0][..], &out[2][..]].concat();
        let cs = keyed::<ShadowItem>(&both(&cpu), |s| s.pixel);
        let gs = keyed::<ShadowItem>(&both(&gpu), |s| s.pixel);
        towards_the_sky += cpu[2].len() / std::mem::size_of::<ShadowItem>();
        let co = keyed::<ControlMsg>(&cpu[1], |m| m.next.path.pixel);
        let go = keyed::<ControlMsg>(&gpu[1], |m| m.next.path.pixel);
        for (id, c) in &cs {
            total += 1;
            shadows += 1;
            towards_the_sun += usize::from(c.ray.t_max > 1000.0);
            let same = gs.get(id).is_some_and(|g| {
                close3(c.ray.org, g.ray.org, tol)
                    && close3(c.ray.dir, g.ray.dir, tol)
                    && close(c.ray.t_max, g.ray.t_max, tol)
                    && close3(c.contribution, g.contribution, tol)
                    && (c.pixel, c.sample, c.depth, c.flags)
                        == (g.pixel, g.sample, g.depth, g.flags)
            });
            off += usize::from(!same);
        }
        for (id, c) in &co {
            total += 1;
            let same = go
                .get(id)
                .is_some_and(|g| bytemuck::bytes_of(c) == bytemuck::bytes_of(g));
            off += usize::from(!same);
        }
    }
    assert!(shadows > 5_000, "only {shadows} shadow rays compared");
    // The twin scene's distant light's shadow rays reach past its bounds (diagonal < 1000).
    assert!(
        towards_the_sun > 500,
        "only {towards_the_sun} shadow rays to the sun"
    );
    assert!(
        towards_the_sky > 500,
        "only {towards_the_sky} shadow rays to the environment image"
    );
    assert!(
        off as f64 <= 0.002 * total as f64,
        "{off} of {total} light samples differ"
    );
}
