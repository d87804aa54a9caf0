#!/usr/bin/env bash
# Storage behaviour of the out-of-core path: a generated scene rendered with a RAM cache far
# smaller than its data, storage capped at MBPS (the paper's 220 MB/s RAID by default) and
# the page cache dropped after each read, so every miss costs a real, throttled read:
# prefetch off vs on, alternating runs, median of RUNS. Then the three page-cache policies
# without a cap (what the OS keeps afterwards shows in the last column).
# Usage: tests/bench/storage.sh [TRIANGLES] [RUNS] [CACHE_MB] [MBPS]
set -euo pipefail
cd "$(dirname "$0")/../.."
n=${1:-10000000}
runs=${2:-3}
cache_mb=${3:-192}
mbps=${4:-220}
cargo build --release --workspace --quiet
mkdir -p target/bench
big=target/bench/gen-$n.json
static=target/bench/gen-$n-static
[ -f "$big" ] || target/release/outcore generate --triangles "$n" --out "$big" >/dev/null 2>&1
[ -d "$static" ] || target/release/outcore preprocess "$big" --out "$static" >/dev/null 2>&1
data_mb=$(du -sm "$static" | cut -f1)
field() { python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))' "$@"; }
median() { printf '%s\n' $1 | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
run() { # label, extra flags...
  local out=target/bench/storage-stats.json
  # shellcheck disable=SC2068
  target/release/outcore render "$static" --spp 1 --threads "$(nproc)" --gpus 0 --ram-cache-mb "$cache_mb" \
    $@ --out target/bench/storage.exr --stats "$out" --force >/dev/null 2>&1
  echo "$(field $out 'd["wall_seconds"]') $(field $out 'd["cache"]["storage_bytes_read"]/1e6') $(field $out 'd["cache"]["prefetches"]')"
}
echo "## Prefetch under a storage cap ($n triangles, $data_mb MB of chunks, $cache_mb MiB RAM cache, $mbps MB/s, page cache dropped, median of $runs)"
echo
printf '| prefetch | wall s | MB read | prefetches | vs off | command |\n|---|---|---|---|---|---|\n'
declare -A wall=() mb=() pf=()
for r in $(seq "$runs"); do
  for p in false true; do
    read -r w m f < <(run --storage-mbps "$mbps" --page-cache drop --set "storage.prefetch=$p")
    wall[$p]+="$w "; mb[$p]+="$m "; pf[$p]+="$f "
  done
done
off=$(median "${wall[false]}")
for p in false true; do
  w=$(median "${wall[$p]}")
  printf '| %s | %.2f | %.0f | %s | %.2fx | `outcore render %s --spp 1 --ram-cache-mb %s --storage-mbps %s --page-cache drop --set storage.prefetch=%s` |\n' \
    "$p" "$w" "$(median "${mb[$p]}")" "$(median "${pf[$p]}")" "$(echo "$w / $off" | bc -l)" "$static" "$cache_mb" "$mbps" "$p"
done
echo
echo "## Page-cache policies, no cap ($cache_mb MiB RAM cache, median of $runs)"
echo
printf '| page cache | wall s | MB read | chunk pages cached after the run | command |\n|---|---|---|---|---|\n'
declare -A wall=() mb=() kept=()
for r in $(seq "$runs"); do
  for pc in use drop bypass; do
    # Start cold: drop the chunk files' pages, then read them with the policy under test.
    python3 - "$static" <<'PY'
import os, sys
for f in os.listdir(sys.argv[1]):
    fd = os.open(os.path.join(sys.argv[1], f), os.O_RDONLY)
    os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    os.close(fd)
PY
    read -r w m f < <(run --page-cache "$pc")
    wall[$pc]+="$w "; mb[$pc]+="$m "
    kept[$pc]=$(python3 - "$static" <<'PY'
import mmap, os, sys, ctypes
libc = ctypes.CDLL(None, use_errno=True)
libc.mmap.restype = ctypes.c_void_p
libc.mmap.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_long]
libc.mincore.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_char_p]
libc.munmap.argtypes = [ctypes.c_void_p, ctypes.c_size_t]
res = tot = 0
for f in os.listdir(sys.argv[1]):
    p = os.path.join(sys.argv[1], f)
    n = os.path.getsize(p)
    if n == 0 or not f.startswith("chunk"):
        continue
    fd = os.open(p, os.O_RDONLY)
    addr = libc.mmap(None, n, mmap.PROT_READ, mmap.MAP_SHARED, fd, 0)
    pages = (n + 4095) // 4096
    vec = ctypes.create_string_buffer(pages)
    libc.mincore(addr, n, vec)
    res += sum(b & 1 for b in vec.raw)
    tot += pages
    libc.munmap(addr, n)
    os.close(fd)
print("%.0f %%" % (100.0 * res / tot))
PY
)
  done
done
for pc in use drop bypass; do
  printf '| %s | %.2f | %.0f | %s | `outcore render %s --spp 1 --ram-cache-mb %s --page-cache %s` |\n' \
    "$pc" "$(median "${wall[$pc]}")" "$(median "${mb[$pc]}")" "${kept[$pc]}" "$static" "$cache_mb" "$pc"
done
echo
echo "## Transient spill (1M-triangle scene, 64 MiB transient pool, 4M paths in flight allowed, median of $runs)"
echo
small=target/bench/gen-1000000-static
[ -f target/bench/gen-1000000.json ] || target/release/outcore generate --triangles 1000000 --out target/bench/gen-1000000.json >/dev/null
[ -d "$small" ] || target/release/outcore preprocess target/bench/gen-1000000.json --out "$small" >/dev/null
printf '| spill above | wall s | MB spilled | pool peak MB | command |\n|---|---|---|---|---|\n'
declare -A wall=() sp=() pk=()
for r in $(seq "$runs"); do
  for t in 0 33554432; do
    out=target/bench/spill-stats.json
    target/release/outcore render "$small" --spp 4 --threads "$(nproc)" --gpus 0 \
      --set pools.transient_bytes=67108864 --set pools.spill_above_bytes=$t \
      --set parameters.max_paths_in_flight=4194304 \
      --out target/bench/spill.exr --stats "$out" --force >/dev/null 2>&1
    wall[$t]+="$(field $out 'd["wall_seconds"]') "
    sp[$t]+="$(field $out 'd["spill"]["bytes_written"]/1e6') "
    pk[$t]+="$(field $out 'd["pool"]["peak_in_use_bytes"]/1e6') "
  done
done
for t in 0 33554432; do
  printf '| %s | %.2f | %.0f | %.0f | `outcore render %s --spp 4 --set pools.transient_bytes=67108864 --set pools.spill_above_bytes=%s --set parameters.max_paths_in_flight=4194304` |\n' \
    "$([ $t = 0 ] && echo off || echo "32 MiB")" "$(median "${wall[$t]}")" "$(median "${sp[$t]}")" "$(median "${pk[$t]}")" "$small" "$t"
done
