#!/usr/bin/env bash
# The width tracker on randomized looks (weldvision synth bead --look random), measured offline
# with `weldvision measure` and scored against each frame's truth, per look and per family:
# frames with a width, mean error of the mean width on frames at confidence >= 0.5, how many
# frames erring by more than 0.1 mm said confidence < 0.5, and RMS z = error / u_mm.
# Usage: benches/random_looks.sh [FIRST_SEED [LOOKS [FRAMES]]]   (default 101 20 60); AUTO=1 finds
# the bead without the seeds.
# A report, not a test: issue 26's accuracy suite turns its figures into thresholds.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ -z "${CARGO_TARGET_DIR:-}" && -d /var/cache/weldvision/target ]]; then
  export CARGO_TARGET_DIR=/var/cache/weldvision/target
fi
# WELDVISION_BIN measures with that binary (for comparing two builds) instead of building one.
if [[ -n "${WELDVISION_BIN:-}" ]]; then
  BIN="$WELDVISION_BIN"
else
  cargo build --release --bin weldvision --manifest-path "$ROOT/Cargo.toml"
  BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/weldvision"
fi
FIRST=${1:-101}; LOOKS=${2:-20}; FRAMES=${3:-60}
# RANDOM_LOOKS_DIR keeps the rendered looks (and reuses them on the next run: only the
# measuring is redone, for trying a change to the tracker).
if [[ -n "${RANDOM_LOOKS_DIR:-}" ]]; then
  WORK="$RANDOM_LOOKS_DIR"; mkdir -p "$WORK"
else
  WORK="$(mktemp -d)"; trap 'rm -rf "$WORK"' EXIT
fi
for s in $(seq "$FIRST" $((FIRST + LOOKS - 1))); do
  d="$WORK/$s"
  if [[ ! -f "$d/truth.json" || "$(ls "$d/f" 2>/dev/null | wc -l)" -ne "$FRAMES" ]]; then
    rm -rf "$d"
    "$BIN" synth bead "$d" --look random --seed "$s" --frames "$FRAMES" >/dev/null 2>&1
    mkdir -p "$d/f" && mv "$d"/frame*.jpg "$d/f/"
  fi
  seeds=(--seeds "$(cat "$d/seeds.txt")")
  [[ "${AUTO:-0}" == 1 ]] && seeds=()
  "$BIN" measure --model "$d/camera.json" "${seeds[@]}" "$d/f" >"$d/out.csv" 2>/dev/null
done
python3 - "$WORK" "$FIRST" "$LOOKS" <<'PY'
import csv, json, math, sys
work, first, looks = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
fams = {}
print("seed family        mm/px  q  noise angle | widths  err(conf>=.5)  >0.1mm low-conf  RMS z")
for s in range(first, first + looks):
    d = f"{work}/{s}"
    look = json.load(open(f"{d}/look.json"))
    truth = json.load(open(f"{d}/truth.json"))
    rows = list(csv.DictReader(open(f"{d}/out.csv")))
    n = len(truth); got = 0; conf_err = []; big = 0; big_low = 0; z = []
    for r, t in zip(rows, truth):
        if not r["width_mm"] or "mean_mm" not in t:
            continue
        got += 1
        e = float(r["width_mm"]) - t["mean_mm"]
        c = float(r["confidence"] or 0)
        if c >= 0.5:
            conf_err.append(abs(e))
        if abs(e) > 0.1:
            big += 1
            big_low += c < 0.5
        if r["u_mm"] and float(r["u_mm"]) > 0:
            z.append(e / float(r["u_mm"]))
    f = fams.setdefault(look["family"], {"n": 0, "got": 0, "ce": [], "big": 0, "low": 0, "z": []})
    f["n"] += n; f["got"] += got; f["ce"] += conf_err; f["big"] += big; f["low"] += big_low; f["z"] += z
    mean = lambda v: sum(v) / len(v) if v else float("nan")
    rms = lambda v: math.sqrt(sum(x * x for x in v) / len(v)) if v else float("nan")
    print(f"{s:4d} {look['family']:13s} {look['mm_per_px']:.3f} {look['jpeg_quality']:2d} {look['noise_grey']:5.1f} {look['angle_deg']:5.0f} |"
          f" {got:3d}/{n:<3d} {mean(conf_err):8.4f} mm    {big_low}/{big}          {rms(z):7.1f}")
print("\nfamily        | widths   err(conf>=.5)  >0.1mm low-conf  RMS z")
for k in sorted(fams):
    f = fams[k]
    mean = sum(f["ce"]) / len(f["ce"]) if f["ce"] else float("nan")
    rz = math.sqrt(sum(x * x for x in f["z"]) / len(f["z"])) if f["z"] else float("nan")
    print(f"{k:13s} | {100 * f['got'] / f['n']:5.1f} %  {mean:8.4f} mm    {f['low']}/{f['big']}          {rz:7.1f}")
PY
