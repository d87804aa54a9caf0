#!/usr/bin/env bash
# Render throughput: rays/s (primary + secondary + shadow) and wall time for the bundled
# Cornell box and a generated scene (default 10M triangles), 1 and 2 threads, the kernel
# pipeline against the in-core baseline, alternating runs, median of RUNS.
# Usage: tests/bench/render.sh [TRIANGLES] [RUNS] [CORNELL_SPP] [BIG_SPP]
set -euo pipefail
cd "$(dirname "$0")/../.."
n=${1:-10000000}
runs=${2:-3}
cornell_spp=${3:-16}
big_spp=${4:-4}
cargo build --release --workspace --quiet
mkdir -p target/bench
export OUTCORE_CACHE=$PWD/target/bench/cache
big=target/bench/gen-$n.json
[ -f "$big" ] || target/release/outcore generate --triangles "$n" --out "$big" >/dev/null 2>&1
[ -d "target/bench/gen-$n-static" ] || target/release/outcore preprocess "$big" --out "target/bench/gen-$n-static" >/dev/null 2>&1
# Warm the Cornell cache.
target/release/outcore render --spp 1 --out target/bench/warm.exr --force >/dev/null 2>&1
stat() { python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); print(d["wall_seconds"])' "$1"; }
rays() {
  python3 - "$1" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
if "rays" in d:
    print(d["rays"]); sys.exit()
k = d["kernels"]
def traced(name):
    items = sum(k[name][p]["items_in"] for p in ("cpu", "gpu"))
    return items - k[name]["ports"].get("continue", 0)
print(traced("ray_trace") + traced("shadow_trace"))
PY
}
printf '| scene | spp | threads | engine | wall s (median of %d) | Mrays/s | command |\n|---|---|---|---|---|---|---|\n' "$runs"
for scene in cornell big; do
  if [ $scene = cornell ]; then arg=""; spp=$cornell_spp; label="Cornell box (bundled)"; else arg="target/bench/gen-$n-static"; spp=$big_spp; label="generated, $n triangles"; fi
  for threads in 1 2; do
    declare -A times=() ; declare -A ray=()
    for r in $(seq "$runs"); do
      for engine in pipeline incore; do
        target/release/outcore render $arg --spp "$spp" --threads "$threads" --engine $engine \
          --out target/bench/bench.exr --stats target/bench/bench-stats.json --force >/dev/null 2>&1
        times[$engine]+="$(stat target/bench/bench-stats.json) "
        ray[$engine]=$(rays target/bench/bench-stats.json)
      done
    done
    for engine in pipeline incore; do
      median=$(printf '%s\n' ${times[$engine]} | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}')
      printf '| %s | %s | %s | %s | %.2f | %.2f | `outcore render %s --spp %s --threads %s --engine %s` |\n' \
        "$label" "$spp" "$threads" "$engine" "$median" "$(echo "${ray[$engine]} / $median / 1000000" | bc -l)" "$arg" "$spp" "$threads" "$engine"
    done
    unset times ray
  done
done
