#!/usr/bin/env bash
# Stream throughput on loopback, as a client sees it: the release binary serving, a posed
# virtual-torch camera, 800×600 JPEG bead frames encoded once, `weldvision bench-stream` with
# 1 and 4 streams in both modes, one stream with Rerun off and on, with weld records off and on, width and depth at 800×600
# PNG and at 1528×1200 JPEG; then the server's own per-stage costs from /metrics.
# Usage: benches/stream_bench.sh [COUNT]   (frames per stream, default 2000). Needs a quiet machine.
set -euo pipefail
COUNT="${1:-2000}"
SERVE_ARGS=()
source "$(dirname "${BASH_SOURCE[0]}")/bead_service.sh"
echo "== $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg); frames: $(du -sh "$WORK/frames" | cut -f1) of JPEG, $(ls "$WORK/frames"/*.jpg | wc -l) distinct"
bench() { "$BIN" bench-stream --url "ws://127.0.0.1:$PORT/v1/stream" --model "$ID" --seeds "$SEEDS" --count "$COUNT" "$@" "$WORK/frames"; }
echo "== throughput: clients send as fast as the service takes frames (round trip includes queueing)"
for mode in lossless live; do
  for streams in 1 4; do bench --streams "$streams" --mode "$mode"; done
done
echo "== latency: one stream paced at 200 frames/s, then 300"
bench --streams 1 --mode lossless --rate 200
bench --streams 1 --mode lossless --rate 300
echo "== Rerun: every step of every frame recorded to an .rrd (lossless records every frame), against the same without"
bench --streams 1 --mode lossless
bench --streams 1 --mode lossless --rerun
bench --streams 1 --mode lossless --rate 300 --rerun
echo "recordings: $(ls "$WORK/data/recordings" | wc -l) files, $(du -sh "$WORK/data/recordings" | cut -f1)"
echo "== weld records: every frame stored (SQLite in the data dir, batches of 500 or 250 ms), against the same without"
bench --streams 1 --mode lossless
bench --streams 1 --mode lossless --record bench
bench --streams 4 --mode lossless
bench --streams 4 --mode lossless --record bench
curl -fsS "http://127.0.0.1:$PORT/metrics" | grep -E '^weldvision_weld_(frames|write_errors)_total' || true
# Width and depth on a torch scene from `synth laser` (DIR/torch): its posed model with the light
# plane taught from its raises, then one lossless stream of FRAMES measuring width, then both.
torch_bench() {
  local dir="$1" frames="$2" count="$3" id seeds
  id=$(curl -fsS -H 'content-type: application/json' --data @"$dir/torch/camera.json" \
    "http://127.0.0.1:$PORT/v1/models" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
  curl -fsS -o /dev/null -F 'offsets=[0,1,2,3]' $(for i in 0 1 2 3; do echo "-F images=@$dir/torch/plane/raise$i.png"; done) \
    "http://127.0.0.1:$PORT/v1/models/$id/laser-plane"
  seeds=$(python3 -c 'import json,sys; s=json.load(open(sys.argv[1]))["seeds_px"]; print(",".join(str(x) for p in s for x in p))' "$dir/torch/truth.json")
  for measure in width width,depth; do
    "$BIN" bench-stream --url "ws://127.0.0.1:$PORT/v1/stream" --model "$id" --seeds "$seeds" \
      --count "$count" --streams 1 --mode lossless --measure "$measure" "$frames"
  done
}
echo "== width and depth together: the torch camera seeing bead and laser line (800×600 PNG), width alone first"
"$BIN" synth laser "$WORK/laser" >/dev/null 2>&1
torch_bench "$WORK/laser" "$WORK/laser/torch/frames" "$COUNT"
echo "== width and depth on 1528×1200 JPEG frames (quality 95): the same view with 3.8× the pixels"
"$BIN" synth laser "$WORK/big" --torch-size 1528x1200 --torch-jpeg >/dev/null 2>&1
torch_bench "$WORK/big" "$WORK/big/torch/frames-jpeg" "$((COUNT / 2))"
echo "== server per-stage cost, mean over every frame above (from /metrics)"
curl -fsS "http://127.0.0.1:$PORT/metrics" | python3 -c '
import re, sys
sums, counts = {}, {}
for line in sys.stdin:
    m = re.match(r"weldvision_stage_seconds_(sum|count)\{stage=\"(\w+)\"\} ([0-9.e+-]+)", line)
    if m:
        (sums if m[1] == "sum" else counts)[m[2]] = float(m[3])
for stage in ("decode", "measure", "total", "rerun"):
    if counts.get(stage):
        print(f"{stage:8} {1e3 * sums[stage] / counts[stage]:7.3f} ms/frame over {int(counts[stage])} frames")
'
curl -fsS "http://127.0.0.1:$PORT/metrics" | grep -E '^weldvision_rerun_(dropped|recordings)_total' || true
