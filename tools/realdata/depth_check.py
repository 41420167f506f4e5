#!/usr/bin/env python3
"""Column-depth error of an ONNX mono model on a real-photo check set:

    python tools/realdata/depth_check.py models/mono.onnx DATA/real/hololens/hololens.npz [--json]

The set is what tools/realdata/hololens.py or panorama.py wrote: images
(N,120,160,3) uint8 in the level model camera (fx = fy = 60, cx = 80, cy = 60),
masks (N,120,160) uint8, depth40 (N,40) float32 metres (NaN = no label),
cam_height (N,), names (N,).

The model (docs/model-format.md): input `image` [1,3,120,160] = (x/255 - mean)/std
multiplied by the mask, `mask` [1,120,160]; output `depth` [1,40]. mean/std and
the tensor names come from the manifest beside the model (MODEL.json), else
(0.5, 0.5) and image/mask/depth.

`--view HFOV[:ASPECT]` keeps only what a level camera of that horizontal
field of view (degrees) and aspect (width/height, default 4/3) centred on the
model camera would see (tools/train/photo_data.view_mask) in every frame: a
phone's narrower view of the same scene, the rest masked out (it imports
photo_data, so it needs torch and Pillow; without it numpy and onnxruntime do).

Prints, over the valid columns (a finite label; and, separately, those whose
column is at least --min-observed observed in the mask), the mean and median
absolute error, the signed mean (prediction - truth), the correlation, and per
true-depth bin (0-1, 1-2, 2-3, 3-5, 5+ m) the count, mean truth, mean
prediction and mean absolute error; the tail (the share of columns more than
1 m off, the share of the summed error they carry, and how many of them read
too far); and, where frame names are `SOURCE@VIEW` (panorama.py's views), the
same figures for each source.

`--overlay OUT.png [--worst N]`: the N frames (default 12) with the largest
mean error over their labelled columns, three to a row, each as
common.overlay draws a frame (3 x, unobserved pixels tinted, each column's
floor line from its label in green — row cy + fy h / z with the frame's
camera height h — and from the prediction in red), its name and mean error
in the corner: where the error is and what the network read there.
"""
import argparse
import json
import os
import sys

import numpy as np

BINS = [(0, 1), (1, 2), (2, 3), (3, 5), (5, np.inf)]


def load_model(path, threads):
    import onnxruntime as ort

    man = os.path.splitext(path)[0] + ".json"
    mean, std, names = [0.5] * 3, [0.5] * 3, {"image": "image", "mask": "mask", "depth": "depth"}
    if os.path.exists(man):
        m = json.load(open(man))
        mean, std = m["input"]["mean"], m["input"]["std"]
        names = {"image": m["inputs"]["image"], "mask": m["inputs"]["mask"], "depth": m["outputs"]["depth"]}
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    return sess, np.array(mean, np.float32), np.array(std, np.float32), names


def predict(sess, mean, std, names, images, masks):
    out = np.zeros((len(images), 40), np.float32)
    for i, (im, m) in enumerate(zip(images, masks)):
        x = (im.astype(np.float32) / 255.0 - mean) / std
        x = np.transpose(x, (2, 0, 1))[None] * m[None, None].astype(np.float32)
        out[i] = sess.run([names["depth"]], {names["image"]: x.astype(np.float32),
                                             names["mask"]: m[None].astype(np.float32)})[0][0]
    return out


def eval_aspect(text):
    """An aspect as `1.777`, `16/9` or `9/16`."""
    num, _, den = text.partition("/")
    return float(num) / float(den) if den else float(num)


def summary(pred, true):
    ok = np.isfinite(true)
    p, t = pred[ok], true[ok]
    if len(t) == 0:
        return {"columns": 0}
    e = p - t
    res = {
        "columns": int(len(t)),
        "mean_abs_m": float(np.mean(np.abs(e))),
        "median_abs_m": float(np.median(np.abs(e))),
        "signed_mean_m": float(np.mean(e)),
        "mean_truth_m": float(np.mean(t)),
        "mean_pred_m": float(np.mean(p)),
        "correlation": float(np.corrcoef(p, t)[0, 1]) if len(t) > 2 else float("nan"),
        "bins": [],
    }
    far = np.abs(e) > 1.0
    res["tail_over_1m"] = {"share_of_columns": float(far.mean()),
                           "share_of_error": float(np.abs(e)[far].sum() / max(np.abs(e).sum(), 1e-9)),
                           "too_far_share": float((e[far] > 0).mean()) if far.any() else None}
    for lo, hi in BINS:
        s = (t >= lo) & (t < hi)
        res["bins"].append({
            "bin": f"{lo}-{hi if np.isfinite(hi) else ''} m", "columns": int(s.sum()),
            "mean_truth_m": float(t[s].mean()) if s.any() else None,
            "mean_pred_m": float(p[s].mean()) if s.any() else None,
            "mean_abs_m": float(np.abs(e[s]).mean()) if s.any() else None,
        })
    return res


def show(title, r):
    if r["columns"] == 0:
        print(f"{title}: no valid columns")
        return
    print(f"{title}: {r['columns']} columns: mean abs {r['mean_abs_m']:.3f} m, median abs {r['median_abs_m']:.3f} m, "
          f"signed {r['signed_mean_m']:+.3f} m, mean truth {r['mean_truth_m']:.2f} m, mean pred {r['mean_pred_m']:.2f} m, "
          f"corr {r['correlation']:.2f}")
    t = r["tail_over_1m"]
    if t["too_far_share"] is not None:
        print(f"    over 1 m off: {t['share_of_columns'] * 100:.1f} % of columns, {t['share_of_error'] * 100:.1f} % of the "
              f"summed error, {t['too_far_share'] * 100:.0f} % of them too far")
    for b in r["bins"]:
        if b["columns"]:
            print(f"    truth {b['bin']:>6}: {b['columns']:5d} columns, mean truth {b['mean_truth_m']:.2f}, "
                  f"mean pred {b['mean_pred_m']:.2f}, mean abs {b['mean_abs_m']:.2f}")


def sources(names):
    """Each source's frame indices where every name is `SOURCE@VIEW`, else None."""
    if not all("@" in str(n) for n in names):
        return None
    out = {}
    for i, n in enumerate(names):
        out.setdefault(str(n).split("@")[0], []).append(i)
    return out if len(out) > 1 else None


def overlay(path, images, masks, true, pred, heights, names, worst):
    """Writes the `worst` frames with the largest mean error, each drawn by
    common.overlay (label floor line green, prediction red), three to a row."""
    from PIL import Image, ImageDraw

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from common import overlay as frame_overlay

    labelled = np.isfinite(true)
    err = np.where(labelled, np.abs(pred - true), 0.0).sum(1) / np.maximum(labelled.sum(1), 1)
    err[~labelled.any(1)] = np.nan
    order = [i for i in np.argsort(-np.nan_to_num(err, nan=-1.0)) if np.isfinite(err[i])][:worst]
    tiles = []
    for i in order:
        tile = frame_overlay(images[i], masks[i], true[i], float(heights[i]), pred=pred[i])
        ImageDraw.Draw(tile).text((4, 4), f"{names[i]}: {err[i]:.2f} m", fill=(255, 255, 0))
        tiles.append(tile)
    k = 3
    tw, th = tiles[0].size if tiles else (1, 1)
    sheet = Image.new("RGB", (k * tw, max(1, -(-len(tiles) // k)) * th))
    for j, tile in enumerate(tiles):
        sheet.paste(tile, ((j % k) * tw, (j // k) * th))
    sheet.save(path)
    return order


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model")
    ap.add_argument("set")
    ap.add_argument("--min-observed", type=float, default=0.2,
                    help="fraction of a column's pixels the mask must cover for the 'observed' figures")
    ap.add_argument("--view", help="HFOV[:ASPECT]: mask each frame to a narrower level camera (degrees, width/height)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--save-pred", help="write the predictions (N,40) here (.npy)")
    ap.add_argument("--overlay", help="write the worst frames with label and predicted floor lines here (.png)")
    ap.add_argument("--worst", type=int, default=12, help="frames in --overlay")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    d = dict(np.load(args.set))
    if args.view:
        sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "train"))
        from photo_data import view_mask

        hfov, _, aspect = args.view.partition(":")
        a = eval_aspect(aspect) if aspect else 4 / 3
        view = view_mask(float(hfov), 640, int(round(640 / a)), 0.0, 0.0).astype(np.uint8)
        d["masks"] = d["masks"] * view[None]
    sess, mean, std, names = load_model(args.model, args.threads)
    pred = predict(sess, mean, std, names, d["images"], d["masks"])
    if args.save_pred:
        np.save(args.save_pred, pred)
    true = d["depth40"].astype(np.float32)
    cover = d["masks"].reshape(len(true), 120, 40, 4).mean(axis=(1, 3))
    observed = np.where(cover >= args.min_observed, true, np.nan)
    res = {"model": args.model, "set": args.set, "frames": int(len(true)),
           "observed_pixels": float(d["masks"].mean()),
           "all_labelled": summary(pred, true),
           f"observed_ge_{args.min_observed}": summary(pred, observed)}
    by = sources(d["names"])
    if by:
        res["by_source"] = {k: summary(pred[v], true[v]) for k, v in by.items()}
    if args.overlay:
        res["overlay"] = {"path": args.overlay, "frames": [str(d["names"][i]) for i in
                          overlay(args.overlay, d["images"], d["masks"], true, pred, d["cam_height"], d["names"], args.worst)]}
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{args.set}: {len(true)} frames, {res['observed_pixels']*100:.1f} % of model pixels observed")
        show("all labelled columns", res["all_labelled"])
        show(f"columns >= {args.min_observed:.0%} observed", res[f"observed_ge_{args.min_observed}"])
        for k, r in res.get("by_source", {}).items():
            show(f"source {k}, all labelled columns", r)
        if args.overlay:
            print(f"wrote {args.overlay}: {', '.join(res['overlay']['frames'])}")


if __name__ == "__main__":
    main()
