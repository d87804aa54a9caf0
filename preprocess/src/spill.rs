//! Spill files of preprocessing: the triangle records that pass through disk between the
//! passes, so that memory does not grow with the scene, and the directory that holds them.

use crate::obj::InputTri;
use crate::PreprocessError;
use bytemuck::{Pod, Zeroable};
use glam::Vec3;
use pt_common::geometry::{ATTR_NORMALS, ATTR_UV};
use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// A triangle in the spill files.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct SpillTri {
    pub(crate) p: [[f32; 3]; 3],
    pub(crate) n: [[f32; 3]; 3],
    pub(crate) uv: [[f32; 2]; 3],
    pub(crate) material: u32,
    pub(crate) flags: u32,
}

/// A triangle reference in a cell's spill file.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct CellRecord {
    pub(crate) tri: SpillTri,
    pub(crate) min: [f32; 3],
    pub(crate) max: [f32; 3],
}

impl SpillTri {
    pub(crate) fn from_input(t: &InputTri, material: u32) -> SpillTri {
        let mut s = SpillTri {
            p: t.p.map(Into::into),
            material,
            ..Default::default()
        };
        if let Some(n) = t.n {
            s.n = n.map(Into::into);
            s.flags |= ATTR_NORMALS;
        }
        if let Some(uv) = t.uv {
            s.uv = uv;
            s.flags |= ATTR_UV;
        }
        s
    }
    pub(crate) fn points(&self) -> [Vec3; 3] {
        self.p.map(Vec3::from)
    }
}

/// Removes the spill directory however preprocessing ends.
pub(crate) struct SpillDir(pub(crate) PathBuf);

/// Removes what earlier preprocessing into `parent` left behind when it was killed before
/// its clean-up ran: `.NAME.spill-PID` and `.NAME.partial-PID` directories whose process is
/// gone, for the output `name` only or (`None`, in a directory only outcore writes, such as
/// the scene cache) for any. Best effort: what cannot be removed stays.
pub fn remove_stale(parent: &Path, name: Option<&str>) {
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for entry in entries.flatten() {
        let file = entry.file_name();
        let Some((output, tail)) = file
            .to_str()
            .and_then(|f| f.strip_prefix('.'))
            .and_then(|f| f.rsplit_once('.'))
        else {
            continue;
        };
        if name.is_some_and(|n| n != output) {
            continue;
        }
        let pid = tail
            .strip_prefix("spill-")
            .or_else(|| tail.strip_prefix("partial-"))
            .and_then(|p| p.parse::<u32>().ok());
        if let Some(pid) = pid {
            if pid != std::process::id()
                && !Path::new("/proc").join(pid.to_string()).exists()
                && entry.file_type().is_ok_and(|t| t.is_dir())
            {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
    }
}

impl Drop for SpillDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub(crate) fn io_err<'a>(
    path: &'a Path,
    what: &str,
) -> impl Fn(std::io::Error) -> PreprocessError + 'a {
    let what = what.to_owned();
    move |e| PreprocessError::new(path, format!("{what}: {e}"))
}

/// Appends records to per-cell spill files through bounded buffers.
pub(crate) struct CellSpill {
    dir: PathBuf,
    buffers: Vec<Vec<u8>>,
    cap: usize,
}

impl CellSpill {
    /// Buffers of `budget` bytes in all, split among `cells`.
    pub(crate) fn new(dir: &Path, cells: usize, budget: u64) -> CellSpill {
        let cap = (budget as usize / cells.max(1)).clamp(4096, 1 << 20);
        CellSpill {
            dir: dir.to_owned(),
            buffers: vec![Vec::new(); cells],
            cap,
        }
    }
    fn path(&self, cell: usize) -> PathBuf {
        self.dir.join(format!("cell-{cell:06}.bin"))
    }
    pub(crate) fn push(&mut self, cell: usize, r: &CellRecord) -> Result<(), PreprocessError> {
        if cell >= self.buffers.len() {
            self.buffers.resize(cell + 1, Vec::new());
        }
        self.buffers[cell].extend_from_slice(bytemuck::bytes_of(r));
        if self.buffers[cell].len() >= self.cap {
            self.flush(cell)?;
        }
        Ok(())
    }
    fn flush(&mut self, cell: usize) -> Result<(), PreprocessError> {
        if self.buffers[cell].is_empty() {
            return Ok(());
        }
        let path = self.path(cell);
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io_err(&path, "cannot write spill file"))?;
        f.write_all(&self.buffers[cell])
            .map_err(io_err(&path, "cannot write spill file"))?;
        self.buffers[cell].clear();
        Ok(())
    }
    pub(crate) fn flush_all(&mut self) -> Result<(), PreprocessError> {
        (0..self.buffers.len()).try_for_each(|c| self.flush(c))
    }
    pub(crate) fn read(&self, cell: usize) -> Result<Vec<CellRecord>, PreprocessError> {
        let path = self.path(cell);
        let mut bytes = Vec::new();
        match File::open(&path) {
            Ok(mut f) => {
                f.read_to_end(&mut bytes)
                    .map_err(io_err(&path, "cannot read spill file"))?;
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => {
                return Err(PreprocessError::new(
                    &path,
                    format!("cannot read spill file: {e}"),
                ))
            }
        }
        let _ = std::fs::remove_file(&path);
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_leftover_directories_of_dead_processes_are_removed() {
        let dir = crate::testing::dir("stale");
        let dead = 999_999_999u32;
        let live = std::process::id();
        let make = |name: &str| {
            let p = dir.0.join(name);
            std::fs::create_dir_all(&p).unwrap();
            p
        };
        let gone = [
            make(&format!(".scene-1f.spill-{dead}")),
            make(&format!(".other.v2.partial-{dead}")),
        ];
        let kept = [
            make(&format!(".scene-1f.spill-{live}")),
            make(&format!("scene.spill-{dead}")),
            make(&format!(".scene.spill-{dead}x")),
            make("scene-1f"),
        ];
        let file = dir.0.join(format!(".out.exr.partial-{dead}"));
        std::fs::write(&file, b"a file, not a directory of ours").unwrap();

        remove_stale(&dir.0, Some("other.v2"));
        assert!(
            !gone[1].exists() && gone[0].exists(),
            "only the named output's"
        );
        remove_stale(&dir.0, None);
        assert!(!gone[0].exists());
        for p in kept.iter().chain([&file]) {
            assert!(p.exists(), "{} was removed", p.display());
        }
    }
}
