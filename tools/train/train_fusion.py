#!/usr/bin/env python3
"""Trains f3loc's fusion model (per-column weights between the mono and the
multi-view distributions) from the *exported* mono and multi-view models, run
through ONNX Runtime exactly as the SDK runs them, and exports fusion.onnx +
fusion.json (docs/model-format.md).

    python tools/train/train_fusion.py --data DATA_DIR --models models/ --out models/ --seed 1

It uses the validation layouts of DATA_DIR (tools/train/make_dataset.sh), which
neither network was trained on: the first 80 % of them train the fusion, the
rest choose when to stop (the weights with the lowest depth error on them are
kept) and give the figures in the manifest. The fusion starts out trusting the
mono model (weight 0.95) and learns where the multi-view one is better.
Frames are masked as a camera tilted by up to ±15° would be, half of the time.
"""
import argparse
import json
import math
import os
import random
import time

import numpy as np
import onnxruntime as ort
import torch

from train_mono import H, W, tilt_mask
from train_mv import L, Fusion, load_walks, normalise, relative, samples


def session(models, manifest, key="file"):
    with open(os.path.join(models, manifest)) as f:
        m = json.load(f)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 2
    return m, ort.InferenceSession(os.path.join(models, m[key]), opts, providers=["CPUExecutionProvider"])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--models", required=True, help="directory with mono.json and mv.json")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--epochs", type=int, default=60)
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    rng = random.Random(args.seed)
    mrng = np.random.default_rng(args.seed)
    masks = [tilt_mask(*mrng.uniform(-math.radians(15), math.radians(15), 2)) for _ in range(64)]

    t0 = time.time()
    walks = load_walks(os.path.join(args.data, "val"))
    mono_m, mono = session(args.models, "mono.json")
    mv_m, enc = session(args.models, "mv.json", "encoder")
    _, matcher = session(args.models, "mv.json")
    mono_prob, feats = [], []
    for _, imgs, _, _ in walks:
        mp, fs = [], []
        for i in range(len(imgs)):
            x = torch.from_numpy(imgs[i:i + 1]).float().div(255.0).permute(0, 3, 1, 2)
            m = torch.from_numpy(masks[rng.randrange(len(masks))]).unsqueeze(0) if rng.random() < 0.5 \
                else torch.ones(1, H, W)
            feed = {"image": normalise(x, m).numpy(), "mask": m.numpy()}
            mp.append(mono.run([mono_m["outputs"]["prob"]], {mono_m["inputs"][k]: v for k, v in feed.items()})[0][0])
            fs.append(enc.run([mv_m["outputs"]["features"]], {mv_m["inputs"][k]: v for k, v in feed.items()})[0][0])
        mono_prob.append(np.stack(mp))
        feats.append(np.stack(fs))
    print(f"mono and encoder on {sum(len(w[1]) for w in walks)} frames in {time.time() - t0:.0f} s", flush=True)

    def build(items, noise):
        poses, pm, pv, d = [], [], [], []
        for wi, t, src in items:
            wp = walks[wi][3]
            rel = [relative(wp[t], wp[j]) for j in src]
            if noise:
                rel = [[r[0] + rng.gauss(0, 0.03), r[1] + rng.gauss(0, 0.03), r[2] + rng.gauss(0, math.radians(1))]
                       for r in rel]
            rel = np.asarray([rel], np.float32)
            out = matcher.run([mv_m["outputs"]["prob"]], {
                mv_m["inputs"]["reference"]: feats[wi][t:t + 1],
                mv_m["inputs"]["sources"]: feats[wi][src][None],
                mv_m["inputs"]["poses"]: rel})[0]
            poses.append(rel[0])
            pm.append(mono_prob[wi][t])
            pv.append(out[0])
            d.append(walks[wi][2][t])
        return (torch.from_numpy(np.stack(poses)), torch.from_numpy(np.stack(pm)), torch.from_numpy(np.stack(pv)),
                torch.from_numpy(np.stack(d)))

    cut = int(len(walks) * 0.8)
    all_items = samples(walks, random.Random(args.seed + 1))
    tr = build([it for it in all_items if it[0] < cut], True)
    va = build([it for it in all_items if it[0] >= cut], False)
    print(f"{len(tr[0])} training and {len(va[0])} held-out samples, matcher run in {time.time() - t0:.0f} s", flush=True)

    fus = Fusion()
    with torch.no_grad():
        fus.mlp[-1].weight.zero_()
        fus.mlp[-1].bias.fill_(math.log(0.95 / 0.05))  # start: trust the mono model
    opt = torch.optim.AdamW(fus.parameters(), lr=1e-3, weight_decay=1e-2)

    def err(data):
        with torch.no_grad():
            dm = (data[1] * fus.d_hyp).sum(-1)
            dv = (data[2] * fus.d_hyp).sum(-1)
            df, _, w = fus(data[0], data[1], data[2])
            t = data[3]
            return {"mono": float((dm - t).abs().mean()), "mv": float((dv - t).abs().mean()),
                    "fused": float((df - t).abs().mean()), "mean_mono_weight": float(w.mean())}

    best = (err(va)["fused"], {k: v.clone() for k, v in fus.state_dict().items()}, 0)
    n = len(tr[0])
    for epoch in range(1, args.epochs + 1):
        order = torch.randperm(n)
        for i in range(0, n, 64):
            idx = order[i:i + 64]
            p, _, _ = fus(tr[0][idx], tr[1][idx], tr[2][idx])
            loss = (p - tr[3][idx]).abs().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        e = err(va)
        if e["fused"] < best[0]:
            best = (e["fused"], {k: v.clone() for k, v in fus.state_dict().items()}, epoch)
        if epoch % 10 == 0:
            print(f"epoch {epoch}: held-out {e}", flush=True)
    fus.load_state_dict(best[1])
    e_va, e_tr = err(va), err(tr)
    print(f"kept epoch {best[2]}: held-out {e_va}, training {e_tr}", flush=True)

    fus.eval()
    os.makedirs(args.out, exist_ok=True)
    D = fus.d_hyp.numel()
    cols = mono_prob[0].shape[1]
    uni = torch.full((1, cols, D), 1.0 / D)
    torch.onnx.export(fus, (torch.zeros(1, L, 3), uni, uni), os.path.join(args.out, "fusion.onnx"),
                      input_names=["poses", "mono_prob", "mv_prob"], output_names=["depth", "prob", "weight"],
                      opset_version=17, dynamo=False)
    man = {k: mono_m[k] for k in ("schema", "version", "input", "camera", "columns", "depth")}
    man.update({
        "kind": "fusion", "file": "fusion.onnx", "sources": L,
        "inputs": {"poses": "poses", "mono_prob": "mono_prob", "mv_prob": "mv_prob"},
        "outputs": {"depth": "depth", "prob": "prob", "weight": "weight"},
        "training": {
            "data": f"{len(tr[0])} samples of {cut} validation layouts (neither network saw them); "
                    f"{len(va[0])} samples of {len(walks) - cut} others chose the epoch and give the figures",
            "seed": args.seed, "epochs_kept": best[2], "parameters": sum(p.numel() for p in fus.parameters()),
            "held_out_mean_abs_depth_error_m": {k: round(v, 4) for k, v in e_va.items()},
            "models": "the mono.onnx and mv.onnx beside it, through ONNX Runtime",
        },
    })
    with open(os.path.join(args.out, "fusion.json"), "w") as f:
        json.dump(man, f, indent=2)
        f.write("\n")
    print(f"exported {args.out}/fusion.onnx", flush=True)


if __name__ == "__main__":
    main()
