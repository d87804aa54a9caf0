//! Helpers for the integration tests: where the built binaries and plugins are, scratch
//! directories, and running the `outcore` command.
//!
//! `cargo test` builds test harnesses but not `cdylib` artifacts or the binaries of other
//! packages, so the first call to [`target_dir`] in a test process runs `cargo build
//! --workspace` for the profile the tests were built with: the plugins and the `outcore`
//! binary the tests load are always those of the tree under test. It runs with the same
//! profile, target directory and flags (the environment's `RUSTFLAGS` and
//! `.cargo/config.toml` reach both), so after `cargo test` has built the workspace it only
//! checks that everything is fresh.

pub mod agreement;
pub mod compare;
pub mod scenes;
pub mod twin;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Once;

/// The cargo target profile directory holding `outcore` and the plugin libraries, built and
/// up to date.
pub fn target_dir() -> PathBuf {
    // Test executables live in target/<profile>/deps.
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .to_owned();
    static BUILD: Once = Once::new();
    BUILD.call_once(|| build_workspace(&dir));
    dir
}

fn build_workspace(profile_dir: &Path) {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let profile = match profile_dir.file_name().and_then(|n| n.to_str()) {
        Some("debug") => "dev".to_owned(),
        Some(other) => other.to_owned(),
        None => panic!("unexpected target directory {}", profile_dir.display()),
    };
    let status = Command::new(cargo)
        .args(["build", "--workspace", "--quiet", "--profile", &profile])
        .current_dir(workspace_root())
        .status()
        .expect("run cargo build for the plugins");
    assert!(
        status.success(),
        "cargo build --workspace --profile {profile} failed"
    );
}

/// Runs `cargo build` with `args` (packages, features, `--manifest-path`) for the profile
/// these tests were built with, into the target directory `target/<name>` of its own, so
/// that what it builds never replaces what the other tests run; returns the profile's output
/// directory there (where the binaries and plugins are).
pub fn build_into(name: &str, args: &[&str]) -> PathBuf {
    let profile_dir = target_dir();
    let profile = profile_dir
        .file_name()
        .and_then(|n| n.to_str())
        .expect("target/<profile>")
        .to_owned();
    let cargo_profile = if profile == "debug" { "dev" } else { &profile };
    let target = profile_dir.parent().expect("target").join(name);
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = Command::new(cargo)
        .args(["build", "--quiet", "--profile", cargo_profile])
        .args(args)
        .arg("--target-dir")
        .arg(&target)
        .current_dir(workspace_root())
        .status()
        .expect("run cargo build");
    assert!(
        status.success(),
        "cargo build {args:?} into target/{name} failed"
    );
    target.join(profile)
}

/// Path of the `outcore` binary.
pub fn outcore_bin() -> PathBuf {
    let p = target_dir().join(format!("outcore{}", std::env::consts::EXE_SUFFIX));
    assert!(p.is_file(), "{} was not built", p.display());
    p
}

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_owned()
}

/// A scratch directory: removed when the test that made it passes, kept for a look when it
/// fails (dropped while panicking). It dereferences to its path.
#[derive(Debug)]
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh, empty scratch directory unique to `name` and this process (see [`Scratch`]).
pub fn scratch(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("outcore-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create scratch dir");
    Scratch(d)
}

/// Runs `outcore` with `args`, with plugins found next to the binary and scene caches in a
/// directory private to this test process.
pub fn outcore(args: &[&str]) -> Output {
    outcore_with_cache(
        &std::env::temp_dir().join(format!("outcore-test-cache-{}", std::process::id())),
        args,
    )
}

/// Runs `outcore` with `args` and its scene cache (`OUTCORE_CACHE`) in `cache`.
pub fn outcore_with_cache(cache: &Path, args: &[&str]) -> Output {
    Command::new(outcore_bin())
        .args(args)
        .env("RUST_LOG", "warn")
        .env("OUTCORE_CACHE", cache)
        .output()
        .expect("run outcore")
}

/// Writes `json` to `dir/name` and returns the path.
pub fn write_json(dir: &Path, name: &str, json: &serde_json::Value) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, serde_json::to_string_pretty(json).unwrap()).unwrap();
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scratch_directory_is_removed_when_its_test_passes() {
        let dir = scratch("removed");
        std::fs::write(dir.join("file"), b"x").unwrap();
        let path = dir.to_path_buf();
        assert!(path.join("file").is_file());
        drop(dir);
        assert!(!path.exists());
    }
}
