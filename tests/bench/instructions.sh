#!/usr/bin/env bash
# Instruction counts of a render of a Mitsuba peer scene (target/peers/SCENE.json, written
# by tests/bench/mitsuba-peer.sh) under callgrind: deterministic where times drift between
# runs (docs/benchmarks.md), so a change that removes work shows even when a timed A/B
# cannot resolve it (memory stalls do not show here: confirm with tests/bench/peer-ab.sh).
# Prints each build's total instructions, the ratio candidate / baseline, and the
# candidate's twelve costliest functions. The counts are of the whole process, so keep SPP
# small but not so small that start-up and the image write dominate (the default is 2 spp).
#
# valgrind 3.19 does not decode the VPCLMULQDQ instruction that the PNG writer's checksum
# picks on CPUs that have it: the process then ends with SIGILL after the render and the
# EXR. The counts are complete by then; the script checks the EXR was written and the
# summary line is there.
# Usage: tests/bench/instructions.sh [BASELINE_DIR] [SCENE] [SPP]
#   BASELINE_DIR holds a baseline's outcore binary and lib*.so plugins (see peer-ab.sh);
#   without it only this tree's release build is counted.
set -euo pipefail
cd "$(dirname "$0")/../.."
base=${1:-}
scene=${2:-cornell}
spp=${3:-2}
work=target/peers
command -v valgrind >/dev/null || { echo "valgrind: not installed (apt-get install valgrind)" >&2; exit 1; }
[ -e "$work/$scene.json" ] || { echo "$work/$scene.json: missing; run tests/bench/mitsuba-peer.sh once first" >&2; exit 1; }
[ -z "$base" ] || [ -x "$base/outcore" ] || { echo "$base/outcore: no baseline binary there" >&2; exit 1; }
cargo build --release --workspace --quiet
export OUTCORE_CACHE=$PWD/$work/cache
out=$work/instructions
mkdir -p "$out"
# First use preprocesses the scene into the cache: not counted.
target/release/outcore render "$work/$scene.json" --spp 1 --gpus 0 --out "$out/warm.exr" --force >/dev/null 2>&1
count() { # build directory, label
  local exr="$out/$2.exr" cg="$out/$2.callgrind"
  rm -f "$exr" "$cg"
  valgrind --tool=callgrind --callgrind-out-file="$cg" "$1/outcore" render "$work/$scene.json" \
    --spp "$spp" --max-depth 8 --gpus 0 --out "$exr" --force >/dev/null 2>"$out/$2.log" || true
  [ -s "$exr" ] || { echo "$2: the render did not finish; see $out/$2.log" >&2; exit 1; }
  grep -q '^summary:' "$cg" || { echo "$2: no callgrind summary in $cg" >&2; exit 1; }
  awk '/^summary:/ {print $2}' "$cg"
}
ours=$(count target/release candidate)
if [ -n "$base" ]; then
  theirs=$(count "$base" baseline)
  printf '%s, %s spp: baseline %s, candidate %s instructions, candidate / baseline %.3f\n' \
    "$scene" "$spp" "$theirs" "$ours" "$(echo "$ours / $theirs" | bc -l)"
  cmp -s "$out/baseline.exr" "$out/candidate.exr" && echo "images: byte-identical" || echo "images: differ"
else
  printf '%s, %s spp: %s instructions\n' "$scene" "$spp" "$ours"
fi
callgrind_annotate "$out/candidate.callgrind" 2>/dev/null | awk '/file:function/ {on=1; next} on && /^ *[0-9]/ {print; if (++n == 12) exit}' | cut -c1-160
