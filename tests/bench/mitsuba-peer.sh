#!/usr/bin/env bash
# Peer timing against Mitsuba 3: the bundled Cornell box and a bunny-in-box scene (the
# Stanford bunny, 69K triangles, on the Cornell box's floor) rendered by outcore and by
# Mitsuba 3 (scalar_rgb and llvm_ad_rgb) at equal resolution (512x512), spp and max depth
# (8), alternating runs, median of RUNS. Reports outcore / fastest Mitsuba variant, on
# render time (outcore: the engine run from its stats; Mitsuba: render_mitsuba.py's
# RENDER_TIME, which includes llvm's kernel compilation, as a warm second run would not).
# Sets up Mitsuba in target/peers/venv (pip install mitsuba numpy) on first use; llvm_ad_rgb
# needs libLLVM 19 (apt-get install libllvm19; see ../shared/peers/mitsuba/README.txt).
# Usage: tests/bench/mitsuba-peer.sh [SPP] [RUNS]
set -euo pipefail
cd "$(dirname "$0")/../.."
spp=${1:-64}
runs=${2:-3}
peers=../shared/peers/mitsuba
work=target/peers
cargo build --release --workspace --quiet
mkdir -p "$work"
[ -x "$work/venv/bin/python" ] || python3 -m venv "$work/venv"
"$work/venv/bin/python" -c 'import mitsuba' 2>/dev/null || "$work/venv/bin/python" -m pip install -q mitsuba numpy
variants="scalar_rgb"
if [ -e /usr/lib/x86_64-linux-gnu/libLLVM-19.so ]; then
  export DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so
  variants="scalar_rgb llvm_ad_rgb"
fi
assets=preprocess/assets
cp "$assets/cornell/cornell.obj" "$assets/cornell/cornell.mtl" "$assets/cornell/camera.json" "$work/"
# bunny-in-box: one OBJ, so both renderers read the same triangles; the bunny is white,
# scaled 1500x, standing on the floor in the middle; vertex normals dropped (both shade flat).
python3 - "$assets/models/stanford-bunny.obj" "$work" <<'PY'
import sys
bunny, work = sys.argv[1], sys.argv[2]
box = open(f"{work}/cornell.obj").read().splitlines()
nv = sum(1 for l in box if l.startswith("v "))
out = box + ["usemtl white"]
verts, faces = [], []
for l in open(bunny):
    t = l.split()
    if not t:
        continue
    if t[0] == "v":
        verts.append([float(x) for x in t[1:4]])
    elif t[0] == "f":
        faces.append([int(x.split("/")[0]) for x in t[1:]])
ymin = min(v[1] for v in verts)
for x, y, z in verts:
    out.append(f"v {278 + 1500 * x:.4f} {1500 * (y - ymin):.4f} {200 + 1500 * z:.4f}")
for f in faces:
    out.append("f " + " ".join(str(i + nv) for i in f))
open(f"{work}/bunny-in-box.obj", "w").write("\n".join(out) + "\n")
PY
grep -q '^newmtl white' "$work/cornell.mtl" || { echo "cornell.mtl has no material named white" >&2; exit 1; }
for s in cornell bunny-in-box; do
  python3 - "$work" "$s" <<'PY'
import json, sys
work, name = sys.argv[1], sys.argv[2]
cam = {k: v for k, v in json.load(open(f"{work}/camera.json")).items() if k in ("eye", "target", "up", "fov_y_deg", "width", "height")}
json.dump({"camera": cam, "models": [{"obj": f"{name}.obj"}], "render": {"spp": 64, "max_depth": 8}},
          open(f"{work}/{name}.json", "w"))
PY
done
export OUTCORE_CACHE=$PWD/$work/cache
median() { printf '%s\n' $1 | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
printf '| scene | renderer | render s (median of %s) | outcore / this |\n|---|---|---|---|\n' "$runs"
for s in cornell bunny-in-box; do
  # First use preprocesses the scene into the cache: not timed.
  target/release/outcore render "$work/$s.json" --spp 1 --gpus 0 --out "$work/warm.exr" --force >/dev/null 2>&1
  declare -A t=()
  for r in $(seq "$runs"); do
    target/release/outcore render "$work/$s.json" --spp "$spp" --max-depth 8 --gpus 0 \
      --out "$work/$s-outcore.exr" --stats "$work/stats.json" --force >/dev/null 2>&1
    t[outcore]+="$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["wall_seconds"])' "$work/stats.json") "
    for v in $variants; do
      line=$("$work/venv/bin/python" "$peers/render_mitsuba.py" "$work/$s.obj" "$work/camera.json" "$spp" 8 \
        "$work/$s-$v.exr" "$v" --seed "$r" 2>&1 | grep RENDER_TIME)
      t[$v]+="$(echo "$line" | awk '{print $2}') "
    done
  done
  ours=$(median "${t[outcore]}")
  best=""
  for v in $variants; do
    m=$(median "${t[$v]}")
    if [ -z "$best" ] || [ "$(echo "$m < $best" | bc -l)" = 1 ]; then best=$m; fi
    printf '| %s | Mitsuba 3 %s | %.2f | %.2f |\n' "$s" "$v" "$m" "$(echo "$ours / $m" | bc -l)"
  done
  printf '| %s | outcore (2 threads) | %.2f | ratio to the fastest Mitsuba: **%.2f** |\n' "$s" "$ours" "$(echo "$ours / $best" | bc -l)"
  unset t
done
