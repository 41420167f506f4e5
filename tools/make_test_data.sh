#!/usr/bin/env bash
# Regenerates the small recordings in tests/data/ (deterministic from the seeds).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
rm -rf tests/data/sim_small_seed7
./target/release/f3loc sim --map tests/maps/small.yaml --seed 7 --frames 40 --image-size 320x240 --out tests/data/sim_small_seed7
