#!/usr/bin/env python3
"""How deep a cell's geometry boxes should go: the scaling scenes rendered with the boxes of
their chunks' BVH nodes DEPTH levels below the root, for several depths, alternating runs,
median of RUNS, under scaling.py's settings (same cgroup memory limit, cache, paths in
flight and read policy).

The preprocessor writes the boxes of one depth (`GEOMETRY_BOX_DEPTH` in
preprocess/src/chunks.rs). For each depth this writes a copy of the scene's manifest whose
cells carry boxes of that depth, taken from the chunks' own quantized nodes (rounded
outwards, and widened by one more quantization step), next to links to the same chunk
files (`target/bench/scale-N-RES-depthD`), so every depth reads the same bytes per chunk and
only the boxes differ. Reports wall time, bytes read and the queue filters' CPU time (what
the box tests cost).

Needs root (see scaling.py) and the scenes scaling.py generates for the sizes.

Usage: tests/bench/geometry-depth.py [--sizes 106e6,4e6] [--depths 5,6,7] [--runs 3]
       [--spp 64] [--in-flight 1048576] [--limit-mb 1024]
"""

import argparse
import json
import statistics
import struct
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scaling  # noqa: E402

CHUNK_HEADER = 64
GEOM_HEADER = 96
NODE = 16


def boxes_at(chunk_file, depth):
    """The boxes of the chunk's BVH nodes `depth` levels down (and of leaves above that)."""
    with open(chunk_file, "rb") as f:
        f.seek(CHUNK_HEADER)
        h = struct.unpack("<24f", f.read(GEOM_HEADER))
        origin, step = h[16:19], h[20:23]

        def node(i):
            f.seek(CHUNK_HEADER + GEOM_HEADER + NODE * i)
            q = struct.unpack("<6HI", f.read(NODE))
            lo = [origin[a] + q[a] * step[a] - step[a] for a in range(3)]
            hi = [origin[a] + q[3 + a] * step[a] + step[a] for a in range(3)]
            return lo, hi, q[6] & 15, q[6] >> 4

        out, stack = [], [(0, 0)]
        while stack:
            i, d = stack.pop()
            lo, hi, prims, first = node(i)
            if prims > 0 or d == depth:
                out.append([lo, hi])
            else:
                stack += [(first + 1, d + 1), (first, d + 1)]
        return out


def scene_at_depth(static, depth):
    dst = static.with_name(static.name.replace("-static", f"-depth{depth}"))
    dst.mkdir(exist_ok=True)
    manifest = json.loads((static / "manifest.json").read_text())
    files = {c["id"]: c["file"] for c in manifest["chunks"]}
    for f in static.iterdir():
        link = dst / f.name
        if f.name != "manifest.json" and not link.exists():
            link.symlink_to(f.resolve())
    for cell in manifest["application"]["pt"]["top"]["cells"]:
        if cell.get("chunk") is not None:
            cell["geometry"] = boxes_at(static / files[cell["chunk"]], depth)
    (dst / "manifest.json").write_text(json.dumps(manifest))
    return dst


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="106e6,4e6")
    ap.add_argument("--depths", default="5,6,7")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--in-flight", type=int, default=1048576)
    ap.add_argument("--limit-mb", type=int, default=1024)
    ap.add_argument("--res", type=int, default=128)
    a = ap.parse_args()
    scaling.sh("cargo", "build", "--release", "--workspace", "--quiet", cwd=scaling.ROOT)
    sizes = [int(float(s)) for s in a.sizes.split(",")]
    depths = [int(d) for d in a.depths.split(",")]
    scenes = {(n, d): scene_at_depth(scaling.scene(n, a.res), d) for n in sizes for d in depths}
    stats = scaling.BENCH / "geometry-depth-stats.json"
    got = {k: [] for k in scenes}
    for _ in range(a.runs):
        for key, static in scenes.items():
            cmd = scaling.render_cmd(static, "pipeline", a.spp, a.limit_mb // 2, 2, stats,
                                     a.in_flight)
            r = scaling.limited_run(cmd, a.limit_mb << 20, 24 * 3600)
            s = json.loads(stats.read_text())
            filt = sum(s["kernels"][k]["queue_filter_seconds"] for k in ("ray_trace", "shadow_trace"))
            got[key].append((r["wall_s"], s["cache"]["storage_bytes_read"], filt))
    print(f"## Geometry-box depth ({a.limit_mb} MiB limit, {a.limit_mb // 2} MiB RAM cache, "
          f"{a.res}x{a.res}, {a.spp} spp, {a.in_flight} paths in flight, median of {a.runs})\n")
    print("| triangles | levels | boxes | wall s | GB read | queue-filter CPU s |")
    print("|---|---|---|---|---|---|")
    for (n, d), static in scenes.items():
        cells = json.loads((static / "manifest.json").read_text())["application"]["pt"]["top"]["cells"]
        boxes = sum(len(c.get("geometry", [])) for c in cells)
        w, b, f = (statistics.median(x[i] for x in got[(n, d)]) for i in range(3))
        print(f"| {n:,} | {d} | {boxes} | {w:.2f} | {b / 1e9:.2f} | {f:.2f} |")


if __name__ == "__main__":
    main()
