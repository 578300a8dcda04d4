"""parallax.Sim against the command line: the same scene and seed give the same run."""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from conftest import parallax_bin
from mcap.reader import make_reader

import parallax

SCENE = "scenes/box_ahead_2ms.toml"


def content(path) -> list[tuple[str, int, object]]:
    """Every message's topic, time and data in file order — the detector records without their
    wall-clock timings, which measure the machine, not the run (as `content_digest` in Rust)."""
    out = []
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(log_time_order=False):
            data: object = m.data
            if ch.topic == "/detector/objects":
                d = json.loads(m.data)
                d.pop("segment_s", None), d.pop("stereo_s", None)
                data = d
            out.append((ch.topic, m.log_time, data))
    return out


def run_to_end(sim: parallax.Sim, brake=lambda obs: None):
    obs, done, n = sim.reset(), False, 0
    while not done:
        obs, done = sim.step(brake(obs))
        n += 1
    return obs, n


def test_observations_are_numpy_arrays_of_the_frame(tmp_path):
    sim = parallax.Sim(SCENE, segmenter="gt")
    obs = sim.reset()
    cal = sim.calibration()
    h, w = cal["height"], cal["width"]
    assert obs["left"].shape == (h, w, 3) and obs["left"].dtype == np.uint8
    assert obs["right"].shape == (h, w, 3)
    assert obs["depth"].dtype == np.float32 and obs["instance"].dtype == np.uint16
    assert obs["obstacle_truth"].dtype == np.bool_ and obs["mask"].shape == (h, w)
    # The box (obstacle 0) is 7 m ahead of the start: its pixels' true depth is within the
    # distance from the camera to the box's front face.
    box = obs["instance"] == 1
    assert box.sum() > 500
    assert 5.5 < float(np.median(obs["depth"][box])) < 7.0
    assert obs["time"] == 0.0 and abs(obs["speed"] - 2.0) < 1e-3
    sim.close()


def test_stepping_with_the_builtin_policy_is_the_cli_run(tmp_path):
    py, cli = tmp_path / "py.mcap", tmp_path / "cli.mcap"
    sim = parallax.Sim(SCENE, segmenter="gt", record=py)
    _, steps = run_to_end(sim)
    summary = sim.summary
    out = subprocess.run([parallax_bin(), "run", SCENE, "--segmenter", "gt", "--out", str(cli)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert summary["outcome"]["kind"] == "stopped"
    py_content, cli_content = content(py), content(cli)
    assert len(py_content) > 100
    assert py_content == cli_content, "the same recording content, message for message"
    assert steps == summary["frames"]
    with open(cli, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    cli_outcome = json.loads(meta["run_summary"]["outcome"])
    assert cli_outcome["kind"] == summary["outcome"]["kind"] and cli_outcome["time"] == summary["outcome"]["time"]
    assert cli_outcome["clearance"] == pytest.approx(summary["outcome"]["clearance"], rel=1e-6)


def test_python_brakes_when_it_says_so():
    sim = parallax.Sim(SCENE, segmenter="gt")
    # Never braking: the robot hits the box.
    run_to_end(sim, lambda obs: False)
    assert sim.summary["outcome"]["kind"] == "collided"
    # Braking at once: it stops near the start, far from the box.
    run_to_end(sim, lambda obs: True)
    s = sim.summary
    assert s["outcome"]["kind"] == "stopped" and s["outcome"]["clearance"] > 5.0


def test_the_builtin_detector_is_callable_on_a_frame():
    """parallax.detect on an observation's pair gives the loop's own detections of it."""
    sim = parallax.Sim(SCENE, segmenter="gt")
    obs = sim.reset()
    for _ in range(20):
        obs, _ = sim.step()
    mask, objects = parallax.detect(SCENE, obs["left"], obs["right"], segmenter="gt", instance=obs["instance"], klass=obs["class"])
    assert np.array_equal(mask, obs["mask"])
    assert [o["label"] for o in objects] == [o["label"] for o in obs["objects"]]
    assert [o["depth"] for o in objects] == [o["depth"] for o in obs["objects"]]
    sim.close()
