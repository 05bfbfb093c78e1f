#!/usr/bin/env bash
# `primas detect` as a whole (decoding by ffmpeg, detection, MCAP writing) against ffmpeg
# decoding the same file to /dev/null, on the sim's walk filmed by one camera (604 x 288,
# 1,000 frames), as FFV1 video and as a PNG folder; best of 3 each.
# Detection alone and the PNG decoding floor: `cargo bench -p primas-footage --bench footage_speed`.
#
# Run: bash benchmarks/footage_speed.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p primas-host
primas=target/release/primas
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
floor=$("$primas" simulate --scene walk --frames 1000 --images "$work/ffv1" --image-format ffv1 --truth "$work/truth" | sed -n 's/.*ring floor \([0-9]*\).*/\1/p')
"$primas" simulate --scene walk --frames 1000 --images "$work/png" --truth "$work/truth" > /dev/null
best() { # best wall time of 3 runs of "$@", seconds
  local best=999999
  for _ in 1 2 3; do
    local t0 t1
    t0=$(date +%s.%N); "$@" > /dev/null 2>&1; t1=$(date +%s.%N)
    best=$(echo "$t1 - $t0" | bc -l | awk -v b="$best" '{ print ($1 < b) ? $1 : b }')
  done
  echo "$best"
}
detect() { "$primas" detect --camera "$1" --threshold 60 --floor "$floor" --no-annotations --out "$work/out.mcap"; }
null=$(best ffmpeg -v error -i "$work/ffv1/cam0.mkv" -f rawvideo -pix_fmt gray -y /dev/null)
video=$(best detect "$work/ffv1/cam0.mkv")
png=$(best detect "$work/png/cam0")
awk -v n="$null" -v v="$video" -v p="$png" 'BEGIN {
  printf "1,000 frames 604 x 288: ffmpeg to /dev/null %.3f s; primas detect from FFV1 %.3f s = %.2fx ffmpeg; from PNG %.3f s\n", n, v, v / n, p }'
