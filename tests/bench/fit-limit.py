#!/usr/bin/env python3
"""Whether a render with the bundled pipeline's own budgets fits the memory limit it runs
under: a generated scene rendered by `outcore render` with no budget given (the RAM cache
and the transient pool `"auto"`: shares of the cgroup's limit), and, alternating with it,
the same render with the fixed budgets the bundled pipeline had before (2 GiB cache, 1 GiB
pool), under each cgroup v1 memory limit in turn. Reports per limit and variant whether the
run finished or the kernel killed it for memory, its peak (the cgroup's
`memory.max_usage_in_bytes`, page cache included) and wall time, median of RUNS.

`--variants` picks the settings compared (default `auto,fixed`): `auto` (no budget given),
`fixed` (the former fixed budgets) and `cap-262144` (`auto`, but with the control kernel's
default 262144 paths in flight and no spill given explicitly, which is what a default render
did before `outcore render` raised both for scenes larger than the RAM cache). The stats'
chunk bytes read are reported too.

Needs root (the cgroup v1 memory controller at /sys/fs/cgroup/memory) and the scene that
scaling.py generates for --size at --res x --res (it generates it when missing).

Usage: tests/bench/fit-limit.py [--size 110e6] [--limits 384,512,1024] [--spp 16] [--res 128]
       [--variants auto,fixed] [--runs 1] [--out target/bench/fit-limit.json]
"""

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scaling  # noqa: E402

VARIANTS = {
    "auto": ("auto", []),
    "fixed": ("fixed 2 GiB + 1 GiB", ["--set", f"cache.ram_bytes={2 << 30}",
                                      "--set", f"pools.transient_bytes={1 << 30}"]),
    "cap-262144": ("auto, 262144 paths in flight",
                   ["--set", "parameters.max_paths_in_flight=262144"]),
}


def run(cmd, limit_bytes, timeout):
    """`cmd` in a fresh memory cgroup of `limit_bytes`: wall s, peak bytes, and "finished",
    "killed" (by the limit: the cgroup counts an OOM kill) or "timeout"."""
    group = scaling.CGROUP / f"outcore-fit-{os.getpid()}"
    group.mkdir(exist_ok=True)
    (group / "memory.limit_in_bytes").write_text(str(limit_bytes))
    scaling.drop_caches()
    start = time.monotonic()
    p = subprocess.Popen([str(c) for c in cmd],
                         preexec_fn=lambda: (group / "cgroup.procs").write_text(str(os.getpid())),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        _, err = p.communicate(timeout=timeout)
        outcome = "finished" if p.returncode == 0 else None
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGKILL)
        _, err = p.communicate()
        outcome = "timeout"
    wall = time.monotonic() - start
    peak = int((group / "memory.max_usage_in_bytes").read_text())
    oom = (group / "memory.oom_control").read_text()
    killed = any(l.split()[0] == "oom_kill" and int(l.split()[1]) > 0
                 for l in oom.splitlines() if l.strip())
    group.rmdir()
    if outcome is None:
        if p.returncode == -signal.SIGKILL and killed:
            outcome = "killed"
        else:
            sys.exit(f"{cmd}: failed ({p.returncode}):\n{err.decode(errors='replace')}")
    return {"wall_s": wall, "peak_bytes": peak, "outcome": outcome}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", default="110e6")
    ap.add_argument("--limits", default="384,512,1024", help="MiB, comma-separated")
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--variants", default="auto,fixed",
                    help=f"comma-separated, of {', '.join(VARIANTS)}")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=600)
    ap.add_argument("--out", default=str(scaling.BENCH / "fit-limit.json"))
    a = ap.parse_args()
    if os.geteuid() != 0:
        sys.exit("needs root for the cgroup memory controller")
    scaling.sh("cargo", "build", "--release", "--workspace", "--quiet", cwd=scaling.ROOT)
    variants = a.variants.split(",")
    for v in variants:
        if v not in VARIANTS:
            sys.exit(f"--variants: {v} is not one of {', '.join(VARIANTS)}")
    static = scaling.scene(int(float(a.size)), a.res)
    stats = scaling.BENCH / "fit-limit-stats.json"
    limits = [int(x) for x in a.limits.split(",")]
    rows = []
    for limit in limits:
        runs = {v: [] for v in variants}
        for _ in range(a.runs):
            for name in variants:
                cmd = [scaling.BIN, "render", static, "--spp", a.spp, "--gpus", "0",
                       "--out", scaling.BENCH / "fit-limit.exr", "--stats", stats, "--force",
                       *VARIANTS[name][1]]
                stats.unlink(missing_ok=True)
                r = run(cmd, limit << 20, a.timeout)
                if r["outcome"] == "finished":
                    r["chunk_bytes_read"] = json.loads(stats.read_text())["cache"]["storage_bytes_read"]
                runs[name].append(r)
        for name, rs in runs.items():
            done = [r for r in rs if r["outcome"] == "finished"]
            rows.append({
                "limit_mb": limit, "variant": VARIANTS[name][0], "runs": rs,
                "gb_read": (statistics.median(r["chunk_bytes_read"] for r in done) / 1e9
                            if done else None),
                "finished": f"{len(done)} of {len(rs)}",
                "outcomes": sorted({r["outcome"] for r in rs}),
                "peak_mb": max(r["peak_bytes"] for r in rs) / 1e6,
                "wall_s": statistics.median(r["wall_s"] for r in done) if done else None,
            })
    print(f"## Budgets against the memory limit ({a.size} triangles, {a.res}x{a.res}, {a.spp} spp, "
          f"{time.strftime('%Y-%m-%d')})\n")
    print("| limit MiB | budgets | finished | outcomes | peak MB | wall s (median) | GB of chunks read (median) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        wall = f"{r['wall_s']:.2f}" if r["wall_s"] is not None else "-"
        read = f"{r['gb_read']:.2f}" if r["gb_read"] is not None else "-"
        print(f"| {r['limit_mb']} | {r['variant']} | {r['finished']} | {', '.join(r['outcomes'])} "
              f"| {r['peak_mb']:.0f} | {wall} | {read} |")
    Path(a.out).write_text(json.dumps({"size": a.size, "spp": a.spp, "res": a.res, "rows": rows},
                                      indent=1))


if __name__ == "__main__":
    main()
