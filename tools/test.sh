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
