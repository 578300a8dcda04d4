#!/usr/bin/env python3
"""A time-to-collision braking controller as an external process: for every object whose
points lie in the robot's path corridor, the time until the robot's front reaches its
nearest point at the current speed (and the object's closing speed, where the detector
gives one); brake when that time is shorter than the time stopping takes — the response
latency, one frame, then braking at the deceleration the brakes give — plus a margin, and
keep braking until the robot stands (an object too near to measure is still there).

    parallax run scenes/box_ahead_2ms.toml --controller-cmd "python3 examples/ttc_controller.py"

Speaks docs/protocol.md through px_protocol.py (numpy only).
"""
from __future__ import annotations

import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from px_protocol import NONE, Client  # noqa: E402

MARGIN_S = 0.3


def main() -> None:
    client = Client("ttc", NONE)
    braking_for = 0
    for state in client.messages():
        h = client.hello
        v = max(state.speed, 0.0)
        need_s = h.latency_s + h.frame_period_s + v / (2.0 * h.decel) + MARGIN_S
        brake, cause = False, 0
        for o in state.objects:
            pts = o.points[~np.isnan(o.points).any(axis=1)]
            if len(pts) == 0:
                continue
            lateral = pts[:, 1]
            if lateral.min() > h.corridor_half_width or lateral.max() < -h.corridor_half_width:
                continue
            gap = float(pts[:, 0].min()) - h.front_m
            closing = v + (o.closing_speed if not math.isnan(o.closing_speed) else 0.0)
            if closing > 1e-3 and gap / closing < need_s:
                brake, cause = True, o.label
        if braking_for and state.speed > 0.01:
            brake, cause = True, cause or braking_for
        braking_for = cause if brake else 0
        client.command(state.index, brake, cause)


if __name__ == "__main__":
    main()
