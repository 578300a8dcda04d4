#!/usr/bin/env python3
"""Move a Panoptic-DeepLab export's final upsampling out of the graph.

    python tools/quarter_heads.py models/panoptic.onnx models/panoptic.onnx

The trained network predicts its three heads at 1/4 of the input resolution and upsamples
them bilinearly to the input size inside the graph (then a sigmoid on the centre heatmap and
x4 on the offsets). On a CPU that last step is a fifth of the run: three full-resolution
Resize ops, their NCHWc reorders and a full-resolution sigmoid. This rewrites the graph to
output the heads where they are computed:

    semantic       [1, C, H/4, W/4]  logits (the Resize removed)
    center_logits  [1, 1, H/4, W/4]  the centre heatmap before its sigmoid (Resize and Sigmoid removed)
    offset         [1, 2, H/4, W/4]  (dy, dx) in input pixels (the x4 kept, the Resize removed)

The Rust side (crates/panoptic) upsamples them bilinearly (half-pixel centres, as the removed
Resize did) while post-processing, and thresholds the centre logits at logit(threshold): the
same function, evaluated where it is needed. Every weight is kept byte for byte.
"""
import argparse

import onnx
from onnx import helper

ap = argparse.ArgumentParser()
ap.add_argument("model")
ap.add_argument("out")
args = ap.parse_args()

m = onnx.load(args.model)
g = m.graph
producer = {o: n for n in g.node for o in n.output}


def resize_input(node):
    assert node.op_type == "Resize", f"expected a Resize before the output, found {node.op_type} ({node.name})"
    return node.input[0]


drop = set()
outputs = {}
for out in g.output:
    n = producer[out.name]
    if out.name == "semantic":
        drop.add(n.name)
        outputs["semantic"] = resize_input(n)
    elif out.name == "center":
        assert n.op_type == "Sigmoid", n.op_type
        r = producer[n.input[0]]
        drop |= {n.name, r.name}
        outputs["center_logits"] = resize_input(r)
    elif out.name == "offset":
        assert n.op_type == "Mul", n.op_type
        r = producer[n.input[0]]
        drop.add(r.name)
        # x4 now applies to the 1/4-resolution offsets (it commutes with the interpolation).
        n.input[0] = resize_input(r)
        outputs["offset"] = n.output[0]
    else:
        raise SystemExit(f"unexpected output {out.name}")
assert len(outputs) == 3, outputs

kept = [n for n in g.node if n.name not in drop]
# Rename each head tensor to its output name.
for name, tensor in outputs.items():
    for n in kept:
        n.output[:] = [name if o == tensor else o for o in n.output]
        n.input[:] = [name if i == tensor else i for i in n.input]
del g.node[:]
g.node.extend(kept)
del g.output[:]
g.output.extend(helper.make_tensor_value_info(k, onnx.TensorProto.FLOAT, None) for k in ("semantic", "center_logits", "offset"))
# Shape inference fills the output shapes; unused initialisers/nodes (the Resize sizes) are pruned.
m = onnx.shape_inference.infer_shapes(m)
used = {i for n in m.graph.node for i in n.input}
live = [n for n in m.graph.node if any(o in used or o in outputs for o in n.output)]
while len(live) != len(m.graph.node):
    del m.graph.node[:]
    m.graph.node.extend(live)
    used = {i for n in m.graph.node for i in n.input}
    live = [n for n in m.graph.node if any(o in used or o in outputs for o in n.output)]
inits = [t for t in m.graph.initializer if t.name in used]
del m.graph.initializer[:]
m.graph.initializer.extend(inits)
onnx.checker.check_model(m)
onnx.save(m, args.out)
print(args.out, [(o.name, [d.dim_value for d in o.type.tensor_type.shape.dim]) for o in m.graph.output])
