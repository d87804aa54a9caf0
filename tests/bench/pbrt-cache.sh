#!/usr/bin/env bash
# A render of a cached pbrt-v4 scene with the cache's list of the files the scene reads,
# against the same render with the list removed first (so that the scene's bytes are
# scanned again), alternating: whole-process wall time of `outcore render FILE --spp 1`.
# FILE defaults to the 4M-triangle file tests/bench/pbrt-stream.sh writes (made here if
# missing); the scene is preprocessed once, into a cache of its own, before the timed runs.
# Usage: tests/bench/pbrt-cache.sh [FILE] [RUNS]
set -euo pipefail
cd "$(dirname "$0")/../.."
file=${1:-target/bench/pbrt-4000000.pbrt}
runs=${2:-3}
[ -f "$file" ] || tests/bench/pbrt-stream.sh 4000000 >/dev/null
cargo build --release --workspace --quiet
export OUTCORE_CACHE=$PWD/target/bench/pbrt-cache
render=(target/release/outcore render "$file" --spp 1 --gpus 0 --force --out target/bench/pbrt-cache.exr)
"${render[@]}" >/dev/null 2>&1
now() { python3 -c 'import time; print(time.monotonic())'; }
echo "$(du -m "$file" | cut -f1) MB: $file"
for r in $(seq "$runs"); do
  t0=$(now); "${render[@]}" >/dev/null 2>&1; t1=$(now)
  rm -f "$OUTCORE_CACHE"/scenes/.pbrt-references-*
  "${render[@]}" >/dev/null 2>&1; t2=$(now)
  python3 -c "print('round $r: with the list %.2f s, scanned %.2f s' % ($t1 - $t0, $t2 - $t1))"
done
