#!/usr/bin/env bash
# Renders walks through a venue's levels for the multi-level evaluation
# (issue 29): the IMDF venue IMDF (default: the test venue
# tests/data/imdf/two_levels) imported into OUT_DIR/venue, then WALKS walks
# of FRAMES frames at 320 x 240 and 10 frames per second, each changing level
# twice at the venue's stairs or elevator (`f3loc sim --venue`), seeds
# FIRST_SEED.. (default 40000). Then:
#
#   target/release/f3loc eval OUT_DIR/walks            # the shipped model
#   target/release/f3loc eval OUT_DIR/walks --oracle-rays
#
#   tools/make_venue_eval_set.sh OUT_DIR [WALKS] [FRAMES] [IMDF] [FIRST_SEED]
set -euo pipefail
out=${1:?usage: make_venue_eval_set.sh OUT_DIR [WALKS] [FRAMES] [IMDF] [FIRST_SEED]}
n=${2:-20}
frames=${3:-900}
root=$(cd "$(dirname "$0")/.." && pwd)
imdf=${4:-$root/tests/data/imdf/two_levels}
first=${5:-40000}
bin="$root/target/release/f3loc"
[ -x "$bin" ] || (cd "$root" && cargo build --release --locked)
[ -f "$out/venue/venue.yaml" ] || "$bin" import-imdf "$imdf" --out "$out/venue" > /dev/null
for i in $(seq 0 $((n - 1))); do
  seed=$((first + i))
  rec="$out/walks/$seed"
  [ -f "$rec/frames.jsonl" ] || "$bin" sim --venue "$out/venue/venue.yaml" --seed "$seed" \
    --frames "$frames" --fps 10 --image-size 320x240 --level-changes 2 --wander-s 10 --out "$rec" 2>&1 | tail -1
done
echo "venue evaluation set in $out: $n walks of $frames frames"
