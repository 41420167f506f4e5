#!/usr/bin/env bash
# Writes the install tree a C or C++ build consumes, target/dist/f3loc/:
#
#   include/f3loc.h
#   lib/libf3loc.so.X.Y.Z   the C ABI, SONAME libf3loc.so.0.Y while 0.x (.X after)
#   lib/libf3loc.so.0.Y, lib/libf3loc.so   symbolic links
#   lib/libf3loc.a          the static library
#   lib/libonnxruntime.so.1.31.1 (+ libonnxruntime.so, libonnxruntime.so.1,
#                           its SONAME)   ONNX Runtime, which libf3loc finds
#                           beside itself at run time
#   lib/pkgconfig/f3loc.pc
#   lib/cmake/f3loc/f3locConfig.cmake, f3locConfigVersion.cmake  (f3loc::f3loc,
#                           f3loc::f3loc_static, F3LOC_MODELS_DIR, F3LOC_ONNXRUNTIME_LIBRARY)
#   share/f3loc/models/     the default models, which libf3loc finds from lib/
#   share/licenses/f3loc/   the licences of f3loc, ONNX Runtime and the model weights
#
#   tools/dist.sh [OUT_DIR]     (default target/dist/f3loc)
#
# The library is the C ABI alone (no uniffi, no JNI: those are for the
# Android and iOS packages), built with the `ship` profile (release without
# debug info) into target/ship/. Nothing in it names the build machine: the
# models and ONNX Runtime are found at run time (beside the library, or
# where the app says), and there is no debug info to hold the build
# directory (crates/f3loc-ffi/tests/it/dist.rs checks it).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/target/dist/f3loc}
cd "$root"
tools/fetch-onnxruntime.sh >/dev/null
cargo build --profile ship --locked -p f3loc-ffi
version=$(sed -n 's/^version = "\(.*\)"/\1/p' Cargo.toml | head -1)
IFS=. read -r major minor _ <<<"$version"
if [ "$major" = 0 ]; then soname="libf3loc.so.$major.$minor"; else soname="libf3loc.so.$major"; fi
file="libf3loc.so.$version"
ort=$(cd target/onnxruntime && ls libonnxruntime.so.*.*.* | head -1)
rm -rf "$out"
mkdir -p "$out/include" "$out/lib/pkgconfig" "$out/lib/cmake/f3loc" "$out/share/f3loc/models" "$out/share/licenses/f3loc"
cp include/f3loc.h "$out/include/"
got=$(readelf -d target/ship/libf3loc.so | sed -n 's/.*(SONAME).*\[\(.*\)\]/\1/p')
[ "$got" = "$soname" ] || { echo "target/ship/libf3loc.so has SONAME '$got', expected $soname" >&2; exit 1; }
strip --strip-debug -o "$out/lib/$file" target/ship/libf3loc.so
ln -s "$file" "$out/lib/$soname"
ln -s "$soname" "$out/lib/libf3loc.so"
strip --strip-debug -o "$out/lib/libf3loc.a" target/ship/libf3loc.a
cp "target/onnxruntime/$ort" "$out/lib/"
ln -s "$ort" "$out/lib/libonnxruntime.so"
ln -s "$ort" "$out/lib/libonnxruntime.so.1"
subst() { sed -e "s/@VERSION@/$version/g" -e "s/@MAJOR@/$major/g" -e "s/@MINOR@/$minor/g" \
  -e "s/@SONAME@/$soname/g" -e "s/@SONAME_FILE@/$file/g" -e "s/@ORT_FILE@/$ort/g" "$1"; }
subst tools/dist/f3loc.pc.in > "$out/lib/pkgconfig/f3loc.pc"
subst tools/dist/f3locConfig.cmake.in > "$out/lib/cmake/f3loc/f3locConfig.cmake"
subst tools/dist/f3locConfigVersion.cmake.in > "$out/lib/cmake/f3loc/f3locConfigVersion.cmake"
cp models/*.json models/*.onnx "$out/share/f3loc/models/"
cp LICENSE-MIT LICENSE-APACHE "$out/share/licenses/f3loc/"
cp target/onnxruntime/LICENSE "$out/share/licenses/f3loc/onnxruntime-LICENSE"
cp tools/dist/NOTICE "$out/share/licenses/f3loc/NOTICE"
echo "install tree in $out ($(du -sh "$out" | cut -f1))"
