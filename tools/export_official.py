#!/usr/bin/env python3
"""Converts the official F3Loc checkpoints into f3loc's model format
(docs/model-format.md): mono.onnx + mono.json, mv_encoder.onnx + mv.onnx +
mv.json, fusion.onnx + fusion.json.

    python tools/export_official.py --mono mono.ckpt --mv mv.ckpt --comp comp.ckpt --out DIR
    python tools/export_official.py --random-init --check --out DIR   # the test

The checkpoints (PyTorch Lightning, from the paper's authors) are downloaded by
the user; this project cannot fetch them. Any of the three may be `comp.ckpt`,
which holds the mono and the multi-view network besides the selector.

The networks are written here from the paper and METHOD.md (shapes, and the
parameter names the checkpoints use, so their weights load one to one):

* mono: ResNet-50 to layer4 (its last stage dilated: stride 16, 30 x 40 cells at
  480 x 640), a 3x3 conv + BN + ReLU to 128 channels, the vertical mean of each
  column as its query, single-head attention over all cells (keys and values with
  a 2D positional MLP, queries with a 1D one; scores divided by 128^2, as the
  reference), the attended 128 values of a column as the logits of its 128 depth
  hypotheses. The reference builds its 2D positional grid with
  `meshgrid(x, y)` ("ij") and flattens it against cells flattened row-major; that
  ordering is reproduced exactly, since the weights were trained with it.
* multi-view: ResNet-50 to layer1 (stride 4: 160 columns), 3x3 conv + BN + ReLU to
  C = 64, per-column attention (query: the masked vertical mean; keys/values with a
  1D positional MLP over the height; scores / 64^2), then a plane sweep of the L = 3
  source columns into the reference at every hypothesis, the variance over the
  views that see the point, a U-Net cost filter, softmax(-cost). Split in two
  graphs as the SDK runs it: the encoder (image -> (64, 160) column features, run
  once per keyframe) and the matcher (features + poses -> depth).
* fusion: the reference's selector (an MLP with batch norm over the 9 pose values
  and the two mean depths -> 2 softmax weights), P = w_mv P_mv + w_mono P_mono.

Differences from the reference, all inside the exported graphs and stated in the
manifests: the matcher resamples its 160-column distribution to the mono model's
40 columns (linear interpolation along the columns) so that the SDK fuses and
takes rays at 40 columns, where the reference fuses at 160 (rays are
interpolated from columns either way; the selector's mean multi-view depth is
then the mean over those 40 columns); masked attention scores are -1e9 instead
of -inf (the same softmax unless a whole column is masked, where the reference
gives NaN).

Poses: the matcher and the fusion take each source camera's pose in the
reference camera's level frame, [forward, left, yaw] (metres, radians CCW): the
reference's `get_rel_pose(ref_pose, src_pose)`.

--check runs each exported graph in ONNX Runtime against the PyTorch modules on
random inputs and fails when they differ (max abs difference > 1e-4 on depths,
1e-5 on probabilities). It needs torch, torchvision and onnxruntime, so it runs
outside CI:

    python3 -m venv /tmp/ev && /tmp/ev/bin/pip install torch torchvision onnx onnxruntime
    /tmp/ev/bin/python tools/export_official.py --random-init --check --out /tmp/official
"""
import argparse
import json
import math
import os

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from torchvision.models import resnet50
from torchvision.models._utils import IntermediateLayerGetter

H, W = 480, 640  # the reference's images
FX = FY = 240.0  # F_W = 3/8
CX, CY = 320.0, 240.0
MEAN = [0.485, 0.456, 0.406]
STD = [0.229, 0.224, 0.225]
D, D_MIN, D_MAX, POWER = 128, 0.1, 15.0, -0.2
MONO_COLS, MV_COLS = 40, 160
L, C_MV = 3, 64
NEG = -1e9


def hypotheses():
    return torch.linspace(D_MIN ** POWER, D_MAX ** POWER, D) ** (1 / POWER)


# Parameter containers named as in the checkpoints ------------------------------

class ConvBn(nn.Module):
    def __init__(self, cin, cout, k, stride, padding):
        super().__init__()
        self.convbn = nn.Sequential(nn.Conv2d(cin, cout, k, stride=stride, padding=padding), nn.BatchNorm2d(cout))

    def forward(self, x):
        return self.convbn(x)


class ConvBnReLU(nn.Module):
    def __init__(self, cin, cout, k, stride, padding):
        super().__init__()
        self.convbn = ConvBn(cin, cout, k, stride, padding)

    def forward(self, x):
        return F.relu(self.convbn(x))


class ConvTransBnReLU(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.convtransbn = nn.Module()
        self.convtransbn.convtransbn = nn.Sequential(
            nn.ConvTranspose2d(cin, cout, 3, stride=2, padding=1, output_padding=1), nn.BatchNorm2d(cout))

    def forward(self, x):
        return F.relu(self.convtransbn.convtransbn(x))


def pos_mlp(n_in):
    return nn.Sequential(nn.Linear(n_in, 32), nn.Tanh(), nn.Linear(32, 32), nn.Tanh())


def attend(q, k, v, blocked, scale):
    """Single-head attention; `blocked` (…, S) is 1 where a key may not be attended."""
    s = torch.matmul(q, k.transpose(-1, -2)) / scale + blocked.unsqueeze(-2) * NEG
    return torch.matmul(torch.softmax(s, -1), v)


class MonoFeature(nn.Module):
    def __init__(self):
        super().__init__()
        net = resnet50(weights=None, replace_stride_with_dilation=[False, False, True])
        self.resnet = nn.Sequential(IntermediateLayerGetter(net, return_layers={"layer4": "feat"}))
        self.conv = ConvBnReLU(2048, 128, 3, 1, 1)
        self.pos_mlp_2d = pos_mlp(2)
        self.pos_mlp_1d = pos_mlp(1)
        self.q_proj = nn.Linear(160, 128, bias=False)
        self.k_proj = nn.Linear(160, 128, bias=False)
        self.v_proj = nn.Linear(160, 128, bias=False)

    def forward(self, image, mask):
        x = self.conv(self.resnet(image)["feat"])  # (1, 128, fh, fw)
        n, c, fh, fw = x.shape
        query = x.mean(2).transpose(1, 2)  # (1, fw, 128)
        tokens = x.flatten(2).transpose(1, 2)  # (1, fh*fw, 128), row-major cells
        px = torch.linspace(0, 1, fw) - 0.5
        py = torch.linspace(0, 1, fh) - 0.5
        # The reference's grid: index (i over fw, j over fh) -> (px[i], py[j]), flattened i-major.
        grid = torch.stack([px.view(fw, 1).expand(fw, fh), py.view(1, fh).expand(fw, fh)], -1).reshape(1, fw * fh, 2)
        tokens = torch.cat([tokens, self.pos_mlp_2d(grid).expand(n, -1, -1)], -1)
        pv = (torch.linspace(0, 1, fw) - 0.5).view(fw, 1)
        query = torch.cat([query, self.pos_mlp_1d(pv).unsqueeze(0).expand(n, -1, -1)], -1)
        m = F.interpolate(mask.unsqueeze(1), size=(fh, fw), mode="nearest")  # (1, 1, fh, fw)
        blocked = (m.flatten(1) < 0.5).float()  # (1, fh*fw)
        return attend(self.q_proj(query), self.k_proj(tokens), self.v_proj(tokens), blocked, 128.0 ** 2)


class Mono(nn.Module):
    def __init__(self):
        super().__init__()
        self.depth_feature = MonoFeature()
        self.register_buffer("d_vals", hypotheses(), persistent=False)

    def forward(self, image, mask):
        prob = torch.softmax(self.depth_feature(image, mask), -1)  # (1, 40, 128)
        return (prob * self.d_vals).sum(-1), prob


class MvFeature(nn.Module):
    def __init__(self):
        super().__init__()
        net = resnet50(weights=None)
        self.resnet = IntermediateLayerGetter(net, return_layers={"layer1": "feat"})
        self.conv = ConvBnReLU(256, C_MV, 3, 1, 1)
        self.pos_mlp_1d = pos_mlp(1)
        self.q_proj = nn.Linear(C_MV, C_MV, bias=False)
        self.k_proj = nn.Linear(C_MV + 32, C_MV, bias=False)
        self.v_proj = nn.Linear(C_MV + 32, C_MV, bias=False)

    def forward(self, image, mask):
        x = self.conv(self.resnet(image)["feat"])  # (1, C, fh, fw)
        n, c, fh, fw = x.shape
        m = F.interpolate(mask.unsqueeze(1), size=(fh, fw), mode="nearest")  # (1, 1, fh, fw)
        cnt = m.sum(2)  # (1, 1, fw)
        query = torch.where(cnt > 0, (x * m).sum(2) / cnt.clamp(min=1.0), torch.zeros_like(cnt))  # (1, C, fw)
        py = (torch.linspace(0, 1, fh) - 0.5).view(fh, 1)
        pos = self.pos_mlp_1d(py)  # (fh, 32)
        cols = x.permute(0, 3, 2, 1)  # (1, fw, fh, C)
        cols = torch.cat([cols, pos.view(1, 1, fh, 32).expand(n, fw, fh, 32)], -1)
        q = self.q_proj(query.transpose(1, 2)).unsqueeze(2)  # (1, fw, 1, C)
        blocked = (m.squeeze(1).transpose(1, 2) < 0.5).float()  # (1, fw, fh)
        out = attend(q, self.k_proj(cols), self.v_proj(cols), blocked, float(C_MV) ** 2)  # (1, fw, 1, C)
        return out.squeeze(2).transpose(1, 2)  # (1, C, fw)


class CostFilter(nn.Module):
    def __init__(self):
        super().__init__()
        self.cbr1 = ConvBnReLU(C_MV, 8, 3, 1, 1)
        self.down1 = nn.Sequential(ConvBnReLU(8, 16, 3, 2, 1), ConvBnReLU(16, 16, 3, 1, 1))
        self.down2 = nn.Sequential(ConvBnReLU(16, 32, 3, 2, 1), ConvBnReLU(32, 32, 3, 1, 1))
        self.down3 = nn.Sequential(ConvBnReLU(32, 64, 3, 2, 1), ConvBnReLU(64, 64, 3, 1, 1))
        self.up1 = ConvTransBnReLU(64, 32)
        self.up2 = ConvTransBnReLU(32, 16)
        self.up3 = ConvTransBnReLU(16, 8)
        self.conv = nn.Conv2d(8, 1, 3, 1, 1)

    def forward(self, x):
        o1 = self.cbr1(x)
        o2 = self.down1(o1)
        o3 = self.down2(o2)
        x = o3 + self.up1(self.down3(o3))
        x = o2 + self.up2(x)
        x = o1 + self.up3(x)
        return self.conv(x)


class Mv(nn.Module):
    """Parameter container of the multi-view net (names as the checkpoint's)."""

    def __init__(self):
        super().__init__()
        self.depth_feature = MvFeature()
        self.cost_filter = CostFilter()


class MvEncoder(nn.Module):
    def __init__(self, mv):
        super().__init__()
        self.mv = mv

    def forward(self, image, mask):
        return self.mv.depth_feature(image, mask)


class MvMatcher(nn.Module):
    def __init__(self, mv):
        super().__init__()
        self.mv = mv
        self.register_buffer("d_vals", hypotheses(), persistent=False)
        f = MV_COLS * FX / W  # focal length in feature columns
        self.a0, self.f = (MV_COLS - 1) / 2, f

    def forward(self, reference, sources, poses):
        # Columns w of the reference at depth d: forward d, left -(w - a0)/f * d.
        w = torch.arange(MV_COLS, dtype=torch.float32).view(MV_COLS, 1)
        d = self.d_vals.view(1, D)
        fwd = d.expand(MV_COLS, D)
        left = -(w - self.a0) / self.f * d
        vols, valid = [reference.unsqueeze(-1).expand(-1, -1, -1, D)], [torch.ones(1, MV_COLS, D)]
        for k in range(L):
            x, y, th = poses[:, k, 0].view(1, 1, 1), poses[:, k, 1].view(1, 1, 1), poses[:, k, 2].view(1, 1, 1)
            c, s = torch.cos(th), torch.sin(th)
            dx, dy = fwd - x, left - y
            xs = dx * c + dy * s
            ys = -dx * s + dy * c
            ws = -ys / xs * self.f + self.a0  # (1, fw, D); behind the camera falls out of range
            g = ws / MV_COLS * 2 - 1  # the reference's normalisation (grid_sample, align_corners=False)
            valid.append(((g > -1) & (g < 1)).float())
            grid = torch.stack([torch.zeros_like(g), g.clamp(-2, 2)], -1)  # sample along the columns
            vols.append(F.grid_sample(sources[:, k].unsqueeze(-1), grid, mode="bilinear", align_corners=False))
        vol = torch.stack(vols, 1)  # (1, L+1, C, fw, D)
        val = torch.stack(valid, 1).unsqueeze(2)  # (1, L+1, 1, fw, D)
        n = val.sum(1)
        mean = (vol * val).sum(1) / n
        var = (((vol * val) - mean.unsqueeze(1)) ** 2 * val).sum(1) / n  # (1, C, fw, D)
        cost = self.mv.cost_filter(var).squeeze(1)  # (1, fw, D)
        prob = torch.softmax(-cost, -1)
        # Resampled to the mono model's columns (linear, column centres aligned).
        prob40 = F.interpolate(prob.transpose(1, 2), size=MONO_COLS, mode="linear", align_corners=False).transpose(1, 2)
        return (prob40 * self.d_vals).sum(-1), prob40


class Selector(nn.Module):
    def __init__(self):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(L * 3 + 2, C_MV), nn.BatchNorm1d(C_MV), nn.ReLU(), nn.Linear(C_MV, C_MV),
                                 nn.BatchNorm1d(C_MV), nn.ReLU(), nn.Linear(C_MV, 2), nn.Softmax(dim=-1))


class Fusion(nn.Module):
    def __init__(self, selector):
        super().__init__()
        self.selector = selector
        self.register_buffer("d_vals", hypotheses(), persistent=False)

    def forward(self, poses, mono_prob, mv_prob):
        d_mono = (mono_prob * self.d_vals).sum(-1)
        d_mv = (mv_prob * self.d_vals).sum(-1)
        x = torch.cat([poses.reshape(-1, L * 3), d_mv.mean(-1, keepdim=True), d_mono.mean(-1, keepdim=True)], -1)
        w = self.selector.mlp(x)  # (1, 2): multi-view, mono
        prob = w[:, 0:1, None] * mv_prob + w[:, 1:2, None] * mono_prob
        return (prob * self.d_vals).sum(-1), prob, w[:, 1:2].expand(-1, MONO_COLS)


# Checkpoints --------------------------------------------------------------------

def load_into(module, path, what):
    """Loads the parameters of `module` from the checkpoint at `path`, finding
    the prefix under which the checkpoint holds them (Lightning adds one)."""
    ck = torch.load(path, map_location="cpu", weights_only=False)
    sd = ck.get("state_dict", ck)
    want = module.state_dict()
    probe = next(k for k in want if k.endswith("conv.convbn.convbn.0.weight") or k.startswith("mlp."))
    prefixes = sorted({k[: len(k) - len(probe)] for k in sd if k.endswith(probe)}, key=len)
    for p in prefixes:
        sub = {k[len(p):]: v for k, v in sd.items() if k.startswith(p)}
        if all(k in sub for k in want):
            module.load_state_dict({k: sub[k] for k in want})
            print(f"{what}: {len(want)} tensors from {path} (prefix `{p}`)")
            return
    raise SystemExit(f"{path}: no {what} parameters found (looked for `{probe}` under {prefixes or 'any prefix'})")


def randomise(module, seed):
    """Random weights and batch-norm statistics (so a test exercises them)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in module.state_dict().items():
            if t.dtype.is_floating_point:
                if name.endswith("running_var"):
                    t.copy_(torch.rand(t.shape, generator=g) + 0.5)
                elif name.endswith("running_mean"):
                    t.copy_(torch.randn(t.shape, generator=g) * 0.1)
                else:
                    fan = max(1, t[0].numel() if t.dim() > 1 else 1)
                    t.copy_(torch.randn(t.shape, generator=g) / math.sqrt(fan))


# Export -------------------------------------------------------------------------

def manifest(kind, file, source, extra):
    m = {
        "schema": "f3loc.model", "version": 1, "kind": kind, "file": file,
        "input": {"width": W, "height": H, "layout": "nchw", "color": "rgb", "mean": MEAN, "std": STD},
        "camera": {"fx": FX, "fy": FY, "cx": CX, "cy": CY},
        "columns": MONO_COLS,
        "depth": {"count": D, "min": D_MIN, "max": D_MAX, "spacing": "inverse_power", "power": POWER},
        "training": {"source": source},
    }
    m.update(extra)
    return m


def export(mono, mv, selector, out, source):
    os.makedirs(out, exist_ok=True)
    enc, matcher, fusion = MvEncoder(mv), MvMatcher(mv), Fusion(selector)
    for m in (mono, enc, matcher, fusion):
        m.eval()
    img, mask = torch.zeros(1, 3, H, W), torch.ones(1, H, W)
    feats = torch.zeros(1, C_MV, MV_COLS)
    src = torch.zeros(1, L, C_MV, MV_COLS)
    poses = torch.tensor([[[-0.3, 0.0, 0.0], [-0.6, 0.1, 0.1], [-0.9, 0.1, 0.2]]])
    prob = torch.full((1, MONO_COLS, D), 1.0 / D)
    graphs = [
        ("mono.onnx", mono, (img, mask), ["image", "mask"], ["depth", "prob"]),
        ("mv_encoder.onnx", enc, (img, mask), ["image", "mask"], ["features"]),
        ("mv.onnx", matcher, (feats, src, poses), ["reference", "sources", "poses"], ["depth", "prob"]),
        ("fusion.onnx", fusion, (poses, prob, prob), ["poses", "mono_prob", "mv_prob"], ["depth", "prob", "weight"]),
    ]
    for file, m, args, ins, outs in graphs:
        torch.onnx.export(m, args, os.path.join(out, file), input_names=ins, output_names=outs, opset_version=17,
                          dynamo=False)
    manifests = {
        "mono.json": manifest("monocular", "mono.onnx", source, {
            "inputs": {"image": "image", "mask": "mask"}, "outputs": {"depth": "depth", "prob": "prob"}}),
        "mv.json": manifest("multi_view", "mv.onnx", source, {
            "encoder": "mv_encoder.onnx", "sources": L, "channels": C_MV, "feature_columns": MV_COLS,
            "inputs": {"image": "image", "mask": "mask", "reference": "reference", "sources": "sources", "poses": "poses"},
            "outputs": {"depth": "depth", "prob": "prob", "features": "features"},
            "note": "features at 160 columns; the matcher's distribution resampled to 40 columns"}),
        "fusion.json": manifest("fusion", "fusion.onnx", source, {
            "sources": L, "inputs": {"poses": "poses", "mono_prob": "mono_prob", "mv_prob": "mv_prob"},
            "outputs": {"depth": "depth", "prob": "prob", "weight": "weight"}}),
    }
    for name, m in manifests.items():
        with open(os.path.join(out, name), "w") as f:
            json.dump(m, f, indent=2)
            f.write("\n")
    return graphs


def check(graphs, out, seed):
    """ONNX Runtime against PyTorch on random inputs; raises on a difference."""
    import onnxruntime as ort

    g = torch.Generator().manual_seed(seed)
    img = torch.randn(1, 3, H, W, generator=g)
    mask = torch.ones(1, H, W)
    mask[:, :60, :] = 0  # a tilted frame's unobserved top
    mask[:, :, :30] = 0
    feats = torch.randn(1, C_MV, MV_COLS, generator=g)
    src = torch.randn(1, L, C_MV, MV_COLS, generator=g)
    poses = torch.tensor([[[-0.35, 0.05, 0.08], [-0.7, 0.12, 0.15], [-1.1, 0.1, 0.3]]])
    p1 = torch.softmax(torch.randn(1, MONO_COLS, D, generator=g) * 3, -1)
    p2 = torch.softmax(torch.randn(1, MONO_COLS, D, generator=g) * 3, -1)
    inputs = {"mono.onnx": (img, mask), "mv_encoder.onnx": (img, mask), "mv.onnx": (feats, src, poses),
              "fusion.onnx": (poses, p1, p2)}
    worst = {}
    for file, m, _, ins, outs in graphs:
        args = inputs[file]
        with torch.no_grad():
            want = m(*args)
        want = want if isinstance(want, tuple) else (want,)
        sess = ort.InferenceSession(os.path.join(out, file), providers=["CPUExecutionProvider"])
        got = sess.run(outs, {n: a.numpy() for n, a in zip(ins, args)})
        for name, a, b in zip(outs, want, got):
            diff = float(np.abs(a.numpy() - b).max())
            tol = 1e-4 if name in ("depth", "features") else 1e-5
            worst[f"{file}:{name}"] = diff
            if not (diff <= tol and np.isfinite(b).all()):
                raise SystemExit(f"{file} output {name}: ONNX Runtime differs from PyTorch by {diff:.3g} (> {tol})")
    print("ONNX Runtime equals PyTorch:", json.dumps({k: f"{v:.2e}" for k, v in worst.items()}))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mono", help="mono.ckpt (or comp.ckpt)")
    ap.add_argument("--mv", help="mv.ckpt (or comp.ckpt)")
    ap.add_argument("--comp", help="comp.ckpt")
    ap.add_argument("--out", required=True)
    ap.add_argument("--random-init", action="store_true", help="random weights instead of checkpoints (the test)")
    ap.add_argument("--check", action="store_true", help="compare ONNX Runtime with PyTorch after exporting")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    torch.manual_seed(args.seed)
    mono, mv, selector = Mono(), Mv(), Selector()
    if args.random_init:
        for i, m in enumerate((mono, mv, selector)):
            randomise(m, args.seed + i)
        source = f"random initialisation (seed {args.seed}): a test export, not a usable model"
    else:
        if not (args.mono and args.mv and args.comp):
            raise SystemExit("--mono, --mv and --comp are needed (or --random-init)")
        load_into(mono, args.mono, "mono")
        load_into(mv, args.mv, "multi-view")
        load_into(selector, args.comp, "selector")
        source = (f"official F3Loc checkpoints ({os.path.basename(args.mono)}, {os.path.basename(args.mv)}, "
                  f"{os.path.basename(args.comp)}) converted by tools/export_official.py; Gibson-trained, "
                  "CC BY-NC-SA 4.0 data: check the licence before shipping")
    graphs = export(mono, mv, selector, args.out, source)
    print(f"exported to {args.out}: mono.json, mv.json, fusion.json")
    if args.check:
        check(graphs, args.out, args.seed + 10)


if __name__ == "__main__":
    main()
