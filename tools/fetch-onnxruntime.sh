#!/usr/bin/env bash
# Puts ONNX Runtime 1.31.1 (the CPU build PyPI ships, MIT licence) at
# target/onnxruntime/libonnxruntime.so, where f3loc finds it without
# ORT_DYLIB_PATH. No network access beyond PyPI; idempotent.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
dest="$root/target/onnxruntime"
lib="$dest/libonnxruntime.so"
# Its SONAME too, for programs linked against it (feature onnxruntime-linked).
if [ -f "$lib" ]; then
  [ -e "$dest/libonnxruntime.so.1" ] || ln -sf "$(basename "$(readlink "$lib")")" "$dest/libonnxruntime.so.1"
  echo "$lib"; exit 0
fi
mkdir -p "$dest"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
python3 -m pip download --quiet --no-deps --only-binary=:all: onnxruntime==1.31.1 -d "$tmp" >&2
wheel=$(ls "$tmp"/onnxruntime-1.31.1-*.whl)
python3 - "$wheel" "$dest" <<'PY'
import sys, zipfile, os
wheel, dest = sys.argv[1], sys.argv[2]
with zipfile.ZipFile(wheel) as z:
    names = [n for n in z.namelist() if n.startswith("onnxruntime/capi/libonnxruntime.so")]
    for n in names:
        data = z.read(n)
        with open(os.path.join(dest, os.path.basename(n)), "wb") as f:
            f.write(data)
    lic = [n for n in z.namelist() if n.endswith("LICENSE") or n.endswith("LICENSE.txt")]
    if lic:
        with open(os.path.join(dest, "LICENSE"), "wb") as f:
            f.write(z.read(lic[0]))
PY
real=$(ls "$dest"/libonnxruntime.so.* | head -1)
ln -sf "$(basename "$real")" "$lib"
ln -sf "$(basename "$real")" "$dest/libonnxruntime.so.1"
echo "$lib"
