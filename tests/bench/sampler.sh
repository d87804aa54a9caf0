#!/usr/bin/env bash
# The sampler's noise per second: the bundled Cornell box at 512x512, SPP spp, depth 8, CPU
# threads only, rendered ROUNDS times by each sampler in turn (independent, then Owen-scrambled
# Sobol, each round with its own seed) and compared with Mitsuba 3's 4096-spp reference in
# ../shared/peers/mitsuba. Prints each run's engine time (from the stats) and relMSE, the
# medians, and the time each sampler needs for the independent sampler's error at SPP
# (Monte Carlo error falling as 1/spp, which for Sobol points is the conservative rate).
# Usage: tests/bench/sampler.sh [SPP] [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/../.."
spp=${1:-64}
rounds=${2:-3}
ref=../shared/peers/mitsuba/reference_4096spp.exr
[ -e "$ref" ] || { echo "$ref: missing (the repository's sibling shared/ directory)" >&2; exit 1; }
cargo build --release --workspace --quiet
out=target/bench/sampler
mkdir -p "$out"
: > "$out/runs"
for r in $(seq "$rounds"); do
  for sampler in independent sobol; do
    target/release/outcore render --spp "$spp" --max-depth 8 --gpus 0 --seed "$r" \
      --sampler "$sampler" --out "$out/$sampler.exr" --stats "$out/$sampler.json" --force \
      >/dev/null 2>&1 || { echo "$sampler: render failed" >&2; exit 1; }
    t=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["wall_seconds"])' "$out/$sampler.json")
    e=$(target/release/outcore-compare "$ref" "$out/$sampler.exr" | awk 'NR == 2 {print $2}')
    echo "round $r $sampler: $t s, relMSE $e"
    echo "$sampler $t $e" >> "$out/runs"
  done
done
python3 - "$out/runs" "$spp" <<'PY'
import statistics, sys
runs = {}
for line in open(sys.argv[1]):
    sampler, t, e = line.split()
    runs.setdefault(sampler, []).append((float(t), float(e)))
med = {k: (statistics.median(t for t, _ in v), statistics.median(e for _, e in v)) for k, v in runs.items()}
(ti, ei), (ts, es) = med["independent"], med["sobol"]
print(f"{sys.argv[2]} spp, medians of {len(runs['sobol'])}: independent {ti:.2f} s relMSE {ei:.6f}; sobol {ts:.2f} s relMSE {es:.6f}")
print(f"sobol / independent: time {ts / ti:.3f}, relMSE {es / ei:.3f}, time to the independent sampler's error {ts * es / (ti * ei):.3f}")
PY
