#!/usr/bin/env python3
"""Criterion results against the baseline recorded in the repo (benches/baseline.json).

After `cargo bench -p weldvision` (any of the benches), this reads each benchmark's latest
estimate under $CARGO_TARGET_DIR/criterion and prints it beside the baseline: a mean more than
--tolerance times the baseline is a regression (exit 1). `--record` writes the current results
as the new baseline (commit it with the PERFORMANCE.md figures it goes with).

Usage: benches/check_baseline.py [--target-dir DIR] [--tolerance 1.25] [--record]
"""
import argparse
import glob
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
BASELINE = os.path.join(HERE, "baseline.json")


def current(target_dir):
    out = {}
    for bench in glob.glob(os.path.join(target_dir, "criterion", "**", "new", "benchmark.json"), recursive=True):
        new = os.path.dirname(bench)
        with open(bench) as f:
            full_id = json.load(f)["full_id"]
        with open(os.path.join(new, "estimates.json")) as f:
            out[full_id] = json.load(f)["mean"]["point_estimate"] / 1e6  # ns → ms
    return out


def main():
    ap = argparse.ArgumentParser()
    default_dir = os.environ.get("CARGO_TARGET_DIR", os.path.join(HERE, "..", "target"))
    ap.add_argument("--target-dir", default=default_dir)
    ap.add_argument("--tolerance", type=float, default=1.25)
    ap.add_argument("--record", action="store_true")
    args = ap.parse_args()
    now = current(args.target_dir)
    if not now:
        sys.exit(f"no criterion results under {args.target_dir}/criterion: run cargo bench first")
    if args.record:
        with open(BASELINE, "w") as f:
            json.dump({k: round(v, 6) for k, v in sorted(now.items())}, f, indent=1)
            f.write("\n")
        print(f"recorded {len(now)} benchmarks in {BASELINE}")
        return
    with open(BASELINE) as f:
        base = json.load(f)
    worse = []
    print(f"{'benchmark':<60}{'baseline ms':>12}{'now ms':>10}{'ratio':>8}")
    for name in sorted(set(base) | set(now)):
        b, n = base.get(name), now.get(name)
        if b is None or n is None:
            fmt = lambda v: "-" if v is None else f"{v:.4f}"
            print(f"{name:<60}{fmt(b):>12}{fmt(n):>10}  (only on one side)")
            continue
        ratio = n / b
        mark = "  REGRESSION" if ratio > args.tolerance else ""
        print(f"{name:<60}{b:>12.4f}{n:>10.4f}{ratio:>8.2f}{mark}")
        if mark:
            worse.append(name)
    if worse:
        sys.exit(f"{len(worse)} benchmark(s) slower than {args.tolerance}× the baseline: {', '.join(worse)}")


if __name__ == "__main__":
    main()
