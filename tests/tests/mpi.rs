//! `outcore render --mpi` under `mpirun` on this machine gives the same EXR, bit for bit, as
//! one process at the same total spp. Needs OpenMPI (or MPICH); in CI (CI=true) a missing MPI
//! is a failure, elsewhere the test says it did not run.

use outcore_tests::{build_into, outcore, scratch, target_dir};
use std::path::PathBuf;
use std::process::Command;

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

#[test]
fn mpi_render_equals_a_single_process_render() {
    let Some(mpirun) = mpirun() else {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI must install MPI (mpirun not found)"
        );
        eprintln!(
            "mpirun not found: the MPI test did not run (install openmpi-bin and libopenmpi-dev)"
        );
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
        let out = Command::new(&mpirun)
            .args([
                "--allow-run-as-root",
                "--oversubscribe",
                "--mca",
                "pml",
                "ob1",
                "--mca",
                "btl",
                "self,vader",
            ])
            .args(["--mca", "oob_tcp_if_include", "lo", "-np", ranks])
            .arg(&bin)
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
            .env("OUTCORE_PLUGIN_PATH", target_dir())
            .env(
                "OUTCORE_CACHE",
                std::env::temp_dir().join(format!("outcore-test-cache-{}", std::process::id())),
            )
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
        assert_eq!(per_rank[0], 0, "rank 0 coordinates");
        assert_eq!(
            stats["ranks"].as_array().unwrap().len(),
            per_rank.len() - 1,
            "one statistics document per worker"
        );
        assert!(stats["rays"].as_u64().unwrap() > 0);
    }
    // Without enough ranks it refuses clearly.
    let out = Command::new(&bin)
        .args([
            "render",
            "--mpi",
            "--spp",
            "1",
            "--out",
            dir.join("x.exr").to_str().unwrap(),
        ])
        .env("OUTCORE_PLUGIN_PATH", target_dir())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least two ranks"));
}
