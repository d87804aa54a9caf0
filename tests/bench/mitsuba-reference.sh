#!/usr/bin/env bash
# Full-size correctness check against Mitsuba 3: renders the bundled Cornell box at 512x512
# and SPP samples per pixel (default 1024) and compares it with the 4096-spp reference in
# ../shared/peers/mitsuba. Targets (peers/mitsuba/README.txt): corrected relMSE at most 2x
# Mitsuba's own at the same spp (0.000157 at 1024 spp, scaling as 1/spp), every channel's
# mean within 1 %.
# Usage: tests/bench/mitsuba-reference.sh [SPP] [SEED]
set -euo pipefail
cd "$(dirname "$0")/../.."
spp=${1:-1024}
seed=${2:-1}
refs=../shared/peers/mitsuba
cargo build --release --workspace --quiet
mkdir -p target/bench
start=$(date +%s.%N)
target/release/outcore render --spp "$spp" --seed "$seed" --out "target/bench/cornell-$spp.exr" --force
end=$(date +%s.%N)
target/release/outcore-compare "$refs/reference_4096spp.exr" "target/bench/cornell-$spp.exr"
python3 -c "print('render wall time: %.1f s; Mitsuba at %d spp: corrected relMSE ~%.6f, bound %.6f' % ($end - $start, $spp, 0.000157 * 1024 / $spp, 2 * 0.000157 * 1024 / $spp))"
