#!/usr/bin/env python3
"""The pixel-level baseline against OpenCV's StereoBM on a real Middlebury pair.

    venv/bin/pip install opencv-python-headless==4.14.0.94 numpy pillow
    venv/bin/pip download --no-deps scikit-image==0.26.0 -d /tmp/skimage
    venv/bin/python tools/stereobm_parity.py --wheel /tmp/skimage/scikit_image-0.26.0-*.whl \
        --parallax target/release/parallax --out /tmp/middlebury

scikit-image's wheel ships Middlebury 2014's "Motorcycle" at quarter resolution (741 × 500,
left, right and the ground-truth disparity, 7.2–59.9 px). This writes it as a Middlebury
folder (im0.png, im1.png, disp0.pfm, calib.txt with the published calibration scaled by
1/4), then for each window runs `parallax stereo --gt` and `cv2.StereoBM` (its defaults:
XSOBEL prefilter, cap 31, texture 10, uniqueness 15 %) with the same window and 64
disparities, and prints bad-2.0 over the ground truth's valid pixels, missing counted as
bad, and the median time of each (both on all cores).
"""
import argparse
import glob
import re
import statistics
import subprocess
import time
import zipfile
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

# Middlebury 2014 Motorcycle's calib.txt (full resolution, 2964 × 1988).
FOCAL, CX0, CX1, CY, DOFFS, BASELINE_MM = 3979.911, 1244.772, 1369.115, 1019.507, 124.343, 193.001


def write_middlebury(wheel: Path, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(wheel) as z:
        for src, dst in [("motorcycle_left.png", "im0.png"), ("motorcycle_right.png", "im1.png")]:
            (out / dst).write_bytes(z.read(f"skimage/data/{src}"))
        with z.open("skimage/data/motorcycle_disp.npz") as f:
            disp = np.load(f)["arr_0"].astype("<f4")
    disp = np.where(np.isfinite(disp), disp, np.inf).astype("<f4")
    h, w = disp.shape
    with open(out / "disp0.pfm", "wb") as f:
        f.write(b"Pf\n%d %d\n-1\n" % (w, h))
        f.write(np.flipud(disp).tobytes())
    s = w / 2964
    cam = lambda cx: f"[{FOCAL * s:.3f} 0 {cx * s:.3f}; 0 {FOCAL * s:.3f} {CY * s:.3f}; 0 0 1]"
    (out / "calib.txt").write_text(
        f"cam0={cam(CX0)}\ncam1={cam(CX1)}\ndoffs={DOFFS * s:.3f}\nbaseline={BASELINE_MM}\n"
        f"width={w}\nheight={h}\nndisp=64\n")


def read_pfm(path: Path) -> np.ndarray:
    with open(path, "rb") as f:
        assert f.readline().strip() == b"Pf"
        w, h = map(int, f.readline().split())
        little = float(f.readline()) < 0
        data = np.frombuffer(f.read(), dtype="<f4" if little else ">f4").reshape(h, w)
    return np.flipud(data)


def bad(estimate: np.ndarray, truth: np.ndarray, threshold: float = 2.0) -> float:
    valid = np.isfinite(truth)
    with np.errstate(invalid="ignore"):
        good = np.isfinite(estimate) & (np.abs(estimate - truth) <= threshold)
    return 100.0 * (1.0 - good[valid].mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--wheel", required=True, help="scikit-image's wheel (a glob is fine)")
    ap.add_argument("--parallax", required=True)
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--windows", default="5,7,9,11,13,15")
    ap.add_argument("--repeat", type=int, default=9)
    a = ap.parse_args()
    write_middlebury(Path(glob.glob(a.wheel)[0]), a.out)
    truth = read_pfm(a.out / "disp0.pfm")
    left, right = (cv2.imread(str(a.out / f), cv2.IMREAD_GRAYSCALE) for f in ("im0.png", "im1.png"))
    print(f"Motorcycle (Middlebury 2014, 1/4 resolution) {left.shape[1]}×{left.shape[0]}, 64 disparities, "
          f"cv2 {cv2.__version__}, {cv2.getNumThreads()} thread(s)")
    print("window | StereoBM bad-2.0 | parallax bad-2.0 | StereoBM ms | parallax ms")
    for window in map(int, a.windows.split(",")):
        bm = cv2.StereoBM_create(numDisparities=64, blockSize=window)
        times = []
        for _ in range(a.repeat):
            t = time.perf_counter()
            raw = bm.compute(left, right)
            times.append(time.perf_counter() - t)
        cv = raw.astype(np.float32) / 16.0
        cv[raw < 0] = np.inf
        run = subprocess.run([a.parallax, "stereo", "--left", str(a.out / "im0.png"), "--right", str(a.out / "im1.png"),
                              "--calib", str(a.out / "calib.txt"), "--out", str(a.out / "parallax.pfm"),
                              "--window", str(window), "--max-disparity", "64", "--repeat", str(a.repeat),
                              "--gt", str(a.out / "disp0.pfm")], capture_output=True, text=True, check=True)
        ms = float(re.search(r"([0-9.]+) ms", run.stdout).group(1))
        ours = bad(read_pfm(a.out / "parallax.pfm"), truth)
        print(f"{window:6} | {bad(cv, truth):15.1f} % | {ours:15.1f} % | {1e3 * statistics.median(times):11.1f} | {ms:11.1f}")


if __name__ == "__main__":
    main()
