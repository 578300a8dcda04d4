"""The Gymnasium environment `parallax/Brake-v0`: brake or not, one camera frame a step.

    env = gymnasium.make("parallax/Brake-v0", scene="scenes/box_ahead_2ms.toml")

Observation (a Dict space):
    speed (1,) float32 — the robot's odometry speed (m/s), 0 to 100;
    nearest_in_path_m (1,) float32 — the depth of the nearest object the detector reports in
        the path corridor (m), NO_OBJECT_M (1000) when there is none;
    time (1,) float32 — simulation time of the frame (s);
    left (H, W, 3) uint8 — the left rectified image, only with `images=True`.
Action: Discrete(2) — 0 release, 1 brake; the decision on a frame reaches the brakes after
    the scene's response latency.
Reward, per step: +1 per metre driven since the last frame (progress); −100 on the step the
    robot collides; −20 on the last step of a run whose brakes engaged for nothing in the path
    (a nuisance stop, as the testbed's causes judge it).
Episode: terminated when the robot collides or stops; truncated when the scene's duration
    ends first. `reset(seed=…)` draws the scene's distributions and sensor noise with that seed.
"""
from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import Sim

NO_OBJECT_M = 1000.0
COLLISION_REWARD = -100.0
NUISANCE_REWARD = -20.0


class BrakeEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, scene: str, segmenter: str | None = "gt", images: bool = False, render_mode: str | None = None):
        self.sim = Sim(scene, segmenter=segmenter)
        cal = self.sim.calibration()
        self.images, self.render_mode = images, render_mode
        obs = {
            "speed": spaces.Box(0.0, 100.0, (1,), np.float32),
            "nearest_in_path_m": spaces.Box(0.0, NO_OBJECT_M, (1,), np.float32),
            "time": spaces.Box(0.0, 1e6, (1,), np.float32),
        }
        if images:
            obs["left"] = spaces.Box(0, 255, (cal["height"], cal["width"], 3), np.uint8)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Discrete(2)
        self._raw: dict[str, Any] | None = None
        self._seeded = False

    def _obs(self, raw: dict[str, Any]) -> dict[str, np.ndarray]:
        near = raw["nearest_in_path_m"]
        out = {
            "speed": np.array([min(max(raw["speed"], 0.0), 100.0)], np.float32),
            "nearest_in_path_m": np.array([NO_OBJECT_M if near is None else min(near, NO_OBJECT_M)], np.float32),
            "time": np.array([raw["time"]], np.float32),
        }
        if self.images:
            out["left"] = raw["left"]
        return out

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            scene_seed = seed
        elif self._seeded:
            scene_seed = int(self.np_random.integers(0, 2**63 - 1))
        else:
            scene_seed = None  # the scene's own seed, on the first reset
        self._seeded = True
        self._raw = self.sim.reset(scene_seed)
        return self._obs(self._raw), {}

    def step(self, action):
        assert self._raw is not None, "call reset() first"
        before = self._raw["position"]
        raw, done = self.sim.step(bool(action))
        reward = float(np.linalg.norm((raw["position"] - before)[:2]))
        terminated = truncated = False
        info: dict[str, Any] = {}
        if done:
            summary = self.sim.summary
            kind = summary["outcome"]["kind"]
            info["summary"] = summary
            if kind == "collided":
                reward += COLLISION_REWARD
            if summary.get("nuisance_brake"):
                reward += NUISANCE_REWARD
            terminated = kind in ("collided", "stopped")
            truncated = not terminated
        self._raw = raw
        return self._obs(raw), reward, terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array" and self._raw is not None:
            return self._raw["left"]
        return None

    def close(self):
        self.sim.close()
