//! The memory limit the process runs under (its cgroup's), the budgets `"auto"` derives from
//! it (or from physical memory), and a warning when a pipeline's budgets leave too little of
//! it for everything else.
//!
//! Past a cgroup's limit (v1 `memory.limit_in_bytes`, v2 `memory.max`; both count the page
//! cache) the kernel kills the process, and the run ends without a message. The RAM cache,
//! the transient pool and the spill window are budgets the pipeline sets, and kernels declare
//! the memory they hold themselves (`KernelSpec::host_memory`: the path tracer's films); the
//! rest of the process (its code and plugins, job buffers, chunk reads in flight, heap) needs
//! room of its own beside them: budgets that leave it too little get the run killed, or keep
//! it alive only on page-cache reclaim (docs/benchmarks.md, "Settings chosen by
//! measurement").

use std::path::{Path, PathBuf};

/// Budgets above this share of the limit get a warning: the rest of the process needs the
/// remaining quarter.
pub const WARN_ABOVE: f64 = 0.75;

/// The tightest memory limit of the cgroups this process is in, if any is set.
pub fn memory_limit() -> Option<u64> {
    let own = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    limit_in(Path::new("/sys/fs/cgroup"), &own)
}

/// The tightest limit for the cgroups listed in `proc_cgroup` (the format of
/// `/proc/self/cgroup`) under the cgroup file systems mounted at `root`, over each group and
/// its ancestors (a v1 limit applies to everything below it).
fn limit_in(root: &Path, proc_cgroup: &str) -> Option<u64> {
    let mut tightest: Option<u64> = None;
    for line in proc_cgroup.lines() {
        let mut fields = line.splitn(3, ':');
        let (Some(_), Some(controllers), Some(path)) =
            (fields.next(), fields.next(), fields.next())
        else {
            continue;
        };
        let (dir, file) = if controllers.is_empty() {
            (root.to_path_buf(), "memory.max")
        } else if controllers.split(',').any(|c| c == "memory") {
            (root.join("memory"), "memory.limit_in_bytes")
        } else {
            continue;
        };
        let mut group = PathBuf::from(path.trim_start_matches('/'));
        loop {
            if let Some(limit) = read_limit(&dir.join(&group).join(file)) {
                tightest = Some(tightest.map_or(limit, |t| t.min(limit)));
            }
            if !group.pop() {
                break;
            }
        }
    }
    tightest
}

/// A limit file's value; `None` for "max" (v2) or the near-2^63 value v1 shows for no limit.
fn read_limit(file: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(file).ok()?;
    let limit: u64 = text.trim().parse().ok()?;
    (limit < 1 << 60).then_some(limit)
}

/// The memory a run may use: the process's memory limit when it has one, else the machine's
/// physical memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MachineMemory {
    /// Bytes.
    pub bytes: u64,
    /// Whether `bytes` is a cgroup's limit (else physical memory).
    pub limited: bool,
}

impl MachineMemory {
    /// The limit if there is one, else `MemTotal` from `/proc/meminfo`; `None` when neither
    /// can be read.
    pub fn of_this_process() -> Option<MachineMemory> {
        if let Some(bytes) = memory_limit() {
            return Some(MachineMemory {
                bytes,
                limited: true,
            });
        }
        let meminfo = std::fs::read_to_string("/proc/meminfo").ok()?;
        Some(MachineMemory {
            bytes: mem_total(&meminfo)?,
            limited: false,
        })
    }

    /// What it is, for messages: "the 512 MiB memory limit" or "the 24105 MiB of RAM".
    pub fn describe(&self) -> String {
        if self.limited {
            format!("the {} MiB memory limit", self.bytes >> 20)
        } else {
            format!("the {} MiB of RAM", self.bytes >> 20)
        }
    }
}

/// `MemTotal` of a `/proc/meminfo` text, in bytes.
fn mem_total(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib << 10)
}

/// Share of the run's memory that `"auto"` gives the RAM cache (`cache.ram_bytes`).
pub const AUTO_RAM_CACHE_SHARE: f64 = 0.4;
/// Share that `"auto"` gives the transient pool (`pools.transient_bytes`), up to
/// [`AUTO_TRANSIENT_MAX`].
pub const AUTO_TRANSIENT_SHARE: f64 = 0.15;
/// The most `"auto"` gives the transient pool: past it, paths in flight stop shortening
/// chunk reads (docs/benchmarks.md) and the cache makes better use of the memory.
pub const AUTO_TRANSIENT_MAX: u64 = 1 << 30;
/// The least `"auto"` gives either budget.
pub const AUTO_MIN: u64 = 16 << 20;

/// The `"auto"` budgets for `memory`: `(RAM cache, transient pool)` bytes. Together with the
/// films of the path tracer's default settings and the rest of the process they stay under
/// three quarters of a memory limit down to about 256 MiB (so the start-up warning stays
/// quiet), and leave most of an unlimited machine's RAM to the cache.
pub fn auto_budgets(memory: MachineMemory) -> (u64, u64) {
    let share = |s: f64| ((memory.bytes as f64 * s) as u64).max(AUTO_MIN);
    (
        share(AUTO_RAM_CACHE_SHARE),
        share(AUTO_TRANSIENT_SHARE).min(AUTO_TRANSIENT_MAX),
    )
}

/// One thing a run sets RAM aside for: what it is (as the warning names it) and its bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Budget {
    /// "the RAM cache", "kernel control's own memory", ...
    pub what: String,
    /// Bytes.
    pub bytes: u64,
}

/// A warning when the `budgets` (RAM cache, transient pool, spill window, the memory
/// kernels declare) leave less than a quarter of a `limit`-byte memory limit for the rest of
/// the process. The warning lists every budget, largest first.
pub fn budget_warning(budgets: &[Budget], limit: u64) -> Option<String> {
    let total: u64 = budgets.iter().map(|b| b.bytes).sum();
    if (total as f64) <= WARN_ABOVE * limit as f64 {
        return None;
    }
    let mib = |b: u64| b >> 20;
    let mut named: Vec<&Budget> = budgets.iter().filter(|b| b.bytes > 0).collect();
    named.sort_by_key(|b| std::cmp::Reverse(b.bytes));
    let list = named
        .iter()
        .map(|b| format!("{} {} MiB", b.what, mib(b.bytes)))
        .collect::<Vec<_>>()
        .join(", ");
    Some(format!(
        "the run's budgets ({list}; {} MiB in all) leave {} MiB of this process's {} MiB \
         memory limit (its cgroup's) for everything else; past the limit the kernel kills the \
         run without a message. Lower cache.ram_bytes (--ram-cache-mb), \
         pools.transient_bytes, or the config that sizes a kernel's own memory (its docs say \
         which)",
        mib(total),
        mib(limit.saturating_sub(total)),
        mib(limit)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(path: &Path, text: &str) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, text).unwrap();
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "outcore-memory-limit-{name}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_v1_limit_is_the_tightest_on_the_way_up_and_unlimited_groups_are_ignored() {
        let root = scratch("v1");
        let memory = root.join("memory");
        write(
            &memory.join("memory.limit_in_bytes"),
            "9223372036854771712\n",
        );
        write(&memory.join("a/memory.limit_in_bytes"), "2147483648\n");
        write(
            &memory.join("a/b/memory.limit_in_bytes"),
            "9223372036854771712\n",
        );
        let own = "9:pids:/\n4:memory:/a/b\n1:cpu,cpuacct:/\n0::/\n";
        assert_eq!(limit_in(&root, own), Some(2 << 30));
        write(&memory.join("a/b/memory.limit_in_bytes"), "1073741824\n");
        assert_eq!(limit_in(&root, own), Some(1 << 30));
        // No memory controller line and no v2 file: no limit.
        assert_eq!(limit_in(&root, "9:pids:/\n"), None);
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_v2_limit_is_read_from_memory_max_and_max_means_none() {
        let root = scratch("v2");
        write(&root.join("user.slice/memory.max"), "max\n");
        assert_eq!(limit_in(&root, "0::/user.slice\n"), None);
        write(&root.join("user.slice/job/memory.max"), "536870912\n");
        assert_eq!(limit_in(&root, "0::/user.slice/job\n"), Some(512 << 20));
        // A container's own group is the root of its view.
        write(&root.join("memory.max"), "805306368\n");
        assert_eq!(limit_in(&root, "0::/\n"), Some(768 << 20));
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn auto_budgets_are_shares_of_the_limit_or_the_ram() {
        let mib = |m: u64| m << 20;
        let limited = |m| MachineMemory {
            bytes: mib(m),
            limited: true,
        };
        // The scaling benchmark's 512 MiB limit: 204 MiB of cache, 76 MiB of pool.
        assert_eq!(
            auto_budgets(limited(512)),
            (
                (mib(512) as f64 * 0.4) as u64,
                (mib(512) as f64 * 0.15) as u64
            )
        );
        // A large machine: the cache grows with it, the pool stops at 1 GiB.
        let ram = MachineMemory {
            bytes: mib(256 << 10),
            limited: false,
        };
        let (cache, pool) = auto_budgets(ram);
        assert_eq!(
            (cache, pool),
            ((mib(256 << 10) as f64 * 0.4) as u64, 1 << 30)
        );
        // A tiny limit still gets workable budgets.
        assert_eq!(auto_budgets(limited(32)), (mib(16), mib(16)));
        assert_eq!(limited(512).describe(), "the 512 MiB memory limit");
        assert_eq!(ram.describe(), "the 262144 MiB of RAM");
        assert_eq!(
            mem_total("MemFree: 1 kB\nMemTotal:       24683532 kB\n"),
            Some(24683532 << 10)
        );
        assert_eq!(mem_total("MemFree: 1 kB\n"), None);
    }

    #[test]
    fn budgets_past_three_quarters_of_the_limit_are_warned_about_naming_each() {
        let gib = 1 << 30;
        let budget = |what: &str, mib: u64| Budget {
            what: what.into(),
            bytes: mib << 20,
        };
        // The scaling benchmark's budgets: 512 MiB cache, 128 MiB pool, 32 MiB window.
        let mut budgets = vec![
            budget("the RAM cache", 512),
            budget("the transient pool", 128),
            budget("the spill window", 32),
        ];
        assert_eq!(budget_warning(&budgets, gib), None);
        // A kernel's own memory tips it over.
        budgets.push(budget("kernel control's own memory", 256));
        let warning = budget_warning(&budgets, gib).expect("928 MiB of budgets warn");
        assert!(
            warning.contains(
                "(the RAM cache 512 MiB, kernel control's own memory 256 MiB, the transient \
                 pool 128 MiB, the spill window 32 MiB; 928 MiB in all) leave 96 MiB of this \
                 process's 1024 MiB"
            ),
            "{warning}"
        );
        assert!(warning.contains("--ram-cache-mb"), "{warning}");
        assert!(budget_warning(&[budget("the RAM cache", 2048)], gib)
            .unwrap()
            .contains("leave 0 MiB"));
    }
}
