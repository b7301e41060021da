"""The paper's reported figures (Hecker, Dai, Van Gool, IV 2018) and the text layout of its tables.

Table 1 is control performance (MAE); Table 2 the safety gain of the learned failure predictor
over regular-interval handover, for manual-driving budgets of 10–40 % and three failure
thresholds. :func:`format_report` prints a run's figures beside them (``drivefail report RUN``).
"""
from __future__ import annotations

import math

import numpy as np

from .constants import FPS, PAPER_THRESHOLDS, Threshold

# Table 1: mean absolute error (speed in m/s, steering-wheel angle in degrees)
PAPER_MAE = {"speed_ms": 0.15, "steer_deg": 3.66}
PAPER_MAE_BASELINES = {"CNN+LSTM": {"speed_ms": None, "steer_deg": 4.15}}

# Table 2: safety gain (as a fraction: 0.069 = +6.9 %) per threshold, aligned with the budgets
PAPER_GAIN_BUDGETS = (0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40)
PAPER_GAIN = {
    (5.0, 2.0): (0.069, 0.110, 0.151, 0.190, 0.238, 0.296, 0.349),
    (7.0, 3.0): (0.231, 0.355, 0.512, 0.647, 0.787, 0.964, 1.162),
    (10.0, 5.0): (0.525, 0.812, 1.174, 1.537, 1.950, 2.494, 3.499),
}


def _threshold_entry(metrics: dict, t_a: float, t_s: float) -> dict | None:
    for th in metrics.get("thresholds", []):
        if math.isclose(th["t_a"], t_a) and math.isclose(th["t_s"], t_s):
            return th
    return None


def run_gain(metrics: dict, t_a: float, t_s: float, budgets=PAPER_GAIN_BUDGETS,
             method: str = "learned") -> list[float | None]:
    """A run's safety gain at ``budgets`` for one threshold (None where it has no such head or
    budget, or the gain is undefined)."""
    th = _threshold_entry(metrics, t_a, t_s)
    if th is None:
        return [None] * len(budgets)
    run_budgets = np.asarray(metrics["budgets"], dtype=float)
    gains, removed = th["safety_gain"][method], th["reduction"][method]
    out = []
    for b in budgets:
        hit = np.flatnonzero(np.isclose(run_budgets, b))
        if not len(hit):
            out.append(None)
            continue
        g, r = gains[hit[0]], removed[hit[0]]
        # metrics.json stores an infinite gain as null: the predictor left no failure at all
        out.append(math.inf if g is None and r is not None and r >= 1.0 else g)
    return out


def _pct(v, signed: bool = True) -> str:
    if v is None or not math.isfinite(v):
        return "n/a" if v is None else ("+inf" if v > 0 else "n/a")
    return f"{v:+.1%}" if signed else f"{v:.1%}"


def _num(v, digits: int = 2) -> str:
    return "N.A." if v is None else f"{v:.{digits}f}"


def format_report(run) -> str:
    """A run's MAE beside the paper's Table 1 and its gain table in the layout of Table 2."""
    m = run.metrics
    meta = run.meta
    lines = [
        f"Run {run.run_id}  ({run.path})",
        f"  source: {meta.get('source', '?')}   created: {meta.get('created', '?')}   "
        f"{m.get('n_drives', '?')} drives, {m.get('n_frames', '?'):,} frames at {meta.get('fps', FPS)} Hz"
        f"   MC dropout passes: {meta.get('mc_passes', '?')}",
        "",
        "Table 1. Control performance: mean absolute error",
        f"  {'Model':<24}{'MAE speed (m/s)':>17}{'MAE angle (deg)':>17}",
    ]
    for name, v in PAPER_MAE_BASELINES.items():
        lines.append(f"  {name + ' (paper)':<24}{_num(v['speed_ms']):>17}{_num(v['steer_deg']):>17}")
    lines.append(f"  {'Paper model':<24}{_num(PAPER_MAE['speed_ms']):>17}{_num(PAPER_MAE['steer_deg']):>17}")
    mae = m.get("mae", {})
    lines.append(f"  {'This run':<24}{_num(mae.get('speed_ms')):>17}{_num(mae.get('steer_deg')):>17}")
    lines += ["", "Table 2. Safety gain of failure prediction over regular-interval handover",
              "  (failures left by the baseline / failures left by the predictor − 1)"]

    col = 22
    header = f"  {'Manual driving':<16}" + "".join(
        f"{Threshold(a, s).label:^{col}}" for a, s in PAPER_THRESHOLDS)
    sub = f"  {'':<16}" + "".join(f"{'ours':>10}{'paper':>10}  " for _ in PAPER_THRESHOLDS)
    lines += [header.rstrip(), sub.rstrip()]
    ours = {th: run_gain(m, *th) for th in PAPER_THRESHOLDS}
    for i, b in enumerate(PAPER_GAIN_BUDGETS):
        row = f"  {b:<16.1%}"
        for th in PAPER_THRESHOLDS:
            row += f"{_pct(ours[th][i]):>10}{_pct(PAPER_GAIN[th][i]):>10}  "
        lines.append(row.rstrip())

    lines += ["", "Failure rate and the run's other handover scores at a 25 % budget "
              "(fraction of failures removed)",
              f"  {'threshold':<20}{'failures':>10}{'learned':>10}{'MC drop.':>10}{'regular':>10}"
              f"{'oracle':>10}"]
    budgets = np.asarray(m.get("budgets", []), dtype=float)
    at = np.flatnonzero(np.isclose(budgets, 0.25))
    for a, s in PAPER_THRESHOLDS:
        th = _threshold_entry(m, a, s)
        label = Threshold(a, s).label
        if th is None:
            lines.append(f"  {label:<20}  no hazard head for this threshold in the run")
            continue
        r = th["reduction"]
        pick = (lambda k: r[k][at[0]]) if len(at) else (lambda k: None)
        lines.append(f"  {label:<20}{_pct(th['failure_rate'], False):>10}" + "".join(
            f"{_pct(pick(k), False):>10}" for k in ("learned", "mc_dropout", "regular_interval", "oracle")))
    missing = [th for th in PAPER_THRESHOLDS if _threshold_entry(m, *th) is None]
    if missing:
        lines += ["", "  n/a: the run has no hazard head for "
                  + ", ".join(th.label for th in missing)]
    return "\n".join(lines)
