#!/usr/bin/env bash
# One lossless 800×600 JPEG width stream with the bead at 0°, 45° and 90° (`synth bead --seed 3
# --angle A`, each its own posed model and seeds), RUNS rounds interleaved so that a noisy host
# shows in all three alike; frames/s and the server's CPU per frame from `weldvision bench-stream`.
# Usage: benches/angle_bench.sh [COUNT] [RUNS]   (frames per stream, default 2000; rounds, default 3).
set -euo pipefail
COUNT="${1:-2000}"
RUNS="${2:-3}"
SERVE_ARGS=()
source "$(dirname "${BASH_SOURCE[0]}")/bead_service.sh"
echo "== $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
declare -A MODEL SEED
for angle in 0 45 90; do
  dir="$WORK/angle$angle"
  "$BIN" synth bead "$dir" --frames 100 --seed 3 --angle "$angle" >/dev/null
  MODEL[$angle]=$(curl -fsS -H 'content-type: application/json' --data @"$dir/camera.json" \
    "http://127.0.0.1:$PORT/v1/models" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
  SEED[$angle]=$(cat "$dir/seeds.txt")
done
for run in $(seq "$RUNS"); do
  for angle in 0 45 90; do
    echo "-- run $run, bead at $angle°"
    "$BIN" bench-stream --url "ws://127.0.0.1:$PORT/v1/stream" --model "${MODEL[$angle]}" \
      --seeds "${SEED[$angle]}" --count "$COUNT" --streams 1 --mode lossless "$WORK/angle$angle"
  done
done
