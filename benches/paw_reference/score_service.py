#!/usr/bin/env python3
"""Scores the service's widths against truth.json the same way paw_reference.py scores its own.

Usage:  weldvision stream --model ID --seeds "$(cat DIR/seeds.txt)" DIR > answers.jsonl
        python score_service.py DIR answers.jsonl [--json]

The service reports `px` in the RAW image (between the points where its measuring section meets
the two edge lines), so its pixel truth is the true section imaged with the lens distortion; the
reference's pixel truth is the same section in the undistorted image. Millimetres are compared
with truth.json's width_mm directly for both.
"""

import argparse
import json
import os
import sys

import cv2
import numpy as np

sys.dont_write_bytecode = True  # no __pycache__ beside the benches
from paw_reference import Plane, error_stats, load, true_width_px


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("frames_dir")
    ap.add_argument("answers", help="JSON lines from `weldvision stream`")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    cam, _seeds, names, _blobs, truth = load(a.frames_dir)
    plane = Plane(cam)
    K, dist = plane.K, plane.dist
    meas = []
    with open(a.answers) as f:
        for line in f:
            m = json.loads(line)
            if m.get("type") == "measurement":
                meas.append(m)
    err_px, err_mm, found = [], [], 0
    for m in meas:
        seq = m["seq"]
        if seq >= len(names):
            continue
        t = truth[names[seq]]
        w = m.get("width")
        if not w:
            continue
        found += 1
        err_mm.append(w["mm"] - t["width_mm"])
        raw = np.array(w["edges_px"], float).reshape(-1, 1, 2)
        und = cv2.undistortPoints(raw, K, dist, P=K).reshape(2, 2)
        p1, p2 = plane.to_plane(und[0]), plane.to_plane(und[1])
        err_px.append(w["px"] - true_width_px(plane, t["edges_grid_mm"], p1, p2, True))
    out = {
        "impl": "weldvision-service",
        "frames": min(len(meas), len(names)),
        "found_both": found,
        **error_stats(err_px, err_mm),
    }
    if a.json:
        print(json.dumps(out))
        return
    print(f"service widths, {os.path.basename(os.path.normpath(a.frames_dir))}: "
          f"both edges found {found}/{out['frames']} frames")
    print(f"width error px   mean |e| {out['mae_px']:.3f}  max {out['max_err_px']:.3f}  "
          f"bias {out['bias_px']:+.3f}  (raw image)")
    print(f"width error mm   mean |e| {out['mae_mm']:.4f}  max {out['max_err_mm']:.4f}  "
          f"bias {out['bias_mm']:+.4f}")


if __name__ == "__main__":
    main()
