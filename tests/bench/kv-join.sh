#!/usr/bin/env bash
# Out-of-core key-value join: storage bytes read per data byte and wall time, with the RAM
# cache at 1/8 of the data and at all of it, for 1 and 2 CPU threads (median of RUNS runs).
# Usage: tests/bench/kv-join.sh [KEY_SPACE] [KEYS] [RUNS]
set -euo pipefail
cd "$(dirname "$0")/../.."
key_space=${1:-8000000}
keys=${2:-8000000}
runs=${3:-3}
cargo build --release --workspace --quiet
data=target/bench/kv-data-$key_space
[ -d "$data" ] || target/release/kv-gen --out "$data" --key-space "$key_space" --keys-per-chunk $((key_space / 32))
bytes=$(du -sb "$data" | cut -f1)
pipeline=pipelines/examples/kv-join.json
printf '| threads | RAM cache | checksum | storage read / data | wall s (median of %d) |\n|---|---|---|---|---|\n' "$runs"
for threads in 1 2; do
  for frac in 8 1; do
    ram=$((bytes / frac))
    times=()
    for _ in $(seq "$runs"); do
      out=$(target/release/outcore run "$pipeline" --threads "$threads" \
        --set "static_data=\"$PWD/$data\"" --set cache.ram_bytes=$ram \
        --set kernels.source.config.keys=$keys --stats target/bench/kv-stats.json --force 2>/dev/null)
      times+=("$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["wall_seconds"])' target/bench/kv-stats.json)")
    done
    ratio=$(python3 -c 'import json,sys; print("%.3f" % json.load(open(sys.argv[1]))["static_data"]["storage_bytes_read_per_data_byte"])' target/bench/kv-stats.json)
    checksum=$(echo "$out" | python3 -c 'import json,sys; print(json.loads(sys.stdin.read().split(": ",1)[1])["checksum"])')
    median=$(printf '%s\n' "${times[@]}" | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}')
    label=$([ "$frac" = 1 ] && echo "all ($ram B)" || echo "1/$frac ($ram B)")
    printf '| %s | %s | %s | %s | %.3f |\n' "$threads" "$label" "$checksum" "$ratio" "$median"
  done
done
