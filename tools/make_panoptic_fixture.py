#!/usr/bin/env python3
"""Write the reference fixture of crates/panoptic/tests/onnx_reference.rs.

    python tools/make_panoptic_fixture.py --model models/panoptic.onnx --image data/val/images/000000.png

Takes one rendered left image, area-averages it to the network input size (as the Rust
preprocessing does), runs it through Python's onnxruntime, and stores the input PNG plus
sampled outputs and output sums as JSON. The Rust test runs the same input through `ort`
and must agree.

Run it on the full-resolution export (before tools/quarter_heads.py): the fixture then holds
the heads as the trained graph upsampled them, which the Rust side's own upsampling of the
shipped 1/4-resolution heads must reproduce.
"""
import argparse
import json

import numpy as np
import onnxruntime as ort
from PIL import Image

ap = argparse.ArgumentParser()
ap.add_argument("--model", required=True)
ap.add_argument("--image", required=True)
ap.add_argument("--out", default="crates/panoptic/tests/fixtures")
args = ap.parse_args()

sess = ort.InferenceSession(args.model)
_, _, h, w = sess.get_inputs()[0].shape
rgb = np.asarray(Image.open(args.image).convert("RGB"), dtype=np.float32)
H, W, _ = rgb.shape
rgb = np.round(rgb.reshape(h, H // h, w, W // w, 3).mean(axis=(1, 3))).astype(np.uint8)
Image.fromarray(rgb).save(f"{args.out}/panoptic_input.png")
x = (rgb.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]
sem, ctr, off = sess.run(["semantic", "center", "offset"], {"image": x})
rng = np.random.default_rng(0)
pixels = [(int(y), int(x)) for y, x in zip(rng.integers(0, h, 64), rng.integers(0, w, 64))]
ref = {
    "input": "panoptic_input.png",
    "pixels": pixels,
    "semantic": [[float(sem[0, c, y, x]) for c in range(sem.shape[1])] for y, x in pixels],
    "center": [float(ctr[0, 0, y, x]) for y, x in pixels],
    "offset": [[float(off[0, 0, y, x]), float(off[0, 1, y, x])] for y, x in pixels],
    "sums": {"semantic": float(sem.sum()), "center": float(ctr.sum()), "offset": float(off.sum())},
    "onnxruntime": ort.__version__,
}
json.dump(ref, open(f"{args.out}/panoptic_reference.json", "w"), indent=1)
print("wrote", args.out)
