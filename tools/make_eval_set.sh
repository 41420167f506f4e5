#!/usr/bin/env bash
# Renders the held-out evaluation set of issue 5: 100-frame walks through
# procedural layouts whose seeds no training or validation run used
# (training 10000+, validation 20000+, evaluation 30000+), at a phone-like
# 320 x 240 with the reference's field of view, once level-ish (roll/pitch
# wobble ±ROLL_PITCH_A degrees) and once tilted (±ROLL_PITCH_B degrees).
#
#   tools/make_eval_set.sh OUT_DIR [LAYOUTS] [ROLL_PITCH_A] [ROLL_PITCH_B] [FIRST_SEED]
#
# FIRST_SEED (default 30000) picks another block of layouts, e.g. 50000 for a
# set to tune the localizer's parameters on without touching the evaluation's.
set -euo pipefail
out=${1:?usage: make_eval_set.sh OUT_DIR [LAYOUTS] [ROLL_PITCH_A] [ROLL_PITCH_B] [FIRST_SEED]}
n=${2:-50}
rpa=${3:-2}
rpb=${4:-15}
first=${5:-30000}
root=$(cd "$(dirname "$0")/.." && pwd)
bin="$root/target/release/f3loc"
[ -x "$bin" ] || (cd "$root" && cargo build --release --locked)
sizes=(16x12 20x15 24x18 30x20 18x18 26x14)
for i in $(seq 0 $((n - 1))); do
  seed=$((first + i))
  size=${sizes[$((i % ${#sizes[@]}))]}
  map="$out/maps/$seed"
  [ -f "$map/map.yaml" ] || "$bin" sim-map --seed "$seed" --size "$size" --out "$map" > /dev/null
  for rp in "$rpa" "$rpb"; do
    rec="$out/rp$rp/$seed"
    [ -f "$rec/frames.jsonl" ] || "$bin" sim --map "$map/map.yaml" --seed "$seed" --frames 100 --fps 10 \
      --roll-pitch "$rp" --image-size 320x240 --out "$rec" > /dev/null
  done
done
echo "evaluation set in $out: $n layouts, roll/pitch ±$rpa° and ±$rpb°"
