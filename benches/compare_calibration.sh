#!/usr/bin/env bash
# Calibration speed, weldvision against OpenCV-Python on the very same images, in one run:
# the criterion bench (service/measure/benches/calibration.rs) dumps its 15 synthetic PNGs, then
# benches/opencv_calibrate.py times the classic and SB detectors on those and on the udacity
# photos, and a table sets the figures side by side. Owns only this comparison.
#
# Usage: benches/compare_calibration.sh   (about 1-2 minutes on a quiet 2-core machine with a warm
# target dir; PYTHON=/path/to/python picks another OpenCV-Python, e.g. one matching the linked OpenCV)
# Timings are wall clock and need a quiet machine: the load average is printed before and after.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DATA="$ROOT/service/testkit/data/chessboard-udacity"
PY="${PYTHON:-python3}"

# The project's shared, warm target directory when it exists (a cold release build takes ~10 min).
if [[ -z "${CARGO_TARGET_DIR:-}" && -d /var/cache/weldvision/target ]]; then
  export CARGO_TARGET_DIR=/var/cache/weldvision/target
fi

[[ -d "$DATA" ]] || { echo "no udacity photos at $DATA" >&2; exit 1; }
if ! "$PY" -c 'import cv2, numpy' 2>/dev/null; then
  echo "installing opencv-python-headless and numpy for $PY" >&2
  "$PY" -m pip install --quiet opencv-python-headless numpy
fi

WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
SYNTH="$WORK/synthetic"

TARGET="$(cargo metadata --format-version 1 --no-deps --manifest-path "$ROOT/Cargo.toml" \
  | "$PY" -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"
CRIT="$TARGET/criterion/calibrate"
LOAD_BEFORE="$(cut -d' ' -f1-3 /proc/loadavg)"

echo "== building the bench (target dir $TARGET)"
cargo bench -p weldvision-measure --bench calibration --no-run --manifest-path "$ROOT/Cargo.toml"

echo "== weldvision: criterion bench"
rm -rf "$CRIT"/*/new
WV_BENCH_DUMP="$SYNTH" cargo bench -p weldvision-measure --bench calibration --manifest-path "$ROOT/Cargo.toml" \
  | tee "$WORK/rust.log"
grep -o 'WV_RESULT {.*}' "$WORK/rust.log" | sed 's/^WV_RESULT //' >"$WORK/rust.jsonl"

echo "== OpenCV-Python on the same images (best of 3 each)"
: >"$WORK/python.jsonl"
for sb in "" --sb; do
  "$PY" "$ROOT/benches/opencv_calibrate.py" "$SYNTH" --cols 9 --rows 6 --square 20 --label synthetic $sb \
    | tee -a "$WORK/python.jsonl"
  "$PY" "$ROOT/benches/opencv_calibrate.py" "$DATA" --cols 9 --rows 6 --square 1 --label udacity $sb \
    | tee -a "$WORK/python.jsonl"
done
LOAD_AFTER="$(cut -d' ' -f1-3 /proc/loadavg)"

echo
"$PY" - "$WORK/rust.jsonl" "$WORK/python.jsonl" "$CRIT" "$LOAD_BEFORE" "$LOAD_AFTER" <<'EOF'
import json, os, statistics, sys

rust_path, py_path, crit, load_before, load_after = sys.argv[1:6]
rust = {r["case"]: r for r in map(json.loads, open(rust_path))}
py = {(r["label"], r["detector"]): r for r in map(json.loads, open(py_path))}
bench_ids = {"synthetic": "synthetic_15_views_800x600", "udacity": "udacity_20_views_1280x720"}

def criterion_times(case):
    """Per-iteration seconds of every sample criterion took in this run."""
    with open(os.path.join(crit, bench_ids[case], "new", "sample.json")) as f:
        s = json.load(f)
    return [t / n / 1e9 for t, n in zip(s["times"], s["iters"])]

version = next(iter(py.values()))["opencv"]
print(f"OpenCV-Python {version}; seconds per full calibration (decode + detect + solve), wall clock")
print(f"weldvision: criterion, min and median of {len(criterion_times('synthetic'))} samples;"
      " OpenCV-Python: best of 3")
head = f"{'images':<22}{'weldvision min':>15}{'median':>9}{'cv classic':>12}{'cv SB':>9}{'ours/classic':>14}{'ours/SB':>9}"
print(head)
print("-" * len(head))
for case, label in [("synthetic", "15 synthetic 800×600"), ("udacity", "20 udacity 1280×720")]:
    times = criterion_times(case)
    ours, med = min(times), statistics.median(times)
    classic, sb = py[(case, "classic")]["seconds"], py[(case, "sb")]["seconds"]
    print(f"{label:<22}{ours:>15.3f}{med:>9.3f}{classic:>12.3f}{sb:>9.3f}{ours / classic:>13.1f}×{ours / sb:>8.1f}×")
print()
head = f"{'images':<22}{'who':<16}{'views used':>11}{'rms px':>9}{'fx':>11}{'fy':>11}"
print(head)
print("-" * len(head))
for case, label in [("synthetic", "15 synthetic 800×600"), ("udacity", "20 udacity 1280×720")]:
    rows = [("weldvision", rust[case])] + [(f"cv {d}", py[(case, d)]) for d in ("classic", "sb")]
    for who, r in rows:
        print(f"{label:<22}{who:<16}{r['views_used']:>11}{r['rms']:>9.4f}{r['fx']:>11.2f}{r['fy']:>11.2f}")
    if "true_fx" in rust[case]:
        print(f"{label:<22}{'truth':<16}{'':>11}{'':>9}{rust[case]['true_fx']:>11.2f}{rust[case]['true_fy']:>11.2f}")
print()
print(f"load average before {load_before}, after {load_after} ({os.cpu_count()} cores; 'after' includes"
      " this run): figures are only fair when nothing else was running")
EOF
