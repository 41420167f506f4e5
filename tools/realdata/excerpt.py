#!/usr/bin/env python3
"""Cuts a short excerpt out of a recording (docs/recording-format.md) for the
repository's tests: every N-th frame of a range, images re-encoded as JPEG,
the floorplan and session copied, frames renumbered from 0 (their `index`,
file names and order; times and poses as recorded):

    python tools/realdata/excerpt.py REC OUT [--every 8] [--first 0] [--last -1] [--quality 85] [--depth-stride 1]

A recording with a depth sensor's images (a `depth` stream) keeps them as
16-bit PNGs, every `--depth-stride`-th pixel of every such row (the depth
stream's intrinsics divided alike; 2 turns the HoloLens's 540 x 360 into
270 x 180, about an iPhone LiDAR's 256 x 192).

`tests/data/hololens_office` is `excerpt.py DATA/real/hololens/rec
tests/data/hololens_office --first 243 --every 3` (see its README.md).
"""
import argparse
import io
import json
import os
import shutil

import numpy as np
from PIL import Image


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rec")
    ap.add_argument("out")
    ap.add_argument("--every", type=int, default=8)
    ap.add_argument("--first", type=int, default=0, help="first frame index kept")
    ap.add_argument("--last", type=int, default=-1, help="last frame index considered (-1: the end)")
    ap.add_argument("--quality", type=int, default=85, help="JPEG quality, 1-100")
    ap.add_argument("--depth-stride", type=int, default=1, help="keep every N-th depth pixel in both directions")
    args = ap.parse_args()
    if args.every < 1 or not 1 <= args.quality <= 100 or args.depth_stride < 1:
        raise SystemExit("--every and --depth-stride must be >= 1 and --quality in 1..100")
    with open(os.path.join(args.rec, "session.json")) as f:
        session = json.load(f)
    frames = [json.loads(line) for line in open(os.path.join(args.rec, "frames.jsonl")) if line.strip()]
    last = len(frames) - 1 if args.last < 0 else min(args.last, len(frames) - 1)
    kept = frames[args.first:last + 1:args.every]
    if not kept:
        raise SystemExit(f"no frame of {len(frames)} in {args.first}..{last}")
    os.makedirs(os.path.join(args.out, "frames"), exist_ok=True)
    plan = os.path.dirname(session["floorplan"])
    if plan:
        shutil.copytree(os.path.join(args.rec, plan), os.path.join(args.out, plan), dirs_exist_ok=True)
    n = args.depth_stride
    if "depth" in session:
        # Pixel i of the kept image is pixel n·i of the original.
        c = session["depth"]["camera"]
        session["depth"]["camera"] = {"fx": c["fx"] / n, "fy": c["fy"] / n, "cx": c["cx"] / n, "cy": c["cy"] / n,
                                      "width": len(range(0, c["width"], n)), "height": len(range(0, c["height"], n))}
        os.makedirs(os.path.join(args.out, "depth"), exist_ok=True)
    session.setdefault("extra", {})["excerpt"] = {
        "of": session.get("source", ""), "frames": f"{args.first}..{last} every {args.every}", "jpeg_quality": args.quality}
    with open(os.path.join(args.out, "session.json"), "w") as f:
        json.dump(session, f, indent=2)
        f.write("\n")
    total = depth_bytes = 0
    with open(os.path.join(args.out, "frames.jsonl"), "w") as f:
        for i, fr in enumerate(kept):
            img = Image.open(os.path.join(args.rec, fr["image"])).convert("RGB")
            buf = io.BytesIO()
            img.save(buf, format="JPEG", quality=args.quality)
            name = f"frames/{i:06d}.jpg"
            with open(os.path.join(args.out, name), "wb") as g:
                g.write(buf.getvalue())
            total += buf.tell()
            fr = dict(fr, index=i, image=name)
            if "depth" in fr:
                d = np.asarray(Image.open(os.path.join(args.rec, fr["depth"])))[::n, ::n]
                fr["depth"] = f"depth/{i:06d}.png"
                Image.fromarray(np.ascontiguousarray(d)).save(os.path.join(args.out, fr["depth"]), optimize=True)
                depth_bytes += os.path.getsize(os.path.join(args.out, fr["depth"]))
            f.write(json.dumps(fr) + "\n")
    print(f"{len(kept)} frames of {len(frames)} ({total / 1e6:.2f} MB of JPEG, {depth_bytes / 1e6:.2f} MB of depth)"
          f" -> {args.out}")


if __name__ == "__main__":
    main()
