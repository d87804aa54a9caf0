#!/usr/bin/env python3
"""Where a run's chunk reads go over the frame: from a `--trace` file (Chrome trace events),
per equal part of the run's time, the chunk reads started (prefetches and demand reads),
their megabytes, the ray and shadow items traced, and the items traced per read. A tail
where reads serve few items shows as parts with many megabytes and few items.

Usage: tests/bench/trace-reads.py TRACE.json [--parts 10]
"""

import argparse
import json


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("trace")
    ap.add_argument("--parts", type=int, default=10)
    a = ap.parse_args()
    doc = json.load(open(a.trace))
    events = doc["traceEvents"] if isinstance(doc, dict) else doc
    reads = [(e["ts"], e["args"].get("bytes", 0)) for e in events
             if e.get("ph") == "X" and e.get("name") in ("prefetch chunk", "read chunk")]
    traced = [(e["ts"], e["args"]["items"]) for e in events
              if e.get("ph") == "X" and e.get("name") in ("ray_trace", "shadow_trace")
              and e["args"].get("chunk") is not None]
    if not traced:
        raise SystemExit(f"{a.trace}: no ray_trace or shadow_trace tasks on chunks")
    start = min(t for t, _ in reads + traced)
    end = max(t for t, _ in reads + traced)
    span = (end - start) or 1.0
    part = lambda t: min(int((t - start) / span * a.parts), a.parts - 1)  # noqa: E731
    rows = [[0, 0, 0] for _ in range(a.parts)]
    for t, b in reads:
        rows[part(t)][0] += 1
        rows[part(t)][1] += b
    for t, n in traced:
        rows[part(t)][2] += n
    print(f"{a.trace}: {len(reads)} chunk reads, {sum(b for _, b in reads) / 1e6:.0f} MB, "
          f"{sum(n for _, n in traced)} items traced over {span / 1e6:.2f} s\n")
    print("| part of the run | from s | reads | MB read | items traced | items per read |")
    print("|---|---|---|---|---|---|")
    for i, (n, b, items) in enumerate(rows):
        per = f"{items / n:.0f}" if n else "-"
        print(f"| {i + 1} of {a.parts} | {span * i / a.parts / 1e6:.2f} | {n} | {b / 1e6:.0f} "
              f"| {items} | {per} |")


if __name__ == "__main__":
    main()
