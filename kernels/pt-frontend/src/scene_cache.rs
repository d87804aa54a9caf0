//! The preprocessed-scene cache behind `outcore render SCENE.json`: where it lives, the key
//! of a scene (a fingerprint of the files preprocessing reads), and its upkeep.
//!
//! Layout under `<root>/scenes/`: one directory `<stem>-<key>` per preprocessed version of a
//! scene, and beside it `<stem>-<key>.lock`, which holds the scene file's canonical path. A
//! render holds a shared lock on the `.lock` file of the version it reads for as long as it
//! runs. When a render finds or builds a version, it removes the other versions of the same
//! scene file that no render holds (an exclusive lock taken without waiting), so editing a
//! scene does not leave a copy of its chunks behind per edit. Versions written before the
//! `.lock` files existed are left alone.

use std::fs::File;
use std::path::{Path, PathBuf};

fn cache_root() -> PathBuf {
    if let Some(d) = std::env::var_os("OUTCORE_CACHE") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(d).join("outcore");
    }
    match std::env::var_os("HOME") {
        Some(h) => PathBuf::from(h).join(".cache/outcore"),
        None => std::env::temp_dir().join("outcore-cache"),
    }
}

pub(crate) fn fnv(bytes: &[u8], mut h: u64) -> u64 {
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}

/// A fingerprint of a scene input: a JSON scene's bytes, plus the name, size and
/// modification time of each file preprocessing reads (the models and the environment
/// image, the MTL files next to them, the textures those MTL files name; beside a glTF model, its buffers and images; for
/// a pbrt-v4 file, the files it includes and names, as [`pbrt_references`] remembers them). Only those: a render that writes its image or
/// statistics next to the scene must find its cache again.
fn fingerprint(input: &Path) -> Result<u64, String> {
    let mut h = fnv(env!("CARGO_PKG_VERSION").as_bytes(), 0xcbf2_9ce4_8422_2325);
    h = fnv(&outcore_preprocess::OUTPUT_REVISION.to_le_bytes(), h);
    h = fnv(&outcore_preprocess::SCENE_FORMAT.to_le_bytes(), h);
    let base = input.parent().unwrap_or(Path::new(""));
    let models = if input.extension().and_then(|e| e.to_str()) == Some("json") {
        let bytes =
            std::fs::read(input).map_err(|e| format!("{}: cannot read: {e}", input.display()))?;
        h = fnv(&bytes, h);
        match outcore_preprocess::scene_file::SceneFile::read(input) {
            Ok(scene) => scene.input_paths(base),
            // Preprocessing reports the problem with the file.
            Err(_) => Vec::new(),
        }
    } else if outcore_preprocess::pbrt::is_pbrt(input) {
        let mut files = vec![input.to_owned()];
        files.extend(pbrt_references(input));
        files
    } else {
        vec![input.to_owned()]
    };
    let mut dirs: Vec<PathBuf> = models
        .iter()
        .map(|m| m.parent().unwrap_or(Path::new(".")).to_owned())
        .collect();
    dirs.sort();
    dirs.dedup();
    let gltf_dirs: Vec<PathBuf> = models
        .iter()
        .filter(|m| {
            outcore_preprocess::model::ModelFormat::of(m)
                == Some(outcore_preprocess::model::ModelFormat::Gltf)
        })
        .map(|m| m.parent().unwrap_or(Path::new(".")).to_owned())
        .collect();
    let mut files = models;
    for d in dirs {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        let entries: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
        if gltf_dirs.contains(&d) {
            // A glTF model's buffers and images: whatever of those kinds lies beside it.
            let mut beside: Vec<PathBuf> = entries
                .iter()
                .filter(|p| {
                    p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                        ["bin", "png", "jpg", "jpeg"]
                            .iter()
                            .any(|k| e.eq_ignore_ascii_case(k))
                    })
                })
                .cloned()
                .collect();
            beside.sort();
            files.extend(beside);
        }
        let mut mtls: Vec<PathBuf> = entries
            .into_iter()
            .filter(|p| {
                p.extension()
                    .and_then(|e| e.to_str())
                    .is_some_and(|e| e.eq_ignore_ascii_case("mtl"))
            })
            .collect();
        mtls.sort();
        for mtl in mtls {
            let text = std::fs::read_to_string(&mtl).unwrap_or_default();
            let textures = text.lines().filter_map(|l| {
                let rest = l.trim_start().strip_prefix("map_Kd")?;
                rest.split_whitespace().last().map(|t| d.join(t))
            });
            let textures: Vec<PathBuf> = textures.collect();
            files.push(mtl);
            files.extend(textures);
        }
    }
    for f in files {
        // The name, not the path: the same scene reached from another directory is the same.
        let name = f.file_name().unwrap_or_default().to_string_lossy();
        h = fnv(name.as_bytes(), h);
        let Ok(m) = std::fs::metadata(&f) else {
            h = fnv(b"missing", h);
            continue;
        };
        let mtime = m
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        h = fnv(&m.len().to_le_bytes(), h);
        h = fnv(&mtime.to_le_bytes(), h);
    }
    Ok(h)
}

/// The size and modification time of `path` as one line's worth (`None`: it cannot be read).
fn stamp(path: &Path) -> Option<String> {
    let m = std::fs::metadata(path).ok()?;
    let mtime = m
        .modified()
        .ok()?
        .duration_since(std::time::UNIX_EPOCH)
        .ok()?
        .as_nanos();
    Some(format!("{} {mtime}", m.len()))
}

/// The files the pbrt-v4 scene `input` may read ([`outcore_preprocess::pbrt::referenced_files`]),
/// remembered in the cache: a scan reads every byte of the scene, and a scene of gigabytes
/// would be read again by every render. The list is kept with the size and modification
/// time of the scene file and of every file on it, and is used only while all of those are
/// unchanged (an edited file may name other files); otherwise the scan runs again.
fn pbrt_references(input: &Path) -> Vec<PathBuf> {
    let key = fnv(input.to_string_lossy().as_bytes(), 0xcbf2_9ce4_8422_2325);
    let list = cache_root()
        .join("scenes")
        .join(format!(".pbrt-references-{key:016x}"));
    let remembered = std::fs::read_to_string(&list).ok().and_then(|text| {
        let mut lines = text.lines();
        let (head, main) = lines.next()?.split_once('\t')?;
        if Path::new(main) != input || stamp(input).as_deref() != Some(head) {
            return None;
        }
        lines
            .map(|l| {
                let (stamped, file) = l.split_once('\t')?;
                let file = PathBuf::from(file);
                // A file that did not exist must still not; one that did, be the same.
                (stamp(&file).as_deref().unwrap_or("missing") == stamped).then_some(file)
            })
            .collect::<Option<Vec<PathBuf>>>()
    });
    if let Some(files) = remembered {
        return files;
    }
    let files = outcore_preprocess::pbrt::referenced_files(input);
    let mut text = format!(
        "{}\t{}\n",
        stamp(input).unwrap_or_default(),
        input.display()
    );
    for f in &files {
        let stamped = stamp(f).unwrap_or_else(|| "missing".into());
        text += &format!("{stamped}\t{}\n", f.display());
    }
    // Best effort, whole or not at all: without the list the next render scans again.
    let partial = list.with_extension(format!("partial-{}", std::process::id()));
    if std::fs::create_dir_all(list.parent().unwrap_or(Path::new(".")))
        .and_then(|()| std::fs::write(&partial, text))
        .and_then(|()| std::fs::rename(&partial, &list))
        .is_err()
    {
        let _ = std::fs::remove_file(&partial);
    }
    files
}

/// A scene's preprocessed directory, held in use (so no other render evicts it) while this
/// value lives.
pub struct CachedScene {
    /// The static-data directory.
    pub dir: PathBuf,
    /// The shared lock on the version's `.lock` file; `None` for a directory the user gave.
    _in_use: Option<File>,
}

/// The static-data directory for the scene argument, preprocessing into the cache if needed.
/// `strict`: refuse a pbrt-v4 scene with anything outcore would render otherwise than pbrt
/// (a separate cache entry, since what it accepts is the same scene).
pub fn resolve(scene: Option<&Path>, strict: bool) -> Result<CachedScene, String> {
    let input = match scene {
        Some(p) if p.join("manifest.json").is_file() => {
            return Ok(CachedScene {
                dir: p.to_owned(),
                _in_use: None,
            })
        }
        Some(p) if p.is_dir() => {
            return Err(format!(
                "{}: a directory without manifest.json is not a preprocessed scene",
                p.display()
            ))
        }
        Some(p) => p.to_owned(),
        None => {
            let dir = cache_root().join("bundled-cornell");
            let scene = dir.join("cornell.json");
            let fresh = std::fs::read_to_string(dir.join("cornell.obj"))
                .ok()
                .as_deref()
                == Some(outcore_preprocess::assets::CORNELL_OBJ);
            if !fresh || !scene.is_file() {
                outcore_preprocess::assets::write_cornell(&dir)
                    .map_err(|e| format!("{}: {e}", dir.display()))?;
            }
            scene
        }
    };
    if !input.is_file() {
        return Err(format!(
            "{}: no such scene file or preprocessed scene directory",
            input.display()
        ));
    }
    let mut key = fingerprint(&input)?;
    if strict {
        key = fnv(b"strict", key);
    }
    let source = input
        .canonicalize()
        .map_err(|e| format!("{}: {e}", input.display()))?;
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let scenes = cache_root().join("scenes");
    let out = scenes.join(format!("{stem}-{key:016x}"));
    let in_use = hold(&out, &source)?;
    if !out.join("manifest.json").is_file() {
        eprintln!("preprocessing {} into {}", input.display(), out.display());
        let options = outcore_preprocess::Options {
            strict,
            ..Default::default()
        };
        let summary = crate::scene_commands::preprocess_interruptibly(&input, &out, options)?;
        for w in &summary.warnings {
            eprintln!("warning: {w}");
        }
    }
    evict_other_versions(&scenes, &out, &source);
    Ok(CachedScene {
        dir: out,
        _in_use: Some(in_use),
    })
}

fn lock_path(version: &Path) -> PathBuf {
    let mut name = version.file_name().unwrap_or_default().to_owned();
    name.push(".lock");
    version.with_file_name(name)
}

/// Marks the version directory `version` (of scene file `source`) in use: its `.lock` file,
/// written with the source path if new, locked shared.
fn hold(version: &Path, source: &Path) -> Result<File, String> {
    let path = lock_path(version);
    let parent = version.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent)
        .map_err(|e| format!("{}: cannot create: {e}", parent.display()))?;
    let text = source.to_string_lossy();
    if std::fs::read_to_string(&path).ok().as_deref() != Some(&*text) {
        std::fs::write(&path, text.as_bytes())
            .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
    }
    let file = File::open(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    file.lock_shared()
        .map_err(|e| format!("{}: cannot lock: {e}", path.display()))?;
    Ok(file)
}

/// Removes every version of `source` under `scenes` other than `keep` that no render holds,
/// and what killed preprocesses of any scene left there. Best effort: a version that cannot
/// be removed stays, and the render goes on.
fn evict_other_versions(scenes: &Path, keep: &Path, source: &Path) {
    // Spill and partial directories of any scene whose preprocess was killed.
    outcore_preprocess::remove_stale(scenes, None);
    let Ok(entries) = std::fs::read_dir(scenes) else {
        return;
    };
    let source = source.to_string_lossy();
    for entry in entries.flatten() {
        let lock = entry.path();
        if lock.extension().and_then(|e| e.to_str()) != Some("lock") {
            continue;
        }
        let version = lock.with_extension("");
        if version == keep || std::fs::read_to_string(&lock).ok().as_deref() != Some(&*source) {
            continue;
        }
        let Ok(file) = File::open(&lock) else {
            continue;
        };
        if file.try_lock().is_err() {
            tracing::debug!("{} is in use; kept", version.display());
            continue;
        }
        let bytes = dir_bytes(&version);
        match std::fs::remove_dir_all(&version) {
            Ok(()) => {
                let _ = std::fs::remove_file(&lock);
                eprintln!(
                    "removed {} ({:.1} MB), the cache of an earlier version of {source}",
                    version.display(),
                    bytes as f64 / 1e6
                );
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let _ = std::fs::remove_file(&lock);
            }
            Err(e) => eprintln!("warning: {}: cannot remove: {e}", version.display()),
        }
    }
}

/// Bytes of the files directly in `dir` (a static-data directory is flat).
fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.metadata().ok())
        .map(|m| m.len())
        .sum()
}
