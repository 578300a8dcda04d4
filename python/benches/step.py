"""What stepping the loop from Python costs a frame, beside the same run in Rust alone.

    python python/benches/step.py SCENE [REPEATS]

Runs SCENE (GT segmenter, no recording) REPEATS times each way, alternating: `parallax.run`
(the Rust loop, no Python per frame) and `parallax.Sim` stepped with the built-in decision,
every observation's numpy arrays made (both images, depth, ids, classes, masks). Prints the
medians per frame, and the overhead of a step: the median of the per-pair differences (each
stepped run against the Rust run just before it, on a machine in the same state).
"""
from __future__ import annotations

import statistics
import sys
import time

import parallax


def main() -> None:
    scene, repeats = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 9
    sim = parallax.Sim(scene, segmenter="gt")
    rust, stepped, frames = [], [], 0
    parallax.run(scene, segmenter="gt")  # warm-up: shaders
    for _ in range(repeats):
        s = parallax.run(scene, segmenter="gt")
        rust.append(s["wall_time_s"] / s["frames"])
        t0 = time.perf_counter()
        obs, done = sim.reset(), False
        while not done:
            obs, done = sim.step()
        frames = sim.summary["frames"]
        stepped.append((time.perf_counter() - t0) / frames)
    r, p = statistics.median(rust), statistics.median(stepped)
    overhead = statistics.median(b - a for a, b in zip(rust, stepped))
    print(
        f"Python step with images ({obs['left'].shape[1]}x{obs['left'].shape[0]}, {frames} frames, median of {repeats}): "
        f"{p * 1e3:.2f} ms a frame vs {r * 1e3:.2f} ms in Rust alone: overhead {overhead * 1e3:6.2f} ms   (target <= 2 ms)"
    )


if __name__ == "__main__":
    main()
