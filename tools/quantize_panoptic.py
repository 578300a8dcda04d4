#!/usr/bin/env python3
"""Quantises the shipped float model to int8 (ONNX Runtime static quantisation, QDQ).

    target/release/parallax dataset --out data/calib4 --count 300 --seed 4
    target/release/parallax dataset --out data/calib7 --count 300 --seed 7
    venv/bin/pip install onnxruntime==1.32.0 onnx sympy pillow numpy
    venv/bin/python tools/quantize_panoptic.py --model models/panoptic.onnx \
        --calib data/calib4,data/calib7 --out models/panoptic-int8.onnx

Weights int8 per output channel, activations uint8 per tensor from min/max over the
calibration images (preprocessed exactly as `parallax-panoptic` does: 2×2 area average,
rounded to 8 bits, scaled to [0, 1]). The head convolutions (semantic, centre, offset)
stay float: quantising them cost the most PQ. Calibration families 4 and 7 are neither the
training seeds (1, 3, 5) nor the held-out seed 2 the model card reports on.
"""
import argparse
import glob

import numpy as np
from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                      quantize_static)
from onnxruntime.quantization.shape_inference import quant_pre_process
from PIL import Image

# The heads' convolutions: as exported (six), or as tools/merge_heads.py computes them (two).
FLOAT_NODES = [
    "/semantic/semantic.0/semantic.0.0/Conv", "/semantic/semantic.1/Conv",
    "/center/center.0/center.0.0/Conv", "/center/center.1/Conv",
    "/offset/offset.0/offset.0.0/Conv", "/offset/offset.1/Conv",
    "/heads/heads.0/Conv", "/heads/heads.1/Conv",
]


def preprocess(path):
    a = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32)
    h, w, _ = a.shape
    a = a.reshape(h // 2, 2, w // 2, 2, 3).mean(axis=(1, 3))
    return (np.round(a) / 255.0).transpose(2, 0, 1)[None].astype(np.float32)


class Images(CalibrationDataReader):
    def __init__(self, files):
        self.files = iter(files)

    def get_next(self):
        f = next(self.files, None)
        return None if f is None else {"image": preprocess(f)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--calib", required=True, help="comma-separated dataset folders (each with images/)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    files = sorted(f for d in a.calib.split(",") for f in glob.glob(f"{d}/images/*.png"))
    if not files:
        raise SystemExit(f"no calibration images under {a.calib}")
    pre = a.out + ".pre.onnx"
    quant_pre_process(a.model, pre)
    quantize_static(pre, a.out, Images(files), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                    calibrate_method=CalibrationMethod.MinMax, nodes_to_exclude=FLOAT_NODES,
                    op_types_to_quantize=["Conv"])
    import os
    os.remove(pre)
    print(f"wrote {a.out} from {len(files)} calibration images")


if __name__ == "__main__":
    main()
