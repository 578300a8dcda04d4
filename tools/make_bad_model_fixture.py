#!/usr/bin/env python3
"""Writes crates/panoptic/tests/fixtures/offset_of_rank_3.onnx: a tiny model that breaks the
segmenter contract in one place — its `offset` output is declared [2, 240, 320] (rank 3), not
[1, 2, h, w]. The loader must refuse it as a bad model file (exit 2), not fail while running.

    venv/bin/pip install onnx
    venv/bin/python tools/make_bad_model_fixture.py
"""
import onnx
from onnx import TensorProto, helper

image = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 240, 320])
outputs = [
    helper.make_tensor_value_info("semantic", TensorProto.FLOAT, [1, 6, 240, 320]),
    helper.make_tensor_value_info("center", TensorProto.FLOAT, [1, 1, 240, 320]),
    helper.make_tensor_value_info("offset", TensorProto.FLOAT, [2, 240, 320]),
]
nodes = [
    helper.make_node("Concat", ["image", "image"], ["semantic"], axis=1),
    helper.make_node("ReduceMean", ["image"], ["center"], axes=[1], keepdims=1),
    helper.make_node("Slice", ["image", "start", "end", "axis"], ["two"]),
    helper.make_node("Squeeze", ["two", "batch"], ["offset"]),
]
inits = [helper.make_tensor(n, TensorProto.INT64, [1], [v]) for n, v in
                  [("start", 0), ("end", 2), ("axis", 1), ("batch", 0)]]
graph = helper.make_graph(nodes, "offset_of_rank_3", [image], outputs, inits)
model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="parallax tests")
onnx.checker.check_model(model, full_check=True)
onnx.save(model, "crates/panoptic/tests/fixtures/offset_of_rank_3.onnx")
