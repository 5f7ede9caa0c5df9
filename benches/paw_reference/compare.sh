#!/usr/bin/env bash
# The PAW paper's routine in OpenCV-Python (paw_reference.py) against the service, on the same
# synthetic 800×600 JPEG bead frames, in one run: throughput, latency, decode cost and width
# accuracy against truth.json for both. Does not build anything.
# Usage: benches/paw_reference/compare.sh [FRAMES] [REPEAT]   (default 200 frames, 10 passes)
#   BIN=path/to/release/weldvision   (default: $CARGO_TARGET_DIR or /var/cache/weldvision/target-rel)
#   PY=path/to/venv/bin/python       (default: /var/cache/weldvision/paw-venv/bin/python; see README)
# Needs a quiet machine for numbers that mean something.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
FRAMES="${1:-200}"
REPEAT="${2:-10}"
BIN="${BIN:-${CARGO_TARGET_DIR:-/var/cache/weldvision/target-rel}/release/weldvision}"
PY="${PY:-/var/cache/weldvision/paw-venv/bin/python}"
[[ -x "$BIN" ]] || { echo "no weldvision binary at $BIN (set BIN)" >&2; exit 2; }
"$PY" -c 'import cv2, numpy' || { echo "$PY lacks cv2/numpy: see $HERE/README.md" >&2; exit 2; }
WORK="$(mktemp -d)"
PORT=$((20000 + RANDOM % 20000))
cleanup() { [[ -n "${PID:-}" ]] && kill "$PID" 2>/dev/null; rm -rf "$WORK"; }
trap cleanup EXIT

"$BIN" synth bead "$WORK/frames" --frames "$FRAMES" --seed 3 >/dev/null
# Newer binaries pace each stream (--max-stream-fps); the comparison measures the service unpaced.
EXTRA=()
"$BIN" serve --help | grep -q -- --max-stream-fps && EXTRA=(--max-stream-fps 0)
RUST_LOG=warn "$BIN" serve --addr "127.0.0.1:$PORT" --data "$WORK/data" "${EXTRA[@]}" &
PID=$!
for _ in $(seq 100); do curl -fs "http://127.0.0.1:$PORT/readyz" >/dev/null && break; sleep 0.1; done
ID=$(curl -fsS -H 'content-type: application/json' --data @"$WORK/frames/camera.json" \
  "http://127.0.0.1:$PORT/v1/models" | "$PY" -c 'import json,sys; print(json.load(sys.stdin)["id"])')
SEEDS=$(cat "$WORK/frames/seeds.txt")
COUNT=$((FRAMES * REPEAT))
echo "== $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg); $FRAMES frames, $COUNT timed per run"

echo "== Python, the paper's routine (mean shift), one process, 1 OpenCV thread"
"$PY" "$HERE/paw_reference.py" "$WORK/frames" --repeat "$REPEAT"
echo "== Python, step 3 swapped for a median + bilateral filter (not the paper)"
"$PY" "$HERE/paw_reference.py" "$WORK/frames" --repeat "$REPEAT" --filter bilateral | sed -n '3,5p'

echo "== service: throughput (client sends as fast as the service takes frames; round trip includes queueing)"
"$BIN" bench-stream --url "ws://127.0.0.1:$PORT/v1/stream" --model "$ID" --seeds "$SEEDS" --count "$COUNT" "$WORK/frames"
echo "== service: latency, one stream paced at 60 frames/s (the Python routine's pace) and 200"
for rate in 60 200; do
  "$BIN" bench-stream --url "ws://127.0.0.1:$PORT/v1/stream" --model "$ID" --seeds "$SEEDS" \
    --count $((rate * 10)) --rate "$rate" "$WORK/frames"
done
echo "== service: per-stage cost, mean over the frames above (from /metrics)"
curl -fsS "http://127.0.0.1:$PORT/metrics" | "$PY" -c '
import re, sys
s, c = {}, {}
for line in sys.stdin:
    m = re.match(r"weldvision_stage_seconds_(sum|count)\{stage=\"(\w+)\"\} ([0-9.e+-]+)", line)
    if m:
        (s if m[1] == "sum" else c)[m[2]] = float(m[3])
print("  ".join(f"{k} {1e3 * s[k] / c[k]:.2f} ms" for k in ("decode", "measure") if c.get(k)))
'
echo "== service: accuracy, one pass over the frames"
"$BIN" stream --url "ws://127.0.0.1:$PORT/v1/stream" --model "$ID" --seeds "$SEEDS" "$WORK/frames" \
  > "$WORK/answers.jsonl" 2>/dev/null
"$PY" "$HERE/score_service.py" "$WORK/frames" "$WORK/answers.jsonl"
