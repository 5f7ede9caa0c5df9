#!/usr/bin/env bash
# A calibration with curl from start to finish, as a plant engineer would type it.
# Usage: WV_URL=http://127.0.0.1:8080 tests/curl/walkthrough.sh DIR_OF_PNG_VIEWS
# (DIR from `weldvision synth calib DIR`: views of a 9×6 chessboard with 20 mm squares.)
set -euo pipefail
URL=${WV_URL:-http://127.0.0.1:8080}
DIR=${1:?usage: walkthrough.sh DIR_OF_CALIBRATION_IMAGES}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
json() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }

echo "1. Calibrate: each image is one repeated 'images' field, the pattern is JSON."
args=()
for f in "$DIR"/*.png; do args+=(-F "images=@$f"); done
curl -sS --fail-with-body "${args[@]}" \
  -F 'pattern={"kind":"chessboard","cols":9,"rows":6,"square_mm":20}' \
  -F 'options={"reject_outliers":true}' \
  -F 'name=walkthrough camera' \
  "$URL/v1/models/calibrate" -o "$OUT/model.json"
id=$(json "$OUT/model.json" 'd["id"]')
echo "   model $id: rms $(json "$OUT/model.json" 'round(d["rms_px"],3)') px," \
     "fx $(json "$OUT/model.json" 'round(d["K"][0][0],1)'), coverage $(json "$OUT/model.json" 'round(d["coverage"]["fraction"],2)')," \
     "$(json "$OUT/model.json" 'sum(v["status"]=="used" for v in d["per_view"])') views used"
echo "   warnings: $(json "$OUT/model.json" '[w["code"] for w in d["warnings"]]')"

echo "2. List the models."
curl -sS --fail-with-body "$URL/v1/models" -o "$OUT/list.json"
json "$OUT/list.json" '[m["id"] for m in d]' | grep -q "$id"

echo "3. Export for OpenCV and for ROS."
curl -sS --fail-with-body "$URL/v1/models/$id?format=opencv-yaml" -o "$OUT/camera.yml"
grep -q '^camera_matrix: !!opencv-matrix' "$OUT/camera.yml"
curl -sS --fail-with-body "$URL/v1/models/$id?format=ros-yaml" -o "$OUT/camera_info.yaml"
grep -q '^distortion_model: plumb_bob' "$OUT/camera_info.yaml"

echo "4. The revision history (a calibration is revision 1)."
curl -sS --fail-with-body "$URL/v1/models/$id/revisions" -o "$OUT/revs.json"
[ "$(json "$OUT/revs.json" '[r["revision"] for r in d]')" = "[1]" ]

echo "5. A mistake gets a problem+json that says what to change."
code=$(curl -sS -o "$OUT/problem.json" -w '%{http_code}' -F "images=@$0" \
  -F 'pattern={"kind":"chessboard","cols":9,"rows":6,"square_mm":20}' "$URL/v1/models/calibrate")
[ "$code" = 415 ] && echo "   415 $(json "$OUT/problem.json" 'd["code"]'): $(json "$OUT/problem.json" 'd["detail"]')"

echo "6. Delete the model; it is gone."
[ "$(curl -sS -o /dev/null -w '%{http_code}' -X DELETE "$URL/v1/models/$id")" = 204 ]
[ "$(curl -sS -o /dev/null -w '%{http_code}' "$URL/v1/models/$id")" = 404 ]
echo "walkthrough passed"
