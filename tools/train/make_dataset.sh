#!/usr/bin/env bash
# Renders the training and validation data for the default models with `f3loc sim`:
# one procedural floorplan per seed, one walk through it. Training layouts and
# validation layouts never share a seed, so the split is by layout.
#
#   tools/train/make_dataset.sh OUT_DIR [TRAIN_LAYOUTS] [VAL_LAYOUTS] [FRAMES] [CLOSED_FROM] [LOOK]
#
# Training layouts from index CLOSED_FROM on (none by default) close a share of
# their doors, 25, 50, 75 or 100 % in turn (`f3loc sim --doors-closed`), so
# that the networks see door leaves; the labels give the depth to the leaf.
# Validation layouts keep every door open.
#
# LOOK is `f3loc sim --look`: `classic` (the default: the simulator's fixed
# light fall-off and texture scales) or `random` (drawn per layout, so that
# only geometry predicts depth).
#
# Images are rendered level (no roll/pitch: the training script applies the
# virtual roll/pitch augmentation with the masks gravity alignment would give)
# at the model camera: 160 x 120, fx = fy = 60, the reference's 106° field of view.
set -euo pipefail
out=${1:?usage: make_dataset.sh OUT_DIR [TRAIN_LAYOUTS] [VAL_LAYOUTS] [FRAMES] [CLOSED_FROM] [LOOK]}
ntrain=${2:-240}
nval=${3:-30}
frames=${4:-100}
closed_from=${5:-$ntrain}
look=${6:-classic}
root=$(cd "$(dirname "$0")/../.." && pwd)
bin="$root/target/release/f3loc"
[ -x "$bin" ] || (cd "$root" && cargo build --release --locked)
sizes=(16x12 20x15 24x18 30x20 18x18 26x14)
render() { # split seed [doors-closed fraction]
  local split=$1 seed=$2 size=${sizes[$(( $2 % ${#sizes[@]} ))]} closed=${3:-0}
  local dir="$out/$split/$seed"
  [ -f "$dir/rec/frames.jsonl" ] && return 0
  "$bin" sim-map --seed "$seed" --size "$size" --out "$dir/map" > /dev/null
  "$bin" sim --map "$dir/map/map.yaml" --seed "$seed" --frames "$frames" --fps 2 \
    --roll-pitch 0 --image-size 160x120 --doors-closed "$closed" --look "$look" --out "$dir/rec" > /dev/null
}
shares=(0.25 0.5 0.75 1)
for i in $(seq 0 $((ntrain - 1))); do
  closed=0
  [ "$i" -lt "$closed_from" ] || closed=${shares[$(( i % 4 ))]}
  render train $((10000 + i)) "$closed"
done
for i in $(seq 0 $((nval - 1))); do render val $((20000 + i)); done
echo "dataset in $out: $ntrain training and $nval validation layouts, $frames frames each, look $look"
[ "$closed_from" -ge "$ntrain" ] || echo "doors partly closed in training layouts $closed_from to $((ntrain - 1))"
