"""Parallax from Python: a scene in closed loop, stepped one camera frame at a time.

    import parallax
    sim = parallax.Sim("scenes/box_ahead_2ms.toml", segmenter="gt")
    obs = sim.reset()
    done = False
    while not done:
        obs, done = sim.step(brake=obs["nearest_in_path_m"] is not None and obs["nearest_in_path_m"] <= 3.0)
    print(sim.summary["outcome"])

`step()` with no brake takes the built-in policy's decision: the run is then `parallax run`'s
run, frame for frame, and `record=` writes the same recording content. Observations are dicts
of numpy arrays (see `Sim.step`). The Gymnasium environment `parallax/Brake-v0` is
registered on import (`parallax.env.BrakeEnv`).
"""
from __future__ import annotations

import json
import os
from typing import Any

from ._parallax import Sim as _Sim
from ._parallax import __version__
from ._parallax import detect as _detect
from ._parallax import SIGNALS
from ._parallax import robustness as _robustness
from ._parallax import run as _run

__all__ = ["Sim", "SIGNALS", "detect", "robustness", "run", "__version__"]


def robustness(requirement: str, trace: dict[str, Any]) -> float:
    """Parallax's robustness of `requirement` (the language of `[expect] require`, see
    docs/rules.md) on a run's `trace` (`run(...)["trace"]`, kept when the scene states
    requirements): >= 0 when it holds, by how much."""
    return _robustness(requirement, json.dumps(trace))


def detect(scene: str | os.PathLike, left, right, segmenter: str | None = None, instance=None, klass=None, speed: float = 0.0):
    """The paper's detector with `scene`'s settings and calibration on one rectified RGB pair
    ((H, W, 3) uint8 each): `(mask, objects)` as in an observation. The GT segmenter reads the
    ground truth: pass an observation's `instance` and `class` as `instance=`, `klass=`."""
    return _detect(os.fspath(scene), left, right, segmenter, instance, klass, speed)


def run(scene: str | os.PathLike, seed: int | None = None, segmenter: str | None = None, record: str | os.PathLike | None = None) -> dict[str, Any]:
    """Runs `scene` to its end on the built-in stack, as `parallax run` does: its summary."""
    return json.loads(_run(os.fspath(scene), seed, segmenter, None if record is None else os.fspath(record)))


class Sim:
    """A scene in closed loop (see the module's doc).

    Args:
        scene: path to the scene file (TOML).
        seed: draw the scene's distributions and sensor noise with this seed (default: the
            scene's own `seed`).
        segmenter: "gt", "learned", "learned-int8" or a path to an .onnx model (default:
            the scene's `detector.segmenter`).
        record: write each run's MCAP recording here, as `parallax run --out` does.

    `reset()` starts a run and returns the first processed frame's observation; `step(brake)`
    decides that frame (True, False, or None for the built-in policy) and returns the next
    observation and whether the run ended. An observation holds `time` (s), `speed` (m/s),
    `position` (3,), `yaw` (rad), `left` / `right` (H, W, 3) uint8 rectified images, `depth`
    (H, W) float32 ground-truth depth of the left image (m, inf for sky), `instance` (H, W)
    uint16 (obstacle k is k + 1), `class` (H, W) uint8, `obstacle_truth` (H, W) bool (the
    true obstacle mask at the scene's threshold), `mask` (H, W) uint8 (the detector's
    obstacle mask), `objects` (the detector's objects: label, class, area, depth, obstacle,
    closing_speed), `nearest_in_path_m` (the nearest detected object in the path corridor,
    None if none) and `builtin_brake` (the built-in policy's decision on this frame).
    """

    def __init__(self, scene: str | os.PathLike, seed: int | None = None, segmenter: str | None = None, record: str | os.PathLike | None = None):
        self._sim = _Sim(os.fspath(scene), seed, segmenter, None if record is None else os.fspath(record))

    def reset(self, seed: int | None = None) -> dict[str, Any]:
        """Starts the run from t = 0 (with `seed`: the scene drawn with it) and returns the first observation."""
        return self._sim.reset(seed)

    def step(self, brake: bool | None = None) -> tuple[dict[str, Any], bool]:
        """Decides the current frame (None: the built-in policy) and runs to the next: (observation, ended)."""
        return self._sim.step(brake)

    def calibration(self) -> dict[str, float]:
        """The calibrated rig: width, height, fx, fy, cx, cy (px), baseline (m)."""
        return self._sim.calibration()

    def close(self) -> None:
        """Ends the run in progress (its recording is finished up to there)."""
        self._sim.close()

    @property
    def summary(self) -> dict[str, Any] | None:
        """The ended run's summary (outcome, clearances, brake events, cause…), None while it runs."""
        text = self._sim.summary_json()
        return None if text is None else json.loads(text)


def _register() -> None:
    try:
        import gymnasium
    except ImportError:  # Gymnasium is a dependency; without it only Sim is offered.
        return
    if "parallax/Brake-v0" not in gymnasium.registry:
        gymnasium.register(id="parallax/Brake-v0", entry_point="parallax.env:BrakeEnv")


_register()
