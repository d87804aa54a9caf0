//! Checkpoint and resume: a render killed at a random moment and resumed ends bit-identical
//! to an uninterrupted one; SIGINT saves a checkpoint and the image so far and exits
//! cleanly; a checkpoint of other settings is refused.

use outcore_tests::scenes::{samples_done, small_cornell};
use outcore_tests::{outcore, outcore_bin, scratch};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Samples per pixel of the renders the kill test compares.
const SPP: &str = "48";

fn render_args<'a>(scene: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    render_args_spp(scene, out, SPP, extra)
}

fn render_args_spp<'a>(
    scene: &'a str,
    out: &'a str,
    spp: &'a str,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut a = vec![
        "render",
        scene,
        "--spp",
        spp,
        "--seed",
        "5",
        "--threads",
        "2",
        "--out",
        out,
        "--force",
    ];
    a.extend_from_slice(extra);
    a
}

fn spawn(args: &[&str]) -> std::process::Child {
    Command::new(outcore_bin())
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits until `path` exists (a first checkpoint was written), then a little more.
fn wait_for(path: &Path, extra: Duration) {
    let start = Instant::now();
    while !path.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no checkpoint appeared"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(extra);
}

#[test]
fn killed_and_resumed_renders_equal_uninterrupted_ones() {
    let dir = scratch("checkpoint-kill");
    let scene = small_cornell(&dir);
    let s = scene.to_str().unwrap();
    let full = dir.join("full.exr");
    let r = outcore(&render_args(s, full.to_str().unwrap(), &[]));
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // A pseudo-random moment after the first checkpoint, from the clock.
    let mut jitter_ms =
        (Instant::now().elapsed().subsec_nanos() as u64 ^ std::process::id() as u64) % 150;
    let (ck, part, resumed) = (
        dir.join("ck.bin"),
        dir.join("part.exr"),
        dir.join("resumed.exr"),
    );
    let done = loop {
        let _ = std::fs::remove_file(&ck);
        let mut child = spawn(&render_args(
            s,
            part.to_str().unwrap(),
            &[
                "--checkpoint",
                ck.to_str().unwrap(),
                "--checkpoint-every",
                "0",
            ],
        ));
        wait_for(&ck, Duration::from_millis(jitter_ms));
        child.kill().unwrap(); // SIGKILL: no chance to save anything more.
        child.wait().unwrap();
        let done = samples_done(&ck);
        // The whole render can take less than the moment chosen: then kill sooner.
        if done < 48 || jitter_ms == 0 {
            break done;
        }
        jitter_ms /= 4;
    };
    assert!(
        done < 48,
        "the render was killed before it finished ({done} samples done)"
    );
    let r = outcore(&render_args(
        s,
        resumed.to_str().unwrap(),
        &["--resume", ck.to_str().unwrap()],
    ));
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(
        std::fs::read(&full).unwrap() == std::fs::read(&resumed).unwrap(),
        "resumed EXR differs from the uninterrupted one"
    );
    // Other settings are refused.
    let r = outcore(&[
        "render",
        s,
        "--spp",
        "40",
        "--seed",
        "5",
        "--out",
        dir.join("x.exr").to_str().unwrap(),
        "--resume",
        ck.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(1), "{err}");
    assert!(
        err.contains("ck.bin") && err.contains("made with --spp 48") && err.contains("--spp 40"),
        "{err}"
    );
}

/// What README says: an interrupted render is continued by `outcore render --resume F`
/// alone, or by the same command with `--resume F` added (no --force: its image so far is
/// the render's own), bit for bit the uninterrupted image either way.
#[test]
fn resume_alone_or_the_same_command_finishes_an_interrupted_render() {
    let dir = scratch("checkpoint-resume-alone");
    let scene = small_cornell(&dir);
    let s = scene.to_str().unwrap();
    let full = dir.join("full.exr");
    let r = outcore(&render_args(s, full.to_str().unwrap(), &[]));
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (ck, part) = (dir.join("ck.bin"), dir.join("part.exr"));
    let (ck_s, part_s) = (ck.to_str().unwrap(), part.to_str().unwrap());
    let command = [
        "render",
        s,
        "--spp",
        SPP,
        "--seed",
        "5",
        "--threads",
        "2",
        "--out",
        part_s,
        "--checkpoint",
        ck_s,
        "--checkpoint-every",
        "0",
    ];
    let child = spawn(&command);
    wait_for(&ck, Duration::from_millis(10));
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    // (A fast machine may finish before the signal: resuming a whole render is then a copy.)
    if out.status.code() == Some(130) {
        assert!(
            err.contains(&format!("continue with `outcore render --resume {ck_s}`")),
            "{err}"
        );
    } else {
        assert!(out.status.success(), "{err}");
    }
    let alone = dir.join("alone.bin");
    std::fs::copy(&ck, &alone).unwrap();

    // From another directory, with nothing but the checkpoint.
    let r = Command::new(outcore_bin())
        .args(["render", "--resume", alone.to_str().unwrap()])
        .current_dir(std::env::temp_dir())
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(
        std::fs::read(&full).unwrap() == std::fs::read(&part).unwrap(),
        "--resume alone gave another image"
    );

    let mut again = command.to_vec();
    again.extend(["--resume", ck_s]);
    let r = outcore(&again);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(
        std::fs::read(&full).unwrap() == std::fs::read(&part).unwrap(),
        "the same command with --resume gave another image"
    );

    // Flags given must agree with the checkpoint's; an output it does not own is refused.
    for (flag, value, made) in [
        ("--seed", "6", "--seed 5"),
        ("--max-depth", "3", ""),
        ("--sampler", "independent", "--sampler sobol"),
    ] {
        let r = outcore(&["render", "--resume", ck_s, flag, value]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{flag}: {err}");
        assert!(err.contains(made) && err.contains(ck_s), "{flag}: {err}");
    }
    let r = outcore(&["render", "--resume", ck_s, "--out", full.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("already exists"), "{err}");
}

#[test]
fn sigint_saves_a_checkpoint_and_the_image_so_far() {
    let dir = scratch("checkpoint-sigint");
    let scene = small_cornell(&dir);
    let s = scene.to_str().unwrap();
    let (ck, part) = (dir.join("ck.bin"), dir.join("part.exr"));
    // Far more samples than the test waits for, so the signal always comes mid-render
    // however fast the machine is.
    let child = spawn(&render_args_spp(
        s,
        part.to_str().unwrap(),
        "10000",
        &[
            "--checkpoint",
            ck.to_str().unwrap(),
            "--checkpoint-every",
            "0",
        ],
    ));
    wait_for(&ck, Duration::from_millis(20));
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(
        err.contains("interrupted: the image holds the") && err.contains("--resume"),
        "{err}"
    );
    assert!(part.is_file() && ck.is_file());
    let done = samples_done(&ck);
    assert!(
        err.contains(&format!("holds the {done} of 10000 samples")),
        "{err}"
    );
}

#[test]
fn a_checkpoint_that_cannot_be_written_loses_no_image() {
    let dir = scratch("checkpoint-unwritable");
    let scene = small_cornell(&dir);
    let image = dir.join("image.exr");
    // Set past the front end's checks, as a pipeline file could: the directory is missing
    // when the checkpoints are written, as if it had gone during the render.
    let gone = dir.join("gone").join("ck.bin");
    let set = format!(
        "kernels.control.config.checkpoint={:?}",
        gone.to_str().unwrap()
    );
    let out = outcore(&render_args_spp(
        scene.to_str().unwrap(),
        image.to_str().unwrap(),
        "4",
        &[
            "--set",
            &set,
            "--set",
            "kernels.control.config.checkpoint_every=0",
        ],
    ));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("cannot write checkpoint") && err.contains("are written"),
        "{err}"
    );
    let written = outcore_tests::compare::read_exr(&image).unwrap();
    assert!(
        written.data.iter().any(|&v| v > 0.0),
        "the image is rendered"
    );
}
