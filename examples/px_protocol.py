"""Parallax's external-process protocol, version 1 (docs/protocol.md), for Python clients.

Standard library and numpy only. A client is a loop over `Client.messages()`; see
`opencv_detector.py` (a detector) and `ttc_controller.py` (a controller).
"""
from __future__ import annotations

import struct
import sys
from dataclasses import dataclass
from typing import BinaryIO, Iterator

import numpy as np

VERSION = 1
HELLO, READY, FRAME, DETECTIONS, STATE, COMMAND, BYE, ERROR = 0x01, 0x02, 0x10, 0x11, 0x20, 0x21, 0x7E, 0x7F
NONE, GREY, RGB = 0, 1, 2
NAN = float("nan")


@dataclass
class Hello:
    version: int
    role: int
    seed: int
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    baseline: float
    doffs: float
    frame_period_s: float
    latency_s: float
    threshold_m: float
    corridor_half_width: float
    decel: float
    camera_height_m: float
    pitch_rad: float
    front_m: float
    scene: str

    @staticmethod
    def parse(body: bytes) -> "Hello":
        head = struct.unpack_from("<IB3xQII6f2d6f", body, 0)
        (n,) = struct.unpack_from("<H", body, 88)
        return Hello(*head, body[90 : 90 + n].decode())


@dataclass
class Frame:
    index: int
    time: float
    speed: float
    left: np.ndarray
    right: np.ndarray


@dataclass
class StateObject:
    label: int
    klass: int
    obstacle: bool
    unmeasured: bool
    depth: float
    closing_speed: float
    points: np.ndarray  # 5 × 3, robot frame (x forward, y left, z up), NaN without depth


@dataclass
class State:
    index: int
    time: float
    speed: float
    pose: tuple[float, float, float]
    objects: list[StateObject]


@dataclass
class Obj:
    """One object of a DETECTIONS answer."""

    label: int
    obstacle: bool
    depth: float = NAN
    klass: int = 0
    closing_speed: float = NAN
    box: tuple[int, int, int, int] | None = None


class Client:
    """Reads Parallax's messages from stdin and writes answers to stdout (nothing else may)."""

    def __init__(self, name: str, fmt: int, stdin: BinaryIO | None = None, stdout: BinaryIO | None = None):
        self.name, self.fmt = name, fmt
        self.rx = stdin or sys.stdin.buffer
        self.tx = stdout or sys.stdout.buffer
        self.hello: Hello | None = None

    def _read(self) -> tuple[int, bytes] | None:
        h = self.rx.read(8)
        if len(h) < 8:
            return None
        magic, kind, n = struct.unpack("<2sHI", h)
        if magic != b"PX":
            raise ValueError(f"bad magic {magic!r}")
        body = self.rx.read(n)
        if len(body) < n:
            return None
        return kind, body

    def send(self, kind: int, body: bytes) -> None:
        self.tx.write(struct.pack("<2sHI", b"PX", kind, len(body)) + body)
        self.tx.flush()

    def messages(self) -> Iterator[Frame | State]:
        """Shakes hands, then yields each FRAME or STATE until BYE."""
        while (m := self._read()) is not None:
            kind, body = m
            if kind == HELLO:
                self.hello = Hello.parse(body)
                name = self.name.encode()
                self.send(READY, struct.pack("<IB3xH", VERSION, self.fmt, len(name)) + name)
            elif kind == FRAME:
                yield self._frame(body)
            elif kind == STATE:
                yield self._state(body)
            elif kind == BYE:
                return

    def _frame(self, body: bytes) -> Frame:
        index, time, speed, fmt = struct.unpack_from("<QdfB3x", body, 0)
        h = self.hello
        c = 3 if fmt == RGB else 1
        n = h.width * h.height * c
        shape = (h.height, h.width, 3) if c == 3 else (h.height, h.width)
        left = np.frombuffer(body, np.uint8, n, 24).reshape(shape)
        right = np.frombuffer(body, np.uint8, n, 24 + n).reshape(shape)
        return Frame(index, time, speed, left, right)

    def _state(self, body: bytes) -> State:
        index, time, speed, x, y, yaw, count = struct.unpack_from("<Qdf3fI", body, 0)
        objects, at = [], 36
        for _ in range(count):
            label, klass, flags, depth, closing = struct.unpack_from("<HBBff", body, at)
            points = np.frombuffer(body, "<f4", 15, at + 12).reshape(5, 3)
            objects.append(StateObject(label, klass, bool(flags & 1), bool(flags & 2), depth, closing, points))
            at += 72
        return State(index, time, speed, (x, y, yaw), objects)

    def detections(self, index: int, objects: list[Obj], labels: np.ndarray | None = None, mask: np.ndarray | None = None) -> None:
        """Answers a FRAME."""
        flags = (1 if labels is not None else 0) | (2 if mask is not None else 0)
        parts = [struct.pack("<QB3x", index, flags)]
        if labels is not None:
            parts.append(np.ascontiguousarray(labels, "<u2").tobytes())
        if mask is not None:
            parts.append(np.ascontiguousarray(mask, np.uint8).tobytes())
        parts.append(struct.pack("<I", len(objects)))
        for o in objects:
            f = (1 if o.obstacle else 0) | (2 if o.box is not None else 0)
            parts.append(struct.pack("<HBBff4I", o.label, o.klass, f, o.depth, o.closing_speed, *(o.box or (0, 0, 0, 0))))
        self.send(DETECTIONS, b"".join(parts))

    def command(self, index: int, brake: bool, cause: int = 0) -> None:
        """Answers a STATE."""
        self.send(COMMAND, struct.pack("<QBxH", index, 1 if brake else 0, cause))

    def error(self, why: str) -> None:
        b = why.encode()
        self.send(ERROR, struct.pack("<H", len(b)) + b)
