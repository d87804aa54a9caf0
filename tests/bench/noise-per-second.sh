#!/usr/bin/env bash
# Noise per second against the peers: the bundled Cornell box at 512x512, max depth 8,
# rendered at 64 spp by Mitsuba 3 (render_mitsuba.py, the fastest variant this machine runs)
# and Blender Cycles (render_cycles.py, CPU, box filter, no denoising or adaptive sampling,
# max_bounces 6), and by outcore (CPU threads only, its default sampler), ROUNDS times in
# turn with each round's own seed, every image compared with Mitsuba's 4096-spp reference
# (corrected relMSE); then the environment-lit scene of tests/fixtures/references
# (make_references.py envmap: glass, gold and diffuse spheres under sky.exr, 128x128)
# by Mitsuba and outcore the same way against its reference (Cycles has no script for it).
# From the medians it estimates, per peer, the spp at which outcore reaches the peer's 64-spp
# error (Monte Carlo error falling as 1/spp), renders outcore there (ROUNDS seeds), raises
# the spp by the error still missing until the median error reaches it, and prints that
# median time divided by the peer's median time for its 64 spp.
# Times: the render alone (outcore: the engine run from its stats; Mitsuba: RENDER_TIME;
# Cycles: render_s), 2 threads each.
# Sets up Mitsuba in target/peers/venv and Cycles (bpy 4.5, Python 3.11) in
# target/peers/bpy-venv on first use.
# Usage: [SCENES="cornell envmap"] tests/bench/noise-per-second.sh [ROUNDS]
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
refs=tests/fixtures/references
"$work/venv/bin/python" "$refs/make_references.py" outcore-scene envmap "$out"
error() { target/release/outcore-compare "$1" "$2" | awk 'NR == 2 {print $3}'; }
outcore_run() { # SCENE REF SPP SEED NAME: prints "seconds error"
  target/release/outcore render ${1:+"$1"} --spp "$3" --max-depth 8 --gpus 0 --threads 2 \
    --seed "$4" --out "$out/render-$5.exr" --stats "$out/render-$5.json" --force >/dev/null 2>&1 \
    || { echo "outcore: render failed" >&2; exit 1; }
  t=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["wall_seconds"])' "$out/render-$5.json")
  echo "$t $(error "$2" "$out/render-$5.exr")"
}
# SCENE_NAME OUTCORE_SCENE REF PEERS...: the rounds, the medians and the checks of one scene.
measure() {
  local name=$1 oscene=$2 ref=$3
  shift 3
  : > "$out/$name.runs"
  for r in $(seq "$rounds"); do
    for peer in "$@"; do
      case $peer in
        mitsuba-cornell)
          t=$("$work/venv/bin/python" "$peers/mitsuba/render_mitsuba.py" "$scene/cornell.obj" \
            "$scene/camera.json" 64 8 "$out/peer.exr" "$variant" --seed "$r" | awk '/^RENDER_TIME/ {print $2}') ;;
        mitsuba-envmap)
          t=$("$work/venv/bin/python" "$refs/make_references.py" time envmap 64 "$r" "$out/peer.exr" \
            | awk '/^RENDER_TIME/ {print $2}') ;;
        cycles-cornell)
          t=$("$work/bpy-venv/bin/python" "$peers/cycles/render_cycles.py" "$scene/cornell.obj" \
            "$scene/camera.json" 64 8 "$out/peer.exr" --seed "$r" --threads 2 \
            | awk -F'[= ]' '/^render_s=/ {print $2}') ;;
      esac
      e=$(error "$ref" "$out/peer.exr")
      echo "$name round $r $peer: $t s, relMSE $e"
      echo "${peer%-*} $t $e" >> "$out/$name.runs"
    done
    read -r t e < <(outcore_run "$oscene" "$ref" 64 "$r" "$name")
    echo "$name round $r outcore: $t s, relMSE $e"
    echo "outcore $t $e" >> "$out/$name.runs"
  done
  python3 - "$out/$name.runs" > "$out/$name.summary" <<'PY'
import math, statistics, sys
runs = {}
for line in open(sys.argv[1]):
    who, t, e = line.split()
    runs.setdefault(who, []).append((float(t), float(e)))
med = {k: (statistics.median(t for t, _ in v), statistics.median(e for _, e in v)) for k, v in runs.items()}
to, eo = med.pop("outcore")
print(f"outcore 64 spp: {to:.2f} s, relMSE {eo:.6f} (medians of {len(runs['outcore'])})")
for peer, (tp, ep) in med.items():
    print(f"{peer} 64 spp: {tp:.2f} s, relMSE {ep:.6f}")
    print(f"check {peer} {max(1, math.ceil(64 * eo / ep))} {ep} {tp}")
PY
  grep -v '^check' "$out/$name.summary" | sed "s/^/$name: /"
  # Error falls as 1/spp only roughly (Sobol points beat it at powers of two and miss it
  # between them): render at the estimate (ROUNDS seeds, medians) and raise the spp by the
  # error still missing until the median reaches the peer's error (at most four tries).
  grep '^check' "$out/$name.summary" | while read -r _ peer spp target tp; do
    for try in 1 2 3 4; do
      : > "$out/$name.check"
      for r in $(seq "$rounds"); do
        outcore_run "$oscene" "$ref" "$spp" "$r" "$name-check" >> "$out/$name.check"
      done
      read -r t e < <(python3 -c 'import statistics as s, sys; r = [l.split() for l in open(sys.argv[1])]; print(s.median(float(x[0]) for x in r), s.median(float(x[1]) for x in r))' "$out/$name.check")
      echo "$name: outcore at $spp spp (medians of $rounds): $t s, relMSE $e (aim: $peer's $target)"
      python3 -c 'import sys; sys.exit(float(sys.argv[1]) > float(sys.argv[2]))' "$e" "$target" && break
      spp=$(python3 -c 'import math,sys; print(math.ceil(int(sys.argv[1]) * float(sys.argv[2]) / float(sys.argv[3])))' "$spp" "$e" "$target")
    done
    python3 -c 'import sys; t, tp = map(float, sys.argv[1:3]); print(f"{sys.argv[3]}: outcore reaches {sys.argv[4]}'"'"'s 64-spp error in {t:.2f} s, {t / tp:.3f}x its time")' \
      "$t" "$tp" "$name" "$peer"
  done
}
for s in ${SCENES:-cornell envmap}; do
  case $s in
    cornell) measure cornell "" "$ref" mitsuba-cornell cycles-cornell ;;
    envmap) measure envmap "$out/envmap.json" "$refs/cornell_envmap_ref.exr" mitsuba-envmap ;;
    *) echo "SCENES: $s is not cornell or envmap" >&2; exit 1 ;;
  esac
done
