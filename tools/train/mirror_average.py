#!/usr/bin/env python3
"""Wraps an exported mono model (`mono.onnx` + `mono.json`, docs/model-format.md)
so that it averages its prediction on the image and on the image mirrored left
to right (test-time augmentation):

    python tools/train/mirror_average.py models/mono.onnx --out /tmp/mirrored

The camera is symmetric about its principal point (cx = W / 2 in the manifest's
pixel-edge convention), so the mirrored image's column j is the image's column
C - 1 - j, seen from the same centre: the network's distribution for column i is
averaged with its distribution for the mirrored image's column C - 1 - i, and the
depth is that average's expectation (the mean of the two depths). The network
was trained with mirrored images (train_mono.py's augmentation), so both halves
are its own predictions; their mean has less variance than either. The cost is a
second run of the network per keyframe.

The graph keeps the model format's names and shapes (inputs image (1, 3, H, W)
and mask (1, H, W), outputs depth (1, C) and prob (1, C, D)); the two runs share
the weights (initialisers), so the file grows only by the copied constant
nodes: 83 kB for the shipped 4.4 MB graph. `--check` compares ONNX Runtime's
output with the mean of two runs of the original graph. `--data DIR` (what
make_dataset.sh wrote) measures the wrapped graph's column-depth error on the
validation layouts and records it in the manifest (`test_time_val_*`).
"""
import argparse
import copy
import json
import os

import numpy as np
import onnx
from onnx import helper, numpy_helper


def mirrored_copy(graph, prefix, rename_inputs):
    """The graph's nodes with every intermediate value renamed (prefix), reading
    the graph inputs named in rename_inputs from other values instead."""
    keep = {i.name for i in graph.initializer}
    nodes = []
    for n in graph.node:
        if any(a.type in (onnx.AttributeProto.GRAPH, onnx.AttributeProto.GRAPHS) for a in n.attribute):
            raise SystemExit(f"node {n.name} ({n.op_type}) has a subgraph: not supported")
        m = copy.deepcopy(n)
        m.name = prefix + n.name if n.name else ""
        for k, v in enumerate(m.input):
            if v in rename_inputs:
                m.input[k] = rename_inputs[v]
            elif v and v not in keep:
                m.input[k] = prefix + v
        for k, v in enumerate(m.output):
            m.output[k] = prefix + v
        nodes.append(m)
    return nodes


def dim(value_info, axis):
    d = value_info.type.tensor_type.shape.dim[axis]
    if not d.HasField("dim_value"):
        raise SystemExit(f"{value_info.name}: axis {axis} has no fixed size")
    return d.dim_value


def wrap(model, image, mask, depth, prob, columns):
    g = model.graph
    ins = {i.name: i for i in g.input}
    outs = {o.name: o for o in g.output}
    width = dim(ins[image], 3)
    # The original graph, its outputs renamed; the mirrored copy after it.
    base = mirrored_copy(g, "a/", {image: image, mask: mask})
    mirror = mirrored_copy(g, "m/", {image: "m/image_in", mask: "m/mask_in"})
    consts = [
        numpy_helper.from_array(np.arange(width - 1, -1, -1, dtype=np.int64), "mirror/pixels"),
        numpy_helper.from_array(np.arange(columns - 1, -1, -1, dtype=np.int64), "mirror/columns"),
        numpy_helper.from_array(np.array(0.5, dtype=np.float32), "mirror/half"),
    ]
    glue = [
        helper.make_node("Gather", [image, "mirror/pixels"], ["m/image_in"], axis=3, name="mirror/image"),
        helper.make_node("Gather", [mask, "mirror/pixels"], ["m/mask_in"], axis=2, name="mirror/mask"),
        helper.make_node("Gather", ["m/" + prob, "mirror/columns"], ["mirror/prob_back"], axis=1, name="mirror/prob_back"),
        helper.make_node("Gather", ["m/" + depth, "mirror/columns"], ["mirror/depth_back"], axis=1, name="mirror/depth_back"),
        helper.make_node("Add", ["a/" + prob, "mirror/prob_back"], ["mirror/prob_sum"], name="mirror/prob_sum"),
        helper.make_node("Mul", ["mirror/prob_sum", "mirror/half"], [prob], name="mirror/prob"),
        helper.make_node("Add", ["a/" + depth, "mirror/depth_back"], ["mirror/depth_sum"], name="mirror/depth_sum"),
        helper.make_node("Mul", ["mirror/depth_sum", "mirror/half"], [depth], name="mirror/depth"),
    ]
    # Outputs of the two copies other than depth and prob are dropped: the
    # format's outputs are those two.
    graph = helper.make_graph(base + glue[:2] + mirror + glue[2:], g.name + "_mirror_average",
                              list(g.input), [outs[depth], outs[prob]], list(g.initializer) + consts)
    out = helper.make_model(graph, opset_imports=model.opset_import, producer_name="f3loc mirror_average")
    out.ir_version = model.ir_version
    onnx.checker.check_model(out)
    return out


def validation_error(path, data):
    """train_mono.depth_error of the graph at `path` (through ONNX Runtime, one
    image at a time: the graph's batch is 1) on DATA/val."""
    import onnxruntime as ort
    import torch
    import train_mono

    images, depths, _, _ = train_mono.load_split(os.path.join(data, "val"))
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
    run = lambda x, m: torch.from_numpy(sess.run(["depth"], {"image": x.numpy(), "mask": m.numpy()})[0])
    return train_mono.depth_error(run, images, depths, bs=1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("model", help="an exported mono.onnx, its mono.json beside it")
    ap.add_argument("--out", required=True, help="directory for the wrapped mono.onnx and mono.json")
    ap.add_argument("--check", action="store_true", help="compare with two runs of the original through ONNX Runtime")
    ap.add_argument("--data", help="measure the wrapped graph on this dataset's validation layouts")
    args = ap.parse_args()
    src = os.path.dirname(os.path.abspath(args.model))
    with open(os.path.join(src, "mono.json")) as f:
        manifest = json.load(f)
    if manifest.get("training", {}).get("test_time") == "mirror average":
        raise SystemExit(f"{args.model} already averages over the mirror image")
    model = onnx.load(args.model)
    io_in, io_out = manifest["inputs"], manifest["outputs"]
    wrapped = wrap(model, io_in["image"], io_in["mask"], io_out["depth"], io_out["prob"], manifest["columns"])
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, manifest["file"])
    onnx.save(wrapped, path)
    manifest.setdefault("training", {})["test_time"] = "mirror average"
    if args.data:
        mean, med = validation_error(path, args.data)
        print(f"validation: mean abs depth error {mean:.3f} m, median {med:.3f} m")
        manifest["training"]["test_time_val_mean_abs_depth_error_m"] = round(mean, 4)
        manifest["training"]["test_time_val_median_abs_depth_error_m"] = round(med, 4)
    with open(os.path.join(args.out, "mono.json"), "w") as f:
        json.dump(manifest, f, indent=2)
        f.write("\n")
    print(f"wrote {path} ({os.path.getsize(path) / 1e6:.2f} MB)")
    if args.check:
        import onnxruntime as ort

        a = ort.InferenceSession(args.model, providers=["CPUExecutionProvider"])
        b = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
        h, w = manifest["input"]["height"], manifest["input"]["width"]
        rng = np.random.default_rng(0)
        x = rng.normal(0, 0.5, (1, 3, h, w)).astype(np.float32)
        m = np.ones((1, h, w), np.float32)
        m[:, : h // 3, : w // 4] = 0  # not symmetric: the mirrored mask differs
        x *= m[:, None]
        names = [io_out["depth"], io_out["prob"]]
        d0, p0 = a.run(names, {io_in["image"]: x, io_in["mask"]: m})
        d1, p1 = a.run(names, {io_in["image"]: x[..., ::-1].copy(), io_in["mask"]: m[..., ::-1].copy()})
        d, p = b.run(names, {io_in["image"]: x, io_in["mask"]: m})
        de = np.abs(d - 0.5 * (d0 + d1[:, ::-1])).max()
        pe = np.abs(p - 0.5 * (p0 + p1[:, ::-1])).max()
        print(f"largest difference to the two runs' mean: depth {de:.2e} m, probability {pe:.2e}")
        if de > 1e-4 or pe > 1e-5:
            raise SystemExit("the wrapped graph does not compute the mean of the two runs")


if __name__ == "__main__":
    main()
