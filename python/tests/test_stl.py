"""The robustness of `[expect] require` against rtamt's, on the signals of real runs."""
from __future__ import annotations

import math
import pathlib
import re

import pytest

import parallax

rtamt = pytest.importorskip("rtamt")

BOOLEANS = ("brake", "in_path", "path_clear")

REQUIREMENTS = [
    "always (clearance >= 0.3)",
    "always (path_clear -> not brake)",
    "eventually[0, 3] brake",
    "always (speed <= 2.01)",
    "always (depth_error <= 0.5)",
    "always (in_path -> eventually[0, 0.5] brake)",
    "always[0.5, 1.5] (clearance > 2 or brake)",
    "eventually (speed < 0.1) and always (clearance >= 0.5)",
    "not eventually[0, 1] (in_path and brake)",
]

SCENE = """name = "stl-{name}"
seed = {seed}
duration_s = 4
[robot]
speed = {speed}
[controller]
policy = "{policy}"
[detector]
segmenter = "gt"
[[obstacle]]
shape = "box"
size = [0.6, 0.8, 0.8]
at = [{x}, {y}]
material = {{ color = [0.75, 0.35, 0.2], texture = "noise", scale = 0.04, contrast = 0.8 }}
[expect]
require = {require}
"""


def rtamt_syntax(requirement: str) -> str:
    """Parallax's STL fragment as rtamt writes it: a boolean signal alone is `x >= 0.5`."""
    text = re.sub(r"\b(%s)\b(?!\s*[<>])" % "|".join(BOOLEANS), r"(\1 >= 0.5)", requirement)
    return text.replace("->", "implies")


def rtamt_robustness(requirement: str, trace: dict, period: float) -> float:
    spec = rtamt.StlDiscreteTimeSpecification()
    for name in parallax.SIGNALS:
        spec.declare_var(name, "float")
    spec.set_sampling_period(period, "s", 0.1)
    spec.spec = rtamt_syntax(requirement)
    spec.parse()
    data = {"time": trace["time"]}
    for name, values in zip(parallax.SIGNALS, trace["values"]):
        data[name] = values
    return spec.evaluate(data)[0][1]


@pytest.mark.parametrize(
    "name,speed,policy,x,y,seed",
    [
        ("ahead", 2.0, "threshold", 7.0, 0.0, 1),
        ("fast", 6.0, "threshold", 9.0, 0.0, 2),
        ("stopping", 6.0, "stopping-distance", 12.0, 0.0, 3),
        ("beside", 3.0, "threshold", 6.0, 1.6, 4),
    ],
)
def test_robustness_equals_rtamts(tmp_path: pathlib.Path, name, speed, policy, x, y, seed):
    scene = tmp_path / f"{name}.toml"
    require = "[" + ", ".join(f'"{r}"' for r in REQUIREMENTS) + "]"
    scene.write_text(SCENE.format(name=name, seed=seed, speed=speed, policy=policy, x=x, y=y, require=require))
    summary = parallax.run(scene, record=tmp_path / f"{name}.mcap")
    trace = summary["trace"]
    assert len(trace["time"]) > 10 and len(trace["values"]) == len(parallax.SIGNALS)
    period = trace["time"][1] - trace["time"][0]
    assert all(abs((b - a) - period) < 1e-9 for a, b in zip(trace["time"], trace["time"][1:])), "no dropped frames"
    for r in REQUIREMENTS:
        ours, theirs = parallax.robustness(r, trace), rtamt_robustness(r, trace, period)
        assert math.isclose(ours, theirs, rel_tol=1e-9, abs_tol=1e-9), f"{r}: parallax {ours}, rtamt {theirs}"
