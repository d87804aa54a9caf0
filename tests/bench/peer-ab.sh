#!/usr/bin/env bash
# A/B of two outcore builds on the Mitsuba peer scenes: alternating renders of
# target/peers/SCENE.json (written by tests/bench/mitsuba-peer.sh) by the baseline build in
# BASELINE_DIR and by this tree's release build, at 512x512, SPP spp, max depth 8, CPU
# threads only. Prints each run's engine time (from the stats) and peak resident set
# (/usr/bin/time), the medians and their ratios, and whether the two builds' last images are
# byte-identical. RES=N renders at NxN instead (a copy of the scene JSON with that camera).
# CANDIDATE_ARGS adds arguments to the candidate's renders (e.g. "--sampler independent", to
# compare with a baseline that predates the Sobol sampler).
# Usage: [RES=N] [CANDIDATE_ARGS=...] tests/bench/peer-ab.sh BASELINE_DIR [SCENE] [SPP] [ROUNDS]
#   BASELINE_DIR holds the baseline's outcore binary and its lib*.so plugins, e.g. from
#   git stash && cargo build --release --workspace && cp target/release/{outcore,lib*.so} DIR
set -euo pipefail
cd "$(dirname "$0")/../.."
base=${1:?usage: tests/bench/peer-ab.sh BASELINE_DIR [SCENE] [SPP] [ROUNDS]}
scene=${2:-cornell}
spp=${3:-64}
rounds=${4:-4}
work=target/peers
[ -x "$base/outcore" ] || { echo "$base/outcore: no baseline binary there" >&2; exit 1; }
[ -e "$work/$scene.json" ] || { echo "$work/$scene.json: missing; run tests/bench/mitsuba-peer.sh once first" >&2; exit 1; }
cargo build --release --workspace --quiet
export OUTCORE_CACHE=$PWD/$work/cache
out=$work/ab
mkdir -p "$out"
: > "$out/times"
json=$work/$scene.json
if [ -n "${RES:-}" ]; then
  json=$out/$scene-$RES.json
  python3 - "$work/$scene.json" "$json" "$RES" "$PWD/$work" <<'PY'
import json, os, sys
src, dst, res, work = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
doc = json.load(open(src))
doc["camera"]["width"] = doc["camera"]["height"] = res
for m in doc["models"]:
    m["obj"] = os.path.join(work, m["obj"])
json.dump(doc, open(dst, "w"))
PY
  # Preprocesses the copy (its OBJ path differs, so its cache entry does too): not timed.
  target/release/outcore render "$json" --spp 1 --gpus 0 --out "$out/warm.exr" --force >/dev/null 2>&1
fi
for r in $(seq "$rounds"); do
  for build in baseline candidate; do
    bin=target/release/outcore
    extra=${CANDIDATE_ARGS:-}
    [ "$build" = baseline ] && bin=$base/outcore && extra=
    # shellcheck disable=SC2086
    /usr/bin/time -f %M -o "$out/rss-$build" "$bin" render "$json" --spp "$spp" --max-depth 8 --gpus 0 $extra \
      --out "$out/$scene-$build.exr" --stats "$out/stats-$build.json" --force >/dev/null 2>&1 \
      || { echo "$build: render failed" >&2; exit 1; }
    t=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["wall_seconds"])' "$out/stats-$build.json")
    kb=$(tail -1 "$out/rss-$build")
    echo "round $r $build: $t s, peak resident $((kb / 1024)) MiB"
    echo "$build $t $kb" >> "$out/times"
  done
done
python3 - "$out/times" "$scene" "$spp" <<'PY'
import statistics, sys
runs = {}
for line in open(sys.argv[1]):
    build, t, kb = line.split()
    runs.setdefault(build, []).append((float(t), int(kb) / 1024))
b, c = (statistics.median(t for t, _ in runs[k]) for k in ("baseline", "candidate"))
mb, mc = (statistics.median(m for _, m in runs[k]) for k in ("baseline", "candidate"))
print(f"{sys.argv[2]}, {sys.argv[3]} spp: baseline {b:.2f} s, candidate {c:.2f} s (medians of {len(runs['baseline'])}), candidate / baseline {c / b:.3f}")
print(f"peak resident: baseline {mb:.0f} MiB, candidate {mc:.0f} MiB, candidate / baseline {mc / mb:.3f}")
PY
if cmp -s "$out/$scene-baseline.exr" "$out/$scene-candidate.exr"; then
  echo "images: byte-identical"
else
  echo "images: differ"
fi
