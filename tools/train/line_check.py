#!/usr/bin/env python3
"""Depth from the training-only line head against the depth head, on
real-photo check sets (tools/realdata/):

    python tools/train/line_check.py RUN/best.pt SET.npz [SET.npz ...]

`best.pt` is a train_photo.py checkpoint (PhotoNet, its line head trained
alongside; an exported mono.onnx has no line head). Per column, the floor
line's angle a below the horizon and the camera height h give the depth
h / tan a; the ceiling line with the set's `ceiling_height` (where it has one)
gives (H - h) / tan(-a). Reported as mean / median absolute error (m) over all
labelled columns, over those whose floor line is in the model image (the wall
further than h / tan 44°) and over the rest.
"""
import math
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from train_mono import backbone_of_state  # noqa: E402
from train_photo import PhotoNet, check_input  # noqa: E402


def predict(net, images, masks, bs=64):
    depth, rows = [], []
    with torch.no_grad():
        for i in range(0, len(images), bs):
            d, _, r = net.forward_all(*check_input(images[i:i + bs], masks[i:i + bs]))
            depth.append(d.numpy())
            rows.append(r.numpy())
    return np.concatenate(depth), np.concatenate(rows)


def errors(name, pred, truth, visible):
    ok = np.isfinite(truth)
    e = np.abs(pred - truth)
    parts = [f"{name:12s} all {e[ok].mean():.3f} / {np.median(e[ok]):.3f} m"]
    for label, sel in (("floor line in view", ok & visible), ("not in view", ok & ~visible)):
        parts.append(f"{label} {e[sel].mean():.3f} / {np.median(e[sel]):.3f} m" if sel.any() else f"{label} -")
    print("  " + ", ".join(parts))


def main():
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    torch.set_num_threads(2)
    state = torch.load(sys.argv[1])
    net = PhotoNet(pretrained=False, backbone=backbone_of_state(state))
    net.load_state_dict(state)
    net.eval()
    for path in sys.argv[2:]:
        z = np.load(path)
        truth = z["depth40"]
        h = z["cam_height"][:, None] * np.ones_like(truth)
        depth, rows = predict(net, z["images"], z["masks"].astype(np.float32))
        floor, ceil = rows[..., 0], rows[..., 1]
        visible = np.arctan(h / np.maximum(np.nan_to_num(truth, nan=1e3), 1e-3)) < math.radians(44)
        print(f"{path}: {int(np.isfinite(truth).sum())} labelled columns, floor line in view in "
              f"{(visible & np.isfinite(truth)).sum() / np.isfinite(truth).sum() * 100:.0f} %")
        errors("depth head", depth, truth, visible)
        from_floor = np.where(floor > 0.02, h / np.tan(np.clip(floor, 0.02, None)), 15.0)
        errors("floor line", np.clip(from_floor, 0.1, 15.0), truth, visible)
        if "ceiling_height" in z.files:
            hc = float(z["ceiling_height"])
            from_ceil = np.where(ceil < -0.02, (hc - h) / np.tan(np.clip(-ceil, 0.02, None)), 15.0)
            errors("ceiling line", np.clip(from_ceil, 0.1, 15.0), truth, visible)


if __name__ == "__main__":
    main()
