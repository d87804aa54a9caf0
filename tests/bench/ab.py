#!/usr/bin/env python3
"""A/B of two outcore builds on the scaling scenes: the same render as scaling.py (same
cgroup memory limit, cache, paths in flight and read policy), the two builds run
alternately, RUNS rounds, medians reported (wall time, bytes read, kernel and queue-filter
time, spill read-back waits, and the cgroup's peak memory). For a code change whose effect
is smaller than the run-to-run noise of one build.

The baseline is a directory holding another build's `outcore` and its plugin `lib*.so`
files, for example:

    git stash && cargo build --release --workspace && mkdir -p /tmp/base \\
        && cp target/release/outcore target/release/lib*.so /tmp/base && git stash pop

The candidate is this checkout's target/release (built first). Needs root (see scaling.py)
and the scenes scaling.py generates for the sizes. When the two builds read different scene
formats, `--baseline-scenes DIR` names where the baseline's preprocessed scenes are (the same
directory names as under target/bench, e.g. a copy moved aside before the format changed).

A baseline from before a settings key moved takes the old key with `--baseline-rename
NEW=OLD` (for example `parameters.max_paths_in_flight=kernels.control.config.max_paths_in_flight`
for builds before the pipeline's `parameters`): every `--set NEW=...` of its runs becomes
`--set OLD=...`.

Usage: tests/bench/ab.py --baseline DIR [--sizes 106e6,4e6] [--runs 5] [--spp 64]
       [--in-flight 1048576] [--limit-mb 1024] [--set KEY=VALUE ...] [--baseline-scenes DIR]
       [--baseline-rename NEW=OLD ...]
"""

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scaling  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--baseline", required=True, help="directory of the baseline build")
    ap.add_argument("--sizes", default="106e6,4e6")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--in-flight", type=int, default=1048576)
    ap.add_argument("--limit-mb", type=int, default=1024)
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--set", action="append", default=[], help="override for both builds")
    ap.add_argument("--baseline-scenes", help="the baseline's preprocessed scenes, if elsewhere")
    ap.add_argument("--baseline-rename", action="append", default=[],
                    help="NEW=OLD: the baseline takes settings key OLD where the candidate takes NEW")
    a = ap.parse_args()
    renames = [r.split("=", 1) for r in a.baseline_rename]
    if any(len(r) != 2 for r in renames):
        sys.exit("--baseline-rename takes NEW=OLD")
    base = Path(a.baseline) / "outcore"
    if not base.is_file():
        sys.exit(f"{base}: no outcore binary there (see --help for how to make a baseline)")
    scaling.sh("cargo", "build", "--release", "--workspace", "--quiet", cwd=scaling.ROOT)
    builds = {"baseline": base, "candidate": scaling.ROOT / "target/release/outcore"}
    stats = scaling.BENCH / "ab-stats.json"
    got = {}
    sizes = [int(float(s)) for s in a.sizes.split(",")]
    statics = {(n, "candidate"): scaling.scene(n, a.res) for n in sizes}
    for n in sizes:
        own = statics[(n, "candidate")]
        if a.baseline_scenes:
            own = Path(a.baseline_scenes) / own.name
            if not (own / "manifest.json").is_file():
                sys.exit(f"{own}: no preprocessed scene there for the baseline")
        statics[(n, "baseline")] = own
    for _ in range(a.runs):
        for n in sizes:
            for name, binary in builds.items():
                scaling.BIN = binary
                cmd = scaling.render_cmd(statics[(n, name)], "pipeline", a.spp, a.limit_mb // 2,
                                         scaling.os.cpu_count(), stats, a.in_flight)
                for s in a.set:
                    cmd += ["--set", s]
                if name == "baseline":
                    cmd = [rename(arg, renames) for arg in cmd]
                r = scaling.limited_run(cmd, a.limit_mb << 20, 24 * 3600)
                doc = json.loads(stats.read_text())
                read = doc["cache"]["storage_bytes_read"]
                kernels = doc["kernels"].values()
                execute = sum(k["cpu"]["execute_seconds"] + k["gpu"]["execute_seconds"]
                              for k in kernels)
                filters = sum(k["queue_filter_seconds"] for k in kernels)
                # Builds before the spill's read counters have no such field.
                spill_wait = doc.get("spill", {}).get("read_wait_seconds")
                got.setdefault((n, name), []).append(
                    (r["wall_s"], read / 1e9, execute, filters, spill_wait, r["peak_bytes"] / 1e6))
                print(f"{n / 1e6:g}M {name}: {r['wall_s']:.2f} s, {read / 1e9:.1f} GB read, "
                      f"kernels {execute:.2f} s, queue filters {filters:.2f} s, "
                      f"spill read-back wait {spill_wait if spill_wait is not None else '-'} s",
                      flush=True)
    print("\n| triangles | build | median wall s | runs | median GB read "
          "| median kernel execute s | median queue filter s | median spill read-back wait s "
          "| median peak MB |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        med = {}
        for name in builds:
            runs = got[(n, name)]
            med[name] = statistics.median(r[0] for r in runs)
            print(f"| {n / 1e6:g}M | {name} | {med[name]:.2f} | "
                  f"{', '.join(f'{r[0]:.2f}' for r in runs)} | "
                  f"{statistics.median(r[1] for r in runs):.1f} | "
                  f"{statistics.median(r[2] for r in runs):.2f} | "
                  f"{statistics.median(r[3] for r in runs):.2f} | "
                  f"{spill_median(runs)} | {statistics.median(r[5] for r in runs):.0f} |")
        print(f"| {n / 1e6:g}M | baseline / candidate | {med['baseline'] / med['candidate']:.2f}x "
              "| | | | | | |")
    out = scaling.BENCH / "ab.json"
    out.write_text(json.dumps({f"{n}/{b}": v for (n, b), v in got.items()}, indent=1))


def rename(arg, renames):
    """`arg` with a leading settings key NEW replaced by OLD, for each NEW=OLD."""
    for new, old in renames:
        if isinstance(arg, str) and arg.startswith(new + "="):
            return old + arg[len(new):]
    return arg


def spill_median(runs):
    waits = [r[4] for r in runs if r[4] is not None]
    return f"{statistics.median(waits):.2f}" if waits else "-"


if __name__ == "__main__":
    main()
