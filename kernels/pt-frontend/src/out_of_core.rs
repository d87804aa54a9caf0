//! What `outcore render` changes when the scene is larger than the RAM cache: more paths in
//! flight, with queues that spill to disk, unless the pipeline or `--set` chose either.
//!
//! Out of core, a chunk read serves the rays queued for it, and the rays queued for each
//! chunk grow with the paths in flight. The control kernel's default cap (262144 paths) keeps
//! an in-core render's transient data small; out of core it has each wave of paths read the
//! scene again. A default render of the 110M-triangle benchmark scene (2.1x a 1 GiB limit) at
//! 256x256 and 64 spp read 19-23 GB of chunks and took 21-24 s with it, and 4.2 GB and
//! 12.7-13.6 s with 1M paths in flight and queues spilling past half the transient pool
//! (docs/benchmarks.md, "More paths in flight out of core"). A scene that fits the cache would
//! only pay for the spill, so nothing changes there.
//!
//! The cap is raised only where the frame is at least four caps long: a frame of one cap's
//! paths is under way all at once, and its drain, not the cap, sets the reads (128x128 at 64
//! spp: 1M paths in flight were no faster than 262144). And only where it fits: the run's
//! budgets with it (the RAM cache as far as the scene fills it, the transient pool, the spill
//! window and the control kernel's films at that cap) must stay under the share of the
//! process's memory past which the start-up warning speaks ([`WARN_ABOVE`]), since a default
//! render should not warn; where the transient pool was left to `"auto"`, it is made smaller
//! for that (down to [`MIN_POOL`]: more paths in flight gain more than a larger pool). Half
//! the raise does not pay (under 512 MiB, where 1M does not fit:
//! 512K paths took 20-23 s, 1M 15 s, 262144 24-27 s), so there is no step between. Nothing is
//! raised either when the spill file would land on a tmpfs, whose pages are memory counted
//! against the same limit, or on a file system with less than [`SPILL_SPACE_PER_PATH`] bytes
//! free per path in flight (the benchmark's spill files peaked at 1.2-1.4 KB a path).

use outcore_runtime::memory_limit::{MachineMemory, WARN_ABOVE};
use pt_common::film_slots::{films_bytes, slot_count};

/// The cap on paths in flight for a scene larger than the RAM cache.
pub const PATHS_IN_FLIGHT: u64 = 1 << 20;

/// Free bytes the spill directory must have per path in flight for the raise.
pub const SPILL_SPACE_PER_PATH: u64 = 4096;

/// The smallest `"auto"` transient pool the raise may shrink it to (with queues spilling past
/// half of it, 32 MiB served the 110M scene under 512 MiB at 0.7x the time of 262144 paths
/// and a 76 MiB pool).
pub const MIN_POOL: u64 = 32 << 20;

/// A frame must be at least this many caps long for the cap to be raised to it.
const FRAME_CAPS: u64 = 4;

/// What the decision looks at.
#[derive(Clone, Copy, Debug)]
pub struct Render {
    /// Bytes of static data (chunks, headers included) the scene holds.
    pub data_bytes: u64,
    /// The RAM cache's budget.
    pub cache_bytes: u64,
    /// The transient pool's budget.
    pub transient_bytes: u64,
    /// Whether that budget was left to `"auto"` (then the raise may make it smaller).
    pub transient_auto: bool,
    /// Image width and height, and samples per pixel.
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    /// The process's memory (its limit, or the machine's RAM); `None`: unknown.
    pub memory: Option<MachineMemory>,
    /// Whether the pipeline (file or `--set`) set the control kernel's
    /// `max_paths_in_flight` or `pools.spill_above_bytes`.
    pub user_chose: bool,
    /// Whether the spill file's directory is on a tmpfs.
    pub spill_dir_in_memory: bool,
    /// Bytes free for an unprivileged user on the spill directory's file system; `None`:
    /// unknown.
    pub spill_dir_free_bytes: Option<u64>,
}

/// The settings for an out-of-core render.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Raise {
    /// The control kernel's `max_paths_in_flight`.
    pub paths_in_flight: u64,
    /// `pools.spill_above_bytes`.
    pub spill_above_bytes: u64,
    /// `pools.transient_bytes`, where an `"auto"` pool is made smaller for the raise to fit.
    pub transient_bytes: Option<u64>,
}

/// Why the settings stay as they are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Keep {
    /// The static data fits the RAM cache.
    InCore,
    /// The pipeline or `--set` chose the paths in flight or the spill threshold.
    UserChose,
    /// The frame is shorter than four raised caps.
    SmallFrame,
    /// With the raised cap, the budgets would come to this many bytes, past the warning's
    /// share of memory.
    Memory(u64),
    /// The spill directory is on a tmpfs.
    SpillInMemory,
    /// The spill directory's file system has only this many bytes free.
    SpillSpace(u64),
}

/// The decision for `r` (see the module docs).
pub fn decide(r: &Render) -> Result<Raise, Keep> {
    if r.data_bytes <= r.cache_bytes {
        return Err(Keep::InCore);
    }
    if r.user_chose {
        return Err(Keep::UserChose);
    }
    if r.spill_dir_in_memory {
        return Err(Keep::SpillInMemory);
    }
    if let Some(free) = r.spill_dir_free_bytes {
        if free < SPILL_SPACE_PER_PATH * PATHS_IN_FLIGHT {
            return Err(Keep::SpillSpace(free));
        }
    }
    let frame_paths = r.width as u64 * r.height as u64 * r.spp as u64;
    if frame_paths < FRAME_CAPS * PATHS_IN_FLIGHT {
        return Err(Keep::SmallFrame);
    }
    let films = films_bytes(
        r.width,
        r.height,
        slot_count(r.width, r.height, PATHS_IN_FLIGHT),
    );
    // The pool and its spill window (half of it) together: 1.5 pools.
    let fixed = r.cache_bytes.min(r.data_bytes) + films;
    let total = fixed + r.transient_bytes + r.transient_bytes / 2;
    let Some(m) = r.memory else {
        return Ok(raise(r.transient_bytes, None));
    };
    let share = (WARN_ABOVE * m.bytes as f64) as u64;
    if total <= share {
        return Ok(raise(r.transient_bytes, None));
    }
    let pool = share.saturating_sub(fixed) * 2 / 3;
    if r.transient_auto && pool >= MIN_POOL {
        return Ok(raise(pool, Some(pool)));
    }
    Err(Keep::Memory(total))
}

fn raise(pool: u64, shrunk: Option<u64>) -> Raise {
    Raise {
        paths_in_flight: PATHS_IN_FLIGHT,
        spill_above_bytes: pool / 2,
        transient_bytes: shrunk,
    }
}

/// Whether `dir` is on a tmpfs (false when that cannot be told).
pub fn on_tmpfs(dir: &std::path::Path) -> bool {
    use std::os::unix::ffi::OsStrExt;
    const TMPFS_MAGIC: libc::c_long = 0x0102_1994;
    let Ok(path) = std::ffi::CString::new(dir.as_os_str().as_bytes()) else {
        return false;
    };
    let mut fs = std::mem::MaybeUninit::<libc::statfs>::uninit();
    // SAFETY: `path` is NUL-terminated and `fs` is written by statfs before it is read.
    let ok = unsafe { libc::statfs(path.as_ptr(), fs.as_mut_ptr()) } == 0;
    // SAFETY: statfs succeeded, so it filled `fs`.
    ok && unsafe { fs.assume_init() }.f_type as libc::c_long == TMPFS_MAGIC
}

/// Bytes free for an unprivileged user on `dir`'s file system (`None` when that cannot be
/// told).
pub fn free_bytes(dir: &std::path::Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let path = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut fs = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: `path` is NUL-terminated and `fs` is written by statvfs before it is read.
    if unsafe { libc::statvfs(path.as_ptr(), fs.as_mut_ptr()) } != 0 {
        return None;
    }
    // SAFETY: statvfs succeeded, so it filled `fs`.
    let fs = unsafe { fs.assume_init() };
    Some(fs.f_bavail.saturating_mul(fs.f_frsize))
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIB: u64 = 1 << 20;

    /// The scaling benchmark's render of the 110M-triangle scene under a 512 MiB limit.
    fn out_of_core() -> Render {
        Render {
            data_bytes: 2162 * 1_000_000,
            cache_bytes: 205 * MIB,
            transient_bytes: 77 * MIB,
            transient_auto: false,
            width: 256,
            height: 256,
            spp: 64,
            memory: Some(MachineMemory {
                bytes: 512 * MIB,
                limited: true,
            }),
            user_chose: false,
            spill_dir_in_memory: false,
            spill_dir_free_bytes: Some(64 << 30),
        }
    }

    fn limit(mib: u64) -> Option<MachineMemory> {
        Some(MachineMemory {
            bytes: mib * MIB,
            limited: true,
        })
    }

    #[test]
    fn a_scene_larger_than_the_cache_gets_more_paths_where_they_fit_and_spills() {
        // Under 1 GiB: cache, pool and spill window 641 MiB, and 67 films of 256x256 (16
        // samples' worth of 1M paths, four slots each, plus two and the main film) 100 MiB,
        // under three quarters of the limit.
        let roomy = Render {
            cache_bytes: 410 * MIB,
            transient_bytes: 154 * MIB,
            memory: limit(1024),
            ..out_of_core()
        };
        assert_eq!(
            decide(&roomy),
            Ok(Raise {
                paths_in_flight: 1 << 20,
                spill_above_bytes: 77 * MIB,
                transient_bytes: None
            })
        );
        // Under 512 MiB the films take the budgets past 384 MiB; an "auto" pool shrinks to
        // what leaves room: (384 - 205 - 100.5) MiB / 1.5.
        let auto = Render {
            transient_auto: true,
            ..out_of_core()
        };
        let films = 67 * 256 * 256 * 24;
        let pool = ((384 - 205) * MIB - films) * 2 / 3;
        assert_eq!(
            decide(&auto),
            Ok(Raise {
                paths_in_flight: 1 << 20,
                spill_above_bytes: pool / 2,
                transient_bytes: Some(pool)
            })
        );
        assert!((MIN_POOL..53 * MIB).contains(&pool));
        // Unknown memory does not hold the raise back.
        let unknown = Render {
            memory: None,
            ..out_of_core()
        };
        assert_eq!(decide(&unknown).map(|r| r.paths_in_flight), Ok(1 << 20));
    }

    #[test]
    fn each_reason_to_keep_the_settings_keeps_them() {
        let r = out_of_core();
        let fits = Render {
            data_bytes: r.cache_bytes,
            ..r
        };
        assert_eq!(decide(&fits), Err(Keep::InCore));
        let chose = Render {
            user_chose: true,
            ..r
        };
        assert_eq!(decide(&chose), Err(Keep::UserChose));
        // 128x128 at 64 spp is 1M paths: shorter than four caps.
        let small = Render {
            width: 128,
            height: 128,
            ..r
        };
        assert_eq!(decide(&small), Err(Keep::SmallFrame));
        // Under 512 MiB, with a pool given as a number: 318.5 MiB before the films, and
        // 100.5 MiB of films pass 384 MiB.
        let films = 67 * 256 * 256 * 24;
        assert_eq!(
            decide(&r),
            Err(Keep::Memory((205 + 77) * MIB + 77 * MIB / 2 + films))
        );
        // Under 384 MiB even the smallest pool leaves no room.
        let tight = Render {
            cache_bytes: 154 * MIB,
            transient_bytes: 58 * MIB,
            transient_auto: true,
            memory: limit(384),
            ..r
        };
        assert_eq!(
            decide(&tight),
            Err(Keep::Memory((154 + 58 + 29) * MIB + films))
        );
        let tmpfs = Render {
            spill_dir_in_memory: true,
            ..r
        };
        assert_eq!(decide(&tmpfs), Err(Keep::SpillInMemory));
        let roomy = Render {
            cache_bytes: 410 * MIB,
            transient_bytes: 154 * MIB,
            memory: limit(1024),
            ..r
        };
        assert!(decide(&roomy).is_ok());
        let full_disk = Render {
            spill_dir_free_bytes: Some((4 << 30) - 1),
            ..roomy
        };
        assert_eq!(decide(&full_disk), Err(Keep::SpillSpace((4 << 30) - 1)));
        let unknown_space = Render {
            spill_dir_free_bytes: None,
            ..roomy
        };
        assert!(decide(&unknown_space).is_ok());
    }

    #[test]
    fn tmpfs_and_free_space_are_read_from_the_file_system() {
        if std::path::Path::new("/dev/shm").is_dir() {
            assert!(on_tmpfs(std::path::Path::new("/dev/shm")));
        }
        assert!(!on_tmpfs(std::path::Path::new("/proc")));
        assert!(!on_tmpfs(std::path::Path::new("/nonexistent/dir")));
        assert!(free_bytes(&std::env::temp_dir()).is_some_and(|b| b > 0));
        assert_eq!(free_bytes(std::path::Path::new("/nonexistent/dir")), None);
    }
}
