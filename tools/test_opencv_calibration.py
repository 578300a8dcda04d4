"""OpenCV against Parallax's real-camera model (issue #26's "done when"), on the real binary:

- OpenCV's undistortion of ``left_raw.png`` with the written ``calibration.yaml`` matches the
  ideal rig's ``left.png`` (NCC >= 0.97 over the central 80 %), for Brown-Conrady and fisheye;
- ``cv2.stereoRectify`` on the written K, D, R, T gives the written R1, R2;
- ``cv2.calibrateCamera`` / ``cv2.stereoCalibrate`` on ``parallax calib-shots`` recover fx, fy
  within 0.5 %, k1 within 5 % and the baseline within 1 % of the configured rig;
- ``cv2.fisheye.calibrate`` on a fisheye rig's shots recovers fx, fy within 0.5 % and its lens
  (image radius against angle) within 0.5 px over the image.
"""
from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
sys.path.insert(0, str(pathlib.Path(__file__).parent))
import opencv_calibration as oc  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXE = os.environ.get("PARALLAX_BIN", str(ROOT / "target" / "release" / "parallax"))

SCENE = """name = "real-camera"
seed = 3
[robot]
speed = 0.0
[sensor]
{sensor}
[[obstacle]]
shape = "box"
size = [0.6, 0.8, 0.9]
at = [4.0, 0.4]
material = {{ color = [0.7, 0.4, 0.3], texture = "noise", scale = 0.05, contrast = 0.8 }}
[[obstacle]]
shape = "cylinder"
radius = 0.2
height = 1.5
at = [6.0, -1.2]
material = {{ color = [0.3, 0.5, 0.6], texture = "checker", scale = 0.1, contrast = 0.6 }}
[[obstacle]]
shape = "wall"
size = [0.2, 6.0, 2.0]
at = [9.0, 0.0]
material = {{ color = [0.6, 0.6, 0.5], texture = "noise", scale = 0.08, contrast = 0.8 }}
"""


def parallax(*args: str) -> None:
    subprocess.run([EXE, *args], check=True, capture_output=True, text=True)


def snapshot(tmp: pathlib.Path, name: str, sensor: str) -> pathlib.Path:
    scene = tmp / f"{name}.toml"
    scene.write_text(SCENE.format(sensor=sensor))
    parallax("snapshot", str(scene), "--out", str(tmp / name))
    return tmp / name


@pytest.mark.parametrize("sensor", [
    "distortion = [-0.3, 0.1, 0.0, 0.0, 0.0]",
    "distortion = [-0.3, 0.0, 0.0, 0.0, 0.0]",
    "distortion = [0.1, -0.05, 0.002, -0.001, 0.0]",
    'distortion_model = "fisheye"\ndistortion = [0.05, 0.01, -0.005, 0.001]',
])
def test_opencv_undistortion_of_the_raw_image_matches_the_ideal_rig(tmp_path: pathlib.Path, sensor: str) -> None:
    ideal = snapshot(tmp_path, "ideal", "")
    real = snapshot(tmp_path, "real", sensor)
    ncc = oc.undistort_ncc(real, ideal)
    print(sensor.replace("\n", "; "), ncc)
    assert ncc["undistorted"] >= 0.97, ncc
    assert ncc["raw"] < ncc["undistorted"], "the raw image is distorted"


def test_opencv_stereo_rectify_gives_the_written_rectification(tmp_path: pathlib.Path) -> None:
    real = snapshot(tmp_path, "rotated", "distortion = [-0.2, 0.05, 0, 0, 0]\neye_rotation_deg = [0.4, -0.8, 0.3]")
    c = oc.read_calibration(real / "calibration.yaml")
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(
        c["camera_matrix"], c["distortion_coefficients"], c["camera_matrix_right"],
        c["distortion_coefficients_right"], (640, 480), c["R"], c["T"], flags=cv2.CALIB_ZERO_DISPARITY)
    assert np.abs(r1 - c["R1"]).max() < 1e-9 and np.abs(r2 - c["R2"]).max() < 1e-9
    # The baseline P2 carries (OpenCV rescales the focal length; ours keeps it).
    assert abs(p2[0, 3] / p2[0, 0] - c["P2"][0, 3] / c["P2"][0, 0]) < 1e-9
    # Rectified with the written maps, the right image's rows meet the left's: the wall's
    # texture lines up row for row (vertical offset found by correlation is 0).
    left = cv2.imread(str(real / "left.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    right = cv2.imread(str(real / "right.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    band = slice(200, 280)
    shifts = {dy: oc.central_ncc(left[band, 100:540], np.roll(right, dy, axis=0)[band, 90:530]) for dy in range(-3, 4)}
    assert max(shifts, key=shifts.get) == 0, shifts


def test_opencv_calibration_on_calib_shots_recovers_the_configured_rig(tmp_path: pathlib.Path) -> None:
    scene = tmp_path / "calib.toml"
    scene.write_text('name = "calib"\n[rig]\nfocal_px = 520\n[sensor]\ndistortion = [-0.3, 0.1, 0.0, 0.0, 0.0]\n')
    parallax("calib-shots", str(scene), "--poses", "20", "--out", str(tmp_path / "shots"))
    r = oc.calibrate(tmp_path / "shots")
    print(r)
    want = r["configured"]
    assert r["pairs"] >= 15, r
    for key in ("fx", "fy"):
        assert abs(r[key] - want[key]) <= 0.005 * want[key], (key, r[key], want[key])
    assert abs(r["k1"] - want["k1"]) <= 0.05 * abs(want["k1"]), (r["k1"], want["k1"])
    assert abs(r["baseline_m"] - want["baseline_m"]) <= 0.01 * want["baseline_m"], r


def test_opencv_fisheye_calibration_on_calib_shots_recovers_the_configured_lens(tmp_path: pathlib.Path) -> None:
    scene = tmp_path / "fisheye.toml"
    scene.write_text('name = "fisheye"\n[rig]\nfocal_px = 400\n[sensor]\ndistortion_model = "fisheye"\n'
                     'distortion = [0.05, 0.01, -0.005, 0.001]\n')
    parallax("calib-shots", str(scene), "--poses", "20", "--out", str(tmp_path / "shots"))
    r = oc.calibrate_fisheye(tmp_path / "shots")
    print(r)
    assert r["boards"] >= 15, r
    for key in ("fx", "fy"):
        assert abs(r[key] - r["configured"][key]) <= 0.005 * r["configured"][key], (key, r)
    assert r["lens_difference_px"] <= 0.5, r
