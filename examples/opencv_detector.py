#!/usr/bin/env python3
"""A complete alternative stack as an external detector: OpenCV's semi-global block matching
(StereoSGBM) on the whole rectified pair, flat (untextured) windows rejected, the ground
plane removed with the rig's height and pitch from HELLO; what stands above it is grouped
into connected regions (the objects: depth the median of their pixels, an obstacle when that
is within the scene's threshold), and the obstacle mask is every standing pixel within the
threshold.

    parallax run scenes/box_ahead_2ms.toml --detector-cmd "python3 examples/opencv_detector.py"

Speaks docs/protocol.md through px_protocol.py; needs numpy and opencv-python(-headless).
Diagnostics go to stderr: stdout is the protocol's.
"""
from __future__ import annotations

import math
import os
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from px_protocol import GREY, Client, Obj  # noqa: E402

MIN_HEIGHT_M = 0.03  # above the ground: not ground
MIN_TEXTURE = 2.0  # grey-level standard deviation of a 7 × 7 window: below it, no match
MAX_RANGE_M = 15.0  # farther is not looked at
MIN_AREA = 0.002  # share of the image a region needs


def main() -> None:
    client = Client("opencv-sgbm", GREY)
    sgbm = None
    for frame in client.messages():
        h = client.hello
        if sgbm is None:
            near = h.fx * h.baseline / 0.4  # disparity of a point 0.4 m away
            num = int(math.ceil(min(near, h.width / 2) / 16.0)) * 16
            block = 7
            sgbm = cv2.StereoSGBM_create(
                minDisparity=0,
                numDisparities=num,
                blockSize=block,
                P1=8 * block * block,
                P2=32 * block * block,
                uniquenessRatio=10,
                speckleWindowSize=50,
                speckleRange=2,
                mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
            )
            v, _ = np.mgrid[0 : h.height, 0 : h.width].astype(np.float32)
            ray_y = (v - h.cy) / h.fy
        disparity = sgbm.compute(frame.left, frame.right).astype(np.float32) / 16.0
        grey = frame.left.astype(np.float32)
        mean = cv2.boxFilter(grey, -1, (7, 7))
        sd = np.sqrt(np.maximum(cv2.boxFilter(grey * grey, -1, (7, 7)) - mean * mean, 0.0))
        valid = (disparity > 0.5) & (sd > MIN_TEXTURE)
        z = np.where(valid, h.fx * h.baseline / (disparity + h.doffs + 1e-6), np.inf)
        # Height above the ground of each pixel's point: the camera is camera_height_m up,
        # pitched down by pitch_rad; camera y points down.
        with np.errstate(invalid="ignore"):
            below = ray_y * z * math.cos(h.pitch_rad) + z * math.sin(h.pitch_rad)
        standing = valid & (z < MAX_RANGE_M) & (h.camera_height_m - below > MIN_HEIGHT_M)
        near = clean(standing & (z <= h.threshold_m))
        count, labels, stats, _ = cv2.connectedComponentsWithStats(clean(standing), connectivity=8)
        objects, keep = [], np.zeros(count, np.uint16)
        for k in range(1, count):
            x, y, w, hh, area = stats[k]
            if area < MIN_AREA * h.width * h.height:
                continue
            depth = float(np.median(z[labels == k]))
            label = len(objects) + 1
            keep[k] = label
            objects.append(Obj(label=label, obstacle=depth <= h.threshold_m, depth=depth))
        client.detections(frame.index, objects, labels=keep[labels], mask=near)


def clean(pixels: np.ndarray) -> np.ndarray:
    """Specks removed and small holes closed (7 × 7)."""
    k = np.ones((7, 7), np.uint8)
    return cv2.morphologyEx(cv2.morphologyEx(pixels.astype(np.uint8), cv2.MORPH_OPEN, k), cv2.MORPH_CLOSE, k)


if __name__ == "__main__":
    main()
