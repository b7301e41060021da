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


def _evidence_budgets(budgets: np.ndarray):
    """(budget, its index in metrics.json's budgets, its key) of each of ``EVIDENCE_BUDGETS``
    the run has."""
    for b in EVIDENCE_BUDGETS:
        hit = np.flatnonzero(np.isclose(budgets, b))
        if len(hit):
            yield b, int(hit[0]), f"{b:g}"


def _paper_entries(m: dict, lines: list[str], width: int):
    """(label, metrics.json entry) of each paper threshold the run has; a line in ``lines`` for
    each it has not."""
    for a, s in PAPER_THRESHOLDS:
        th, label = _threshold_entry(m, a, s), Threshold(a, s).label
        if th is None:
            lines.append(f"  {label:<{width}}  no hazard head for this threshold in the run")
        else:
            yield label, th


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
    for label, th in _paper_entries(m, lines, 20):
        r = th["reduction"]
        pick = (lambda k: r[k][at[0]] if k in r else None) if len(at) else (lambda k: None)
        lines.append(f"  {label:<20}{_pct(th['failure_rate'], False):>10}" + "".join(
            f"{_pct(pick(k), False):>10}" for k in ("learned", "mc_dropout", "regular_interval", "oracle")))
    missing = [th for th in PAPER_THRESHOLDS if _threshold_entry(m, *th) is None]
    if missing:
        lines += ["", "  n/a: the run has no hazard head for "
                  + ", ".join(th.label for th in missing)]
    lines += _headline_lines(m)
    lines += _evidence_lines(m)
    return "\n".join(lines)


# The report's view of the event evidence (docs/evaluation.md): budgets and lead it reads.
EVIDENCE_BUDGETS, EVIDENCE_LEAD_S = (0.10, 0.25, 0.40), 2.0
EVIDENCE_BUDGET = 0.25  # the budget of the shorter tables (the paper's figures at 25 %)
BASELINE_LEGEND = ("  steer_rate |A(t−1) − A(t−2)|, steer_mag |A(t−1)|, speed_change |S(t−1) − S(t−2)|,",
                   "  persistence * g(t−1) (needs the human's signals: shadow mode only), "
                   "mc_sigma σ_A/T_a + σ_S/T_s,",
                   "  signals_only: the failure model without its camera; *_now: the heads for a "
                   "failure at t itself")
HONEST_HEADLINE = ("  A gain depends on the failure rate: where failures are rare a budget can hold "
                   "all of them (the oracle's gain",
                   "  is infinite once the budget reaches the failure rate), so gains over datasets "
                   "with different base rates do not compare.")
BLIND = ("regular_interval", "random", "oracle")
FEW_DRIVES = 10  # fewer drives than this: the report says the intervals understate uncertainty


def _with_interval(v, iv) -> str:
    if v is None:
        return "n/a"
    if not iv or iv[0] is None or iv[1] is None:
        return _pct(v, False)
    return f"{_pct(v, False)} [{iv[0] * 100:.1f}, {iv[1] * 100:.1f}]"


def _gain_interval(v, iv, removed=None, removed_iv=None) -> str:
    """A gain with its interval; metrics.json's null is +inf where the reduction (end) is 1."""
    def value(g, r):
        return math.inf if g is None and r is not None and r >= 1.0 else g

    g = value(v, removed)
    if g is None:
        return "n/a"
    if not iv or not removed_iv:
        return _pct(g)
    lo, hi = (value(iv[i], removed_iv[i]) for i in (0, 1))
    ends = ["n/a" if e is None else ("+inf" if math.isinf(e) else f"{e * 100:+.1f}") for e in (lo, hi)]
    return f"{_pct(g)} [{ends[0]}, {ends[1]}]"


def _number_interval(v, iv, digits: int = 2) -> str:
    if v is None:
        return "n/a"
    if not iv or iv[0] is None or iv[1] is None:
        return f"{v:.{digits}f}"
    return f"{v:.{digits}f} [{iv[0]:.{digits}f}, {iv[1]:.{digits}f}]"


def _get(tree, *path):
    for k in path:
        tree = tree.get(k) if isinstance(tree, dict) else None
        if tree is None:
            return None
    return tree


def _headline_lines(m: dict) -> list[str]:
    """Beside every safety gain of Table 2's budgets at 10 / 25 / 40 %: the failure rate (the
    base rate), what the oracle removes, learned ÷ oracle, the gain with its interval."""
    budgets = np.asarray(m.get("budgets", []), dtype=float)
    w = (18, 14, 8, 10, 10, 18, 26)
    lines = ["", "What each gain rests on: the failure rate, the oracle, learned ÷ oracle "
             "(95 % drive-bootstrap intervals in brackets)", *HONEST_HEADLINE,
             "  " + f"{'threshold':<{w[0]}}{'failure rate':>{w[1]}}{'budget':>{w[2]}}"
             f"{'learned':>{w[3]}}{'oracle':>{w[4]}}{'learned÷oracle':>{w[5]}}   gain [95 %]"]
    for label, th in _paper_entries(m, lines, w[0]):
        for b, i, key in _evidence_budgets(budgets):
            r, o = th["reduction"]["learned"][i], th["reduction"]["oracle"][i]
            ratio = r / o if r is not None and o else None
            gain = _gain_interval(th["safety_gain"]["learned"][i],
                                  _get(th, "intervals", "safety_gain", "learned", key), r,
                                  _get(th, "intervals", "reduction", "learned", key))
            lines.append(("  " + f"{label:<{w[0]}}{_pct(th['failure_rate'], False):>{w[1]}}"
                          f"{b:>{w[2]}.0%}{_pct(r, False):>{w[3]}}{_pct(o, False):>{w[4]}}"
                          f"{_pct(ratio, False):>{w[5]}}   {gain}").rstrip())
            label = ""
    return lines


def _evidence_lines(m: dict) -> list[str]:
    """Per paper threshold and budget (10 / 25 / 40 %), every method of the run: failing frames
    and fresh onsets in the handed-over frames, the safety gain, onset recall 2 s ahead, false
    alarms per hour and F3 of the top-b alarms; then the onset AUROC / AUPRC — each with its 95 %
    drive-bootstrap interval."""
    entries = [(Threshold(a, s), _threshold_entry(m, a, s)) for a, s in PAPER_THRESHOLDS]
    entries = [(th, e) for th, e in entries if e is not None and "events" in e]
    if not entries:
        return ["", "Fair evidence (event metrics, baselines): not in this run's metrics.json — "
                "written before them; recompute with compute_metrics"]
    budgets = np.asarray(m.get("budgets", []), dtype=float)
    l_key = f"{EVIDENCE_LEAD_S:g}"
    lines = ["", "Fair evidence: every method at 10, 25 and 40 % budgets — failing frames and fresh "
             f"onsets in the handed-over frames, the gain, onset recall {l_key} s ahead, false "
             "alarms per hour",
             f"  and F3 ({l_key} s) of the top-b alarms (95 % drive-bootstrap intervals in "
             "brackets; docs/evaluation.md defines each figure)"]
    n_drives = m.get("n_drives") or 0
    if n_drives < FEW_DRIVES:
        lines.append(f"  Only {n_drives} drive{'' if n_drives == 1 else 's'} to resample: the "
                     "intervals understate the uncertainty (a drive bootstrap needs many drives)")
    w = (19, 22, 22, 32, 22, 26, 20)
    head = ("    " + f"{'method':<{w[0]}}{'failures removed':<{w[1]}}{'fresh onsets removed':<{w[2]}}"
            f"{'gain over regular':<{w[3]}}{f'onset recall {l_key} s':<{w[4]}}"
            f"{'false alarms/h':<{w[5]}}{f'F3 ({l_key} s)':<{w[6]}}")
    for th, e in entries:
        ev, iv = e["events"], e.get("intervals", {})
        median = ev.get("median_episode_frames")
        median = "n/a" if median is None else f"{median:g} frame{'' if median == 1 else 's'}"
        methods = [k for k in e["safety_gain"] if k not in BLIND]
        lines += ["", f"  {th.label}: failure rate {_pct(e['failure_rate'], False)}, "
                  f"{e['n_failures']:,} failing frames in {ev['n_episodes']:,} episodes (median "
                  f"{median}), {ev['n_onsets']:,} fresh onsets, "
                  f"{_num(ev.get('failure_free_hours'), 2)} h failure-free"]
        for b, i, key in _evidence_budgets(budgets):
            lines += [f"   at {b:.0%} manual driving", head.rstrip()]
            for name in methods + ["regular_interval", "oracle"]:
                if name not in e["reduction"]:
                    continue
                r = e["reduction"][name][i]
                o = e.get("onset_reduction", {}).get(name, [None] * len(budgets))[i]
                label = name + (" *" if name == "persistence" else "")
                row = ("    " + f"{label:<{w[0]}}"
                       f"{_with_interval(r, _get(iv, 'reduction', name, key)):<{w[1]}}"
                       f"{_with_interval(o, _get(iv, 'onset_reduction', name, key)):<{w[2]}}")
                if name in e["safety_gain"]:
                    row += f"{_gain_interval(e['safety_gain'][name][i], _get(iv, 'safety_gain', name, key), r, _get(iv, 'reduction', name, key)):<{w[3]}}"
                alarm = ev["by_budget"].get(key, {}).get(name)
                if alarm:
                    rec = _with_interval(alarm["onset_recall"].get(l_key),
                                         _get(iv, "onset_recall", "by_budget", key, name, l_key))
                    eiv = _get(iv, "events", "by_budget", key, name) or {}
                    far = _number_interval(alarm.get("false_alarms_per_hour"),
                                           eiv.get("false_alarms_per_hour"), 1)
                    f3 = _number_interval(alarm["f3"].get(l_key), _get(eiv, "f3", l_key))
                    row += f"{rec:<{w[4]}}{far:<{w[5]}}{f3:<{w[6]}}"
                lines.append(row.rstrip())
        lines += [f"   onset warning (a fresh onset within {l_key} s), over all frames",
                  "    " + f"{'method':<{w[0]}}{'AUROC':<{w[1]}}AUPRC"]
        for name in methods:
            ow = ev.get("onset_warning", {}).get(name, {})
            wiv = _get(iv, "onset_warning", name) or {}
            label = name + (" *" if name == "persistence" else "")
            lines.append(("    " + f"{label:<{w[0]}}"
                          f"{_number_interval(ow.get('auroc'), wiv.get('auroc')):<{w[1]}}"
                          f"{_number_interval(ow.get('auprc'), wiv.get('auprc')):<{w[2]}}").rstrip())
        fixed = ev.get("at_alarm_threshold")
        if fixed:
            far = m.get("evidence", {}).get("far_per_hour")
            lines.append(f"   at the alarm thresholds chosen on Dataset 2 (at most {_num(far, 1)} "
                         "false alarms/h there):")
            for name, alarm in fixed.items():
                rec = _with_interval(alarm["onset_recall"].get(l_key),
                                     _get(iv, "onset_recall", "at_alarm_threshold", name, l_key))
                eiv = _get(iv, "events", "at_alarm_threshold", name) or {}
                far_v = _number_interval(alarm.get("false_alarms_per_hour"),
                                         eiv.get("false_alarms_per_hour"), 1)
                f3 = _number_interval(alarm["f3"].get(l_key), _get(eiv, "f3", l_key))
                lines.append(("    " + f"{name:<{w[0]}}{'':<{w[1] + w[2] + w[3]}}{rec:<{w[4]}}"
                              f"{far_v:<{w[5]}}{f3:<{w[6]}}").rstrip())
    lines += ["", *BASELINE_LEGEND]
    return lines
