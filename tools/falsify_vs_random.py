#!/usr/bin/env python3
"""Runs to the first failure, `parallax falsify` (cem) against random sampling (a sweep's
draws) on the same space and budget, over several seeds: the measurement of
docs/measurements.md, "Falsify against random sampling".

    python3 tools/falsify_vs_random.py --out /tmp/fvr [--seeds 10] [--budget 60]

Each (target, method, seed) is one `parallax falsify --stop-at-first --failures 0` in its own
folder; a search with no failure in the budget counts as budget + 1 (censored, said so)."""

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGETS = {
    "threshold": ["plans/families/box_ahead.toml", "--vary", "speed=1..10"],
    # The same, slower: only the top of the range (above 4.34 m/s) fails, and the clearance
    # the robot stops with shrinks with the speed — a robustness that points at the failures.
    "threshold-slow": ["plans/families/box_ahead.toml", "--vary", "speed=1..4.7"],
    # The robust stack (stopping distance, tracking, a brake hold): it fails only where
    # physics says it must — fast, and the box near.
    "stopping-distance": [
        "plans/families/box_ahead.toml",
        "--set",
        "controller.policy=stopping-distance",
        "--set",
        "detector.tracking=true",
        "--set",
        "controller.hold_s=1.0",
        "--vary",
        "speed=4..13",
    ],
}


def first_failure(binary: Path, out: Path, target: list[str], method: str, seed: int, budget: int, segmenter: str) -> int | None:
    cmd = [str(binary), "falsify", *target, "--budget", str(budget), "--out", str(out), "--method", method,
           "--seed", str(seed), "--stop-at-first", "--failures", "0", "--segmenter", segmenter]
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    return json.loads((out / "falsify.json").read_text())["first_failure"]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--budget", type=int, default=80)
    ap.add_argument("--segmenter", default="gt")
    ap.add_argument("--binary", type=Path, default=ROOT / "target/release/parallax")
    ap.add_argument("--targets", nargs="*", default=list(TARGETS), choices=list(TARGETS))
    a = ap.parse_args()
    rows = {}
    for name in a.targets:
        target = TARGETS[name]
        for method in ["cem", "random"]:
            runs = []
            for seed in range(1, a.seeds + 1):
                f = first_failure(a.binary, a.out / f"{name}-{method}-{seed}", target, method, seed, a.budget, a.segmenter)
                runs.append(f)
                print(f"{name:18} {method:6} seed {seed:2}: {f if f is not None else 'none'}", flush=True)
            counted = [r if r is not None else a.budget + 1 for r in runs]
            rows[(name, method)] = (statistics.median(counted), sum(r is None for r in runs), counted)
    print()
    print(f"| target | method | median runs to the first failure | none within {a.budget} | per seed |")
    print("| --- | --- | --- | --- | --- |")
    for (name, method), (med, none, counted) in rows.items():
        print(f"| {name} | {method} | {med} | {none} of {a.seeds} | {', '.join(map(str, counted))} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
