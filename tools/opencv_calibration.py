"""Parallax's real-camera model checked with OpenCV, as a user would check it.

- ``undistort_ncc SNAPSHOT IDEAL``: undistorts and rectifies ``SNAPSHOT/left_raw.png`` with
  ``SNAPSHOT/calibration.yaml`` (``cv2.initUndistortRectifyMap`` + ``cv2.remap``) and prints its
  normalised cross-correlation with the ideal rig's ``IDEAL/left.png`` over the central 80 %.
- ``calibrate SHOTS``: ``cv2.findChessboardCorners`` + ``cv2.calibrateCamera`` on the left shots
  of ``parallax calib-shots`` and ``cv2.stereoCalibrate`` on the pairs; prints what they recover
  next to what ``SHOTS/calibration.yaml`` configured.
- ``calibrate_fisheye SHOTS``: ``cv2.fisheye.calibrate`` on the left shots of a fisheye rig; its
  four coefficients trade off against each other, so the lenses are compared as curves (image
  radius against the ray's angle, in pixels over the image).

The pytest beside it (``test_opencv_calibration.py``) runs both against the ``parallax`` binary.
"""
from __future__ import annotations

import argparse
import json
import pathlib

import cv2
import numpy as np

PATTERN = (9, 6)  # inner corners of Parallax's calibration target (10 x 7 squares)
SQUARE_M = 0.06


def read_calibration(path: pathlib.Path) -> dict[str, np.ndarray]:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    names = ["camera_matrix", "distortion_coefficients", "camera_matrix_right",
             "distortion_coefficients_right", "R", "T", "R1", "R2", "P1", "P2", "Q"]
    out = {n: fs.getNode(n).mat() for n in names}
    out["distortion_model"] = fs.getNode("distortion_model").string()
    fs.release()
    return out


def central_ncc(a: np.ndarray, b: np.ndarray, share: float = 0.8) -> float:
    """Normalised cross-correlation of two grey images over their central ``share``."""
    h, w = a.shape[:2]
    my, mx = int(h * (1 - share) / 2), int(w * (1 - share) / 2)
    a = a[my:h - my, mx:w - mx].astype(np.float64)
    b = b[my:h - my, mx:w - mx].astype(np.float64)
    a -= a.mean()
    b -= b.mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


def undistort_ncc(snapshot: pathlib.Path, ideal: pathlib.Path) -> dict[str, float]:
    c = read_calibration(snapshot / "calibration.yaml")
    raw = cv2.imread(str(snapshot / "left_raw.png"), cv2.IMREAD_GRAYSCALE)
    h, w = raw.shape
    if c["distortion_model"] == "equidistant":
        m1, m2 = cv2.fisheye.initUndistortRectifyMap(
            c["camera_matrix"], c["distortion_coefficients"][0, :4], c["R1"], c["P1"], (w, h), cv2.CV_32FC1)
    else:
        m1, m2 = cv2.initUndistortRectifyMap(
            c["camera_matrix"], c["distortion_coefficients"], c["R1"], c["P1"], (w, h), cv2.CV_32FC1)
    undistorted = cv2.remap(raw, m1, m2, cv2.INTER_LINEAR)
    reference = cv2.imread(str(ideal / "left.png"), cv2.IMREAD_GRAYSCALE)
    return {"undistorted": central_ncc(undistorted, reference), "raw": central_ncc(raw, reference)}


def calibrate(shots: pathlib.Path) -> dict:
    configured = read_calibration(shots / "calibration.yaml")
    board = np.zeros((PATTERN[0] * PATTERN[1], 3), np.float32)
    board[:, :2] = np.mgrid[0:PATTERN[0], 0:PATTERN[1]].T.reshape(-1, 2) * SQUARE_M
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    objects, left, right, size = [], [], [], None
    for lp in sorted(shots.glob("left_*.png")):
        found = []
        for p in (lp, lp.with_name(lp.name.replace("left_", "right_"))):
            grey = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            size = grey.shape[::-1]
            ok, corners = cv2.findChessboardCornersSB(grey, PATTERN, flags=cv2.CALIB_CB_ACCURACY)
            if not ok:
                ok, corners = cv2.findChessboardCorners(grey, PATTERN)
                corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), criteria) if ok else None
            found.append(corners if ok else None)
        if all(f is not None for f in found):
            objects.append(board)
            left.append(found[0])
            right.append(found[1])
    if len(objects) < 5:
        raise SystemExit(f"{shots}: the board was found in only {len(objects)} pairs")
    rms, k, d, _, _ = cv2.calibrateCamera(objects, left, size, None, None)
    _, k_r, d_r, _, _ = cv2.calibrateCamera(objects, right, size, None, None)
    stereo = cv2.stereoCalibrate(objects, left, right, k, d, k_r, d_r, size, flags=cv2.CALIB_FIX_INTRINSIC)
    r, t = stereo[5], stereo[6]
    kc, dc = configured["camera_matrix"], configured["distortion_coefficients"].ravel()
    return {
        "pairs": len(objects),
        "rms_px": rms,
        "fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2],
        "k1": float(d.ravel()[0]), "k2": float(d.ravel()[1]),
        "baseline_m": float(np.linalg.norm(t)),
        "rotation_deg": float(np.degrees(np.linalg.norm(cv2.Rodrigues(r)[0]))),
        "configured": {
            "fx": kc[0, 0], "fy": kc[1, 1], "cx": kc[0, 2], "cy": kc[1, 2],
            "k1": float(dc[0]), "k2": float(dc[1]),
            "baseline_m": float(np.linalg.norm(configured["T"])),
            "rotation_deg": float(np.degrees(np.linalg.norm(cv2.Rodrigues(configured["R"])[0]))),
        },
    }


def calibrate_fisheye(shots: pathlib.Path) -> dict:
    """``cv2.fisheye.calibrate`` on the left shots; the recovered and the configured lens as
    their image radius against the ray's angle, compared over the image (pixels)."""
    configured = read_calibration(shots / "calibration.yaml")
    board = np.zeros((1, PATTERN[0] * PATTERN[1], 3), np.float64)
    board[0, :, :2] = np.mgrid[0:PATTERN[0], 0:PATTERN[1]].T.reshape(-1, 2) * SQUARE_M
    objects, corners, size = [], [], None
    for p in sorted(shots.glob("left_*.png")):
        grey = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        size = grey.shape[::-1]
        ok, c = cv2.findChessboardCornersSB(grey, PATTERN, flags=cv2.CALIB_CB_ACCURACY)
        if ok:
            objects.append(board)
            corners.append(c.reshape(1, -1, 2).astype(np.float64))
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    rms, k, d, _, _ = cv2.fisheye.calibrate(objects, corners, size, np.zeros((3, 3)), np.zeros((4, 1)),
                                            flags=flags, criteria=(3, 100, 1e-9))
    kc, dc = configured["camera_matrix"], configured["distortion_coefficients"].ravel()[:4]
    theta = np.linspace(0.0, np.arctan(np.hypot(*size) / 2 / kc[0, 0]), 200)
    radius = lambda c: theta * (1 + c[0] * theta**2 + c[1] * theta**4 + c[2] * theta**6 + c[3] * theta**8)
    return {
        "boards": len(objects), "rms_px": rms, "fx": k[0, 0], "fy": k[1, 1],
        "coefficients": d.ravel().tolist(),
        "lens_difference_px": float(np.abs(kc[0, 0] * (radius(d.ravel()) - radius(dc))).max()),
        "configured": {"fx": kc[0, 0], "fy": kc[1, 1], "coefficients": dc.tolist()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    u = sub.add_parser("undistort_ncc")
    u.add_argument("snapshot", type=pathlib.Path)
    u.add_argument("ideal", type=pathlib.Path)
    for name in ("calibrate", "calibrate_fisheye"):
        sub.add_parser(name).add_argument("shots", type=pathlib.Path)
    args = parser.parse_args()
    commands = {"undistort_ncc": lambda: undistort_ncc(args.snapshot, args.ideal),
                "calibrate": lambda: calibrate(args.shots), "calibrate_fisheye": lambda: calibrate_fisheye(args.shots)}
    result = commands[args.command]()
    print(json.dumps(result, indent=2, default=float))


if __name__ == "__main__":
    main()
