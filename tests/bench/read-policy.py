#!/usr/bin/env python3
"""Chunk-read policies on a scene larger than memory: outcore alone, under the same cgroup
memory limit as scaling.py, with variants of its read settings run alternately, median of
RUNS. Reports wall time, bytes read from storage, prefetches and the evictions prefetches
made, so a policy's cost in extra reads shows next to its effect on time.

Variants (each a set of `--set` overrides and a thread count):
  default        scaling.py's settings: O_DIRECT reads (storage.page_cache=bypass), each
                 split into up to 8 concurrent segments of at least 1 MiB, prefetch into
                 free room, 4 I/O threads that a thread with no work in RAM starts reads
                 ahead on (storage.read_ahead_when_idle), one execution thread per core,
                 small batches' chunks read in a sweep over chunk ids
                 (storage.read_order=sweep)
  largest-first  storage.read_order=largest: the absent chunk with the most queued items
                 first, however small (the paper's tie rule)
  evict-idle     storage.prefetch_evicts_idle=true
  evict-idle-io4 the same with storage.io_threads=4
  when-dry       storage.prefetch_when_dry=true: with no full batch left in RAM, a prefetch
                 may evict chunks with under a quarter of its pending items
  own-reads      storage.read_ahead_when_idle=false, storage.io_threads=1 (the default until
                 2026-12-16): a thread with no work in RAM reads the chunk it picked itself,
                 instead of starting up to io_threads reads ahead and waiting for one
  io8            storage.io_threads=8: up to 8 reads ahead in flight instead of 4
  threads-2x     twice as many execution threads as cores (more demand reads in flight)
  reads-first    the CPU category list with P&!G&!T (start a read) before P&T (wait for a
                 chunk another thread is reading), so threads read different chunks at once
  one-segment    storage.read_segments=1: each chunk read is one sequential request
  drop           storage.page_cache=drop: buffered reads whose pages are dropped after
                 each read, instead of O_DIRECT
  drop-one-segment  both
  no-spill       pools.spill_above_bytes=0 with a 384 MiB transient pool: queues stay in RAM
                 (what spilling costs; on a scene larger than memory this may not fit the
                 limit)
  no-spill-same-pool  pools.spill_above_bytes=0 with the default 128 MiB pool: only the
                 spilling differs (sources pause sooner instead)

Needs root (see scaling.py) and the scene scaling.py generates for --size.

Usage: tests/bench/read-policy.py [--size 64e6] [--spp 64] [--in-flight 1048576]
       [--limit-mb 1024] [--runs 3] [--variants default,evict-idle,evict-idle-io4,threads-2x,reads-first]
"""

import argparse
import json
import os
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scaling  # noqa: E402

CORES = os.cpu_count()
VARIANTS = {
    "default": ([], CORES),
    "largest-first": (['storage.read_order="largest"'], CORES),
    "evict-idle": (["storage.prefetch_evicts_idle=true"], CORES),
    "evict-idle-io4": (["storage.prefetch_evicts_idle=true", "storage.io_threads=4"], CORES),
    "when-dry": (["storage.prefetch_when_dry=true"], CORES),
    "own-reads": (["storage.read_ahead_when_idle=false", "storage.io_threads=1"], CORES),
    "io8": (["storage.io_threads=8"], CORES),
    "threads-2x": ([], 2 * CORES),
    "reads-first": (['scheduler.cpu=["P&C","S&C","P&N","P&!G&!T","P&T","P&!G","S&N","S&T&!G",'
                     '"~P&N","~P&C&!G","~P&C","S&!G","~P&T&!G","~P&!G","P&G"]'], CORES),
    "one-segment": (["storage.read_segments=1"], CORES),
    "drop": (["storage.page_cache=drop"], CORES),
    "drop-one-segment": (["storage.page_cache=drop", "storage.read_segments=1"], CORES),
    "no-spill": (["pools.spill_above_bytes=0", f"pools.transient_bytes={384 << 20}"], CORES),
    # The same pool as the default (scaling.py's 128 MiB), so only the spilling differs.
    "no-spill-same-pool": (["pools.spill_above_bytes=0"], CORES),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", default="64e6")
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--in-flight", type=int, default=1048576)
    ap.add_argument("--limit-mb", type=int, default=1024)
    ap.add_argument("--res", type=int, default=128)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    a = ap.parse_args()
    names = a.variants.split(",")
    for n in names:
        if n not in VARIANTS:
            sys.exit(f"unknown variant {n!r}; known: {', '.join(VARIANTS)}")
    scaling.sh("cargo", "build", "--release", "--workspace", "--quiet", cwd=scaling.ROOT)
    static = scaling.scene(int(float(a.size)), a.res)
    stats = scaling.BENCH / "read-policy-stats.json"
    cache_mb = a.limit_mb // 2
    got = {n: [] for n in names}
    for _ in range(a.runs):
        for n in names:
            sets, threads = VARIANTS[n]
            cmd = scaling.render_cmd(static, "pipeline", a.spp, cache_mb, threads, stats,
                                     a.in_flight)
            for s in sets:
                cmd += ["--set", s]
            r = scaling.limited_run(cmd, a.limit_mb << 20, 24 * 3600)
            c = json.loads(stats.read_text())["cache"]
            got[n].append((r["wall_s"], c["storage_bytes_read"], c["prefetches"],
                           c["prefetch_evictions"]))
    db = scaling.data_bytes(static)
    print(f"## Chunk-read policies ({int(float(a.size)):,} triangles, {db / 1e6:.0f} MB of chunks, "
          f"{a.limit_mb} MiB limit, {cache_mb} MiB RAM cache, {a.res}x{a.res}, {a.spp} spp, "
          f"{a.in_flight} paths in flight, {CORES} cores, median of {a.runs})\n")
    print("| variant | settings | threads | wall s | vs default | GB read | prefetches | "
          "prefetch evictions |")
    print("|---|---|---|---|---|---|---|---|")
    med = {n: [statistics.median(x[i] for x in got[n]) for i in range(4)] for n in names}
    base = med[names[0]][0]
    for n in names:
        w, b, p, e = med[n]
        sets, threads = VARIANTS[n]
        shown = " ".join(f"`{x}`" for x in sets) if n != "reads-first" else "`scheduler.cpu`: P&!G&!T before P&T"
        print(f"| {n} | {shown or '(none)'} | {threads} | {w:.1f} | {w / base:.2f}x | "
              f"{b / 1e9:.1f} | {p:.0f} | {e:.0f} |")


if __name__ == "__main__":
    main()
