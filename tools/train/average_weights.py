#!/usr/bin/env python3
"""Averages the weights of mono models of one architecture (a uniform
"soup", or any weights) into one checkpoint that `train_photo.py
--export-only` exports:

    python tools/train/average_weights.py OUT.pt RUN/step_1282.pt RUN/step_1701.pt ... \\
        [--weights 0.5,0.25,0.25] [--backbone lite2]

Each input is a checkpoint `train_photo.py` saved (`best.pt`, `step_N.pt`
with `--keep-checkpoints`) or an exported `mono.onnx` (read as `--init`
reads it: folded batch norms become identity statistics, so mix an exported
model only with checkpoints of runs continued from one). Floating-point
tensors are averaged, the others taken from the first input.
"""
import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from train_mono import BACKBONES, backbone_of_manifest, load_exported  # noqa: E402
from train_photo import PhotoNet  # noqa: E402


def state_of(path, backbone):
    if path.endswith(".onnx"):
        net = PhotoNet(pretrained=False, backbone=backbone or backbone_of_manifest(path) or "lite0")
        load_exported(net, path)
        return net.state_dict()
    return torch.load(path, map_location="cpu")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--weights", help="comma-separated, one per input (default: equal); they must sum to 1")
    ap.add_argument("--backbone", choices=BACKBONES, help="the exported inputs' backbone where their manifests do not say")
    args = ap.parse_args()
    w = [float(x) for x in args.weights.split(",")] if args.weights else [1 / len(args.inputs)] * len(args.inputs)
    if len(w) != len(args.inputs) or abs(sum(w) - 1) > 1e-6:
        raise SystemExit(f"--weights: {len(args.inputs)} weights summing to 1, not {w}")
    states = [state_of(p, args.backbone) for p in args.inputs]
    keys = set(states[0])
    for p, s in zip(args.inputs, states):
        if set(s) != keys or any(s[k].shape != states[0][k].shape for k in keys):
            raise SystemExit(f"{p} is not a model of {args.inputs[0]}'s architecture")
    out = {k: (sum(wi * s[k].double() for wi, s in zip(w, states)).to(v.dtype) if v.is_floating_point() else v)
           for k, v in states[0].items()}
    torch.save(out, args.out)
    print(f"wrote {args.out}: {len(states)} models, weights {', '.join(f'{x:.3g}' for x in w)}")


if __name__ == "__main__":
    main()
