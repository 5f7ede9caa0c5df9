#!/usr/bin/env bash
# Property-based API test of weldvision against the OpenAPI document it serves (schemathesis).
#
# Usage: WELDVISION_BIN=path/to/weldvision tests/schemathesis/run.sh [extra `st run` args]
#
# Environment:
#   WELDVISION_BIN     the weldvision binary (required)
#   SCHEMATHESIS_VENV  venv with schemathesis (default /var/cache/weldvision/schemathesis-venv;
#                      created from requirements.txt beside this file if missing)
#   ST_MAX_EXAMPLES    test cases per operation and phase (default 50)
#   ST_WORKERS         concurrent schemathesis workers (default 2)
#   ST_REQUEST_TIMEOUT per-request timeout, s (default 30; a timeout counts as a failure: a hang)
#   ST_MAX_TIME        optional time budget for the whole run, s
#   ST_SEED            optional hypothesis seed (printed by every run, for replays)
#   ST_REALISTIC       1 (default): hooks.py gives many positive cases real images and bodies of the
#                      right shape, so they get past decoding and validation; 0: schema-only data
#   ST_INCLUDE_WS      0: leave the two WebSocket routes out of the run (see below); default 1
#   ST_OUT             where reports and the server log go (default tests/schemathesis/out)
#   ST_KEEP_NDJSON     1: keep the NDJSON report (every request and response; hundreds of MB)
#
# What it does: starts the binary on a free loopback port with a fresh data dir and no rate
# limit, waits for /readyz, stores fixtures (a calibrated model with a pose and a stored JPEG,
# a laser camera with a light plane, a bead camera with a recorded stream session, three
# throw-away models for DELETE), runs `st run` on the served /openapi.json with those ids as
# path-parameter dictionaries and hooks.py loaded, and exits non-zero if schemathesis found
# anything, if schemathesis itself crashed, if the server died or stopped answering, if its log
# shows a panic, or if a fixture model can no longer be read. Every answer the document does not
# describe is listed at the end (summarize.py). The server is always killed.
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
BIN=${WELDVISION_BIN:?set WELDVISION_BIN to the weldvision binary}
VENV=${SCHEMATHESIS_VENV:-/var/cache/weldvision/schemathesis-venv}
MAX_EXAMPLES=${ST_MAX_EXAMPLES:-50}
WORKERS=${ST_WORKERS:-2}
REQUEST_TIMEOUT=${ST_REQUEST_TIMEOUT:-30}
REALISTIC=${ST_REALISTIC:-1}
OUT=${ST_OUT:-$HERE/out}

[ -x "$BIN" ] || { echo "run.sh: $BIN is not an executable" >&2; exit 2; }
BIN=$(cd "$(dirname "$BIN")" && pwd)/$(basename "$BIN")

if [ ! -x "$VENV/bin/st" ]; then
  echo "== installing schemathesis into $VENV"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q -r "$HERE/requirements.txt"
fi
echo "== $("$VENV/bin/st" --version)"

mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
rm -rf "$OUT/report" "$OUT/cache" "$OUT/server.log" "$OUT/st.log" "$OUT/openapi.json"
WORK=$(mktemp -d /tmp/wv-schemathesis.XXXXXX)
SERVER_PID=
cleanup() {
  if [ -n "$SERVER_PID" ] && kill -0 "$SERVER_PID" 2>/dev/null; then
    kill "$SERVER_PID" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$SERVER_PID" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$SERVER_PID" 2>/dev/null || true
  fi
  rm -rf "$WORK"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
URL=http://127.0.0.1:$PORT
mkdir -p "$WORK/data"
echo "== starting $BIN serve on $URL (log: $OUT/server.log)"
# With an admin token, as a plant runs it: schemathesis sends it, and checks that requests
# without it (or with a wrong one) are refused with 401.
TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(16))')
curl() { command curl -H "Authorization: Bearer $TOKEN" "$@"; }
WELDVISION_TOKENS="admin:$TOKEN:schemathesis" \
RUST_BACKTRACE=1 "$BIN" serve --addr "127.0.0.1:$PORT" --data "$WORK/data" --rate-limit 0 \
  >"$OUT/server.log" 2>&1 &
SERVER_PID=$!
for i in $(seq 300); do
  curl -fsS -o /dev/null "$URL/readyz" 2>/dev/null && break
  kill -0 "$SERVER_PID" 2>/dev/null || { echo "server exited before ready:" >&2; cat "$OUT/server.log" >&2; exit 1; }
  [ "$i" = 300 ] && { echo "server not ready after 30 s" >&2; exit 1; }
  sleep 0.1
done

# ---------------------------------------------------------------- fixtures
json() { python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))' "$@"; }
post() { # post OUTFILE CURL-ARGS... : fails unless 2xx
  local out=$1; shift
  local code
  code=$(curl -sS -o "$out" -w '%{http_code}' "$@")
  case $code in 2*) ;; *) echo "fixture request failed ($code): $*" >&2; cat "$out" >&2; exit 1;; esac
}
echo "== fixtures"
F=$WORK/fixtures
"$BIN" synth calib --views 6 "$F/calib" >/dev/null
"$BIN" synth laser "$F/laser" >/dev/null
"$BIN" synth bead --frames 3 "$F/bead" >/dev/null

# A: calibrated model (per_view, std, coverage, stored images) plus a pose. One bead frame
# (a JPEG of another size) goes along and is dropped as a rejected view, so a JPEG is stored too.
args=(); for f in "$F"/calib/*.png; do args+=(-F "images=@$f"); done
post "$WORK/a.json" -X POST "$URL/v1/models/calibrate" "${args[@]}" -F "images=@$F/bead/frame0000.jpg" \
  -F 'pattern={"kind":"chessboard","cols":9,"rows":6,"square_mm":20}' \
  -F 'options={"mixed_sizes":"drop_minority"}' -F 'name=st calibrated'
MODEL_A=$(json "$WORK/a.json" 'd["id"]')
IMAGE_PNG=$(json "$WORK/a.json" 'd["per_view"][0]["sha256"]')
IMAGE_JPG=$(json "$WORK/a.json" '[v["sha256"] for v in d["per_view"] if v["file"].endswith(".jpg")][0]')
post "$WORK/a-pose.json" -X PUT "$URL/v1/models/$MODEL_A/extrinsics" -H 'content-type: application/json' \
  -d '{"R_cw":[[1,0,0],[0,1,0],[0,0,1]],"t_cw":[-80,-50,300],"machine":{"cnc_origin":[0,0,0],"cnc_capture":[10,20,30],"grid_to_machine":"x,-y"}}'
# L: the laser camera with its pose and a laser plane.
post "$WORK/l.json" -X POST "$URL/v1/models" -H 'content-type: application/json' --data-binary "@$F/laser/camera.json"
MODEL_L=$(json "$WORK/l.json" 'd["id"]')
args=(); for f in "$F"/laser/plane/*.png; do args+=(-F "images=@$f"); done
post "$WORK/l-plane.json" -X POST "$URL/v1/models/$MODEL_L/laser-plane" "${args[@]}" -F 'offsets=[0,2,4,6]'
# B: the bead camera (pose, no laser); a stream session on it with a recording.
post "$WORK/b.json" -X POST "$URL/v1/models" -H 'content-type: application/json' --data-binary "@$F/bead/camera.json"
MODEL_B=$(json "$WORK/b.json" 'd["id"]')
"$BIN" stream --token "$TOKEN" --url "ws://127.0.0.1:$PORT/v1/stream" --model "$MODEL_B" --rerun "$F/bead" >"$WORK/stream.jsonl" 2>/dev/null
SESSION=$(python3 -c 'import json,sys
for l in open(sys.argv[1]):
    m=json.loads(l)
    if m.get("type")=="started": print(m["session_id"]); break' "$WORK/stream.jsonl")
[ -n "$SESSION" ] || { echo "no session id from the stream" >&2; exit 1; }
# D1..D3: imported models for DELETE to delete (once each; later deletes get 404).
DELS=()
for n in 1 2 3; do
  post "$WORK/d$n.json" -X POST "$URL/v1/models" -H 'content-type: application/json' \
    -d "{\"name\":\"st delete me $n\",\"K\":[[800,0,320],[0,800,240],[0,0,1]],\"dist\":[0,0,0,0,0],\"image_size\":{\"width\":640,\"height\":480}}"
  DELS+=("\"$(json "$WORK/d$n.json" 'd["id"]')\"")
done
echo "   models: calibrated $MODEL_A, laser $MODEL_L, bead $MODEL_B; delete: ${DELS[*]}"
echo "   session $SESSION, images $IMAGE_PNG (png) $IMAGE_JPG (jpeg)"

# ---------------------------------------------------------------- schemathesis config
# Path ids come from dictionaries of the fixtures' ids, most with probability < 1, so some cases
# still use generated (unknown or odd) ids and exercise the 404 / 400 answers.
cat >"$WORK/schemathesis.toml" <<EOF
# Crash files (for st replay) go with the reports, not into the current directory.
[cache]
directory = "$OUT/cache"

# negative_data_rejection: 413 (payload/image too large) is a rejection too.
[checks.negative_data_rejection]
expected-statuses = [400, 401, 403, 404, 405, 406, 409, 413, 415, 422, 428, 429, "5xx"]

[dictionaries.model_ids]
values = ["$MODEL_A", "$MODEL_L", "$MODEL_B"]
[dictionaries.delete_ids]
values = [$(IFS=,; echo "${DELS[*]}")]
[dictionaries.session_ids]
values = ["$SESSION"]
[dictionaries.image_ids]
values = ["$IMAGE_PNG", "$IMAGE_JPG"]

# No links inferred from Location headers: schemathesis 4.32.5 pairs /v1/models/{id}'s Location
# with /v1/welds/{weld_id} (a parameter it does not have) and then refuses the whole stateful
# phase; the links from the response schemas (dependency analysis) stay.
[phases.stateful]
inference.algorithms = ["dependency-analysis"]

# DELETE only ever gets the throw-away ids (generated ones are tried by the coverage phase):
# with the resource pool on, schemathesis feeds it ids seen in other responses, i.e. the
# fixtures, and the rest of the run would then test 404s only.
# (One include key per entry: in 4.32.5 several include-* keys in one entry are OR-ed.)
[[operations]]
include-name = "DELETE /v1/models/{id}"
parameters = { "path.id" = { dictionary = "delete_ids", probability = 1.0 } }
phases.fuzzing.extra-data-sources.responses = false

[[operations]]
include-name-regex = "^(GET|POST|PUT) /v1/models/\\\\{id\\\\}"
parameters = { "path.id" = { dictionary = "model_ids", probability = 0.85 } }

[[operations]]
include-path-regex = "^/v1/sessions/\\\\{id\\\\}"
parameters = { "path.id" = { dictionary = "session_ids", probability = 0.7 } }

[[operations]]
include-path = "/v1/images/{sha256}"
parameters = { "path.sha256" = { dictionary = "image_ids", probability = 0.7 } }
EOF
echo "hooks = \"$HERE/hooks.py\"" | cat - "$WORK/schemathesis.toml" >"$WORK/st.toml"
mv "$WORK/st.toml" "$WORK/schemathesis.toml"
export WV_ST_FIXTURES=$F WV_ST_REALISTIC=$REALISTIC

# ---------------------------------------------------------------- run
# Checks: all, except
#  - positive_data_acceptance: it wants 2xx for every schema-valid request, but most valid-looking
#    requests here are rightly refused: a random image has no chessboard (422 pattern_not_found),
#    a random K is not 3×3 (400), a random id is unknown (404). Those are answers, not bugs.
# WebSocket routes: /v1/stream and /v1/sessions/{id}/watch are upgrades; schemathesis (plain
# HTTP, no Upgrade header) cannot open one, so nothing of the protocol is tested, and every
# request only reaches the upgrade extractor's rejection. They are excluded; ST_INCLUDE_WS=1
# keeps them, to check that the non-upgrade answers match the document.
EXCLUDE_OPS=()
if [ "${ST_INCLUDE_WS:-1}" != 1 ]; then
  EXCLUDE_OPS=(--exclude-path /v1/stream --exclude-path '/v1/sessions/{id}/watch')
fi
EXTRA=()
[ -n "${ST_MAX_TIME:-}" ] && EXTRA+=(--max-time "$ST_MAX_TIME")
[ -n "${ST_SEED:-}" ] && EXTRA+=(--seed "$ST_SEED")

ST_CMD=("$VENV/bin/st" --config-file "$WORK/schemathesis.toml" --no-color run "$URL/openapi.json"
  --checks all --exclude-checks positive_data_acceptance
  --header "Authorization: Bearer $TOKEN"
  "${EXCLUDE_OPS[@]}"
  --max-examples "$MAX_EXAMPLES" --workers "$WORKERS" --request-timeout "$REQUEST_TIMEOUT"
  --continue-on-failure --suppress-health-check all
  --generation-database none
  --report junit,ndjson --report-dir "$OUT/report"
  "${EXTRA[@]}" "$@")
curl -fsS "$URL/openapi.json" -o "$OUT/openapi.json"
echo "== ${ST_CMD[*]}"
START=$(date +%s)
set +e
# From the temp dir: schemathesis and hypothesis leave their caches in the working directory.
(cd "$WORK" && "${ST_CMD[@]}") 2>&1 | tee "$OUT/st.log"
ST_RC=${PIPESTATUS[0]}
set -e
ELAPSED=$(( $(date +%s) - START ))

# ---------------------------------------------------------------- verdict
FAIL=0
echo "== schemathesis exit code $ST_RC after ${ELAPSED}s"
[ "$ST_RC" = 0 ] || FAIL=1
if ! kill -0 "$SERVER_PID" 2>/dev/null; then
  echo "== FAIL: the server process died during the run (see $OUT/server.log)"
  FAIL=1
elif ! curl -fsS -o /dev/null --max-time 5 "$URL/healthz"; then
  echo "== FAIL: the server no longer answers /healthz"
  FAIL=1
fi
if grep -q "^Traceback\|^Exception in thread" "$OUT/st.log"; then
  echo "== FAIL: schemathesis itself raised (see the traceback in $OUT/st.log); the results are incomplete"
  FAIL=1
fi
# A fixture model that can no longer be read is a failure (a stored model lost or broken),
# unless schemathesis itself deleted it (the stateful phase may follow a link to DELETE).
for m in "$MODEL_A" "$MODEL_L" "$MODEL_B"; do
  code=$(curl -sS -o /dev/null -w '%{http_code}' --max-time 5 "$URL/v1/models/$m" || true)
  [ "$code" = 200 ] && continue
  if python3 - "$OUT/report" "$m" <<'PY'
import glob, json, sys
for path in glob.glob(sys.argv[1] + "/*.ndjson"):
    for line in open(path):
        if sys.argv[2] not in line or '"DELETE"' not in line:
            continue
        for ev in json.loads(line).values():
            for it in ((ev.get("recorder") or {}).get("interactions") or {}).values():
                req, resp = it.get("request") or {}, it.get("response") or {}
                if req.get("method") == "DELETE" and req.get("uri", "").endswith("/" + sys.argv[2]) \
                        and resp.get("status_code") == 204:
                    sys.exit(0)
sys.exit(1)
PY
  then
    echo "== note: fixture model $m was deleted by a schemathesis DELETE (not a server fault)"
  else
    echo "== FAIL: fixture model $m cannot be read after the run (GET /v1/models/$m: $code), and no DELETE of it succeeded"
    FAIL=1
  fi
done
if grep -q "panicked" "$OUT/server.log"; then
  echo "== FAIL: the server log shows a panic:"
  grep -n -A3 "panicked" "$OUT/server.log" | head -40
  FAIL=1
fi
echo "== every answer seen that the document does not describe (all of them, not one per kind):"
python3 "$HERE/summarize.py" "$OUT/report" "$OUT/openapi.json" | grep '^!!\|kinds of answer' || true
# The NDJSON report holds every request and response body (the fixture images, base64) and runs
# to hundreds of MB; it is kept only with ST_KEEP_NDJSON=1 (the curl reproductions in st.log
# and the crash files under $OUT/cache stay either way).
if [ "${ST_KEEP_NDJSON:-0}" != 1 ]; then rm -f "$OUT"/report/*.ndjson; fi
OPS=$(sed -n 's/^ *Tested: *\([0-9]*\).*/\1/p' "$OUT/st.log" | head -1)
CASES=$(sed -n 's/^ *\([0-9]*\) generated.*/\1/p' "$OUT/st.log" | head -1)
FOUND=$(sed -n 's/^ *[0-9]* generated, \(.*\)$/\1/p' "$OUT/st.log" | head -1)
echo "== totals: ${OPS:-?} operations, ${CASES:-?} test cases${FOUND:+ ($FOUND)}, ${ELAPSED}s"
if [ "$FAIL" = 0 ]; then
  echo "== PASS"
else
  echo "== FAIL (schemathesis log: $OUT/st.log, server log: $OUT/server.log)"
fi
exit "$FAIL"
