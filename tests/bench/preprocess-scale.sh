#!/usr/bin/env bash
# Preprocessing throughput and peak memory against scene size: generates scenes of the given
# triangle counts (default 1M 10M 50M) and preprocesses each under /usr/bin/time -v.
# Peak RSS must not grow with the scene: it is bounded by the chunk size, the partition
# sample and one model file at a time.
# Usage: tests/bench/preprocess-scale.sh [TRIANGLES...]
set -euo pipefail
cd "$(dirname "$0")/../.."
counts=("$@")
[ ${#counts[@]} -gt 0 ] || counts=(1000000 10000000 50000000)
cargo build --release --workspace --quiet
mkdir -p target/bench
printf '| triangles | OBJ MB | chunks | seconds | triangles/s | peak RSS MB |\n|---|---|---|---|---|---|\n'
for n in "${counts[@]}"; do
  scene=target/bench/gen-$n.json
  [ -f "$scene" ] || target/release/outcore generate --triangles "$n" --out "$scene" >/dev/null 2>&1
  obj_mb=$(du -sm "target/bench/gen-$n-models" | cut -f1)
  out=target/bench/gen-$n-static
  log=$(/usr/bin/time -v target/release/outcore preprocess "$scene" --out "$out" --force 2>&1)
  line=$(echo "$log" | grep ' triangles (')
  tris=$(echo "$line" | sed -E 's/^[^:]*: ([0-9]+) triangles.*/\1/')
  chunks=$(echo "$line" | sed -E 's/.* in ([0-9]+) geometry chunks.*/\1/')
  secs=$(echo "$line" | sed -E 's/.* in ([0-9.]+) s \(.*/\1/')
  rss=$(echo "$log" | grep 'Maximum resident' | awk '{print $6}')
  printf '| %s | %s | %s | %s | %.0f | %.0f |\n' "$tris" "$obj_mb" "$chunks" "$secs" "$(echo "$tris / $secs" | bc -l)" "$(echo "$rss / 1024" | bc -l)"
done
