#!/usr/bin/env python3
"""A detector that breaks the protocol on purpose, for the fault tests (standard library only).

    faulty.py MODE [FRAME]

Until frame FRAME (default 5) it answers every FRAME with "nothing seen"; then, by MODE:
crash (exits with code 3), segv (kills itself with SIGSEGV), hang (stops answering),
garbage (writes text), wrong-frame (answers for another frame index), error (sends ERROR).
MODE version answers HELLO with protocol version 2.
"""
import os
import signal
import struct
import sys
import time

mode = sys.argv[1]
at = int(sys.argv[2]) if len(sys.argv) > 2 else 5
rx, tx = sys.stdin.buffer, sys.stdout.buffer


def send(kind, body):
    tx.write(struct.pack("<2sHI", b"PX", kind, len(body)) + body)
    tx.flush()


while True:
    head = rx.read(8)
    if len(head) < 8:
        sys.exit(0)
    _, kind, n = struct.unpack("<2sHI", head)
    body = rx.read(n)
    if kind == 0x01:
        send(0x02, struct.pack("<IB3xH", 2 if mode == "version" else 1, 1, 0))
    elif kind == 0x10:
        (index,) = struct.unpack_from("<Q", body, 0)
        if index == at:
            if mode == "crash":
                sys.exit(3)
            if mode == "segv":
                os.kill(os.getpid(), signal.SIGSEGV)
            if mode == "hang":
                time.sleep(3600)
            if mode == "garbage":
                tx.write(b"hello, I am not a message\n")
                tx.flush()
                time.sleep(3600)
            if mode == "wrong-frame":
                index += 7
            if mode == "error":
                why = b"the model file is missing"
                send(0x7F, struct.pack("<H", len(why)) + why)
                continue
        send(0x11, struct.pack("<QB3xI", index, 0, 0))
    elif kind == 0x7E:
        sys.exit(0)
