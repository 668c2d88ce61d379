#!/usr/bin/env python3
"""Where do two int8 runtimes part? Layer by layer, against the exact answer.

    python models/train/int8_parity.py [--model models/local/pose_int8.onnx]
                                       [--goldens tests/data/local] [--data DIR --stride N]

For every QLinearConv of the model, feeds the golden uint8 input for that layer (the exact
graph's, written by `train_local.py export`, `requant` or `int8-goldens`) to the layer alone in
onnxruntime and in tract (the `tract` Python package, the same tract version as Cargo.lock's
where possible), and computes the exact result: the integer accumulator in int64, times the
real multiplier x_scale * w_scale / y_scale in f64, rounded half to even, clamped to uint8.
Prints, per layer, how many cells each runtime has off the exact answer and by how much, and
the cells where the two disagree with their accumulator and exact requantized value.

Then, end to end on golden frame 1, both runtimes against the exact graph (`exact_graph`: the
QLinearConvs as above, the float ops as the ONNX spec writes them, in f32).

Neither runtime is exact. Both approximate the real multiplier (onnxruntime in f32, tract in
fixed point), so a value within about 1e-6 of a half can round either way, and the two then
differ by one step. Examples:
- stage 3 `down32`: 1284 x 0.0050623056 = 6.50000036; onnxruntime 6, tract 7 (exact 7);
- stage 4 `d64` (a test frame, not a golden): 43.4999986; both give 44 (exact 43).
The quantized layers after such a cell amplify its one step end to end. tests/local.rs asserts
the per-layer agreement in Rust.

With --data (a dataset of `egopose render dataset`), also runs both runtimes and the exact graph
on every N-th frame of each test shard and counts, per pair, the frames and heatmap cells on
which they differ.
"""
import argparse
import json
import os
import tempfile

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper


def exact_qlinearconv(x, node, inits):
    """Exact QLinearConv (any group count: dense, or the depthwise convs of the sep archs):
    int64 accumulator, f64 requantization, ties to even."""
    xs, xz, w, ws, wz, ys, yz = (inits[t] for t in node.input[1:8])
    b = inits[node.input[8]] if len(node.input) > 8 and node.input[8] else np.zeros(w.shape[0], np.int32)
    attrs = {a.name: helper.get_attribute_value(a) for a in node.attribute}
    g = attrs.get("group", 1)
    k = w.shape[-1]
    s = attrs.get("strides", [1, 1])[0]
    p = attrs.get("pads", [0, 0, 0, 0])[0]
    co, cig = w.shape[0], w.shape[1]
    w = (w.astype(np.int64) - int(wz)).reshape(g, co // g, cig, k, k)
    xq = np.pad(x.astype(np.int64) - int(xz), ((0, 0), (0, 0), (p, p), (p, p)))
    n = x.shape[0]
    xq = xq.reshape(n, g, cig, xq.shape[2], xq.shape[3])
    h = (x.shape[2] + 2 * p - k) // s + 1
    wd = (x.shape[3] + 2 * p - k) // s + 1
    acc = np.zeros((n, g, co // g, h, wd), np.int64)
    for i in range(k):
        for j in range(k):
            patch = xq[:, :, :, i:i + s * h:s, j:j + s * wd:s]
            acc += np.einsum("goc,ngchw->ngohw", w[:, :, :, i, j], patch)
    acc = acc.reshape(n, co, h, wd) + b.astype(np.int64)[None, :, None, None]
    real = acc * (float(xs) * float(ws) / float(ys)) + int(yz)
    return acc, real, np.clip(np.rint(real), 0, 255).astype(np.uint8)


def exact_graph(m, inits, image):
    """The whole int8 graph with exact QLinearConvs and the float ops as the spec writes them
    (f32; QuantizeLinear rounds x / scale half to even and saturates). Returns every tensor."""
    v = {"image": image}
    for n in m.graph.node:
        i = [v.get(t, inits.get(t)) if t else None for t in n.input]
        if n.op_type == "QLinearConv":
            out = exact_qlinearconv(i[0], n, inits)[2]
        elif n.op_type == "QuantizeLinear":
            q = np.rint(i[0].astype(np.float32) / np.float32(i[1])) + int(i[2])
            out = np.clip(q, 0, 255).astype(np.uint8)
        elif n.op_type == "DequantizeLinear":
            out = (i[0].astype(np.int32) - int(i[2])).astype(np.float32) * np.float32(i[1])
        elif n.op_type == "Resize":  # nearest, asymmetric, floor, integer scales
            sc = [int(f) for f in i[2]]
            out = i[0].repeat(sc[2], axis=2).repeat(sc[3], axis=3)
        elif n.op_type == "Add":
            out = i[0] + i[1]
        elif n.op_type == "Identity":
            out = i[0]
        elif n.op_type == "Reshape":
            out = i[0].reshape([int(d) for d in i[1]])
        elif n.op_type == "Mul":
            out = (i[0] * i[1]).astype(np.float32)
        elif n.op_type == "Softmax":
            e = np.exp(i[0] - i[0].max(axis=-1, keepdims=True))
            out = (e / e.sum(axis=-1, keepdims=True)).astype(np.float32)
        elif n.op_type == "ReduceSum":
            out = i[0].sum(axis=tuple(int(d) for d in i[1]), dtype=np.float32)
        elif n.op_type == "Sigmoid":  # the optional visibility head's output (f32 after dequant)
            out = (1.0 / (1.0 + np.exp(-i[0].astype(np.float64)))).astype(np.float32)
        else:
            raise SystemExit(f"{n.name}: no exact reference for {n.op_type}")
        v[n.output[0]] = out
    return v


def one_node_model(node, inits_pb, shape):
    g = helper.make_graph(
        [node], node.name,
        [helper.make_tensor_value_info(node.input[0], TensorProto.UINT8, list(shape))],
        [helper.make_empty_tensor_value_info(node.output[0])],
        [i for i in inits_pb if i.name in node.input[1:]])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)])
    m.ir_version = 9
    return m.SerializeToString()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="models/local/pose_int8.onnx")
    ap.add_argument("--goldens", default="tests/data/local")
    ap.add_argument("--data", help="also compare the runtimes end to end on this dataset's test split")
    ap.add_argument("--stride", type=int, default=50)
    a = ap.parse_args()
    import tract

    m = onnx.load(a.model)
    inits = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    meta = json.load(open(os.path.join(a.goldens, "golden.json")))
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    nodes = {n.name: n for n in m.graph.node}
    tot = dict(cells=0, ort_off=0, tract_off=0, disagree=0)
    print(f"{'layer':<18} {'cells':>7} {'ort off exact':>14} {'tract off exact':>16} {'ort != tract':>13}")
    for layer in meta["int8_layers"]:
        node = nodes[layer["node"]]
        x = np.load(os.path.join(a.goldens, "int8_layers", layer["input"] + ".npy"))
        b = one_node_model(node, m.graph.initializer, x.shape)
        yo = ort.InferenceSession(b, so, providers=["CPUExecutionProvider"]).run(None, {node.input[0]: x})[0]
        with tempfile.NamedTemporaryFile(suffix=".onnx") as f:
            f.write(b)
            f.flush()
            yt = tract.onnx().load(f.name).into_model().into_runnable().run([x])[0].to_numpy()
        acc, real, ref = exact_qlinearconv(x, node, inits)
        do = np.abs(yo.astype(int) - ref.astype(int))
        dt = np.abs(yt.astype(int) - ref.astype(int))
        dis = np.argwhere(yo != yt)
        print(f"{node.name:<18} {ref.size:>7} {int((do > 0).sum()):>6} (max {int(do.max())}) "
              f"{int((dt > 0).sum()):>8} (max {int(dt.max())}) {len(dis):>13}")
        for c in map(tuple, dis[:8]):
            c = tuple(int(i) for i in c)
            print(f"    cell {c[1:]}: accumulator {acc[c]}, exact {real[c]:.9f}, "
                  f"onnxruntime {yo[c]}, tract {yt[c]}")
        tot["cells"] += ref.size
        tot["ort_off"] += int((do > 0).sum())
        tot["tract_off"] += int((dt > 0).sum())
        tot["disagree"] += len(dis)
    # end to end on the same frame: the exact graph against both runtimes (one session each)
    s8 = ort.InferenceSession(a.model, so, providers=["CPUExecutionProvider"])
    r8 = tract.onnx().load(a.model).into_model().into_runnable()
    k = meta["int8_layers_frame"]
    image = np.load(os.path.join(a.goldens, "golden_input.npy"))[k][None, None].astype(np.float32) / 255.0
    ex = exact_graph(m, inits, image)
    step = meta["int8_heatmaps_step"]
    ho, do_ = s8.run(["heatmaps", "depth"], {"image": image})
    ht = r8.run([image])[0].to_numpy()
    print(f"end to end, depth, onnxruntime vs exact max {np.abs(do_ - ex['depth']).max():.3g} m "
          f"(step {meta['int8_depth_step']:.3g})")
    for name, h in (("onnxruntime", ho), ("tract", ht)):
        d = np.rint(np.abs(h - ex["heatmaps"]) / step)
        print(f"end to end, heatmaps, {name} vs exact: {100 * (d > 0).mean():.3f} % of cells off, "
              f"max {int(d.max())} steps")
    if a.data:
        from train_local import load_split

        xt = load_split(a.data, "test", stride=a.stride)[0]
        pairs = {"onnxruntime vs tract": [0, 0, 0], "tract vs exact": [0, 0, 0],
                 "onnxruntime vs exact": [0, 0, 0]}
        for img in xt:
            x = img[None, None].astype(np.float32) / 255.0
            hm = {"onnxruntime": s8.run(["heatmaps"], {"image": x})[0], "tract": r8.run([x])[0].to_numpy(),
                  "exact": exact_graph(m, inits, x)["heatmaps"]}
            for k, c in pairs.items():
                u, v = k.split(" vs ")
                d = np.rint(np.abs(hm[u] - hm[v]) / step)
                c[0] += int(d.max() > 0)
                c[1] += int((d > 1).sum())
                c[2] = max(c[2], int(d.max()))
        for k, (apart, beyond, worst) in pairs.items():
            print(f"{a.data} test split, every {a.stride}th frame, {k}: {len(xt)} frames, {apart} with "
                  f"any heatmap cell apart, {beyond} cells beyond one step, at most {worst} steps")
    print(f"all layers: {tot['cells']} cells; onnxruntime off the exact answer on {tot['ort_off']}, "
          f"tract on {tot['tract_off']}; the two disagree on {tot['disagree']}")


if __name__ == "__main__":
    main()
