//! `outcore render --mpi` under `mpirun` on this machine gives the same EXR, bit for bit, as
//! one process at the same total spp. Needs OpenMPI (or MPICH); in CI (CI=true) a missing MPI
//! is a failure, elsewhere the test says it did not run.

use outcore_tests::scenes::{samples_done, small_cornell};
use outcore_tests::{build_into, outcore, scratch, target_dir};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn mpirun() -> Option<PathBuf> {
    let out = Command::new("sh")
        .args(["-c", "command -v mpirun"])
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
}

/// Builds `outcore` with the `mpi` feature into its own target directory.
fn mpi_outcore() -> PathBuf {
    build_into("mpi", &["-p", "outcore-cli", "--features", "mpi"]).join("outcore")
}

/// `mpirun`, or `None` outside CI where it is missing (in CI that is a failure).
fn require_mpirun() -> Option<PathBuf> {
    let found = mpirun();
    if found.is_none() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI must install MPI (mpirun not found)"
        );
        eprintln!(
            "mpirun not found: the MPI test did not run (install openmpi-bin and libopenmpi-dev)"
        );
    }
    found
}

/// `mpirun -np ranks bin` on this machine alone, with the plugins and a cache of its own.
fn mpirun_on(mpirun: &Path, bin: &Path, ranks: &str) -> Command {
    let mut c = Command::new(mpirun);
    c.args(["--allow-run-as-root", "--oversubscribe"])
        .args(["--mca", "pml", "ob1", "--mca", "btl", "self,vader"])
        .args(["--mca", "oob_tcp_if_include", "lo", "-np", ranks])
        .arg(bin)
        .env("OUTCORE_PLUGIN_PATH", target_dir())
        .env(
            "OUTCORE_CACHE",
            std::env::temp_dir().join(format!("outcore-test-cache-{}", std::process::id())),
        );
    c
}

#[test]
fn mpi_render_equals_a_single_process_render() {
    let Some(mpirun) = require_mpirun() else {
        return;
    };
    let bin = mpi_outcore();
    let dir = scratch("mpi");
    let single = dir.join("single.exr");
    let r = outcore(&[
        "render",
        "--spp",
        "6",
        "--seed",
        "9",
        "--out",
        single.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for ranks in ["2", "3"] {
        let exr = dir.join(format!("mpi-{ranks}.exr"));
        let out = mpirun_on(&mpirun, &bin, ranks)
            .args([
                "render",
                "--mpi",
                "--spp",
                "6",
                "--seed",
                "9",
                "--out",
                exr.to_str().unwrap(),
            ])
            .arg("--stats")
            .arg(dir.join(format!("stats-{ranks}.json")))
            .output()
            .unwrap();
        let log = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "mpirun -np {ranks}: {log}");
        assert!(log.contains(&format!("over {ranks} MPI ranks")), "{log}");
        assert!(
            std::fs::read(&single).unwrap() == std::fs::read(&exr).unwrap(),
            "-np {ranks}: EXR differs from one process's"
        );
        let stats: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(format!("stats-{ranks}.json"))).unwrap(),
        )
        .unwrap();
        let per_rank: Vec<u64> = stats["samples_per_rank"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(per_rank.iter().sum::<u64>(), 6, "{per_rank:?}");
        assert!(per_rank[0] > 0, "rank 0 renders too: {per_rank:?}");
        assert_eq!(
            stats["ranks"].as_array().unwrap().len(),
            per_rank.len(),
            "one statistics document per rank"
        );
        assert!(stats["rays"].as_u64().unwrap() > 0);
    }
    // A single rank (MPI's singleton start, without mpirun) renders it all alone.
    let alone = dir.join("alone.exr");
    let out = Command::new(&bin)
        .args(["render", "--mpi", "--spp", "6", "--seed", "9", "--out"])
        .arg(&alone)
        .env("OUTCORE_PLUGIN_PATH", target_dir())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(std::fs::read(&single).unwrap() == std::fs::read(&alone).unwrap());
}

/// The processes below `pid`, from /proc.
fn descendants(pid: u32) -> Vec<u32> {
    let parent_of = |p: u32| -> Option<u32> {
        let stat = std::fs::read_to_string(format!("/proc/{p}/stat")).ok()?;
        // After the command name in parentheses: state, then the parent's pid.
        stat.rsplit_once(')')?
            .1
            .split_whitespace()
            .nth(1)?
            .parse()
            .ok()
    };
    let all: Vec<u32> = std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
        .collect();
    let mut found = vec![pid];
    let mut i = 0;
    while i < found.len() {
        let p = found[i];
        found.extend(all.iter().copied().filter(|&c| parent_of(c) == Some(p)));
        i += 1;
    }
    found.remove(0);
    found
}

/// A cluster job pre-empted mid-render (SIGKILL, after a checkpoint) and resumed, under MPI
/// or by one process, gives the uninterrupted image bit for bit.
#[test]
fn a_killed_mpi_render_resumes_bit_for_bit() {
    let Some(mpirun) = require_mpirun() else {
        return;
    };
    let bin = mpi_outcore();
    let dir = scratch("mpi-checkpoint");
    let scene = small_cornell(&dir);
    let s = scene.to_str().unwrap();
    let full = dir.join("full.exr");
    let r = outcore(&[
        "render",
        s,
        "--spp",
        "48",
        "--seed",
        "5",
        "--out",
        full.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let (ck, part) = (dir.join("ck.bin"), dir.join("part.exr"));
    let mut jitter_ms = 40;
    let completed = loop {
        let _ = std::fs::remove_file(&ck);
        let mut job = mpirun_on(&mpirun, &bin, "2");
        job.args([
            "render",
            s,
            "--mpi",
            "--spp",
            "48",
            "--seed",
            "5",
            "--threads",
            "1",
        ])
        .arg("--out")
        .arg(&part)
        .args(["--force", "--checkpoint-every", "0", "--checkpoint"])
        .arg(&ck)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
        let mut child = job.spawn().unwrap();
        let start = Instant::now();
        while !ck.exists() {
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "no checkpoint appeared"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_millis(jitter_ms));
        // The whole job at once, as a scheduler pre-empts it: mpirun and every rank (each
        // in a process group of its own), and nothing runs on before the resume.
        let job = descendants(child.id());
        for &pid in std::iter::once(&child.id()).chain(&job) {
            // SAFETY: a plain system call; the pids are this test's own children.
            unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        }
        let _ = child.wait();
        let start = Instant::now();
        while job
            .iter()
            .any(|pid| Path::new(&format!("/proc/{pid}")).exists())
        {
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "the ranks outlived SIGKILL"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let n = samples_done(&ck);
        if n < 48 || jitter_ms == 0 {
            break n;
        }
        jitter_ms /= 4;
    };
    assert!(
        completed < 48,
        "the job was killed before it finished ({completed} done)"
    );
    let copy = dir.join("ck-copy.bin");
    std::fs::copy(&ck, &copy).unwrap();

    let out = mpirun_on(&mpirun, &bin, "2")
        .args(["render", "--mpi", "--threads", "1", "--resume"])
        .arg(&ck)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        std::fs::read(&full).unwrap() == std::fs::read(&part).unwrap(),
        "the MPI render resumed under MPI differs from the uninterrupted one"
    );
    let out = outcore(&["render", "--resume", copy.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        std::fs::read(&full).unwrap() == std::fs::read(&part).unwrap(),
        "the MPI render resumed by one process differs from the uninterrupted one"
    );
}
