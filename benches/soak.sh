#!/usr/bin/env bash
# Soak: MINUTES (default 10) of 4 concurrent streams (new sessions every few seconds) plus a
# calibration request every few seconds, on loopback, with the server's RSS, open file
# descriptors and threads sampled every 10 s. Fails on any error, or when RSS or descriptors
# keep growing after the warm-up. Prints the samples and a verdict.
# With SOAK_RECORD=1 every stream is also kept as a weld record (in the data dir's SQLite):
# the store's growth per stored frame is printed.
# Usage: WELDVISION_BIN=path/to/weldvision [SOAK_RECORD=1] benches/soak.sh [MINUTES]
#        (without WELDVISION_BIN the release binary is built)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
MINUTES="${1:-10}"
if [[ -z "${WELDVISION_BIN:-}" ]]; then
  cargo build --release --bin weldvision --manifest-path "$ROOT/Cargo.toml"
  WELDVISION_BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/weldvision"
fi
BIN="$WELDVISION_BIN"
WORK="$(mktemp -d)"
PORT=$((20000 + RANDOM % 20000))
URL="http://127.0.0.1:$PORT"
PIDS=()
cleanup() { for p in "${PIDS[@]}" ${PID:-}; do kill "$p" 2>/dev/null || true; done; rm -rf "$WORK"; }
trap cleanup EXIT

"$BIN" synth bead "$WORK/frames" --frames 50 --seed 3 >/dev/null
"$BIN" synth calib "$WORK/calib" --views 8 >/dev/null
RUST_LOG=warn "$BIN" serve --addr "127.0.0.1:$PORT" --data "$WORK/data" 2>"$WORK/server.log" &
PID=$!
for _ in $(seq 300); do curl -fs "$URL/readyz" >/dev/null && break; sleep 0.1; done
ID=$(curl -fsS -H 'content-type: application/json' --data @"$WORK/frames/camera.json" \
  "$URL/v1/models" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
SEEDS=$(cat "$WORK/frames/seeds.txt")
RECORD_ARGS=()
[[ -n "${SOAK_RECORD:-}" ]] && RECORD_ARGS=(--record soak)
END=$(( $(date +%s) + MINUTES * 60 ))
echo "== soak: ${MINUTES} min, server pid $PID, $(nproc) cores; model $ID"

# 4 concurrent streams of 300 frames each, again and again (so sessions open and close).
(
  while [ "$(date +%s)" -lt "$END" ]; do
    if "$BIN" bench-stream --url "ws://127.0.0.1:$PORT/v1/stream" --model "$ID" --seeds "$SEEDS" \
      --streams 4 --count 300 "${RECORD_ARGS[@]}" "$WORK/frames" >"$WORK/last-stream.out" 2>>"$WORK/streams.log"; then
      echo ok >>"$WORK/stream-runs"
    else
      echo "FAILED: $(tail -n 3 "$WORK/streams.log" | tr '\n' ' ')" >>"$WORK/stream-runs"
    fi
  done
) &
PIDS+=($!)
# A calibration of 8 views, then its model deleted again, every 5 s.
(
  form=(); for f in "$WORK"/calib/*.png; do form+=(-F "images=@$f"); done
  while [ "$(date +%s)" -lt "$END" ]; do
    out=$(curl -sS -w '\n%{http_code}' "${form[@]}" -F 'pattern={"kind":"chessboard","cols":9,"rows":6,"square_mm":20}' \
      "$URL/v1/models/calibrate" || echo "curl failed")
    code=$(tail -n 1 <<<"$out")
    if [ "$code" = 201 ]; then
      mid=$(head -n 1 <<<"$out" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
      curl -fsS -o /dev/null -X DELETE "$URL/v1/models/$mid" && echo ok >>"$WORK/calib-runs" || echo "FAILED delete" >>"$WORK/calib-runs"
    else
      echo "FAILED $code" >>"$WORK/calib-runs"
    fi
    sleep 5
  done
) &
PIDS+=($!)

metric() { curl -fsS "$URL/metrics" | awk -v m="$1" '$1 == m { print $2 }'; }
echo "   t_s   rss_MiB  fds  threads  frames  sessions  db_MiB"
: >"$WORK/samples"
T0=$(date +%s)
while [ "$(date +%s)" -lt "$END" ]; do
  rss=$(awk '/^VmRSS/ { printf "%.1f", $2 / 1024 }' "/proc/$PID/status")
  fds=$(ls "/proc/$PID/fd" | wc -l)
  thr=$(awk '/^Threads/ { print $2 }' "/proc/$PID/status")
  frames=$(metric weldvision_stream_frames_total)
  sessions=$(metric weldvision_stream_sessions_total)
  t=$(( $(date +%s) - T0 ))
  db=$(du -cb "$WORK/data"/weldvision.db* 2>/dev/null | awk 'END { printf "%.1f", $1 / 1048576 }')
  printf "%6d %9s %4s %8s %7s %9s %7s\n" "$t" "$rss" "$fds" "$thr" "${frames:-0}" "${sessions:-0}" "$db" | tee -a "$WORK/samples"
  sleep 10
done
wait "${PIDS[@]}" 2>/dev/null || true
PIDS=()
sleep 2
frame_errors=$(curl -fsS "$URL/metrics" | awk '/^weldvision_stream_frame_errors_total/ { s += $2 } END { print s + 0 }')
server_errors=$(curl -fsS "$URL/metrics" | awk '/^weldvision_http_requests_total/ && /status="5/ { s += $2 } END { print s + 0 }')
alive=yes; kill -0 "$PID" 2>/dev/null || alive=no
stored=$(metric weldvision_weld_frames_total)
if [[ -n "${SOAK_RECORD:-}" ]]; then
  welds=$(curl -fsS "$URL/v1/welds?limit=1000" | python3 -c 'import json,sys; w=json.load(sys.stdin)["items"]; print(len(w), sum(x["frames"] for x in w), sum(x["status"]=="done" for x in w))')
  bytes=$(du -cb "$WORK/data"/weldvision.db* | awk 'END { print $1 }')
  echo "== weld records: (count, frames, done) = ($welds); ${stored:-0} frames stored; store $bytes bytes: $(( bytes / (${stored:-0} + 1) )) bytes per stored frame"
fi
python3 - "$WORK" "$frame_errors" "$server_errors" "$alive" <<'PY'
import sys
work, frame_errors, server_errors, alive = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
rows = [l.split() for l in open(f"{work}/samples") if l.strip()]
t = [float(r[0]) for r in rows]; rss = [float(r[1]) for r in rows]; fds = [int(r[2]) for r in rows]
def runs(name):
    try:
        lines = open(f"{work}/{name}").read().split("\n")
    except FileNotFoundError:
        return 0, ["none ran"]
    return sum(l == "ok" for l in lines), [l for l in lines if l.startswith("FAILED")]
s_ok, s_bad = runs("stream-runs"); c_ok, c_bad = runs("calib-runs")
frames = int(float(rows[-1][4])) if rows else 0
def slope(xs, ys):  # least squares, per minute
    n = len(xs); mx = sum(xs) / n; my = sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    return 60 * sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx else 0.0
warm = len(t) // 4  # the first quarter is warm-up (allocator arenas, caches)
rs = slope(t[warm:], rss[warm:]); fs = slope(t[warm:], fds[warm:])
print(f"== {frames} frames in {s_ok} stream runs (4 sessions each), {c_ok} calibrations")
print(f"   RSS {rss[0]:.1f} → {max(rss):.1f} (peak) → {rss[-1]:.1f} MiB; after warm-up {rss[warm]:.1f} → {rss[-1]:.1f} MiB, trend {rs:+.2f} MiB/min")
print(f"   fds {fds[0]} → {max(fds)} (peak) → {fds[-1]}; trend after warm-up {fs:+.2f}/min")
print(f"   frame errors {frame_errors}, 5xx answers {server_errors}, server alive: {alive}")
bad = []
if s_bad or c_bad: bad.append(f"failed runs: {(s_bad + c_bad)[:3]}")
if frame_errors or server_errors: bad.append("errors counted by the server")
if alive != "yes": bad.append("the server died")
# Growth: more than 1 MiB/min sustained after warm-up, or the last sample well above warm-up.
if rs > 1.0 and rss[-1] > 1.15 * rss[warm]: bad.append("RSS keeps growing")
if fds[-1] > fds[warm] + 8: bad.append("file descriptors keep growing")
print("== " + ("FAIL: " + "; ".join(bad) if bad else "PASS: no errors, no growth"))
sys.exit(1 if bad else 0)
PY
