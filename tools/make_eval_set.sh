#!/usr/bin/env bash
# Renders the held-out evaluation set of issue 5: 100-frame walks through
# procedural layouts whose seeds no training or validation run used
# (training 10000+, validation 20000+, evaluation 30000+), at a phone-like
# 320 x 240 with the reference's field of view, once level-ish (roll/pitch
# wobble ±ROLL_PITCH_A degrees) and once tilted (±ROLL_PITCH_B degrees).
#
#   tools/make_eval_set.sh OUT_DIR [LAYOUTS] [ROLL_PITCH_A] [ROLL_PITCH_B] [FIRST_SEED] [phone]
#
# FIRST_SEED (default 30000) picks another block of layouts, e.g. 50000 for a
# set to tune the localizer's parameters on without touching the evaluation's.
# `phone` renders the same walks through phone cameras narrower than the
# reference's 106° instead (roll/pitch ±ROLL_PITCH_A): `fov64` (landscape,
# 64° across, 320 x 240) and `p50` (portrait, 50° across, 240 x 320).
# DEPTH_WIDTH=256 in the environment adds a simulated depth sensor's images
# (`f3loc sim --depth-width 256`: an iPhone LiDAR's, for `eval --sensor-depth`)
# to every walk; the walks and photographs are the same as without.
set -euo pipefail
out=${1:?usage: make_eval_set.sh OUT_DIR [LAYOUTS] [ROLL_PITCH_A] [ROLL_PITCH_B] [FIRST_SEED] [phone]}
n=${2:-50}
rpa=${3:-2}
rpb=${4:-15}
first=${5:-30000}
phone=${6:-}
# name, image size, horizontal field of view (degrees), roll/pitch (degrees)
if [ "$phone" = phone ]; then
  sets=("fov64 320x240 64 $rpa" "p50 240x320 50 $rpa")
else
  sets=("rp$rpa 320x240 106.26020470831196 $rpa" "rp$rpb 320x240 106.26020470831196 $rpb")
fi
root=$(cd "$(dirname "$0")/.." && pwd)
bin="$root/target/release/f3loc"
[ -x "$bin" ] || (cd "$root" && cargo build --release --locked)
sizes=(16x12 20x15 24x18 30x20 18x18 26x14)
for i in $(seq 0 $((n - 1))); do
  seed=$((first + i))
  size=${sizes[$((i % ${#sizes[@]}))]}
  map="$out/maps/$seed"
  [ -f "$map/map.yaml" ] || "$bin" sim-map --seed "$seed" --size "$size" --out "$map" > /dev/null
  for s in "${sets[@]}"; do
    read -r name image fov rp <<< "$s"
    rec="$out/$name/$seed"
    [ -f "$rec/frames.jsonl" ] || "$bin" sim --map "$map/map.yaml" --seed "$seed" --frames 100 --fps 10 \
      --roll-pitch "$rp" --image-size "$image" --fov "$fov" --out "$rec" \
      ${DEPTH_WIDTH:+--depth-width "$DEPTH_WIDTH"} > /dev/null
  done
done
echo "evaluation set in $out: $n layouts, ${sets[*]}"
