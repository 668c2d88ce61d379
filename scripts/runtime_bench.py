#!/usr/bin/env python3
"""tract against onnxruntime on the same model files, one core, in one run.

    cargo build --release
    out/venv/bin/python scripts/runtime_bench.py [--core 1] [--rounds 3] [--runs 200]

For each round and each of models/local/pose_f32.onnx and pose_int8.onnx, in turn:
onnxruntime (one intra-op and one inter-op thread, all graph optimisations, the CPU provider)
and tract (`egopose local time`, the firmware's runner: the same files, embedded, optimised as
on the device, one thread). Both get the same input (egopose::device::tract::timing_input,
rebuilt here), 3 warm-up runs, then --runs timed runs. The process and the tract child are
pinned to --core. --models DIR times another pair of files (e.g. a re-quantized int8).
Rounds alternate the runtimes so that a noisy spell of the shared machine
falls on both.

Prints per runtime and precision the median over rounds of each round's median wall-clock time
per run (each round also prints its mean thread CPU time per run), the range over rounds, and
the ratio tract / onnxruntime, which
the targets are stated in (issue 18: tract within 1.2x of onnxruntime, f32 and int8). With
--json FILE it also writes every round's numbers.
"""
import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time

import numpy as np

S = 256
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def timing_input():
    """egopose::device::tract::timing_input, as float32 [1, 1, S, S]."""
    i = np.arange(S * S, dtype=np.uint64)
    u = (i % S).astype(np.float32)
    w = (i // S).astype(np.float32)
    h = (((i * 2654435761) % (1 << 32)) >> 28).astype(np.float32)
    v = (110.0 + 60.0 * np.sin(u * np.float32(0.05)) * np.cos(w * np.float32(0.08)) + h) / 255.0
    return np.clip(v, 0.0, 1.0).astype(np.float32).reshape(1, 1, S, S)


def spread(v):
    v = sorted(v)
    q = lambda f: v[int(round((len(v) - 1) * f))]
    return {"median": q(0.5), "p10": q(0.1), "p90": q(0.9)}


def time_ort(path, x, runs):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    feed = {"image": x}
    for _ in range(3):
        sess.run(None, feed)
    wall = []
    c = time.thread_time()
    for _ in range(runs):
        t = time.perf_counter()
        sess.run(None, feed)
        wall.append((time.perf_counter() - t) * 1e3)
    cpu = (time.thread_time() - c) * 1e3 / runs
    return {"runtime": "onnxruntime " + ort.__version__, "wall_ms": spread(wall), "cpu_ms_mean": cpu}


def time_tract(exe, precision, runs, core, models=None):
    cmd = ["taskset", "-c", str(core), exe, "local", "time", "--precision", precision,
           "--runs", str(runs)] + (["--models", models] if models else [])
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    r["runtime"] = "tract (egopose local time)"
    return r


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--core", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--exe", default=os.path.join(ROOT, "target/release/egopose"))
    ap.add_argument("--json", help="write every round's numbers here")
    ap.add_argument("--models", help="time DIR/pose_f32.onnx and DIR/pose_int8.onnx instead of the "
                    "shipped models (tract loads them unchecked, as `local time --models`)")
    a = ap.parse_args()
    if not os.path.exists(a.exe):
        sys.exit(f"{a.exe} not found: run `cargo build --release` first")
    os.sched_setaffinity(0, {a.core})
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    x = timing_input()
    mdir = a.models or os.path.join(ROOT, "models/local")
    models = {p: os.path.join(mdir, f"pose_{p}.onnx") for p in ("f32", "int8")}
    rows = {}
    for r in range(a.rounds):
        for p, path in models.items():
            order = [("ort", lambda: time_ort(path, x, a.runs)),
                     ("tract", lambda: time_tract(a.exe, p, a.runs, a.core, a.models))]
            if r % 2:
                order.reverse()
            for name, f in order:
                res = f()
                rows.setdefault((name, p), []).append(res)
                cpu = res["cpu_ms_mean"]
                cpu = "n/a" if cpu is None else f"{cpu:.2f} ms"
                print(f"round {r + 1}/{a.rounds} {name:5s} {p:4s}: wall {res['wall_ms']['median']:.2f} ms "
                      f"(median of {a.runs}), CPU {cpu} per run (mean)", flush=True)
    cpu = next(iter(rows[("tract", "f32")]))["cpu"]
    print(f"\n{platform.processor() or platform.machine()}, tract sees: {cpu}; one core (#{a.core}), "
          f"{a.rounds} rounds x {a.runs} runs")
    print("| precision | onnxruntime | tract | tract / onnxruntime |")
    print("|---|---|---|---|")
    summary = {}
    for p in models:
        cell = {}
        for name in ("ort", "tract"):
            meds = [res["wall_ms"]["median"] for res in rows[(name, p)]]
            cell[name] = (statistics.median(meds), min(meds), max(meds))
        ratio = cell["tract"][0] / cell["ort"][0]
        summary[p] = {"ort_cpu_ms": cell["ort"], "tract_cpu_ms": cell["tract"], "ratio": ratio}
        fmt = lambda c: f"{c[0]:.2f} ms ({c[1]:.2f}-{c[2]:.2f})"
        print(f"| {p} | {fmt(cell['ort'])} | {fmt(cell['tract'])} | {ratio:.2f}x |")
    print("(wall clock per run on the pinned core: the median over rounds of each round's median, "
          "range over rounds; CPU time per round above)")
    if a.json:
        json.dump({"rounds": {f"{k[0]}_{k[1]}": v for k, v in rows.items()}, "summary": summary},
                  open(a.json, "w"), indent=1)


if __name__ == "__main__":
    main()
