#!/usr/bin/env python3
"""The largest geometry chunk's size (`outcore preprocess --chunk-mb`) against render time,
on the scaling benchmark's scenes and under its memory limit.

Each size of scene is preprocessed once per chunk size (kept under target/bench as
`scale-N-RES-cMB-static`; the default size reuses `scaling.py`'s directory), then the chunk
sizes are rendered in alternation, round after round, with `scaling.py`'s settings: 64 spp,
a million paths in flight with queues spilling past 32 MiB, a 512 MiB RAM cache inside a
1 GiB cgroup limit, chunks read with O_DIRECT. Prints a Markdown table of medians (with each
size's time against the scene that fits, the first size) and writes every time to --out.

Needs root, as `scaling.py` does.

Usage: tests/bench/chunk-size.py [--sizes 4e6,134e6] [--chunk-mb 16,4] [--runs 3]
       [--out target/bench/chunk-size.json]
"""

import argparse
import importlib.util
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
spec = importlib.util.spec_from_file_location("scaling", HERE / "scaling.py")
scaling = importlib.util.module_from_spec(spec)
spec.loader.exec_module(scaling)

DEFAULT_CHUNK_MB = 16


def scene(triangles, res, chunk_mb):
    """`scaling.py`'s scene, preprocessed with geometry chunks of at most `chunk_mb` MiB."""
    default = scaling.scene(triangles, res)
    if chunk_mb == DEFAULT_CHUNK_MB:
        return default
    static = scaling.BENCH / f"scale-{triangles}-{res}-c{chunk_mb}-static"
    manifest = static / "manifest.json"
    if manifest.exists():
        found = json.loads(manifest.read_text())["application"]["pt"]["format"]
        if found == scaling.scene_format():
            return static
    js = scaling.BENCH / f"scale-{triangles}-{res}.json"
    scaling.sh(scaling.BIN, "preprocess", js, "--out", static, "--chunk-mb", chunk_mb,
               "--force", stdout=subprocess.DEVNULL)
    return static


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="4e6,134e6")
    ap.add_argument("--chunk-mb", default="16,4")
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--in-flight", type=int, default=1048576)
    ap.add_argument("--limit-mb", type=int, default=1024)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--out", default=str(scaling.BENCH / "chunk-size.json"))
    a = ap.parse_args()
    scaling.BENCH.mkdir(parents=True, exist_ok=True)
    scaling.sh("cargo", "build", "--release", "--workspace", "--quiet", cwd=scaling.ROOT)
    sizes = [int(float(s)) for s in a.sizes.split(",") if s]
    chunk_mbs = [int(c) for c in a.chunk_mb.split(",") if c]
    limit, cache_mb, threads = a.limit_mb << 20, a.limit_mb // 2, 2
    stats = scaling.BENCH / "chunk-size-stats.json"
    statics = {(n, c): scene(n, a.res, c) for n in sizes for c in chunk_mbs}
    results = {"date": time.strftime("%Y-%m-%d"), "limit_bytes": limit, "res": a.res,
               "spp": a.spp, "in_flight": a.in_flight, "ram_cache_mb": cache_mb,
               "disk_read_gbps": [scaling.disk_read_gbps(statics[(max(sizes), chunk_mbs[0])])],
               "rows": []}
    runs = {key: [] for key in statics}
    for r in range(a.runs):
        for key, static in statics.items():
            cmd = scaling.render_cmd(static, "pipeline", a.spp, cache_mb, threads, stats,
                                     a.in_flight)
            got = scaling.limited_run(cmd, limit, 24 * 3600)
            runs[key].append(got)
            print(f"round {r + 1}: {key[0]:,} triangles, {key[1]} MiB chunks: "
                  f"{got['wall_s']:.2f} s, {got['read_bytes'] / 1e6:.0f} MB read",
                  file=sys.stderr)
    results["disk_read_gbps"].append(scaling.disk_read_gbps(statics[(max(sizes), chunk_mbs[0])]))
    print(f"disk {results['disk_read_gbps'][0]:.2f} and {results['disk_read_gbps'][1]:.2f} GB/s "
          f"(before and after)\n")
    print("| triangles | chunk MiB | chunks | chunk data MB | wall s (median) | runs | "
          "vs the first size | MB read (median) | peak MB (max) |")
    print("|---|---|---|---|---|---|---|---|---|")
    fits = {c: statistics.median(r["wall_s"] for r in runs[(sizes[0], c)]) for c in chunk_mbs}
    for (n, c), static in statics.items():
        walls = [r["wall_s"] for r in runs[(n, c)]]
        read = statistics.median(r["read_bytes"] for r in runs[(n, c)])
        peak = max(r["peak_bytes"] for r in runs[(n, c)])
        chunks = len([f for f in static.iterdir() if f.name.startswith("chunk")])
        row = {"triangles": n, "chunk_mb": c, "chunks": chunks,
               "data_bytes": scaling.data_bytes(static), "wall_s_runs": walls,
               "read_bytes": read, "peak_bytes": peak}
        results["rows"].append(row)
        print(f"| {n:,} | {c} | {chunks} | {row['data_bytes'] / 1e6:.0f} | "
              f"{statistics.median(walls):.2f} | {' '.join(f'{w:.2f}' for w in walls)} | "
              f"{statistics.median(walls) / fits[c]:.2f}x | {read / 1e6:.0f} | {peak / 1e6:.0f} |")
    Path(a.out).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
