#!/usr/bin/env bash
# The README's test command (and .ci/run's): ONNX Runtime, the libraries the C,
# JNI and Kotlin tests link (libf3loc.so / libf3loc.a with every foreign
# layer), uniffi's generator for the bindings check, then every crate's tests.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/fetch-onnxruntime.sh >/dev/null
# The same packages and features in the build and the test run, so the test
# build reuses the release build's crates instead of compiling them again.
sel=(--workspace --exclude uniffi-bindgen --features f3loc-ffi/jni)
cargo build --release --locked "${sel[@]}"
cargo build --profile tool --locked -p uniffi-bindgen
cargo test --release --locked "${sel[@]}" "$@"
# ONNX Runtime linked at build time (feature onnxruntime-linked, the iOS way)
# instead of loaded at run time: against PyPI's shared library here, with
# ORT_DYLIB_PATH pointing nowhere to show that nothing is looked up.
if [ "$#" -eq 0 ] && [ "$(uname -s)" = Linux ]; then
  echo "== onnxruntime-linked"
  ort="$PWD/target/onnxruntime"
  ORT_LIB_PATH="$ort" ORT_PREFER_DYNAMIC_LINK=1 LD_LIBRARY_PATH="$ort" \
    ORT_DYLIB_PATH=/nonexistent/libonnxruntime.so \
    cargo test --release --locked -p f3loc --no-default-features \
    --features onnxruntime-linked --test it -- linked::
fi
# The kernels' other x86-64 paths on this CPU (F3LOC_SIMD caps the runtime
# switch): the filter's unit and integration tests and the golden
# conformance, about 15 s each.
if [ "$#" -eq 0 ] && [ "$(uname -m)" = x86_64 ]; then
  for simd in avx2 portable; do
    echo "== F3LOC_SIMD=$simd"
    F3LOC_SIMD=$simd cargo test --release --locked "${sel[@]}" -- filter:: golden::
  done
fi
