//! What a run changes when its static data is larger than the RAM cache: it raises the
//! pipeline parameters the kernels ask for (`Kernel::out_of_core`), and lets queues spill to
//! disk past half the transient pool, unless the pipeline chose either itself.
//!
//! Out of core, a chunk read serves the items queued for that chunk, and those grow with the
//! work in flight; a kernel that keeps work in flight (the path tracer's control kernel and
//! its paths) knows the setting that sets it, what a raise costs in its own memory and
//! whether the run is long enough for it to pay. The runtime knows the rest, and decides
//! here: nothing is raised where the pipeline (its file or `--set`) already gives one of the
//! asked parameters or the spill threshold, where the spill file would land on a tmpfs
//! (whose pages are memory counted against the same limit), where the spill directory lacks
//! the disk the asks need, or where the budgets with the raise (the RAM cache as far as the
//! data fills it, the transient pool and its spill window, and the asking kernels' memory)
//! would pass the share of the process's memory past which the start-up warning speaks
//! ([`WARN_ABOVE`]), since a default run should not warn. Where the transient pool was left
//! to `"auto"`, it is first made smaller to fit, down to [`MIN_POOL`]: more work in flight
//! gains more than a larger pool (docs/benchmarks.md, "More paths in flight out of core").
//! The raises are all applied or none.

use crate::error::Result as RunResult;
use crate::memory_limit::{MachineMemory, WARN_ABOVE};
use crate::pipeline::Pipeline;
use crate::plugin::{InitTexts, Plugin};
use outcore_kernel_api::out_of_core::Raise;
use outcore_kernel_api::OutOfCore;
use outcore_stats::OutOfCoreStats;

/// The smallest `"auto"` transient pool a raise may shrink it to.
pub const MIN_POOL: u64 = 32 << 20;

/// What the decision looks at besides the asks.
#[derive(Clone, Debug)]
pub struct Situation {
    /// Bytes of static data (chunks, headers included).
    pub data_bytes: u64,
    /// The RAM cache's budget.
    pub cache_bytes: u64,
    /// The transient pool's budget.
    pub transient_bytes: u64,
    /// Whether that budget was left to `"auto"` (then a raise may make it smaller).
    pub transient_auto: bool,
    /// The process's memory (its limit, or the machine's RAM); `None`: unknown.
    pub memory: Option<MachineMemory>,
    /// The first of the asked parameters, or `pools.spill_above_bytes`, that the pipeline
    /// already sets (its dotted name).
    pub chosen: Option<String>,
    /// Whether the spill file's directory is on a tmpfs.
    pub spill_dir_in_memory: bool,
    /// Bytes free for an unprivileged user on the spill directory's file system; `None`:
    /// unknown.
    pub spill_dir_free_bytes: Option<u64>,
}

/// The budgets a raise sets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Budgets {
    /// `pools.spill_above_bytes`.
    pub spill_above_bytes: u64,
    /// `pools.transient_bytes`, where an `"auto"` pool is made smaller for the raise to fit.
    pub transient_bytes: Option<u64>,
}

/// Why nothing is raised.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Keep {
    /// The static data fits the RAM cache.
    InCore,
    /// No kernel asks for a raise.
    NoAsk,
    /// The pipeline sets this (a dotted name) itself.
    Chosen(String),
    /// With the raises the budgets would come to this many bytes, past the warning's share
    /// of memory.
    Memory(u64),
    /// The spill directory is on a tmpfs.
    SpillInMemory,
    /// The spill directory's file system has `free` bytes, less than the asks' `needed`.
    SpillSpace { free: u64, needed: u64 },
}

/// The decision for `s` and the kernels' `asks` (see the module docs).
pub fn decide(s: &Situation, asks: &[Raise]) -> Result<Budgets, Keep> {
    if s.data_bytes <= s.cache_bytes {
        return Err(Keep::InCore);
    }
    if asks.is_empty() {
        return Err(Keep::NoAsk);
    }
    if let Some(chosen) = &s.chosen {
        return Err(Keep::Chosen(chosen.clone()));
    }
    if s.spill_dir_in_memory {
        return Err(Keep::SpillInMemory);
    }
    let needed = asks
        .iter()
        .map(|a| a.value.saturating_mul(a.spill_bytes_per_unit))
        .fold(0u64, u64::saturating_add);
    if let Some(free) = s.spill_dir_free_bytes {
        if free < needed {
            return Err(Keep::SpillSpace { free, needed });
        }
    }
    let asked_memory = asks
        .iter()
        .map(|a| a.host_memory_bytes)
        .fold(0u64, u64::saturating_add);
    // The pool and its spill window (half of it) together: 1.5 pools.
    let fixed = s.cache_bytes.min(s.data_bytes).saturating_add(asked_memory);
    let total = fixed + s.transient_bytes + s.transient_bytes / 2;
    let Some(m) = s.memory else {
        return Ok(budgets(s.transient_bytes, None));
    };
    let share = (WARN_ABOVE * m.bytes as f64) as u64;
    if total <= share {
        return Ok(budgets(s.transient_bytes, None));
    }
    let pool = share.saturating_sub(fixed) * 2 / 3;
    if s.transient_auto && pool >= MIN_POOL {
        return Ok(budgets(pool, Some(pool)));
    }
    Err(Keep::Memory(total))
}

fn budgets(pool: u64, shrunk: Option<u64>) -> Budgets {
    Budgets {
        spill_above_bytes: pool / 2,
        transient_bytes: shrunk,
    }
}

/// Asks each of `plugins` (with its config text) what to change for `data_bytes` of static
/// data, applies [`decide`]'s answer to `pipeline`, logs it, and returns it for the
/// statistics. Nothing is asked where the data fits the RAM cache.
pub(crate) fn raise(
    pipeline: &mut Pipeline,
    data_bytes: u64,
    plugins: &[(Plugin, String)],
    application: &str,
) -> RunResult<OutOfCoreStats> {
    if data_bytes <= pipeline.cache.ram_bytes {
        return Ok(OutOfCoreStats::default());
    }
    let parameters = serde_json::Value::Object(pipeline.parameters.clone()).to_string();
    let mut asks: Vec<(String, Raise)> = Vec::new();
    let mut keeps: Vec<String> = Vec::new();
    for (plugin, config) in plugins {
        let texts = InitTexts {
            config,
            application,
            parameters: &parameters,
        };
        match plugin.out_of_core(&texts)? {
            OutOfCore::Nothing => {}
            OutOfCore::Keep(why) => keeps.push(format!("kernel {}: {why}", plugin.name())),
            OutOfCore::Raise(r) => asks.push((plugin.name().to_owned(), r)),
        }
    }
    let chosen = asks
        .iter()
        .map(|(_, r)| &r.parameter)
        .find(|p| pipeline.parameters.contains_key(p.as_str()))
        .map(|p| format!("parameters.{p}"))
        .or_else(|| {
            pipeline
                .spill_above_given
                .then(|| "pools.spill_above_bytes".to_owned())
        });
    let spill_dir = pipeline.spill_dir();
    let situation = Situation {
        data_bytes,
        cache_bytes: pipeline.cache.ram_bytes,
        transient_bytes: pipeline.pools.transient_bytes,
        transient_auto: pipeline.auto_budgets.contains(&"pools.transient_bytes"),
        memory: pipeline.memory.or_else(MachineMemory::of_this_process),
        chosen,
        spill_dir_in_memory: on_tmpfs(&spill_dir),
        spill_dir_free_bytes: free_bytes(&spill_dir),
    };
    let scene = format!(
        "{} MiB of static data, a {} MiB RAM cache",
        data_bytes >> 20,
        situation.cache_bytes >> 20
    );
    let raises: Vec<Raise> = asks.iter().map(|(_, r)| r.clone()).collect();
    let why = match decide(&situation, &raises) {
        Ok(b) => {
            let mut raised = Vec::new();
            for (kernel, r) in &asks {
                pipeline
                    .parameters
                    .insert(r.parameter.clone(), r.value.into());
                raised.push(format!("{} = {} (kernel {kernel})", r.parameter, r.value));
            }
            pipeline.pools.spill_above_bytes = b.spill_above_bytes;
            let pool = match b.transient_bytes {
                Some(bytes) => {
                    pipeline.pools.transient_bytes = bytes;
                    format!(", the transient pool made {} MiB to fit", bytes >> 20)
                }
                None => String::new(),
            };
            tracing::info!(
                "out of core ({scene}): {}, queues spilling past {} MiB to {}{pool}",
                raised.join(", "),
                b.spill_above_bytes >> 20,
                spill_dir.display()
            );
            return Ok(OutOfCoreStats {
                data_larger_than_cache: true,
                raised: true,
                parameters: raises.into_iter().map(|r| (r.parameter, r.value)).collect(),
                spill_above_bytes: Some(b.spill_above_bytes),
                transient_bytes: b.transient_bytes,
                why: None,
            });
        }
        Err(Keep::InCore) => unreachable!("checked above"),
        Err(Keep::NoAsk) if keeps.is_empty() => "no kernel asks for a raise".to_owned(),
        Err(Keep::NoAsk) => keeps.join("; "),
        Err(Keep::Chosen(name)) => format!("the pipeline or --set gives {name}"),
        Err(Keep::Memory(bytes)) => format!(
            "with the raise the budgets would come to {} MiB, past three quarters of {}",
            bytes >> 20,
            situation
                .memory
                .map_or("the memory".into(), |m| m.describe())
        ),
        Err(Keep::SpillInMemory) => format!("{} is a tmpfs", spill_dir.display()),
        Err(Keep::SpillSpace { free, needed }) => format!(
            "{} has {} MiB free, less than the {} MiB the spilled queues may need",
            spill_dir.display(),
            free >> 20,
            needed >> 20
        ),
    };
    // A pipeline whose kernels keep nothing in flight has nothing to say out of core.
    if !(asks.is_empty() && keeps.is_empty()) {
        tracing::info!("out of core ({scene}): nothing raised: {why}");
    }
    Ok(OutOfCoreStats {
        data_larger_than_cache: true,
        why: Some(why),
        ..Default::default()
    })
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

    /// The films of the path tracer's control kernel at 256x256 with 1M paths in flight:
    /// 66 slots and the main film, 24 bytes a pixel each.
    const FILMS: u64 = 67 * 256 * 256 * 24;

    fn paths() -> Raise {
        Raise {
            parameter: "max_paths_in_flight".into(),
            value: 1 << 20,
            host_memory_bytes: FILMS,
            spill_bytes_per_unit: 4096,
        }
    }

    /// A render of 2.1 GB of chunks under a 512 MiB limit.
    fn out_of_core() -> Situation {
        Situation {
            data_bytes: 2162 * 1_000_000,
            cache_bytes: 205 * MIB,
            transient_bytes: 77 * MIB,
            transient_auto: false,
            memory: limit(512),
            chosen: None,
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
    fn data_larger_than_the_cache_gets_the_raise_where_it_fits_and_spills() {
        // Under 1 GiB: cache, pool and spill window 641 MiB, and 100.5 MiB of films, under
        // three quarters of the limit.
        let roomy = Situation {
            cache_bytes: 410 * MIB,
            transient_bytes: 154 * MIB,
            memory: limit(1024),
            ..out_of_core()
        };
        assert_eq!(
            decide(&roomy, &[paths()]),
            Ok(Budgets {
                spill_above_bytes: 77 * MIB,
                transient_bytes: None
            })
        );
        // Under 512 MiB the films take the budgets past 384 MiB; an "auto" pool shrinks to
        // what leaves room: (384 - 205 - 100.5) MiB / 1.5.
        let auto = Situation {
            transient_auto: true,
            ..out_of_core()
        };
        let pool = ((384 - 205) * MIB - FILMS) * 2 / 3;
        assert_eq!(
            decide(&auto, &[paths()]),
            Ok(Budgets {
                spill_above_bytes: pool / 2,
                transient_bytes: Some(pool)
            })
        );
        assert!((MIN_POOL..53 * MIB).contains(&pool));
        // Unknown memory does not hold the raise back.
        let unknown = Situation {
            memory: None,
            ..out_of_core()
        };
        assert!(decide(&unknown, &[paths()]).is_ok());
        // Two asks together: their memory adds up (two sets of films pass 768 MiB where one
        // did not), and so does the disk they need.
        assert_eq!(
            decide(&roomy, &[paths(), paths()]),
            Err(Keep::Memory((410 + 154 + 77) * MIB + 2 * FILMS))
        );
        let tight_disk = Situation {
            spill_dir_free_bytes: Some(6 << 30),
            memory: None,
            ..roomy.clone()
        };
        assert!(decide(&tight_disk, &[paths()]).is_ok());
        assert_eq!(
            decide(&tight_disk, &[paths(), paths()]),
            Err(Keep::SpillSpace {
                free: 6 << 30,
                needed: 8 << 30
            })
        );
    }

    #[test]
    fn each_reason_to_keep_the_settings_keeps_them() {
        let s = out_of_core();
        let fits = Situation {
            data_bytes: s.cache_bytes,
            ..s.clone()
        };
        assert_eq!(decide(&fits, &[paths()]), Err(Keep::InCore));
        assert_eq!(decide(&s, &[]), Err(Keep::NoAsk));
        let chose = Situation {
            chosen: Some("parameters.max_paths_in_flight".into()),
            ..s.clone()
        };
        assert_eq!(
            decide(&chose, &[paths()]),
            Err(Keep::Chosen("parameters.max_paths_in_flight".into()))
        );
        // Under 512 MiB, with a pool given as a number: 318.5 MiB before the films, and
        // 100.5 MiB of films pass 384 MiB.
        assert_eq!(
            decide(&s, &[paths()]),
            Err(Keep::Memory((205 + 77) * MIB + 77 * MIB / 2 + FILMS))
        );
        // Under 384 MiB even the smallest pool leaves no room.
        let tight = Situation {
            cache_bytes: 154 * MIB,
            transient_bytes: 58 * MIB,
            transient_auto: true,
            memory: limit(384),
            ..s.clone()
        };
        assert_eq!(
            decide(&tight, &[paths()]),
            Err(Keep::Memory((154 + 58 + 29) * MIB + FILMS))
        );
        let tmpfs = Situation {
            spill_dir_in_memory: true,
            ..s.clone()
        };
        assert_eq!(decide(&tmpfs, &[paths()]), Err(Keep::SpillInMemory));
        let roomy = Situation {
            cache_bytes: 410 * MIB,
            transient_bytes: 154 * MIB,
            memory: limit(1024),
            ..s
        };
        let full_disk = Situation {
            spill_dir_free_bytes: Some((4 << 30) - 1),
            ..roomy.clone()
        };
        assert_eq!(
            decide(&full_disk, &[paths()]),
            Err(Keep::SpillSpace {
                free: (4 << 30) - 1,
                needed: 4 << 30
            })
        );
        let unknown_space = Situation {
            spill_dir_free_bytes: None,
            ..roomy
        };
        assert!(decide(&unknown_space, &[paths()]).is_ok());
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
