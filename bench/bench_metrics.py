"""Cost of the paper's metrics on 1,000,000 frames against a sort-bound baseline, same process.

Measured: failure_flags + horizon_flags (2 s, per drive) + three reduction curves (learned heads
of a run, 101 budgets) through ``reduction_curves``. Baseline: three ``np.argsort`` of the same
scores plus the elementwise passes any sort-based curve needs — the flag expression written
inline and, per curve, the failures gathered in sort order and summed (``np.cumsum(g[order])``).
Prints the median of several repeats and the ratio (goal: ≤ 1.5). Run with ``nice``.

    python bench/bench_metrics.py [--frames 1000000] [--repeats 7] [--run-store]

``--run-store`` also times writing and opening a synthetic run of that size (all synthetic hazard
heads: ``compute_metrics`` is most of the write). ``--evidence`` times the event-level evidence
of the three paper heads (``events.RunEvidence``: fresh onsets, top-b alarms, onset recall, false
alarms, onset AUROC, the drive bootstrap of every reduction and onset recall) against the same
sort-bound baseline.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from drivefail_core.constants import HORIZON, PAPER_THRESHOLDS
from drivefail_core.metrics import failure_flags, horizon_flags, reduction_curves
from drivefail_core.testing import synthetic_frames

HEADS = tuple(th.column for th in PAPER_THRESHOLDS)


def sort_baseline(a, ap_, s, sp, scores) -> None:
    """The baseline: the flag expression inline, then per score an argsort and the failures
    gathered in sort order and summed."""
    g = (np.abs(a - ap_) >= 5.0) | (np.abs(s - sp) >= 2.0)
    for v in scores.values():
        np.cumsum(g[np.argsort(v)])


def median_time(fn, repeats: int, clock=time.perf_counter) -> float:
    """Median seconds per call of ``fn`` by ``clock`` (wall time; ``time.process_time``: the
    process's CPU time, about what a call takes on a free core of a shared machine)."""
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--dtype", action="append", choices=["float32", "float64"],
                    help="score dtype(s) to time (default: both; runs store heads as float32)")
    ap.add_argument("--run-store", action="store_true",
                    help="also time write_run / open_run / Run.frames on a synthetic run")
    ap.add_argument("--evidence", action="store_true",
                    help="also time the event metrics and drive-bootstrap intervals (3 paper heads)")
    args = ap.parse_args()

    df = synthetic_frames(args.frames, seed=0, grid=False, scenes=False)
    a, ap_, s, sp = (df[c].to_numpy() for c in ("steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh"))
    segment = df["drive_id"].factorize()[0]
    budgets = np.linspace(0, 1, 101)
    for dtype in args.dtype or ["float32", "float64"]:
        scores = {c: df[c].to_numpy().astype(dtype) for c in HEADS}
        time_one(a, ap_, s, sp, segment, scores, budgets, args)
    if args.evidence:
        time_evidence(df, a, ap_, s, sp, segment, args)
    if args.run_store:
        time_run_store(args.frames)


def time_evidence(df, a, ap_, s, sp, segment, args) -> None:
    from drivefail_core.baselines import (consecutive_segments, input_baselines, previous_errors,
                                          threshold_baselines)
    from drivefail_core.events import RunEvidence, Segments
    from drivefail_core.metrics import Ranking, handover_table
    from drivefail_core.runs import BUDGETS

    budgets = np.array(BUDGETS)
    heads = [(th.column, *th) for th in PAPER_THRESHOLDS]
    scores = {c: df[c].to_numpy() for c in HEADS}

    def measured():
        seg = Segments(segment, len(df))
        past = consecutive_segments(df)
        errors = previous_errors(df, past)
        shared = {"mc_dropout": Ranking(df["mc_score"].to_numpy()),
                  **{k: Ranking(v) for k, v in input_baselines(df, segment=past).items()}}
        evidence = RunEvidence(seg, 4, shared)
        for column, t_a, t_s in heads:
            g = failure_flags(a, ap_, s, sp, t_a, t_s)
            rankings = {"learned": Ranking(scores[column]), **shared,
                        **{k: Ranking(v) for k, v in
                           threshold_baselines(df, t_a, t_s, errors=errors).items()}}
            table = handover_table(g, budgets, rankings)
            evidence.threshold_entry(column, g, rankings, budgets, table)

    def baseline():
        sort_baseline(a, ap_, s, sp, scores)

    measured()  # warm up
    repeats = max(1, min(args.repeats, 3))
    t_m = [median_time(measured, 1) for _ in range(repeats)]
    t_b = [median_time(baseline, 1) for _ in range(repeats)]
    m, b = float(np.median(t_m)), float(np.median(t_b))
    print(f"evidence, 3 paper heads × 6 scores (heuristics, events, 200 drive resamples): "
          f"{m * 1000:.0f} ms (median of {repeats})")
    print(f"baseline (3 argsort + elementwise passes): {b * 1000:.1f} ms;  ratio {m / b:.1f}\n")


def time_run_store(n_frames: int) -> None:
    import tempfile

    from drivefail_core.runs import compute_metrics, open_run, write_run
    from drivefail_core.testing import synthetic_heads

    df = synthetic_frames(n_frames, seed=0)
    meta = {"source": "bench", "hazard_heads": synthetic_heads()}
    t0 = time.perf_counter()
    compute_metrics(df, meta)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as root:
        write_run(root, "bench", df, meta)
        t2 = time.perf_counter()
        run = open_run("bench", data_root=root)
        t3 = time.perf_counter()
        run.frames
        t4 = time.perf_counter()
    print(f"run store, {n_frames:,} frames, {len(meta['hazard_heads'])} hazard heads:")
    print(f"  compute_metrics {t1 - t0:.2f} s   write_run {t2 - t1:.2f} s   "
          f"open_run {(t3 - t2) * 1000:.1f} ms   Run.frames {t4 - t3:.2f} s")


def time_one(a, ap_, s, sp, segment, scores, budgets, args) -> None:

    def measured():
        g = failure_flags(a, ap_, s, sp, 5.0, 2.0)
        horizon_flags(g, m=HORIZON, segment=segment)
        return reduction_curves(scores, g, budgets)

    def baseline():
        sort_baseline(a, ap_, s, sp, scores)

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
