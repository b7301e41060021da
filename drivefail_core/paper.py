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
        pick = (lambda k: r[k][at[0]] if k in r else None) if len(at) else (lambda k: None)
        lines.append(f"  {label:<20}{_pct(th['failure_rate'], False):>10}" + "".join(
            f"{_pct(pick(k), False):>10}" for k in ("learned", "mc_dropout", "regular_interval", "oracle")))
    missing = [th for th in PAPER_THRESHOLDS if _threshold_entry(m, *th) is None]
    if missing:
        lines += ["", "  n/a: the run has no hazard head for "
                  + ", ".join(th.label for th in missing)]
    lines += _evidence_lines(m)
    return "\n".join(lines)


# The report's view of the event evidence (docs/evaluation.md): budget and lead it reads.
EVIDENCE_BUDGET, EVIDENCE_LEAD_S = 0.25, 2.0
BASELINE_LEGEND = ("  steer_rate |A(t−1) − A(t−2)|, steer_mag |A(t−1)|, speed_change |S(t−1) − S(t−2)|,",
                   "  persistence * g(t−1) (needs the human's signals: shadow mode only), "
                   "mc_sigma σ_A/T_a + σ_S/T_s")


def _with_interval(v, iv) -> str:
    if v is None:
        return "n/a"
    if not iv or iv[0] is None or iv[1] is None:
        return _pct(v, False)
    return f"{_pct(v, False)} [{iv[0] * 100:.1f}, {iv[1] * 100:.1f}]"


def _evidence_lines(m: dict) -> list[str]:
    """Failures and fresh onsets removed at a 25 % budget, onset recall 2 s ahead and false alarms,
    for the learned head beside MC dropout, the input heuristics and the score-blind handovers,
    with 95 % drive-bootstrap intervals."""
    entries = [(Threshold(a, s), _threshold_entry(m, a, s)) for a, s in PAPER_THRESHOLDS]
    entries = [(th, e) for th, e in entries if e is not None and "events" in e]
    if not entries:
        return ["", "Fair evidence (event metrics, baselines): not in this run's metrics.json — "
                "written before them; recompute with compute_metrics"]
    budgets = np.asarray(m.get("budgets", []), dtype=float)
    at = np.flatnonzero(np.isclose(budgets, EVIDENCE_BUDGET))
    b_key, l_key = f"{EVIDENCE_BUDGET:g}", f"{EVIDENCE_LEAD_S:g}"
    lines = ["", f"Fair evidence at a {EVIDENCE_BUDGET * 100:g} % budget: failing frames and fresh onsets "
             f"in the handed-over frames, onset recall {EVIDENCE_LEAD_S:g} s ahead",
             "  (95 % drive-bootstrap intervals in brackets; docs/evaluation.md defines each figure)"]
    w = (18, 24, 24, 24, 10)
    for th, e in entries:
        ev, iv = e["events"], e.get("intervals", {})
        median = ev.get("median_episode_frames")
        median = "n/a" if median is None else f"{median:g} frame{'' if median == 1 else 's'}"
        lines += ["", f"  {th.label}: {e['n_failures']:,} failing frames in {ev['n_episodes']:,} "
                  f"episodes (median {median}), {ev['n_onsets']:,} fresh onsets",
                  "    " + f"{'method':<{w[0]}}{'failures removed':<{w[1]}}"
                  f"{'fresh onsets removed':<{w[2]}}{f'onset recall {l_key} s':<{w[3]}}{'false al./h':>{w[4]}}"]
        blind = ("regular_interval", "random", "oracle")
        for name in [k for k in e["reduction"] if k not in blind] + ["regular_interval", "oracle"]:
            if name not in e["reduction"]:
                continue
            r = e["reduction"][name][at[0]] if len(at) else None
            o = e.get("onset_reduction", {}).get(name, [None] * len(budgets))
            o = o[at[0]] if len(at) else None
            alarm = ev["by_budget"].get(b_key, {}).get(name)
            rec = alarm["onset_recall"].get(l_key) if alarm else None
            rec_iv = iv.get("onset_recall", {}).get("by_budget", {}).get(b_key, {}).get(name, {})
            far = alarm.get("false_alarms_per_hour") if alarm else None
            label = name + (" *" if name == "persistence" else "")
            row = ("    " + f"{label:<{w[0]}}"
                   f"{_with_interval(r, iv.get('reduction', {}).get(name, {}).get(b_key)):<{w[1]}}"
                   f"{_with_interval(o, iv.get('onset_reduction', {}).get(name, {}).get(b_key)):<{w[2]}}")
            if alarm:
                row += f"{_with_interval(rec, rec_iv.get(l_key)):<{w[3]}}{_num(far, 1):>{w[4]}}"
            lines.append(row.rstrip())
        fixed = ev.get("at_alarm_threshold")
        if fixed:
            far = m.get("evidence", {}).get("far_per_hour")
            lines.append(f"    at the alarm thresholds chosen on Dataset 2 (at most {_num(far, 1)} "
                         "false alarms/h there):")
            fixed_iv = iv.get("onset_recall", {}).get("at_alarm_threshold", {})
            for name, alarm in fixed.items():
                rec = _with_interval(alarm["onset_recall"].get(l_key), fixed_iv.get(name, {}).get(l_key))
                lines.append("    " + f"{name:<{w[0]}}{'':<{w[1] + w[2]}}{rec:<{w[3]}}"
                             f"{_num(alarm.get('false_alarms_per_hour'), 1):>{w[4]}}")
    lines += ["", *BASELINE_LEGEND]
    return lines
