#!/usr/bin/env bash
# Renders the door evaluation set of issue 8: walks of FRAMES frames at 10 fps
# (100 by default, 10 s; 300 gives the 30-s walks; 320 x 240, the reference's
# field of view, roll/pitch wobble ±2°) through procedural layouts
# whose seeds no training, validation or issue-5 evaluation run used (40000+),
# each walked three times with the same seed: with 0 %, 50 % and 100 % of the
# layout's doors closed. The floorplan each recording carries has every door
# open and the doors as its door layer, as a building's plan would.
# Closed doors confine those walks (the walker turns back at them), so the
# sets keptN hold, besides, the very walks of closed0 with N % of the doors
# the walk does not pass closed (`f3loc sim --keep-path-doors-open`): the same
# trajectory, sensors and exposure, only the doors differ. With
# CHANGES_PER_MIN > 0 the set changing50 holds, besides, walks that start as
# those of closed50 (the same seed and doors) and during which that many
# doors open or close per minute (`f3loc sim --door-changes-per-min`).
#
#   tools/make_door_eval_set.sh OUT_DIR [LAYOUTS] [FIRST_SEED] [FRAMES] [CHANGES_PER_MIN]
#
# (FIRST_SEED 40000, FRAMES 100 and CHANGES_PER_MIN 0 by default; the door
# tuning set, on which the default door model was chosen, is
# `tools/make_door_eval_set.sh /data/doors-tune 40 45000`.)
#
# then, for example:
#   f3loc eval OUT_DIR/closed50 --doors best-of
#   f3loc eval OUT_DIR/closed50 --doors open
set -euo pipefail
out=${1:?usage: make_door_eval_set.sh OUT_DIR [LAYOUTS] [FIRST_SEED] [FRAMES] [CHANGES_PER_MIN]}
n=${2:-40}
first=${3:-40000}
frames=${4:-100}
changes=${5:-0}
root=$(cd "$(dirname "$0")/.." && pwd)
bin="$root/target/release/f3loc"
[ -x "$bin" ] || (cd "$root" && cargo build --release --locked)
sizes=(16x12 20x15 24x18 30x20 18x18 26x14)
# render REC SIM_ARGS...: one walk of the layout $seed on $map, unless REC
# holds one already.
render() {
  local rec=$1
  shift
  [ -f "$rec/frames.jsonl" ] || "$bin" sim --map "$map/map.yaml" --seed "$seed" --frames "$frames" --fps 10 \
    --roll-pitch 2 --image-size 320x240 --out "$rec" "$@" > /dev/null 2>&1
}
for i in $(seq 0 $((n - 1))); do
  seed=$((first + i))
  size=${sizes[$((i % ${#sizes[@]}))]}
  map="$out/maps/$seed"
  [ -f "$map/map.yaml" ] || "$bin" sim-map --seed "$seed" --size "$size" --out "$map" > /dev/null
  for pct in 0 50 100; do
    frac=$(awk "BEGIN { print $pct / 100 }")
    render "$out/closed$pct/$seed" --doors-closed "$frac"
    [ "$pct" = 0 ] || render "$out/kept$pct/$seed" --doors-closed "$frac" --keep-path-doors-open
  done
  if awk "BEGIN { exit !($changes > 0) }"; then
    render "$out/changing50/$seed" --doors-closed 0.5 --door-changes-per-min "$changes"
  fi
done
echo "door evaluation set in $out: $n layouts, $frames frames each, 0 / 50 / 100 % of doors closed (closedN), and the walks of closed0 with 50 / 100 % of the doors off their path closed (keptN)"
if awk "BEGIN { exit !($changes > 0) }"; then
  echo "and changing50: half the doors closed at the start, $changes doors opening or closing per minute"
fi
