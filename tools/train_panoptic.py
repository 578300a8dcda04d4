#!/usr/bin/env python3
"""Train Parallax's small Panoptic-DeepLab-shaped segmenter on rendered COCO panoptic data.

    parallax dataset --out data/train --count 2400 --seed 1
    parallax dataset --out data/val --count 300 --seed 2
    python tools/train_panoptic.py --train data/train --val data/val --out models/panoptic.onnx

CPU only (PyTorch from PyPI), seeded and reproducible for a given thread count. The network
sees the left image at half resolution (320x240, 2x2 box-averaged, RGB in [0, 1]) and
predicts, at the input resolution (bilinear upsampling from 1/4 inside the graph):
  semantic  [1, C, 240, 320]  class logits, channel k = class k of docs/classes.md; C is one more
                              than the training data's largest category id (the plain family: 6,
                              0 none/sky, 1 ground, 2 wall, 3 box, 4 cylinder, 5 sphere;
                              `parallax dataset --world`: 16), things = its isthing categories
  center    [1, 1, 240, 320]  instance-centre heatmap in [0, 1]
  offset    [1, 2, 240, 320]  (dy, dx) from each pixel to its instance centre, in input pixels
The grouping (centre NMS, top-k, offset voting, stuff/thing merge) runs in Rust
(crates/panoptic). See models/README.md for the contract and the measured figures.
"""

import argparse
import json
import math
import os
import random
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from PIL import Image

NET_W, NET_H = 320, 240
SIGMA = 4.0  # centre heatmap Gaussian, input pixels


def classes(dirs):
    """The class count and the thing classes of the (comma-separated) dataset folders, which
    must all have the same categories."""
    tables = {json.dumps(json.load(open(os.path.join(d, "panoptic.json")))["categories"], sort_keys=True) for d in dirs.split(",")}
    assert len(tables) == 1, f"{dirs}: the folders' categories differ"
    categories = json.loads(tables.pop())
    return max(c["id"] for c in categories) + 1, tuple(c["id"] for c in categories if c["isthing"])


def load(dirs, things, limit=None):
    """Images, semantic and thing-instance maps of one or more (comma-separated) dataset folders."""
    parts = [load_one(d, things, limit) for d in dirs.split(",")]
    return tuple(np.concatenate(p) for p in zip(*parts))


def load_one(dir_, things, limit=None):
    meta = json.load(open(os.path.join(dir_, "panoptic.json")))
    anns = {a["image_id"]: a for a in meta["annotations"]}
    images, sem, inst = [], [], []
    for entry in meta["images"][:limit]:
        rgb = np.asarray(Image.open(os.path.join(dir_, "images", entry["file_name"])).convert("RGB"), dtype=np.float32)
        # 2x2 box average, exactly as the Rust preprocessing does.
        rgb = rgb.reshape(NET_H, 2, NET_W, 2, 3).mean(axis=(1, 3))
        images.append(np.round(rgb).astype(np.uint8))
        pan = np.asarray(Image.open(os.path.join(dir_, "panoptic", entry["file_name"])).convert("RGB"), dtype=np.uint32)
        ids = pan[..., 0] + 256 * pan[..., 1] + 65536 * pan[..., 2]
        ids = ids[1::2, 1::2]  # nearest: the bottom-right pixel of each 2x2 block
        cat = {s["id"]: s["category_id"] for s in anns[entry["id"]]["segments_info"]}
        s = np.zeros(ids.shape, np.uint8)
        for k, c in cat.items():
            s[ids == k] = c
        i = np.where(np.isin(s, things), ids, 0).astype(np.int32)
        sem.append(s)
        inst.append(i)
    return np.stack(images), np.stack(sem), np.stack(inst)


def targets(inst):
    """Centre heatmap and offsets (dy, dx) for one instance map."""
    h, w = inst.shape
    heat = np.zeros((h, w), np.float32)
    off = np.zeros((2, h, w), np.float32)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    for k in np.unique(inst):
        if k == 0:
            continue
        m = inst == k
        cy, cx = ys[m].mean(), xs[m].mean()
        heat = np.maximum(heat, np.exp(-((ys - cy) ** 2 + (xs - cx) ** 2) / (2 * SIGMA**2)))
        off[0][m] = cy - ys[m]
        off[1][m] = cx - xs[m]
    return heat, off


def conv(cin, cout, stride=1, dilation=1):
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class Context(nn.Module):
    """A wide residual block at 1/16: x + bn(conv(relu(bn(conv_dilated(x))))). The last BatchNorm
    starts at zero, so a network grown by such blocks computes exactly what it computed before."""

    def __init__(self, c, width, dilation):
        super().__init__()
        self.a = conv(c, width, dilation=dilation)
        self.b = nn.Sequential(nn.Conv2d(width, c, 3, padding=1, bias=False), nn.BatchNorm2d(c))
        nn.init.zeros_(self.b[1].weight)

    def forward(self, x):
        return F.relu(x + self.b(self.a(x)))


class PanopticNet(nn.Module):
    """Encoder (strides 2 to 16, dilated context at 1/16) + decoder back to 1/4 + three heads."""

    def __init__(self, num_classes, context_blocks=0):
        super().__init__()
        self.s2 = nn.Sequential(conv(3, 16, 2), conv(16, 16))
        self.s4 = nn.Sequential(conv(16, 32, 2), conv(32, 32))
        self.s8 = nn.Sequential(conv(32, 64, 2), conv(64, 64))
        blocks = [Context(96, 192, dilation=2 + 2 * (k % 2)) for k in range(context_blocks)]
        self.s16 = nn.Sequential(conv(64, 96, 2), conv(96, 96, dilation=2), conv(96, 96, dilation=4), *blocks)
        self.up8 = nn.Sequential(nn.Conv2d(96 + 64, 64, 1, bias=False), nn.BatchNorm2d(64), nn.ReLU(inplace=True), conv(64, 64))
        self.up4 = nn.Sequential(nn.Conv2d(64 + 32, 48, 1, bias=False), nn.BatchNorm2d(48), nn.ReLU(inplace=True), conv(48, 48))
        self.semantic = nn.Sequential(conv(48, 32), nn.Conv2d(32, num_classes, 1))
        self.center = nn.Sequential(conv(48, 24), nn.Conv2d(24, 1, 1))
        self.offset = nn.Sequential(conv(48, 24), nn.Conv2d(24, 2, 1))

    def forward(self, x):
        f4 = self.s4(self.s2(x))
        f8 = self.s8(f4)
        f16 = self.s16(f8)
        up = lambda f, to: F.interpolate(f, size=to.shape[2:], mode="bilinear", align_corners=False)
        d8 = self.up8(torch.cat([up(f16, f8), f8], 1))
        d = self.up4(torch.cat([up(d8, f4), f4], 1))
        size = x.shape[2:]
        sem = F.interpolate(self.semantic(d), size=size, mode="bilinear", align_corners=False)
        ctr = torch.sigmoid(F.interpolate(self.center(d), size=size, mode="bilinear", align_corners=False))
        # Offsets are predicted in 1/4-resolution pixels and scaled to input pixels.
        off = 4.0 * F.interpolate(self.offset(d), size=size, mode="bilinear", align_corners=False)
        return sem, ctr, off


def load_onnx(model, path, sample):
    """Start from an exported model: its Conv weights have each BatchNorm folded in.

    Every (conv, bn) pair gets the folded weights, and BN statistics measured on `sample`, chosen so
    that eval mode computes exactly the exported function while training-mode batch statistics
    start close to the running ones."""
    import onnx
    from onnx import numpy_helper

    graph = onnx.load(path).graph
    weights = {i.name: torch.from_numpy(numpy_helper.to_array(i).copy()) for i in graph.initializer}
    convs = [(weights[n.input[1]], weights[n.input[2]]) for n in graph.node if n.op_type == "Conv"]
    mods = list(model.modules())
    pairs = [(m, (mods + [None])[k + 1]) for k, m in enumerate(mods) if isinstance(m, nn.Conv2d)]
    assert len(pairs) == len(convs), f"{path}: {len(convs)} convolutions, this network has {len(pairs)}"
    stats = []
    for (conv_, bn), (w, b) in zip(pairs, convs):
        conv_.weight.data.copy_(w)
        if isinstance(bn, nn.BatchNorm2d):
            bn.weight.data.fill_(1.0)
            bn.bias.data.copy_(b)
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0 - bn.eps)
            stats.append((conv_, bn))
        else:
            conv_.bias.data.copy_(b)
    seen = {}
    hooks = [c.register_forward_hook(lambda m, i, o: seen.__setitem__(m, (o.mean((0, 2, 3)), o.std((0, 2, 3))))) for c, _ in stats]
    model.eval()
    with torch.no_grad():
        model(sample)
    for h in hooks:
        h.remove()
    for conv_, bn in stats:
        mu, sd = seen[conv_]
        sd = sd.clamp(min=1e-3)
        bn.running_mean.copy_(mu)
        bn.running_var.copy_(sd * sd - bn.eps)
        bn.weight.data.copy_(sd)
        bn.bias.data.add_(mu)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--train", required=True)
    ap.add_argument("--val", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--thing-weight", type=float, default=0.0, help="extra mean cross-entropy over thing pixels")
    ap.add_argument("--context-blocks", type=int, default=0, help="wide residual blocks at 1/16 (the shipped model: 2)")
    ap.add_argument("--init", default=None, help="start from these weights (a .pt written by an earlier run; new context blocks start as identity, new classes unlikely)")
    ap.add_argument("--init-onnx", default=None, help="start from an exported model of this architecture (models/panoptic.onnx)")
    args = ap.parse_args()

    torch.manual_seed(args.seed)
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.set_num_threads(args.threads)

    t0 = time.time()
    num_classes, things = classes(args.train)
    assert classes(args.val) == (num_classes, things), f"{args.val}: other categories than {args.train}"
    print(f"{num_classes} classes, things {things}", flush=True)
    img, sem, inst = load(args.train, things, args.limit)
    heat, off = zip(*(targets(i) for i in inst))
    heat, off = np.stack(heat), np.stack(off)
    print(f"loaded {len(img)} training images in {time.time() - t0:.0f} s", flush=True)

    model = PanopticNet(num_classes, args.context_blocks)
    if args.init:
        state = torch.load(args.init)
        # A model of fewer classes: its classes keep their weights; the new ones start with zero
        # weights and a bias below every old class's, so they begin as unlikely.
        for key in ("semantic.1.weight", "semantic.1.bias"):
            have, want = state[key], model.state_dict()[key]
            if have.shape != want.shape:
                grown = torch.zeros_like(want)
                grown[: have.shape[0]] = have
                if key.endswith("bias"):
                    grown[have.shape[0] :] = have.min() - 1.0
                state[key] = grown
                print(f"{key}: {have.shape[0]} classes grown to {want.shape[0]}", flush=True)
        missing, unexpected = model.load_state_dict(state, strict=False)
        new = [k for k in missing if k.startswith("s16.") and int(k.split(".")[1]) >= 3]
        assert not unexpected and len(new) == len(missing), f"{args.init} does not fit: {missing} {unexpected}"
        if missing:
            print(f"{len(missing)} tensors of the new context blocks start as identity", flush=True)
    if args.init_onnx:
        load_onnx(model, args.init_onnx, torch.from_numpy(img[:64]).permute(0, 3, 1, 2).float() / 255.0)
    print("parameters:", sum(p.numel() for p in model.parameters()), flush=True)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    steps = args.epochs * math.ceil(len(img) / args.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=steps, pct_start=0.1)

    x_all = torch.from_numpy(img).permute(0, 3, 1, 2)  # uint8 N,3,H,W
    sem_all, heat_all, off_all = torch.from_numpy(sem), torch.from_numpy(heat), torch.from_numpy(off)
    inst_all = torch.from_numpy(inst)
    t_train = time.time()
    for epoch in range(args.epochs):
        model.train()
        order = torch.randperm(len(img))
        total = 0.0
        for b in range(0, len(img), args.batch):
            idx = order[b : b + args.batch]
            x = x_all[idx].float() / 255.0
            s, h, o, thing = sem_all[idx].long(), heat_all[idx].unsqueeze(1), off_all[idx].clone(), inst_all[idx] > 0
            if random.random() < 0.5:  # horizontal flip: dx changes sign
                x, s, h, o, thing = x.flip(-1), s.flip(-1), h.flip(-1), o.flip(-1), thing.flip(-1)
                o[:, 1] = -o[:, 1]
            x = (x * (0.8 + 0.4 * torch.rand(len(idx), 1, 1, 1))).clamp(0, 1)  # exposure jitter
            ps, ph, po = model(x)
            # Hard pixel mining (Panoptic-DeepLab): the loss of the worst 20 % of pixels.
            ce = F.cross_entropy(ps, s, reduction="none").flatten()
            l_sem = ce.topk(max(1, ce.numel() // 5)).values.mean()
            # Thing pixels' class on its own: boxes and cylinders are the classes confused most.
            tf = thing.flatten()
            l_sem = l_sem + args.thing_weight * (ce[tf].mean() if tf.any() else ce.sum() * 0.0)
            l_ctr = F.mse_loss(ph, h) * 200.0
            w = thing.unsqueeze(1).float()
            l_off = (F.l1_loss(po, o, reduction="none") * w).sum() / w.sum().clamp(min=1.0) * 0.05
            loss = l_sem + l_ctr + l_off
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item() * len(idx)
        print(
            f"epoch {epoch + 1}/{args.epochs}: loss {total / len(img):.4f} "
            f"(sem {l_sem.item():.3f} ctr {l_ctr.item():.3f} off {l_off.item():.3f}), {time.time() - t_train:.0f} s",
            flush=True,
        )

    model.eval()
    torch.save(model.state_dict(), args.out + ".pt")
    dummy = torch.zeros(1, 3, NET_H, NET_W)
    torch.onnx.export(
        model,
        (dummy,),
        args.out,
        input_names=["image"],
        output_names=["semantic", "center", "offset"],
        opset_version=17,
        dynamo=False,
    )
    print(f"exported {args.out} ({os.path.getsize(args.out)} bytes); training took {time.time() - t_train:.0f} s", flush=True)


if __name__ == "__main__":
    main()
