#!/usr/bin/env bash
# Builds ios/build/F3locFFI.xcframework (libf3loc.a for aarch64-apple-ios and
# the simulators, with the uniffi headers and module map), copies the Swift
# bindings and the default model into Sources/F3loc, and unpacks ONNX
# Runtime's xcframework (onnxruntime-c from CocoaPods / the GitHub release,
# 1.31.x, given as ONNXRUNTIME_XCFRAMEWORK_ZIP) into ios/build/.
#
# Needs macOS with Xcode, `rustup target add aarch64-apple-ios
# aarch64-apple-ios-sim`. Not run in this repository's CI.
#
# ONNX Runtime is linked statically, as the App Store needs: f3loc is built
# with the feature onnxruntime-linked (no run-time loading) against the
# xcframework named by ORT_IOS_XCFWK_PATH; the app links that xcframework
# too (the Swift package's binary target). See README.md.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
build="$here/../build"
mkdir -p "$build"
cd "$root"
: "${ONNXRUNTIME_XCFRAMEWORK_ZIP:?set ONNXRUNTIME_XCFRAMEWORK_ZIP to onnxruntime.xcframework-1.31.x.zip}"
rm -rf "$build/onnxruntime.xcframework"
unzip -q "$ONNXRUNTIME_XCFRAMEWORK_ZIP" -d "$build"
for t in aarch64-apple-ios aarch64-apple-ios-sim; do
  ORT_IOS_XCFWK_PATH="$build/onnxruntime.xcframework" \
    cargo build --release -p f3loc-ffi --no-default-features --features uniffi,onnxruntime-linked --target "$t"
done
headers="$build/headers"
rm -rf "$headers" && mkdir -p "$headers"
cp bindings/swift/f3locFFI.h "$headers/"
cp bindings/swift/f3locFFI.modulemap "$headers/module.modulemap"
cp target/aarch64-apple-ios-sim/release/libf3loc.a "$build/libf3loc-sim.a"
rm -rf "$build/F3locFFI.xcframework"
xcodebuild -create-xcframework \
  -library target/aarch64-apple-ios/release/libf3loc.a -headers "$headers" \
  -library "$build/libf3loc-sim.a" -headers "$headers" \
  -output "$build/F3locFFI.xcframework"
cp bindings/swift/f3loc.swift "$here/../Sources/F3loc/f3loc.swift"
mkdir -p "$here/../Sources/F3loc/Resources"
cp models/mono.onnx models/mono.json "$here/../Sources/F3loc/Resources/"
echo "built $build/F3locFFI.xcframework"
