#!/usr/bin/env bash
# Compares two builds of examples/phase_times on a shared, noisy machine:
# runs A and B alternately N times (REPS steps each) and prints, per build,
# the fastest update, predict and step (ms, one thread) over all its runs.
# Alternating and taking the fastest is what separates a few per cent from
# the machine's own swings (up to 1.7× within half an hour on the project's
# VMs); single runs of either build say little.
#
#   tools/compare-phase-times.sh A B [N] [MAP] [REPS] [localizer]
#
# A and B are phase_times binaries (e.g. copy target/release/examples/phase_times
# to /tmp/before, change the code, rebuild, compare /tmp/before with the new
# one); defaults N = 6, MAP = tests/maps/large.yaml, REPS = 6.
set -euo pipefail
a=${1:?usage: compare-phase-times.sh A B [N] [MAP] [REPS] [localizer]}
b=${2:?usage: compare-phase-times.sh A B [N] [MAP] [REPS] [localizer]}
n=${3:-6}
map=${4:-tests/maps/large.yaml}
reps=${5:-6}
extra=${6:-}
for _ in $(seq "$n"); do
  "$a" "$map" "$reps" $extra | sed 's/^/A /'
  "$b" "$map" "$reps" $extra | sed 's/^/B /'
done | tr -d ',' | awk '
  # "X fastest of R ms: update U predict P step S update + estimate E"
  { k = $1; u = $7 + 0; p = $9 + 0; s = $11 + 0
    if (!(k in U) || u < U[k]) U[k] = u
    if (!(k in P) || p < P[k]) P[k] = p
    if (!(k in S) || s < S[k]) S[k] = s }
  END { for (k in U) printf "%s fastest: update %.2f, predict %.2f, step %.2f ms\n", k, U[k], P[k], S[k] }' | sort
