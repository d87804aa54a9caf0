#!/usr/bin/env bash
# pbrt-v4 import against scene size: writes pbrt-v4 files of the given triangle counts
# (default 1M and 4M; text trianglemesh shapes of 20000 triangles each, under an area light)
# and preprocesses each under /usr/bin/time -v. Peak RSS must not grow with the file: the
# importer hands triangles on as each shape is read, so it holds one shape at a time.
# Usage: tests/bench/pbrt-stream.sh [TRIANGLES...]
set -euo pipefail
cd "$(dirname "$0")/../.."
counts=("$@")
[ ${#counts[@]} -gt 0 ] || counts=(1000000 4000000)
cargo build --release --workspace --quiet
mkdir -p target/bench
printf '| triangles | pbrt MB | chunks | seconds | triangles/s | peak RSS MB |\n|---|---|---|---|---|---|\n'
for n in "${counts[@]}"; do
  scene=target/bench/pbrt-$n.pbrt
  [ -f "$scene" ] || python3 - "$n" "$scene" <<'PY'
import math, sys
n, path = int(sys.argv[1]), sys.argv[2]
side = 100  # a 100 x 100 grid of quads: 20000 triangles a shape
shapes = max(1, n // (2 * side * side))
per_row = math.ceil(math.sqrt(shapes))
with open(path + ".tmp", "w") as f:
    f.write('LookAt 0 40 -60  0 0 0  0 1 0\nCamera "perspective" "float fov" 45\n'
            'Film "rgb" "integer xresolution" 256 "integer yresolution" 256\nWorldBegin\n'
            'AttributeBegin\nAreaLightSource "diffuse" "rgb L" [8 8 8]\n'
            'Shape "trianglemesh" "point3 P" [-20 30 -20 20 30 -20 20 30 20 -20 30 20] '
            '"integer indices" [0 2 1 0 3 2]\nAttributeEnd\n')
    idx = []
    for j in range(side):
        for i in range(side):
            a = j * (side + 1) + i
            idx += [a, a + 1, a + side + 2, a, a + side + 2, a + side + 1]
    indices = " ".join(map(str, idx))
    for s in range(shapes):
        ox, oz = (s % per_row) - per_row / 2, (s // per_row) - per_row / 2
        pts = []
        for j in range(side + 1):
            for i in range(side + 1):
                x, z = ox + i / side, oz + j / side
                pts.append(f"{x:.5f} {0.2 * math.sin(3 * x) * math.cos(2 * z):.5f} {z:.5f}")
        f.write(f'Shape "trianglemesh" "point3 P" [ {" ".join(pts)} ]\n  "integer indices" [ {indices} ]\n')
import os
os.replace(path + ".tmp", path)
PY
  mb=$(du -m "$scene" | cut -f1)
  out=target/bench/pbrt-$n-static
  log=$(/usr/bin/time -v target/release/outcore preprocess "$scene" --out "$out" --force 2>&1)
  line=$(echo "$log" | grep ' triangles (')
  tris=$(echo "$line" | sed -E 's/^[^:]*: ([0-9]+) triangles.*/\1/')
  chunks=$(echo "$line" | sed -E 's/.* in ([0-9]+) geometry chunks.*/\1/')
  secs=$(echo "$line" | sed -E 's/.* in ([0-9.]+) s \(.*/\1/')
  rss=$(echo "$log" | grep 'Maximum resident' | awk '{print $6}')
  printf '| %s | %s | %s | %s | %.0f | %.0f |\n' "$tris" "$mb" "$chunks" "$secs" "$(echo "$tris / $secs" | bc -l)" "$(echo "$rss / 1024" | bc -l)"
done
