#!/usr/bin/env bash
# Noise per second against the peers: the bundled Cornell box at 512x512, max depth 8,
# rendered at 64 spp by Mitsuba 3 (render_mitsuba.py, the fastest variant this machine runs)
# and Blender Cycles (render_cycles.py, CPU, box filter, no denoising or adaptive sampling,
# max_bounces 6), and by outcore (CPU threads only, its default sampler), ROUNDS times in
# turn with each round's own seed, every image compared with Mitsuba's 4096-spp reference
# (corrected relMSE). From the medians it prints, per peer, the time outcore needs to reach
# the peer's 64-spp error (Monte Carlo error falling as 1/spp: outcore's time at 64 spp times
# its error over the peer's), divided by the peer's time for its 64 spp; then renders
# outcore at the spp that estimate calls for and reports that render's time and error too.
# Times: the render alone (outcore: the engine run from its stats; Mitsuba: RENDER_TIME;
# Cycles: render_s), 2 threads each.
# Sets up Mitsuba in target/peers/venv and Cycles (bpy 4.5, Python 3.11) in
# target/peers/bpy-venv on first use.
# Usage: tests/bench/noise-per-second.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/../.."
rounds=${1:-3}
peers=../shared/peers
ref=$peers/mitsuba/reference_4096spp.exr
scene=../shared/scenes/cornell
[ -e "$ref" ] || { echo "$ref: missing (the repository's sibling shared/ directory)" >&2; exit 1; }
cargo build --release --workspace --quiet
work=target/peers
mkdir -p "$work"
[ -x "$work/venv/bin/python" ] || python3 -m venv "$work/venv"
"$work/venv/bin/python" -c 'import mitsuba' 2>/dev/null || "$work/venv/bin/python" -m pip install -q mitsuba numpy
[ -x "$work/bpy-venv/bin/python" ] || python3.11 -m venv "$work/bpy-venv"
"$work/bpy-venv/bin/python" -c 'import bpy' 2>/dev/null || "$work/bpy-venv/bin/python" -m pip install -q "bpy==4.5.*" numpy
variant=scalar_rgb
if [ -e /usr/lib/x86_64-linux-gnu/libLLVM-19.so ]; then
  export DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so
  variant=llvm_ad_rgb
fi
out=target/bench/noise
mkdir -p "$out"
: > "$out/runs"
error() { target/release/outcore-compare "$ref" "$1" | awk 'NR == 2 {print $3}'; }
outcore_run() { # SPP SEED NAME: prints "seconds error"
  target/release/outcore render --spp "$1" --max-depth 8 --gpus 0 --threads 2 --seed "$2" \
    --out "$out/$3.exr" --stats "$out/$3.json" --force >/dev/null 2>&1 \
    || { echo "outcore: render failed" >&2; exit 1; }
  t=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["wall_seconds"])' "$out/$3.json")
  echo "$t $(error "$out/$3.exr")"
}
for r in $(seq "$rounds"); do
  t=$("$work/venv/bin/python" "$peers/mitsuba/render_mitsuba.py" "$scene/cornell.obj" "$scene/camera.json" \
    64 8 "$out/mitsuba.exr" "$variant" --seed "$r" | awk '/^RENDER_TIME/ {print $2}')
  e=$(error "$out/mitsuba.exr")
  echo "round $r mitsuba $variant: $t s, relMSE $e"
  echo "mitsuba $t $e" >> "$out/runs"
  t=$("$work/bpy-venv/bin/python" "$peers/cycles/render_cycles.py" "$scene/cornell.obj" "$scene/camera.json" \
    64 8 "$out/cycles.exr" --seed "$r" --threads 2 | awk -F'[= ]' '/^render_s=/ {print $2}')
  e=$(error "$out/cycles.exr")
  echo "round $r cycles: $t s, relMSE $e"
  echo "cycles $t $e" >> "$out/runs"
  read -r t e < <(outcore_run 64 "$r" outcore)
  echo "round $r outcore: $t s, relMSE $e"
  echo "outcore $t $e" >> "$out/runs"
done
python3 - "$out/runs" > "$out/summary" <<'PY'
import math, statistics, sys
runs = {}
for line in open(sys.argv[1]):
    who, t, e = line.split()
    runs.setdefault(who, []).append((float(t), float(e)))
med = {k: (statistics.median(t for t, _ in v), statistics.median(e for _, e in v)) for k, v in runs.items()}
to, eo = med["outcore"]
print(f"outcore 64 spp: {to:.2f} s, relMSE {eo:.6f} (medians of {len(runs['outcore'])})")
for peer in ("mitsuba", "cycles"):
    tp, ep = med[peer]
    need = to * eo / ep
    spp = max(1, math.ceil(64 * eo / ep))
    print(f"{peer} 64 spp: {tp:.2f} s, relMSE {ep:.6f}; outcore reaches it in {need:.2f} s "
          f"({spp} spp): {need / tp:.3f}x {peer}'s time")
    print(f"check {peer} {spp}")
PY
grep -v '^check' "$out/summary"
grep '^check' "$out/summary" | while read -r _ peer spp; do
  read -r t e < <(outcore_run "$spp" 1 "check-$peer")
  echo "check: outcore at $spp spp (seed 1): $t s, relMSE $e (the $peer error it aims at is above)"
done
