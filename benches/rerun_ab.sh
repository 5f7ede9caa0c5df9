#!/usr/bin/env bash
# Rerun's cost on throughput, as pairs: one 800×600 JPEG stream unpaced with Rerun off, then on,
# PAIRS times alternating (a single pair swings by ±5 % on a 2-core machine), then the mean
# change. Owns only this comparison; uses the release binary like stream_bench.sh.
# Usage: benches/rerun_ab.sh [PAIRS] [COUNT]   (default 3 pairs of 2000 frames). Needs a quiet machine.
set -euo pipefail
PAIRS="${1:-3}"
COUNT="${2:-2000}"
# Keep only the newest recordings: each Rerun-on run writes ~140 MB.
SERVE_ARGS=(--rerun-keep 2)
source "$(dirname "${BASH_SOURCE[0]}")/bead_service.sh"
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
