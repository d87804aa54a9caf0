//! Golden images: the pixels of three scenes, hashed, against hashes recorded from an earlier
//! build. A restructuring of the code (crates, stages, files) must leave every image bit for
//! bit as it was; a change that means to change images updates these hashes in the same
//! commit and says why.
//!
//! The scenes are the bundled Cornell box (one chunk), a generated scene of many bunnies cut
//! into several geometry chunks, and a scene with a glossy bunny and a textured model (several
//! geometry chunks and texture tiles). Each renders with the kernel pipeline on one thread,
//! on two threads with a cache of one chunk, with the in-core engine, and with the GPU stages
//! on one GPU. The CPU images are one image (the engines agree bit for bit); the GPU image
//! differs from it by float rounding, and is recorded for Mesa's lavapipe, the adapter CI has.
//!
//! Builds target the CPU that builds them (`.cargo/config.toml`), and one triangle test fuses
//! its multiply-adds where the CPU has FMA, so the CPU hashes come in two sets.

use outcore_tests::compare::read_exr;
use outcore_tests::scenes::{chunks_of_kind, largest_chunk_mb, mixed_scene, outcore_ok};
use outcore_tests::scratch;
use outcore_tests::twin::require_adapter;
use std::path::{Path, PathBuf};

/// Recorded hashes of one scene: the CPU image with and without FMA, and the lavapipe image.
struct Golden {
    cpu_fma: u64,
    cpu_no_fma: u64,
    gpu_lavapipe: u64,
}

impl Golden {
    fn cpu(&self) -> u64 {
        if cfg!(target_feature = "fma") {
            self.cpu_fma
        } else {
            self.cpu_no_fma
        }
    }
}

const CORNELL: Golden = Golden {
    cpu_fma: 0x857208ccc6ce8efd,
    cpu_no_fma: 0xd27e01bd5f18a373,
    gpu_lavapipe: 0x780f581f6c8b2323,
};
const GENERATED: Golden = Golden {
    cpu_fma: 0xca3c2fa86885280e,
    cpu_no_fma: 0xde7d51866180253f,
    gpu_lavapipe: 0x4f96350a23d32eca,
};
const TEXTURED: Golden = Golden {
    cpu_fma: 0xdace142a9296a9a7,
    cpu_no_fma: 0xdace142a9296a9a7,
    gpu_lavapipe: 0xc2331f48ce4b6e92,
};

/// FNV-1a over the bits of every pixel value, row-major RGB.
fn pixel_hash(exr: &Path) -> u64 {
    let image = read_exr(exr).unwrap();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in &image.data {
        for b in v.to_bits().to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// Renders `scene` (None: the bundled Cornell box) into `dir/name.exr` and hashes it.
fn render(dir: &Path, scene: Option<&Path>, name: &str, spp: u32, extra: &[&str]) -> u64 {
    let exr = dir.join(format!("{name}.exr"));
    let spp = spp.to_string();
    let mut args = vec!["render"];
    if let Some(s) = scene {
        args.push(s.to_str().unwrap());
    }
    // The independent sampler the hashes were recorded with: the default sampler's images
    // are held to these stages' bits by the thread, cache and engine tests instead.
    args.extend_from_slice(&[
        "--spp",
        &spp,
        "--seed",
        "7",
        "--sampler",
        "independent",
        "--out",
        exr.to_str().unwrap(),
    ]);
    args.extend_from_slice(extra);
    outcore_ok(&args);
    pixel_hash(&exr)
}

/// Every CPU configuration gives the recorded CPU image.
fn assert_cpu_golden(dir: &Path, scene: Option<&Path>, spp: u32, golden: &Golden, what: &str) {
    let mut runs = vec![
        ("t1", vec!["--threads", "1", "--gpus", "0"]),
        ("incore", vec!["--threads", "2", "--engine", "incore"]),
    ];
    let one_chunk;
    if let Some(s) = scene {
        one_chunk = largest_chunk_mb(s);
        runs.push((
            "t2-one-chunk",
            vec![
                "--threads",
                "2",
                "--gpus",
                "0",
                "--ram-cache-mb",
                &one_chunk,
            ],
        ));
    } else {
        runs.push(("t2", vec!["--threads", "2", "--gpus", "0"]));
    }
    for (name, extra) in runs {
        let got = render(dir, scene, name, spp, &extra);
        assert_eq!(
            got,
            golden.cpu(),
            "{what}, {name} {extra:?}: pixel hash {got:#018x}, recorded {:#018x}",
            golden.cpu()
        );
    }
}

/// The GPU stages (both tracing kernels, shading, light sampling) on one GPU only, so which
/// processor runs an item does not depend on timing.
fn assert_gpu_golden(dir: &Path, scene: Option<&Path>, spp: u32, golden: &Golden, what: &str) {
    let mut extra = vec!["--threads", "2", "--gpus", "1"];
    let pins: Vec<String> = ["ray_trace", "shadow_trace", "shade", "light_sample"]
        .iter()
        .map(|k| format!("kernels.{k}.processors=gpu"))
        .collect();
    for p in &pins {
        extra.extend_from_slice(&["--set", p]);
    }
    let name = format!("gpu-{}", what.replace(' ', "-"));
    let got = render(dir, scene, &name, spp, &extra);
    assert_eq!(
        got, golden.gpu_lavapipe,
        "{what} on one GPU: pixel hash {got:#018x}, recorded {:#018x} (on lavapipe)",
        golden.gpu_lavapipe
    );
}

fn generated_scene(dir: &Path) -> PathBuf {
    let json = dir.join("generated.json");
    outcore_ok(&[
        "generate",
        "--triangles",
        "200000",
        "--out",
        json.to_str().unwrap(),
    ]);
    // A smaller frame than the generator's, so the test stays short.
    let mut scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    scene["camera"]["width"] = 128.into();
    scene["camera"]["height"] = 96.into();
    std::fs::write(&json, scene.to_string()).unwrap();
    let out = dir.join("generated-static");
    outcore_ok(&[
        "preprocess",
        json.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--chunk-mb",
        "1",
    ]);
    let geometry = chunks_of_kind(&out, pt_common::KIND_GEOMETRY);
    assert!(
        geometry >= 4,
        "the generated scene has {geometry} geometry chunks"
    );
    out
}

#[test]
fn the_cornell_box_renders_its_recorded_image() {
    let dir = scratch("golden-cornell");
    assert_cpu_golden(&dir, None, 2, &CORNELL, "Cornell box");
}

#[test]
fn a_generated_multi_chunk_scene_renders_its_recorded_image() {
    let dir = scratch("golden-generated");
    let scene = generated_scene(&dir);
    assert_cpu_golden(&dir, Some(&scene), 2, &GENERATED, "generated scene");
}

#[test]
fn a_textured_scene_renders_its_recorded_image() {
    let dir = scratch("golden-textured");
    let scene = mixed_scene(&dir);
    assert_cpu_golden(&dir, Some(&scene), 4, &TEXTURED, "textured scene");
}

#[test]
fn the_three_scenes_render_their_recorded_gpu_images() {
    if !require_adapter("the_three_scenes_render_their_recorded_gpu_images") {
        return;
    }
    let dir = scratch("golden-gpu");
    assert_gpu_golden(&dir, None, 2, &CORNELL, "Cornell box");
    let generated = generated_scene(&dir);
    assert_gpu_golden(&dir, Some(&generated), 2, &GENERATED, "generated scene");
    let textured = mixed_scene(&dir);
    assert_gpu_golden(&dir, Some(&textured), 4, &TEXTURED, "textured scene");
}
