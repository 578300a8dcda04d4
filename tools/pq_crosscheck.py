#!/usr/bin/env python3
"""Independent panoptic-quality cross-check with torchmetrics' PanopticQuality.

    parallax dataset --out data/val --count 300 --seed 2
    parallax panoptic-eval --seed 2 --count 300 --export data/pred
    python tools/pq_crosscheck.py --truth data/val --pred data/pred

Both folders are COCO panoptic (PNG segment maps + panoptic.json). Void (segment id 0) in
the truth is ignored; unknown categories in the predictions are allowed.
"""
import argparse
import json
import os

import numpy as np
import torch
from PIL import Image
from torchmetrics.detection import PanopticQuality

THINGS, STUFFS = [3, 4, 5], [1, 2]


def pairs(dir_, ann):
    pan = np.asarray(Image.open(os.path.join(dir_, "panoptic", ann["file_name"])).convert("RGB"), dtype=np.int64)
    ids = pan[..., 0] + 256 * pan[..., 1] + 65536 * pan[..., 2]
    cat = np.zeros_like(ids)
    for s in ann["segments_info"]:
        cat[ids == s["id"]] = s["category_id"]
    inst = np.where(np.isin(cat, THINGS), ids, 0)
    return np.stack([cat, inst], -1)


ap = argparse.ArgumentParser()
ap.add_argument("--truth", required=True)
ap.add_argument("--pred", required=True)
args = ap.parse_args()
truth = {a["file_name"]: a for a in json.load(open(os.path.join(args.truth, "panoptic.json")))["annotations"]}
pred = json.load(open(os.path.join(args.pred, "panoptic.json")))["annotations"]
metric = PanopticQuality(THINGS, STUFFS, allow_unknown_preds_category=True, return_sq_and_rq=True, return_per_class=True)
for a in pred:
    t = torch.from_numpy(pairs(args.truth, truth[a["file_name"]]))[None]
    p = torch.from_numpy(pairs(args.pred, a))[None]
    metric.update(p, t)
q = metric.compute()
# (classes, 3) in recent torchmetrics, (3, classes) in older ones.
q = q if q.shape[0] == 3 and q.shape[1] == len(THINGS + STUFFS) else q.T
names = {1: "ground", 2: "wall", 3: "box", 4: "cylinder", 5: "sphere"}
order = THINGS + STUFFS
print(f"torchmetrics PanopticQuality on {len(pred)} images")
for k, c in enumerate(order):
    print(f"{names[c]:10} PQ {q[0, k]:.3f} SQ {q[1, k]:.3f} RQ {q[2, k]:.3f}")
print(f"{'overall':10} PQ {q[0].mean():.3f} SQ {q[1].mean():.3f} RQ {q[2].mean():.3f}")
