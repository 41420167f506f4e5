#!/usr/bin/env bash
# Renders the training and validation data for the default models with `f3loc sim`:
# one procedural floorplan per seed, one walk through it. Training layouts and
# validation layouts never share a seed, so the split is by layout.
#
#   tools/train/make_dataset.sh OUT_DIR [TRAIN_LAYOUTS] [VAL_LAYOUTS] [FRAMES]
#
# Images are rendered level (no roll/pitch: the training script applies the
# virtual roll/pitch augmentation with the masks gravity alignment would give)
# at the model camera: 160 x 120, fx = fy = 60, the reference's 106° field of view.
set -euo pipefail
out=${1:?usage: make_dataset.sh OUT_DIR [TRAIN_LAYOUTS] [VAL_LAYOUTS] [FRAMES]}
ntrain=${2:-240}
nval=${3:-30}
frames=${4:-100}
root=$(cd "$(dirname "$0")/../.." && pwd)
bin="$root/target/release/f3loc"
[ -x "$bin" ] || (cd "$root" && cargo build --release --locked)
sizes=(16x12 20x15 24x18 30x20 18x18 26x14)
render() { # split seed
  local split=$1 seed=$2 size=${sizes[$(( $2 % ${#sizes[@]} ))]}
  local dir="$out/$split/$seed"
  [ -f "$dir/rec/frames.jsonl" ] && return 0
  "$bin" sim-map --seed "$seed" --size "$size" --out "$dir/map" > /dev/null
  "$bin" sim --map "$dir/map/map.yaml" --seed "$seed" --frames "$frames" --fps 2 \
    --roll-pitch 0 --image-size 160x120 --out "$dir/rec" > /dev/null
}
for i in $(seq 0 $((ntrain - 1))); do render train $((10000 + i)); done
for i in $(seq 0 $((nval - 1))); do render val $((20000 + i)); done
echo "dataset in $out: $ntrain training and $nval validation layouts, $frames frames each"
