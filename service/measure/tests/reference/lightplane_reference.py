#!/usr/bin/env python3
"""Builds the light-plane reference for ../shared/data/lightplane-dots (photos we may test on, not ship).

Independent of the service's board method, with OpenCV-Python only:

1. `findCirclesGrid` (symmetric 7×7, default blob detector) on each laser-off photo `boardK.jpg`;
   `calibrateCamera` on the six (the folder's README: RMS 0.075 px, fx ≈ 1140).
2. `solvePnP` (iterative) per pose: the board's plane in the camera frame.
3. The line: the grey laser photo minus the grey laser-off photo, Gaussian-blurred (σ 1.5 px);
   in each column inside the grid's outline grown by 0.75 dot spacing (the board's white, never
   the floor or the cabinet), the brightest row, refined to the centroid of the values above half
   of that peak within ±8 rows; columns whose peak is under 15 grey levels are skipped.
4. `undistortPoints`, `fitLine` (Huber) per pose in the undistorted image; points more than
   1.5 px (at fx) off that line are dropped.
5. Each kept point's ray meets its pose's board plane; one plane by SVD through all points.

Prints and writes the plane in the camera frame (n·x = d, n towards the camera's +x), the camera,
per-pose counts and offsets, and the median angle between the rays and the plane. With an
overlay folder, each pose's kept points and outline are drawn on the laser photo (checked by eye).

Usage: python3 lightplane_reference.py DATA_DIR OUT_JSON [OVERLAY_DIR]
"""
import json
import sys

import cv2
import numpy as np

COLS, ROWS, SPACING = 7, 7, 37.5
MARGIN = 0.75


def main():
    data, out = sys.argv[1], sys.argv[2]
    overlay = sys.argv[3] if len(sys.argv) > 3 else None
    obj = np.array([[c * SPACING, r * SPACING, 0] for r in range(ROWS) for c in range(COLS)], np.float32)
    boards, lasers, centres = [], [], []
    for k in range(6):
        b = cv2.imread(f"{data}/board{k}.jpg")
        l = cv2.imread(f"{data}/laser{k}.jpg")
        ok, c = cv2.findCirclesGrid(cv2.cvtColor(b, cv2.COLOR_BGR2GRAY), (COLS, ROWS), flags=cv2.CALIB_CB_SYMMETRIC_GRID)
        assert ok, f"no grid in board{k}.jpg"
        boards.append(b)
        lasers.append(l)
        centres.append(c)
    size = boards[0].shape[1::-1]
    rms, K, dist, _, _ = cv2.calibrateCamera([obj] * 6, centres, size, None, None)
    print(f"calibration: rms {rms:.3f} px, fx {K[0,0]:.2f} fy {K[1,1]:.2f} cx {K[0,2]:.2f} cy {K[1,2]:.2f}")
    points, owner, per_pose = [], [], []
    m = MARGIN * SPACING
    outline = np.array([[-m, -m, 0], [(COLS - 1) * SPACING + m, -m, 0],
                        [(COLS - 1) * SPACING + m, (ROWS - 1) * SPACING + m, 0], [-m, (ROWS - 1) * SPACING + m, 0]], np.float32)
    for k in range(6):
        ok, rvec, tvec = cv2.solvePnP(obj, centres[k], K, dist)
        R, _ = cv2.Rodrigues(rvec)
        normal = R[:, 2]
        d_board = float(normal @ tvec.ravel())
        poly, _ = cv2.projectPoints(outline, rvec, tvec, K, dist)
        poly = poly.reshape(-1, 2)
        mask = np.zeros(boards[k].shape[:2], np.uint8)
        cv2.fillConvexPoly(mask, poly.astype(np.int32), 255)
        diff = cv2.cvtColor(lasers[k], cv2.COLOR_BGR2GRAY).astype(np.float32) - cv2.cvtColor(boards[k], cv2.COLOR_BGR2GRAY).astype(np.float32)
        diff = cv2.GaussianBlur(diff, (0, 0), 1.5)
        diff[mask == 0] = 0
        px = []
        for x in range(diff.shape[1]):
            col = diff[:, x]
            y = int(np.argmax(col))
            peak = col[y]
            if peak < 15:
                continue
            lo, hi = max(0, y - 8), min(len(col), y + 9)
            w = col[lo:hi] - peak / 2
            w[w < 0] = 0
            if w.sum() <= 0:
                continue
            px.append([x, float((np.arange(lo, hi) * w).sum() / w.sum())])
        px = np.array(px, np.float32).reshape(-1, 1, 2)
        und = cv2.undistortPoints(px, K, dist).reshape(-1, 2)
        vx, vy, x0, y0 = cv2.fitLine(und, cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
        off = np.abs((und[:, 0] - x0) * vy - (und[:, 1] - y0) * vx) * K[0, 0]
        keep = off < 1.5
        rays = np.c_[und[keep], np.ones(keep.sum())]
        pts = rays * (d_board / (rays @ normal))[:, None]
        points.append(pts)
        owner += [k] * len(pts)
        per_pose.append({"file": f"laser{k}.jpg", "columns": int(len(px)), "kept": int(keep.sum())})
        if overlay:
            img = lasers[k].copy()
            cv2.polylines(img, [poly.astype(np.int32)], True, (255, 0, 0), 2)
            for (u, v) in px.reshape(-1, 2)[keep]:
                cv2.circle(img, (int(round(u)), int(round(v))), 1, (0, 255, 0), -1)
            cv2.imwrite(f"{overlay}/reference_laser{k}.png", cv2.resize(img, (960, 540)))
    allp = np.vstack(points)
    c = allp.mean(0)
    _, s, vt = np.linalg.svd(allp - c)
    n = vt[2]
    if n[0] < 0:
        n = -n
    d = float(n @ c)
    owner = np.array(owner)
    res = allp @ n - d
    for k, p in enumerate(per_pose):
        p["offset_mm"] = float(res[owner == k].mean())
        p["rms_mm"] = float(np.sqrt((res[owner == k] ** 2).mean()))
    rays = allp / np.linalg.norm(allp, axis=1)[:, None]
    angle = float(np.degrees(np.median(np.arcsin(np.abs(rays @ n)))))
    result = {
        "n_c": n.tolist(), "d_c_mm": d, "rms_mm": float(np.sqrt((res ** 2).mean())), "points": int(len(allp)),
        "ray_plane_angle_deg": angle, "K": K.tolist(), "dist": dist.ravel().tolist(), "calibration_rms_px": rms,
        "per_pose": per_pose,
    }
    print(json.dumps(result, indent=1))
    with open(out, "w") as f:
        json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
