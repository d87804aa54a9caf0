#!/usr/bin/env bash
# GPU processors: ray-kernel throughput (rays/s) on one CPU core and on each Vulkan adapter,
# then whole-frame time of `outcore render` CPU-only vs GPU-only vs hybrid, alternating runs,
# median of RUNS. "GPU-only" puts every stage with a GPU implementation (ray and shadow
# tracing, shading, light sampling) on the GPU; control, eye rays and textures stay on the
# CPU threads. Software adapters (lavapipe) are used when no hardware one exists.
# Usage: tests/bench/gpu.sh [RUNS] [SPP] [RAYS] [TRIANGLES]
set -euo pipefail
cd "$(dirname "$0")/../.."
runs=${1:-3}
spp=${2:-16}
rays=${3:-1048576}
n=${4:-1000000}
cargo build --release --workspace --quiet
mkdir -p target/bench
export OUTCORE_CACHE=$PWD/target/bench/cache
big=target/bench/gen-$n.json
[ -f "$big" ] || target/release/outcore generate --triangles "$n" --out "$big" >/dev/null 2>&1
# A kept scene is preprocessed again when its chunks are of an older format.
format=$(sed -n 's/^pub const SCENE_FORMAT: u32 = \([0-9]*\);/\1/p' kernels/pt-common/src/scene.rs)
found=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["application"]["pt"]["format"])' \
  "target/bench/gen-$n-static/manifest.json" 2>/dev/null || echo none)
[ "$found" = "$format" ] || target/release/outcore preprocess "$big" --out "target/bench/gen-$n-static" --force >/dev/null 2>&1
# The bundled Cornell box, preprocessed into the cache by a first render. The version this
# build's renders hold carries a lock file; versions cached by older builds may linger.
target/release/outcore render --spp 1 --gpus 0 --out target/bench/warm.exr --force >/dev/null 2>&1
cornell=$(ls -t "$OUTCORE_CACHE"/scenes/cornell-*.lock | head -1)
cornell=${cornell%.lock}
gpus=$(target/release/outcore-bench-rays "$cornell" 4096 1 2>/dev/null | grep -c '"gpu ' || true)
[ "$gpus" -gt 0 ] || { echo "no Vulkan adapter: install a driver (mesa-vulkan-drivers for lavapipe)" >&2; exit 1; }
echo "## Ray-kernel throughput ($rays random rays, median of $runs)"
echo
printf '| scene | processor | Mrays/s | vs one CPU core |\n|---|---|---|---|\n'
for scene in cornell big; do
  if [ $scene = cornell ]; then dir=$cornell; label="Cornell box"; else dir=target/bench/gen-$n-static; label="generated, $n triangles"; fi
  target/release/outcore-bench-rays "$dir" "$rays" "$runs" 2>/dev/null | python3 -c '
import json, sys
lines = [json.loads(l) for l in sys.stdin]
cpu = lines[0]["rays_per_second"]
for l in lines:
    print("| %s | %s | %.2f | %.2fx |" % (sys.argv[1], l["processor"], l["rays_per_second"] / 1e6, l["rays_per_second"] / cpu))
' "$label"
done
echo
stat() { python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); print(d["wall_seconds"])' "$1"; }
gpu_only="--set kernels.ray_trace.processors=gpu --set kernels.shadow_trace.processors=gpu --set kernels.shade.processors=gpu --set kernels.light_sample.processors=gpu"
threads=$(nproc)
echo "## Frame time ($spp spp, $threads CPU threads, 1 GPU, median of $runs)"
echo
printf '| scene | mode | wall s | vs CPU-only | command |\n|---|---|---|---|---|\n'
for scene in cornell big; do
  if [ $scene = cornell ]; then arg=""; label="Cornell box (bundled)"; else arg="target/bench/gen-$n-static"; label="generated, $n triangles"; fi
  declare -A times=()
  for r in $(seq "$runs"); do
    for mode in cpu gpu hybrid; do
      case $mode in
        cpu) flags="--gpus 0" ;;
        gpu) flags="--gpus 1 $gpu_only" ;;
        hybrid) flags="--gpus 1" ;;
      esac
      # shellcheck disable=SC2086
      target/release/outcore render $arg --spp "$spp" --threads "$threads" $flags \
        --out target/bench/gpu.exr --stats target/bench/gpu-stats.json --force >/dev/null 2>&1
      times[$mode]+="$(stat target/bench/gpu-stats.json) "
    done
  done
  median() { printf '%s\n' $1 | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
  base=$(median "${times[cpu]}")
  for mode in cpu gpu hybrid; do
    m=$(median "${times[$mode]}")
    case $mode in
      cpu) name="CPU-only"; flags="--gpus 0" ;;
      gpu) name="GPU-only"; flags="--gpus 1 --set kernels.{ray_trace,shadow_trace,shade,light_sample}.processors=gpu" ;;
      hybrid) name="hybrid"; flags="--gpus 1" ;;
    esac
    printf '| %s | %s | %.2f | %.2fx | `outcore render %s --spp %s %s` |\n' "$label" "$name" "$m" "$(echo "$m / $base" | bc -l)" "$arg" "$spp" "$flags"
  done
  unset times
done
