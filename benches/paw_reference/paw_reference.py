#!/usr/bin/env python3
"""The PAW paper's bead-width routine in OpenCV-Python, frame by frame: the reference the service is compared with.

Font comas et al., "A Passive Imaging System for Geometry Measurement for the Plasma Arc Welding
Process", IEEE TIE 64(9), 2017, section IV-C ("Width Tracking"), steps 1-9, written the way a
competent engineer would write it for one camera stream in one Python process:

  1  undistort the frame (maps computed once, cv2.remap per frame)
  2  two windows, one on each of the user's two clicks (seeds.txt); in later frames each is
     centred where its edge's last line crosses the section through the two clicks
  3  mean-shift filter in each window (cv2.pyrMeanShiftFiltering)
  4  Canny
  5  Otsu over the window's gradient magnitudes: Canny pixels below the split (weak edges) go
  6  standard Hough transform (votes = reliability), angles near the edge's last orientation
  7  line selection: (a) the few most-voted lines, (b) the one whose midpoint is nearest the
     previous landmark if within a threshold, (c) otherwise the one furthest into the bead
  8  landmark = the chosen segment's midpoint
  9  width: pixels between the two landmarks (undistorted image), and mm on the work plane by
     the pixel ray / plane intersection of eqs. 16-22 with the camera's pose

Usage:  python paw_reference.py FRAMES_DIR [--repeat N] [--json] [--threads N] [--filter F]

FRAMES_DIR is what `weldvision synth bead OUTDIR` writes: frame*.jpg, camera.json (K, dist,
image_size, pose), seeds.txt (u1,v1,u2,v2 in raw pixels), truth.json (optional: scores accuracy).
All frame files are read into memory as bytes before anything is timed.
"""

import argparse
import json
import os
import sys
import time

import cv2
import numpy as np

# --- Parameters (the paper gives none; these match the service's coarse stage, see README) ---
WINDOW = 128  # side of each square window, pixels (the service's coarse window)
MS_SP, MS_SR = 4, 16  # mean shift: spatial and colour radius (the service's MeanShift variant)
MS_TERM = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 5, 1.0)
CANNY_LO, CANNY_HI = 20, 45  # on the L2 magnitude of 3x3 Sobel derivatives
HOUGH_RHO, HOUGH_THETA = 1.0, np.deg2rad(0.5)
HOUGH_TOL_DEG = 10.0  # Hough angles searched either side of the edge's last orientation
RELIABLE = 5  # rule a: at most this many of the most-voted distinct lines...
MIN_VOTE_SHARE = 0.5  # ...each with at least this share of the best line's votes
SAME_DEG, SAME_PX = 10.0, 4.0  # Hough lines this close (angle, offset at window centre) are one
GATE_PX = 10.0  # rule b's threshold on the midpoint's offset from the last landmark
ON_LINE_PX = 1.5  # edge pixels this close to a Hough line make its segment


def load(frames_dir):
    """Camera, seeds, frame names and their bytes (read once, up front), truth if present."""
    with open(os.path.join(frames_dir, "camera.json")) as f:
        cam = json.load(f)
    with open(os.path.join(frames_dir, "seeds.txt")) as f:
        s = [float(x) for x in f.read().replace(",", " ").split()]
    if len(s) != 4:
        sys.exit("seeds.txt must hold u1,v1,u2,v2")
    names = sorted(
        n for n in os.listdir(frames_dir)
        if n.startswith("frame") and n.lower().endswith((".jpg", ".jpeg", ".png"))
    )
    if not names:
        sys.exit(f"no frame*.jpg in {frames_dir}")
    blobs = []
    for n in names:
        with open(os.path.join(frames_dir, n), "rb") as f:
            blobs.append(np.frombuffer(f.read(), np.uint8))
    truth = None
    tp = os.path.join(frames_dir, "truth.json")
    if os.path.exists(tp):
        with open(tp) as f:
            truth = {t["file"]: t for t in json.load(f)}
    return cam, np.array(s, float).reshape(2, 2), names, blobs, truth


class Plane:
    """The work surface z = 0 of the grid (world) frame seen by a camera with pose R_cw, t_cw."""

    def __init__(self, cam):
        self.K = np.array(cam["K"], float)
        self.dist = np.array(cam["dist"], float)
        pose = cam.get("pose")
        self.R = np.array(pose["R_cw"], float) if pose else None
        self.t = np.array(pose["t_cw"], float) if pose else None
        self.Kinv = np.linalg.inv(self.K)

    def to_plane(self, uv):
        """Eqs. 16-22: the ray of an undistorted pixel r = r0 + lambda*m, with r0 the camera
        centre and m = R^T K^-1 [u v 1]^T in world coordinates, met with the plane n.r = d
        (n = z axis, d = 0): lambda = (d - r0.n) / (m.n)."""
        r0 = -self.R.T @ self.t
        m = self.R.T @ (self.Kinv @ np.array([uv[0], uv[1], 1.0]))
        lam = (0.0 - r0[2]) / m[2]
        return (r0 + lam * m)[:2]

    def to_pixel(self, xy, distorted):
        """A plane point's pixel in the raw (distorted) or the undistorted image."""
        rv, _ = cv2.Rodrigues(self.R)
        p, _ = cv2.projectPoints(
            np.array([[xy[0], xy[1], 0.0]]), rv, self.t, self.K,
            self.dist if distorted else None,
        )
        return p.reshape(2)


def true_width_px(plane, edges_grid_mm, p1, p2, distorted):
    """The true width in pixels where a measurement was made: the section across the true bead
    through the middle of the measured points p1, p2 (plane, mm), met with both true edge lines,
    and those two plane points imaged (raw or undistorted)."""
    (a0, a1), (b0, b1) = np.array(edges_grid_mm, float)
    d = (a1 - a0) / np.linalg.norm(a1 - a0)
    mid = (np.asarray(p1) + np.asarray(p2)) / 2.0
    ta = a0 + d * np.dot(mid - a0, d)  # foot of the section on edge a
    tb = b0 + d * np.dot(ta - b0, d)  # and on edge b (parallel), same section
    return float(np.linalg.norm(plane.to_pixel(tb, distorted) - plane.to_pixel(ta, distorted)))


# --------------------------------------------------------------------------------------------
# The routine


def smooth(roi, how):
    """Step 3. pyrMeanShiftFiltering wants 8-bit 3-channel pixels: the grey window is copied to
    BGR and back (what the service's MeanShift variant does too)."""
    if how == "meanshift":
        bgr = cv2.cvtColor(roi, cv2.COLOR_GRAY2BGR)
        ms = cv2.pyrMeanShiftFiltering(bgr, MS_SP, MS_SR, maxLevel=0, termcrit=MS_TERM)
        return cv2.cvtColor(ms, cv2.COLOR_BGR2GRAY)
    if how == "bilateral":  # not the paper: the service's cheap replacement, for comparison
        return cv2.bilateralFilter(cv2.medianBlur(roi, 3), 5, 25.0, 2.0)
    return roi


def theta_ranges(theta_c, tol):
    """OpenCV's Hough angle lives in [0, pi): a range across 0 or pi is split in two."""
    lo, hi = theta_c - tol, theta_c + tol
    out = [(max(lo, 0.0), min(hi, np.pi))]
    if lo < 0.0:
        out.append((lo + np.pi, np.pi))
    if hi > np.pi:
        out.append((0.0, hi - np.pi))
    return [(a, b) for a, b in out if b - a > 1e-6]


def find_edge(und, prior, inward, how):
    """Steps 2-8 in the window around `prior` (undistorted pixels): the chosen segment's
    midpoint and the unit normal of its line pointing into the bead, or None."""
    h, w = und.shape
    half = WINDOW // 2
    cx, cy = int(round(prior[0])), int(round(prior[1]))
    x0, y0 = max(cx - half, 0), max(cy - half, 0)
    x1, y1 = min(cx + half, w), min(cy + half, h)
    if x1 - x0 < 24 or y1 - y0 < 24:
        return None
    roi = und[y0:y1, x0:x1]
    sm = smooth(roi, how)  # 3
    dx = cv2.Sobel(sm, cv2.CV_16S, 1, 0, ksize=3)
    dy = cv2.Sobel(sm, cv2.CV_16S, 0, 1, ksize=3)
    canny = cv2.Canny(dx, dy, CANNY_LO, CANNY_HI, L2gradient=True)  # 4
    # 5: Otsu over the window's gradient magnitudes splits edge pixels from flat ones; the Canny
    # pixels below the split are the weak edges. (Otsu over the Canny pixels alone would cut a
    # window holding nothing but the bead edge in half.)
    mag = cv2.magnitude(dx.astype(np.float32), dy.astype(np.float32))
    top = float(mag.max())
    if top <= 0.0:
        return None
    m8 = cv2.convertScaleAbs(mag, alpha=255.0 / top)
    t, _ = cv2.threshold(m8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    strong = np.where(m8 > t, canny, 0).astype(np.uint8)
    ys, xs = np.nonzero(strong)
    if len(xs) < 16:
        return None
    # 6: the edge's normal angle, as Hough's theta, +- the tolerance.
    theta_c = float(np.arctan2(inward[1], inward[0]) % np.pi)
    lines = []
    for a, b in theta_ranges(theta_c, np.deg2rad(HOUGH_TOL_DEG)):
        r = cv2.HoughLinesWithAccumulator(
            strong, HOUGH_RHO, HOUGH_THETA, max(8, min(x1 - x0, y1 - y0) // 5),
            min_theta=a, max_theta=b,
        )
        if r is not None:
            lines.extend(r.reshape(-1, 3).tolist())
    lines.sort(key=lambda l: -l[2])
    # 7a: the most-voted distinct lines, none with fewer than half the best one's votes. A
    # line a few degrees off through the same edge pixels is the same edge: lines closer than
    # SAME_DEG and SAME_PX at the window centre count once (the stronger).
    px, py = xs.astype(np.float64), ys.astype(np.float64)
    wc = ((x1 - x0) / 2.0, (y1 - y0) / 2.0)
    kept, cands = [], []
    for rho, theta, votes in lines:
        if votes < MIN_VOTE_SHARE * lines[0][2]:
            break
        off = rho - (wc[0] * np.cos(theta) + wc[1] * np.sin(theta))  # signed, normal (c, s)
        dup = False
        for ko, kt in kept:
            dt = abs(kt - theta)
            do = abs(ko - off) if dt <= np.pi / 2 else abs(ko + off)
            if min(dt, np.pi - dt) < np.deg2rad(SAME_DEG) and do < SAME_PX:
                dup = True
                break
        if dup:
            continue
        kept.append((off, theta))
        c, s = np.cos(theta), np.sin(theta)
        on = np.abs(px * c + py * s - rho) <= ON_LINE_PX
        if on.sum() < 2:
            continue
        along = -px[on] * s + py[on] * c
        mid_along = (along.min() + along.max()) / 2.0
        # 8: the segment's midpoint, back in frame pixels.
        mid = np.array([x0 + c * rho - s * mid_along, y0 + s * rho + c * mid_along])
        n = np.array([c, s])
        if np.dot(n, inward) < 0:
            n = -n
        cands.append((mid, n))
        if len(cands) >= RELIABLE:
            break
    if not cands:
        return None
    # 7b: nearest the previous landmark (offset across the edge), if within the threshold...
    off = [float(np.dot(m - prior, inward)) for m, _ in cands]
    i = int(np.argmin(np.abs(off)))
    if abs(off[i]) > GATE_PX:
        # 7c: ...otherwise the one furthest inside the bead.
        i = int(np.argmax(off))
    return cands[i]


class PawTracker:
    """The two edges carried from frame to frame. The paper's step 2 puts both points on the
    first click's row (its bead ran down the image): the measuring section is fixed by the
    clicks, and each window follows its edge across the bead along that section (the paper's
    second assumption: the edges move little between frames). Each window is centred where its
    edge's last line crosses the section, so it cannot wander along the bead."""

    def __init__(self, seeds_und, landmark="midpoint"):
        self.o = seeds_und[0].copy()
        u = seeds_und[1] - seeds_und[0]
        self.u = u / np.linalg.norm(u)  # the section: o + t*u
        self.line = [(seeds_und[0].copy(), self.u.copy()), (seeds_und[1].copy(), -self.u)]
        self.landmark = landmark

    def on_section(self, q, n):
        """Where the line through q with normal n crosses the section (q if parallel)."""
        den = float(np.dot(n, self.u))
        if abs(den) < 1e-6:
            return q
        return self.o + self.u * (float(np.dot(n, q - self.o)) / den)

    def measure(self, und, how):
        found = []
        for i in range(2):
            q, n = self.line[i]
            f = find_edge(und, self.on_section(q, n), n, how)
            if f is not None:  # an edge not found keeps its last line for the next frame
                self.line[i] = f
            found.append(f)
        if found[0] is None or found[1] is None:
            return None
        if self.landmark == "section":  # not the paper: the chosen lines' crossings
            return tuple(self.on_section(*f) for f in found)
        return found[0][0], found[1][0]  # step 8: the segments' midpoints


# --------------------------------------------------------------------------------------------


def error_stats(err_px, err_mm):
    """Mean and largest absolute width error, and the bias, in px and mm (both scripts report these)."""
    ep, em = np.abs(err_px), np.abs(err_mm)
    return {
        "mae_px": float(ep.mean()),
        "max_err_px": float(ep.max()),
        "bias_px": float(np.mean(err_px)),
        "mae_mm": float(em.mean()),
        "max_err_mm": float(em.max()),
        "bias_mm": float(np.mean(err_mm)),
    }


def percentile(sorted_ms, q):
    if not sorted_ms:
        return float("nan")
    k = min(len(sorted_ms) - 1, max(0, int(np.ceil(q / 100.0 * len(sorted_ms))) - 1))
    return sorted_ms[k]


def run(frames_dir, repeat, how, threads, landmark="midpoint"):
    cv2.setNumThreads(threads)
    cam, seeds, names, blobs, truth = load(frames_dir)
    K = np.array(cam["K"], float)
    dist = np.array(cam["dist"], float)
    W, H = int(cam["image_size"]["width"]), int(cam["image_size"]["height"])
    # Step 1, done the efficient way: the undistortion maps are computed once (newCameraMatrix =
    # K keeps the pixel scale, so pixel widths stay comparable) as 16-bit fixed-point maps, the
    # fastest form for cv2.remap; per frame there is only the remap. (cv2.undistort per frame
    # would recompute the maps every call.)
    map1, map2 = cv2.initUndistortRectifyMap(K, dist, None, K, (W, H), cv2.CV_16SC2)
    # The clicks were made on the raw frame; the windows live in the undistorted one.
    seeds_und = cv2.undistortPoints(seeds.reshape(-1, 1, 2), K, dist, P=K).reshape(2, 2)
    plane = Plane(cam) if cam.get("pose") else None

    per_frame, dec_ms, und_ms, win_ms = [], [], [], []
    results = []
    t_start = time.perf_counter()
    for rep in range(repeat):
        tracker = PawTracker(seeds_und, landmark)  # each pass starts again from the clicks
        for name, blob in zip(names, blobs):
            t0 = time.perf_counter()
            gray = cv2.imdecode(blob, cv2.IMREAD_GRAYSCALE)
            t1 = time.perf_counter()
            und = cv2.remap(gray, map1, map2, cv2.INTER_LINEAR)
            t2 = time.perf_counter()
            lm = tracker.measure(und, how)
            width_px = width_mm = None
            pl = None
            if lm is not None:
                width_px = float(np.linalg.norm(lm[1] - lm[0]))
                if plane is not None:  # step 9
                    pl = (plane.to_plane(lm[0]), plane.to_plane(lm[1]))
                    width_mm = float(np.linalg.norm(pl[1] - pl[0]))
            t3 = time.perf_counter()
            per_frame.append((t3 - t0) * 1e3)
            dec_ms.append((t1 - t0) * 1e3)
            und_ms.append((t2 - t1) * 1e3)
            win_ms.append((t3 - t2) * 1e3)
            if rep == 0:
                results.append((name, width_px, width_mm, pl))
    wall = time.perf_counter() - t_start

    n = len(per_frame)
    lat = sorted(per_frame)
    out = {
        "impl": "python-opencv-paw",
        "opencv": cv2.__version__,
        "numpy": np.__version__,
        "threads": threads,
        "filter": how,
        "landmark": landmark,
        "frames": n,
        "distinct_frames": len(names),
        "fps": n / wall,
        "p50_ms": percentile(lat, 50),
        "p95_ms": percentile(lat, 95),
        "p99_ms": percentile(lat, 99),
        "max_ms": lat[-1],
        "mean_ms": float(np.mean(per_frame)),
        "decode_ms": float(np.mean(dec_ms)),
        "undistort_ms": float(np.mean(und_ms)),
        "windows_ms": float(np.mean(win_ms)),
        "routine_ms": float(np.mean(und_ms) + np.mean(win_ms)),
        "found_both": sum(1 for r in results if r[1] is not None),
    }
    if truth is not None and plane is not None:
        err_px, err_mm = [], []
        for name, wpx, wmm, pl in results:
            t = truth.get(name)
            if t is None or wpx is None:
                continue
            err_mm.append(wmm - t["width_mm"])
            err_px.append(wpx - true_width_px(plane, t["edges_grid_mm"], pl[0], pl[1], False))
        if err_px:
            out.update({"scored": len(err_px), **error_stats(err_px, err_mm)})
    return out, results


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("frames_dir")
    ap.add_argument("--repeat", type=int, default=1, help="passes over the frames (timing)")
    ap.add_argument("--json", action="store_true", help="print one JSON line")
    ap.add_argument("--threads", type=int, default=1,
                    help="cv2.setNumThreads (default 1: one process per stream)")
    ap.add_argument("--filter", choices=["meanshift", "bilateral", "none"], default="meanshift",
                    help="step 3 (default: the paper's mean shift)")
    ap.add_argument("--landmark", choices=["midpoint", "section"], default="midpoint",
                    help="step 8: the segment's midpoint (paper) or where the line crosses the "
                         "clicks' section (not the paper)")
    ap.add_argument("--per-frame", metavar="CSV", help="write each frame's widths to CSV")
    a = ap.parse_args()
    out, results = run(a.frames_dir, max(1, a.repeat), a.filter, a.threads, a.landmark)
    if a.per_frame:
        with open(a.per_frame, "w") as f:
            f.write("file,width_px,width_mm\n")
            for name, wpx, wmm, _ in results:
                f.write(f"{name},{'' if wpx is None else f'{wpx:.3f}'},"
                        f"{'' if wmm is None else f'{wmm:.4f}'}\n")
    if a.json:
        print(json.dumps(out))
        return
    o = out
    print(f"PAW reference (OpenCV {o['opencv']}, numpy {o['numpy']}, "
          f"{o['threads']} OpenCV thread(s), step 3 = {o['filter']}, "
          f"step 8 = {o['landmark']})")
    print(f"frames           {o['frames']} ({o['distinct_frames']} distinct)")
    print(f"frames/s         {o['fps']:.1f}")
    print(f"latency ms       p50 {o['p50_ms']:.2f}  p95 {o['p95_ms']:.2f}  "
          f"p99 {o['p99_ms']:.2f}  max {o['max_ms']:.2f}  (decode + undistort + routine)")
    print(f"per frame ms     decode {o['decode_ms']:.2f}  undistort {o['undistort_ms']:.2f}  "
          f"windows {o['windows_ms']:.2f}  (routine {o['routine_ms']:.2f})")
    print(f"both edges found {o['found_both']}/{o['distinct_frames']} frames")
    if "mae_px" in o:
        print(f"width error px   mean |e| {o['mae_px']:.3f}  max {o['max_err_px']:.3f}  "
              f"bias {o['bias_px']:+.3f}  (undistorted image, {o['scored']} frames)")
        print(f"width error mm   mean |e| {o['mae_mm']:.4f}  max {o['max_err_mm']:.4f}  "
              f"bias {o['bias_mm']:+.4f}")


if __name__ == "__main__":
    main()
