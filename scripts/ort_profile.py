#!/usr/bin/env python3
"""Per-node time of an ONNX model in onnxruntime, one thread: the counterpart of
examples/tract_profile.rs, for finding which layers tract loses time on.

    taskset -c 1 out/venv/bin/python scripts/ort_profile.py [MODEL.onnx] [--runs 200] [--top 30]

onnxruntime as scripts/runtime_bench.py runs it (one intra-op and one inter-op thread, all graph
optimisations, sequential, the CPU provider) with its profiler on, on the same fixed input
(egopose::device::tract::timing_input, rebuilt here); 20 warm-up runs, then --runs. Prints the
sum of the per-node medians and the --top slowest nodes (onnxruntime's own names: its
optimiser fuses each Conv and its ReLU into one NCHWc node). The profiler's JSON goes to a
temporary directory and is removed. A tool, not a benchmark of record: the profiler adds its
own cost, and tract's and onnxruntime's profiles are taken one after the other.
"""
import argparse
import collections
import json
import os
import statistics
import tempfile

import numpy as np
import onnxruntime as ort


def timing_input():
    """egopose::device::tract::timing_input: ((x * 7 + y * 3) % 255) / 255 over 256 x 256."""
    y, x = np.mgrid[0:256, 0:256]
    return (((x * 7 + y * 3) % 255) / 255.0).astype(np.float32)[None, None]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", nargs="?", default="models/local/pose_f32.onnx")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--top", type=int, default=30)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        so.enable_profiling = True
        so.profile_file_prefix = os.path.join(tmp, "ort_profile")
        session = ort.InferenceSession(args.model, so, providers=["CPUExecutionProvider"])
        feed = {session.get_inputs()[0].name: timing_input()}
        for _ in range(20):
            session.run(None, feed)
        for _ in range(args.runs):
            session.run(None, feed)
        with open(session.end_profiling()) as f:
            events = json.load(f)
    times = collections.defaultdict(list)
    for e in events:
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"):
            times[(e["name"][: -len("_kernel_time")], e["args"].get("op_name"))].append(e["dur"])
    rows = sorted(((statistics.median(v) / 1000, k) for k, v in times.items()), reverse=True)
    print(f"{args.model}: sum of node medians {sum(t for t, _ in rows):.3f} ms ({args.runs} runs)")
    for t, (name, op) in rows[: args.top]:
        print(f"  {name:40} {op:20} {t:7.3f} ms")


if __name__ == "__main__":
    main()
