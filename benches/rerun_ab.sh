#!/usr/bin/env bash
# Rerun's cost on throughput, as pairs: one 800×600 JPEG stream unpaced with Rerun off, then on,
# PAIRS times alternating (a single pair swings by ±5 % on a 2-core machine), then the mean
# change. Owns only this comparison; uses the release binary like stream_bench.sh.
# Usage: benches/rerun_ab.sh [PAIRS] [COUNT]   (default 3 pairs of 2000 frames). Needs a quiet machine.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PAIRS="${1:-3}"
COUNT="${2:-2000}"
if [[ -z "${CARGO_TARGET_DIR:-}" && -d /var/cache/weldvision/target ]]; then
  export CARGO_TARGET_DIR=/var/cache/weldvision/target
fi
cargo build --release --bin weldvision --manifest-path "$ROOT/Cargo.toml"
BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/weldvision"
WORK="$(mktemp -d)"
PORT=$((20000 + RANDOM % 20000))
cleanup() { [[ -n "${PID:-}" ]] && kill "$PID" 2>/dev/null; rm -rf "$WORK"; }
trap cleanup EXIT

"$BIN" synth bead "$WORK/frames" --frames 100 --seed 3 >/dev/null
RUST_LOG=warn "$BIN" serve --addr "127.0.0.1:$PORT" --data "$WORK/data" --max-stream-fps 0 --rerun-keep 2 &
PID=$!
for _ in $(seq 100); do curl -fs "http://127.0.0.1:$PORT/readyz" >/dev/null && break; sleep 0.1; done
ID=$(curl -fsS -H 'content-type: application/json' --data @"$WORK/frames/camera.json" \
  "http://127.0.0.1:$PORT/v1/models" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
SEEDS=$(cat "$WORK/frames/seeds.txt")
echo "== $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg); $PAIRS pairs of $COUNT frames"
for _ in $(seq "$PAIRS"); do
  for rerun in "" --rerun; do
    "$BIN" bench-stream --url "ws://127.0.0.1:$PORT/v1/stream" --model "$ID" --seeds "$SEEDS" \
      --count "$COUNT" --streams 1 --mode lossless $rerun "$WORK/frames" | tee -a "$WORK/runs.txt"
  done
done
python3 - "$WORK/runs.txt" <<'PY'
import re, sys
off, on = [], []
for line in open(sys.argv[1]):
    m = re.search(r"lossless(, Rerun on)?: ([0-9.]+) frames/s", line)
    if m:
        (on if m[1] else off).append(float(m[2]))
pairs = [100 * (b / a - 1) for a, b in zip(off, on)]
mean_off, mean_on = sum(off) / len(off), sum(on) / len(on)
print(f"Rerun off {mean_off:.1f} frames/s, on {mean_on:.1f}: {100 * (mean_on / mean_off - 1):+.1f} % "
      f"(pairs: {', '.join(f'{p:+.1f} %' for p in pairs)})")
PY
