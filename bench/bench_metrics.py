"""Cost of the paper's metrics on 1,000,000 frames against a sort-bound baseline, same process.

Measured: failure_flags + horizon_flags (2 s, per drive) + three reduction curves (learned heads
of a run, 101 budgets) through ``reduction_curves``. Baseline: three ``np.argsort`` of the same
scores plus the elementwise passes any sort-based curve needs — the flag expression written
inline and, per curve, the failures gathered in sort order and summed (``np.cumsum(g[order])``).
Prints the median of several repeats and the ratio (goal: ≤ 1.5). Run with ``nice``.

    python bench/bench_metrics.py [--frames 1000000] [--repeats 7]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from drivefail_core.metrics import failure_flags, horizon_flags, reduction_curves
from drivefail_core.testing import synthetic_frames

HEADS = ("hazard_ta5_ts2", "hazard_ta7_ts3", "hazard_ta10_ts5")


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--dtype", action="append", choices=["float32", "float64"],
                    help="score dtype(s) to time (default: both; runs store heads as float32)")
    args = ap.parse_args()

    df = synthetic_frames(args.frames, seed=0, grid=False, scenes=False)
    a, ap_, s, sp = (df[c].to_numpy() for c in ("steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh"))
    segment = df["drive_id"].factorize()[0]
    budgets = np.linspace(0, 1, 101)
    for dtype in args.dtype or ["float32", "float64"]:
        scores = {c: df[c].to_numpy().astype(dtype) for c in HEADS}
        time_one(a, ap_, s, sp, segment, scores, budgets, args)


def time_one(a, ap_, s, sp, segment, scores, budgets, args) -> None:

    def measured():
        g = failure_flags(a, ap_, s, sp, 5.0, 2.0)
        horizon_flags(g, m=8, segment=segment)
        return reduction_curves(scores, g, budgets)

    def baseline():
        g = (np.abs(a - ap_) >= 5.0) | (np.abs(s - sp) >= 2.0)
        for v in scores.values():
            np.cumsum(g[np.argsort(v)])

    measured(), baseline()  # warm up
    t_m, t_b = [], []
    for _ in range(args.repeats):  # interleave so that noise from other processes hits both
        t_m.append(median_time(measured, 1))
        t_b.append(median_time(baseline, 1))
    m, b = float(np.median(t_m)), float(np.median(t_b))
    print(f"frames: {args.frames:,}  drives: {segment.max() + 1}  score dtype: "
          f"{scores[HEADS[0]].dtype}  repeats: {args.repeats}")
    print(f"metrics (flags + 2 s horizon + 3 reduction curves): {m * 1000:.1f} ms (median)")
    print(f"baseline (3 argsort + elementwise passes):          {b * 1000:.1f} ms (median)")
    print(f"ratio: {m / b:.2f}  (goal ≤ 1.5)\n")


if __name__ == "__main__":
    main()
