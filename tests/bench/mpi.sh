#!/usr/bin/env bash
# What spreading a render over MPI ranks costs on one machine, and how the work spreads when
# one rank is slower. Alternating rounds of the bundled Cornell box at SPP spp:
#   single:  one process with RANKS threads;
#   mpi:     mpirun -np RANKS, one thread per rank;
# whole-process wall time (mpirun included), medians, the ratio mpi/single, and whether the
# images are byte-identical. Then one run with rank 0 at two threads and every other rank at
# one (the slow ones), the ranks sharing the cores, printing the samples each rank took.
# Usage: tests/bench/mpi.sh [SPP] [ROUNDS] [RANKS]
set -euo pipefail
cd "$(dirname "$0")/../.."
spp=${1:-64}
rounds=${2:-5}
ranks=${3:-2}
cargo build --release --workspace --quiet
cargo build --release -p outcore-cli --features mpi --target-dir target/mpi --quiet
out=target/bench/mpi
mkdir -p "$out"
: > "$out/times"
export OUTCORE_PLUGIN_PATH=$PWD/target/release
mpirun=(mpirun --allow-run-as-root --oversubscribe --mca pml ob1 --mca btl self,vader
        --mca oob_tcp_if_include lo)
render=(render --spp "$spp" --gpus 0 --force)
now() { python3 -c 'import time; print(time.monotonic())'; }
for r in $(seq "$rounds"); do
  t0=$(now)
  target/release/outcore "${render[@]}" --threads "$ranks" --out "$out/single.exr" 2>/dev/null
  t1=$(now)
  "${mpirun[@]}" -np "$ranks" target/mpi/release/outcore "${render[@]}" --mpi --threads 1 \
    --out "$out/mpi.exr" 2>/dev/null
  t2=$(now)
  single=$(python3 -c "print($t1 - $t0)")
  mpi=$(python3 -c "print($t2 - $t1)")
  echo "round $r: single $single s, mpi $mpi s"
  echo "$single $mpi" >> "$out/times"
done
python3 - "$out/times" "$ranks" <<'PY'
import statistics, sys
single, mpi = zip(*(map(float, l.split()) for l in open(sys.argv[1])))
s, m = statistics.median(single), statistics.median(mpi)
print(f"median: one process with {sys.argv[2]} threads {s:.2f} s, "
      f"mpirun -np {sys.argv[2]} with one thread each {m:.2f} s: ratio {m / s:.3f}")
PY
if cmp -s "$out/single.exr" "$out/mpi.exr"; then echo "images: identical"; else echo "images: DIFFER"; exit 1; fi
# A slow rank: every rank but rank 0 runs one thread while rank 0 runs two, none bound to a
# core of its own (mpirun binds each rank to one by default, which would even them out).
slow=("${mpirun[@]}" --bind-to none -np 1 target/mpi/release/outcore "${render[@]}" --mpi --threads 2
      --out "$out/slow.exr" --stats "$out/slow.json")
for _ in $(seq 2 "$ranks"); do
  slow+=(: -np 1 target/mpi/release/outcore "${render[@]}" --mpi --threads 1
         --out "$out/slow.exr" --stats "$out/slow.json")
done
"${slow[@]}" 2>/dev/null
python3 - "$out/slow.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
per = s["samples_per_rank"]
print("slow rank: samples per rank", per, "(rank 0 two threads, the others one)")
PY
cmp -s "$out/single.exr" "$out/slow.exr" && echo "slow-rank image: identical" || { echo "slow-rank image: DIFFERS"; exit 1; }
