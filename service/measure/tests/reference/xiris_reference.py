#!/usr/bin/env python3
"""Builds the width reference for ../shared/data/weld-bead-xiris (frames we may test on, not ship).

Independent of the service's tracker: for every 6th frame, at five columns right of the pool
(x = 470 … 590, where the bead runs out of the pool as a dark band), the grey profile down the
column (mean of 5 columns, 3-tap smoothed) is read; the upper bead edge is the steepest fall
of grey in y 100-140 and the lower edge the steepest rise in y 138-175, each to sub-pixel by
a parabola through the derivative peak. The band is horizontal to within a degree here, so its
width is the vertical distance. A second definition of the same edges, the half-level crossing,
is written beside it (`half_*`): where the grey crosses halfway between the levels 5-7 px outside
and 5-7 px inside the steepest point. On a sharp edge the two agree; where an edge falls as a
ramp several px long (the bead's top near the pool) the steepest point can sit at either end
of the ramp, and the two differ by 1-3 px: that spread is the reference's own uncertainty, and
the tests score the tracker against the two definitions' mean. Each frame's marks are drawn on
an enlarged crop (out/xiris_reference/frameNNN.png; steepest red/orange, half-level short
white ticks) and were checked by eye; a column whose marks did not sit on the band's visible
edges is listed in REJECT below with the reason.

Usage: python3 xiris_reference.py DATA_DIR OUT_JSON [OVERLAY_DIR]
"""
import json
import sys

import cv2
import numpy as np

COLUMNS = [470, 500, 530, 560, 590]
FRAMES = list(range(0, 150, 6))
# (frame, column): why the column is left out, after looking at the overlay.
REJECT = {}


def edge(deriv, lo, hi, sign):
    seg = sign * deriv[lo:hi]
    j = int(np.argmax(seg))
    if j == 0 or j == len(seg) - 1:
        return None, float(seg[j])
    a, b, c = seg[j - 1], seg[j], seg[j + 1]
    den = a - 2 * b + c
    d = 0.5 * (a - c) / den if den < -1e-9 else 0.0
    return lo + j + float(np.clip(d, -0.5, 0.5)), float(b)


def half_level(col, at, sign):
    """The sub-pixel row nearest `at` where the grey crosses halfway between the levels 5-7 px
    before and 5-7 px after it (`sign` -1: the grey falls going down, +1: it rises)."""
    a = float(col[at - 7:at - 4].mean())
    b = float(col[at + 5:at + 8].mean())
    if sign * (b - a) <= 0:
        return None
    level = 0.5 * (a + b)
    best = None
    for y in range(at - 5, at + 5):
        g0, g1 = col[y] - level, col[y + 1] - level
        if g0 == g1 or g0 * g1 > 0:
            continue
        c = y + g0 / (g0 - g1)
        if best is None or abs(c - at) < abs(best - at):
            best = c
    return best


def main():
    data, out = sys.argv[1], sys.argv[2]
    overlay = sys.argv[3] if len(sys.argv) > 3 else None
    ref = {"method": __doc__.strip().splitlines()[2].strip(), "frames": []}
    for k in FRAMES:
        img = cv2.imread(f"{data}/frame{k:03d}.jpg", cv2.IMREAD_GRAYSCALE).astype(np.float64)
        marks = []
        for x in COLUMNS:
            if (k, x) in REJECT:
                continue
            col = img[:, x - 2:x + 3].mean(axis=1)
            col = np.convolve(col, [0.25, 0.5, 0.25], mode="same")
            deriv = np.zeros_like(col)
            deriv[1:-1] = 0.5 * (col[2:] - col[:-2])
            top, s_top = edge(deriv, 100, 140, -1.0)
            bottom, s_bottom = edge(deriv, 138, 175, 1.0)
            if top is None or bottom is None or min(s_top, s_bottom) < 3.0:
                continue
            half_top = half_level(col, int(round(top)), -1.0)
            half_bottom = half_level(col, int(round(bottom)), 1.0)
            if half_top is None or half_bottom is None:
                continue
            marks.append({"x": x, "top": round(top, 2), "bottom": round(bottom, 2),
                          "width_px": round(bottom - top, 2),
                          "half_top": round(half_top, 2), "half_bottom": round(half_bottom, 2),
                          "half_width_px": round(half_bottom - half_top, 2)})
        ref["frames"].append({"frame": k, "columns": marks})
        if overlay:
            crop = cv2.cvtColor(img[80:200, 380:640].astype(np.uint8), cv2.COLOR_GRAY2BGR)
            crop = cv2.resize(crop, None, fx=3, fy=3, interpolation=cv2.INTER_NEAREST)
            for m in marks:
                for y, colour in ((m["top"], (0, 0, 255)), (m["bottom"], (255, 128, 0))):
                    p = (int((m["x"] - 380) * 3), int((y - 80) * 3))
                    cv2.line(crop, (p[0] - 6, p[1]), (p[0] + 6, p[1]), colour, 1)
                for y in (m["half_top"], m["half_bottom"]):
                    p = (int((m["x"] - 380) * 3), int((y - 80) * 3))
                    cv2.line(crop, (p[0] + 8, p[1]), (p[0] + 12, p[1]), (255, 255, 255), 1)
            cv2.imwrite(f"{overlay}/frame{k:03d}.png", crop)
    with open(out, "w") as f:
        json.dump(ref, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
