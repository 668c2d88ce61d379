#!/usr/bin/env python3
"""Writes the small ONNX files the local model's contract tests load (tests/local.rs).

Each is a tiny valid graph that breaks one clause of the local model contract
(src/local/mod.rs), so the loader's error must name that clause:
    wrong_heatmap_shape.onnx  heatmaps [1, 15, 32, 32] (stride 8 instead of 4)
    wrong_input_shape.onnx    image [1, 3, 256, 256]
    wrong_output_name.onnx    outputs named "hm" and "depth"
    wrong_input_name.onnx     input named "input"
    wrong_visibility_shape.onnx  the optional output visibility [1, 14]
and two that keep it, with and without the optional third output:
    with_visibility.onnx      visibility = sigmoid(depth), [1, 15]
    without_visibility.onnx   heatmaps and depth only (the shipped model has the third output)
Run from the repository root: python3 tests/data/local/make_contract_cases.py (onnx >= 1.14).
"""
import os

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OUT = os.path.dirname(os.path.abspath(__file__))


def model(name, in_name="image", in_shape=(1, 1, 256, 256), stride=4, hm_name="heatmaps", vis=None):
    c = in_shape[1]
    w = numpy_helper.from_array(np.full((15, c, 1, 1), 0.1, np.float32), "w")
    b = numpy_helper.from_array(np.zeros(15, np.float32), "b")
    axes = numpy_helper.from_array(np.array([2, 3], np.int64), "axes")
    side = in_shape[2] // stride
    nodes = [
        helper.make_node("Conv", [in_name, "w", "b"], [hm_name], kernel_shape=[1, 1],
                         strides=[stride, stride]),
        helper.make_node("ReduceMean", [hm_name, "axes"], ["depth"], keepdims=0),
    ]
    outputs = [helper.make_tensor_value_info(hm_name, TensorProto.FLOAT, [1, 15, side, side]),
               helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, 15])]
    inits = [w, b, axes]
    if vis is not None:
        src = "depth"
        if vis != 15:
            inits.append(numpy_helper.from_array(np.array([0], np.int64), "start"))
            inits.append(numpy_helper.from_array(np.array([vis], np.int64), "end"))
            inits.append(numpy_helper.from_array(np.array([1], np.int64), "axis1"))
            nodes.append(helper.make_node("Slice", ["depth", "start", "end", "axis1"], ["depth_cut"]))
            src = "depth_cut"
        nodes.append(helper.make_node("Sigmoid", [src], ["visibility"]))
        outputs.append(helper.make_tensor_value_info("visibility", TensorProto.FLOAT, [1, vis]))
    g = helper.make_graph(
        nodes, name,
        [helper.make_tensor_value_info(in_name, TensorProto.FLOAT, list(in_shape))], outputs, inits)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)])
    m.ir_version = 8
    onnx.checker.check_model(m, full_check=True)
    onnx.save(m, os.path.join(OUT, name + ".onnx"))


model("wrong_heatmap_shape", stride=8)
model("wrong_input_shape", in_shape=(1, 3, 256, 256))
model("wrong_output_name", hm_name="hm")
model("wrong_input_name", in_name="input")
model("wrong_visibility_shape", vis=14)
model("with_visibility", vis=15)
model("without_visibility")
