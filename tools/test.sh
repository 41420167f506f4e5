#!/usr/bin/env bash
# The README's test command (and .ci/run's): ONNX Runtime, the libraries the C,
# JNI and Kotlin tests link, uniffi's generator for the bindings check, then the
# tests.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/fetch-onnxruntime.sh >/dev/null
cargo build --release --locked
cargo build --profile tool --locked -p uniffi-bindgen
cargo test --release --locked "$@"
# The kernels' other x86-64 paths on this CPU (F3LOC_SIMD caps the runtime
# switch): the filter's unit and integration tests and the golden
# conformance, about 15 s each. The same target selection as above (none):
# a `--lib` run here rebuilt every dependency once in CI (2 min 12 s), though
# `cargo --unit-graph` shows the same units for both selections.
if [ "$#" -eq 0 ] && [ "$(uname -m)" = x86_64 ]; then
  for simd in avx2 portable; do
    echo "== F3LOC_SIMD=$simd"
    F3LOC_SIMD=$simd cargo test --release --locked -- filter:: golden::
  done
fi
