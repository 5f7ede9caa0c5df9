# Sourced by the stream benches: builds the release binary, renders 100 synthetic 800×600 JPEG bead
# frames, starts the service on a random loopback port with no per-stream frame-rate limit (the
# benchmarks measure how fast it can go) plus the array SERVE_ARGS, and creates the frames' posed model.
# Sets ROOT BIN WORK PORT PID ID SEEDS; stops the service and removes WORK on exit. Owns no bench.
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ -z "${CARGO_TARGET_DIR:-}" && -d /var/cache/weldvision/target ]]; then
  export CARGO_TARGET_DIR=/var/cache/weldvision/target
fi
# WELDVISION_BIN runs that binary (for comparing two builds) instead of building one.
if [[ -n "${WELDVISION_BIN:-}" ]]; then
  BIN="$WELDVISION_BIN"
else
  cargo build --release --bin weldvision --manifest-path "$ROOT/Cargo.toml"
  BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/weldvision"
fi
WORK="$(mktemp -d)"
PORT=$((20000 + RANDOM % 20000))
cleanup() { [[ -n "${PID:-}" ]] && kill "$PID" 2>/dev/null; rm -rf "$WORK"; }
trap cleanup EXIT

"$BIN" synth bead "$WORK/frames" --frames 100 --seed 3 >/dev/null
RUST_LOG=warn "$BIN" serve --addr "127.0.0.1:$PORT" --data "$WORK/data" --max-stream-fps 0 "${SERVE_ARGS[@]}" &
PID=$!
for _ in $(seq 100); do curl -fs "http://127.0.0.1:$PORT/readyz" >/dev/null && break; sleep 0.1; done
ID=$(curl -fsS -H 'content-type: application/json' --data @"$WORK/frames/camera.json" \
  "http://127.0.0.1:$PORT/v1/models" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
SEEDS=$(cat "$WORK/frames/seeds.txt")
