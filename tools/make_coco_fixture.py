#!/usr/bin/env python3
"""Writes crates/panoptic/tests/fixtures/coco_rows.onnx: a tiny model with a COCO-trained
Panoptic-DeepLab's outputs — `semantic` with COCO panoptic's 133 channels (contiguous ids,
panopticapi's order), `center`, `offset`, heads at 1/4 of the 320 x 240 input — whose
semantic logits depend only on the row: the top 20 of its 60 rows say `sky-other-merged`
(contiguous 119), the next 10 `fence-merged` (117), the rest `road` (100). No centre
anywhere, so no thing instance. With `--classes coco` the segmenter must read it as sky (no
class), a fence (stuff obstacle) and ground; with the parallax table (at most 16 channels)
it must refuse the model when it loads.

    venv/bin/pip install onnx numpy
    venv/bin/python tools/make_coco_fixture.py
"""
import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

SKY, FENCE, ROAD = 119, 117, 100
rows = np.zeros((1, 133, 60, 1), dtype=np.float32)
rows[0, SKY, :20, 0] = 5.0
rows[0, FENCE, 20:30, 0] = 5.0
rows[0, ROAD, 30:, 0] = 5.0

image = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 240, 320])
outputs = [
    helper.make_tensor_value_info("semantic", TensorProto.FLOAT, [1, 133, 60, 80]),
    helper.make_tensor_value_info("center", TensorProto.FLOAT, [1, 1, 60, 80]),
    helper.make_tensor_value_info("offset", TensorProto.FLOAT, [1, 2, 60, 80]),
]
nodes = [
    # A plane of zeros at the heads' size, from the image (so the graph uses its input).
    helper.make_node("AveragePool", ["image"], ["pooled"], kernel_shape=[4, 4], strides=[4, 4]),
    helper.make_node("ReduceMean", ["pooled"], ["grey"], axes=[1], keepdims=1),
    helper.make_node("Mul", ["grey", "zero"], ["zeros"]),
    helper.make_node("Add", ["zeros", "rows"], ["semantic"]),
    helper.make_node("Identity", ["zeros"], ["center"]),
    helper.make_node("Concat", ["zeros", "zeros"], ["offset"], axis=1),
]
inits = [numpy_helper.from_array(rows, "rows"), numpy_helper.from_array(np.zeros((1,), np.float32), "zero")]
graph = helper.make_graph(nodes, "coco_rows", [image], outputs, inits)
model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="parallax tests")
onnx.checker.check_model(model, full_check=True)
onnx.save(model, "crates/panoptic/tests/fixtures/coco_rows.onnx")
