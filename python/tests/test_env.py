"""The Gymnasium environment parallax/Brake-v0."""
from __future__ import annotations

import pathlib
import subprocess

import gymnasium
import numpy as np
from conftest import parallax_bin
from gymnasium.utils.env_checker import check_env

import parallax  # noqa: F401  (registers the environment)

SCENE = "scenes/box_ahead_2ms.toml"


def test_check_env_passes():
    env = gymnasium.make("parallax/Brake-v0", scene=SCENE)
    check_env(env.unwrapped)
    env.close()


def test_check_env_passes_with_images():
    env = gymnasium.make("parallax/Brake-v0", scene=SCENE, images=True)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_brake_at_3m_reproduces_the_cli_threshold_policy(tmp_path):
    """'Always brake at 3 m' from Python is the built-in threshold policy at 3 m."""
    env = gymnasium.make("parallax/Brake-v0", scene=SCENE)
    obs, _ = env.reset()
    done, total, info = False, 0.0, {}
    while not done:
        obs, reward, terminated, truncated, info = env.step(int(obs["nearest_in_path_m"][0] <= 3.0))
        total += reward
        done = terminated or truncated
    gym = info["summary"]
    env.close()
    text = pathlib.Path(SCENE).read_text().replace("[[obstacle]]", "[detector]\nthreshold_m = 3.0\n\n[[obstacle]]", 1)
    text = text.replace('include = ["base/', f'include = ["{pathlib.Path(SCENE).resolve().parent}/base/')
    scene = tmp_path / "at3.toml"
    scene.write_text(text)
    out = tmp_path / "cli.mcap"
    r = subprocess.run([parallax_bin(), "run", str(scene), "--segmenter", "gt", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    from mcap.reader import make_reader
    import json

    with open(out, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    cli = json.loads(meta["run_summary"]["outcome"])
    assert gym["outcome"]["kind"] == cli["kind"] == "stopped"
    assert abs(gym["outcome"]["time"] - cli["time"]) < 1e-9
    assert abs(gym["outcome"]["clearance"] - cli["clearance"]) < 1e-6
    assert total > 0.0, "progress, no penalty"
