#!/usr/bin/env bash
# Fuzzes f3loc's parsers and push_frame with cargo-fuzz (libFuzzer +
# AddressSanitizer) for SECONDS each, starting from the seed corpora in
# fuzz/corpus (real test data), and prints each target's executions and
# coverage. Crashes land in fuzz/artifacts/TARGET/ and fail the run.
#
#   tools/fuzz.sh [SECONDS] [TARGET...]     (default 60 s, every target)
#
# Needs a nightly toolchain and cargo-fuzz (`cargo install cargo-fuzz`), and
# ONNX Runtime for push_frame (tools/fetch-onnxruntime.sh).
set -euo pipefail
secs=${1:-60}
shift || true
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(map_yaml desdf_cache recording manifest push_frame)
export ORT_DYLIB_PATH=${ORT_DYLIB_PATH:-$root/target/onnxruntime/libonnxruntime.so}
mkdir -p target
if ! cargo +nightly fuzz build -O > target/fuzz-build.log 2>&1; then
  tail -40 target/fuzz-build.log
  exit 1
fi
status=0
for t in "${targets[@]}"; do
  mkdir -p "fuzz/corpus/$t" "target/fuzz-corpus/$t"
  log="target/fuzz-$t.log"
  # New inputs go to target/fuzz-corpus (not committed); the seeds stay as they are.
  if cargo +nightly fuzz run -O "$t" "target/fuzz-corpus/$t" "fuzz/corpus/$t" -- \
      -max_total_time="$secs" -rss_limit_mb=4096 -timeout=20 -print_final_stats=1 > "$log" 2>&1; then
    res=ok
  else
    res=FAILED
    status=1
  fi
  done_line=$(grep -E '^#[0-9]+.*DONE' "$log" | tail -1 || true)
  execs=$(grep -E 'stat::number_of_executed_units' "$log" | awk '{print $2}' || true)
  echo "$t: $res, ${execs:-?} executions in $secs s; ${done_line:-see $log}"
  [ "$res" = ok ] || tail -30 "$log"
done
exit $status
