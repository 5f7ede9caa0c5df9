#!/usr/bin/env python3
"""Times a plain OpenCV-Python chessboard calibration of a directory of images.

Owns only this reference timing; it is what a typical OpenCV-Python user writes
(imread grey, findChessboardCorners + cornerSubPix or findChessboardCornersSB,
calibrateCamera), so benches/compare_calibration.sh can set weldvision beside it.
Prints one JSON line: seconds (best of --runs, wall clock), views used, rms, fx, fy.
Needs: pip install opencv-python-headless numpy
"""

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

EXTENSIONS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


def calibrate(paths, cols, rows, square, use_sb):
    """One full run: detect in every image, then calibrate. Returns the result dict."""
    pattern_size = (cols, rows)
    objp = np.zeros((cols * rows, 3), np.float32)
    objp[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)

    object_points, image_points = [], []
    size = None
    for path in paths:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            continue
        if size is None:
            size = gray.shape[::-1]
        elif gray.shape[::-1] != size:
            continue  # a different size than the first image: skip it
        if use_sb:
            found, corners = cv2.findChessboardCornersSB(gray, pattern_size, cv2.CALIB_CB_NORMALIZE_IMAGE)
        else:
            found, corners = cv2.findChessboardCorners(
                gray, pattern_size, cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
            )
            if found:
                corners = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria)
        if not found:
            continue
        object_points.append(objp)
        image_points.append(corners)

    if len(image_points) < 3:
        raise SystemExit(f"pattern found in only {len(image_points)} images: cannot calibrate")
    rms, k, dist, _rvecs, _tvecs = cv2.calibrateCamera(object_points, image_points, size, None, None)
    return {
        "views": len(paths),
        "views_used": len(image_points),
        "rms": float(rms),
        "fx": float(k[0, 0]),
        "fy": float(k[1, 1]),
        "cx": float(k[0, 2]),
        "cy": float(k[1, 2]),
        "dist": [float(d) for d in dist.ravel()],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("directory", type=Path, help="folder of images (png, jpg, ...)")
    ap.add_argument("--cols", type=int, default=9, help="inner corners along a row (default 9)")
    ap.add_argument("--rows", type=int, default=6, help="inner corners along a column (default 6)")
    ap.add_argument("--square", type=float, default=1.0, help="square size in any unit (default 1)")
    ap.add_argument("--sb", action="store_true", help="use findChessboardCornersSB instead of the classic detector")
    ap.add_argument("--runs", type=int, default=3, help="timed runs; the best is reported (default 3)")
    ap.add_argument("--label", default="", help="a name for this case in the JSON line")
    args = ap.parse_args()

    paths = sorted(p for p in args.directory.iterdir() if p.suffix.lower() in EXTENSIONS)
    if not paths:
        raise SystemExit(f"no images in {args.directory}")

    best, result = float("inf"), None
    for _ in range(max(1, args.runs)):
        start = time.perf_counter()
        result = calibrate(paths, args.cols, args.rows, args.square, args.sb)
        best = min(best, time.perf_counter() - start)

    line = {
        "label": args.label or args.directory.name,
        "detector": "sb" if args.sb else "classic",
        "opencv": cv2.__version__,
        "threads": cv2.getNumThreads(),
        "seconds": round(best, 4),
        "runs": max(1, args.runs),
        **result,
    }
    print(json.dumps(line))
    return 0


if __name__ == "__main__":
    sys.exit(main())
