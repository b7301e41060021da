"""Failures as events: episodes, fresh onsets, onset recall, false alarms per hour, F3.

Counting frames rewards flagging a failure that is already under way: failures come in bursts, so
a score that repeats "the last frame failed" removes many failing frames. The misbehaviour
predictors of SelfOracle (ICSE 2020), ThirdEye (ASE 2022) and Grewal, Tonella and Stocco
(ICST 2024) are scored on events instead, and so are ours here. Definitions, with the exact
formulas, are in ``docs/evaluation.md``; brute-force references are in ``tests/core/test_events.py``.

Numpy in, numpy out. Per frame arrays are in time order; ``segment`` holds one id per frame (the
drive) and each run of equal ids is one drive, as in :func:`drivefail_core.metrics.horizon_flags`:
no episode, onset window or alarm reaches into the next drive. Nothing loops over frames.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .constants import FPS, HORIZON, HORIZON_S
from .errors import DrivefailError
from .metrics import Ranking, _budgets, _flags, _same_length, _vector, positive_rows

__all__ = [
    "Segments", "episodes", "fresh_onsets", "onset_recall", "onset_reduction", "false_alarms",
    "false_alarms_per_hour", "false_alarm_curve", "alarm_threshold_for_far", "budget_threshold",
    "f_beta", "alarm_thresholds", "LEADS_S", "ALARM_BUDGETS",
]

LEADS_S = (0.5, 1.0, 2.0, 3.0)        # onset recall: an alarm this long before the onset counts
ALARM_BUDGETS = (0.10, 0.25, 0.40)    # top-b alarms (the handover view) and interval budgets
F_BETA = 3.0                          # F3: a missed onset costs 9 times a false alarm


# --- drives -------------------------------------------------------------------------------------

class Segments:
    """Where every frame's drive starts and ends, from per-frame drive ids (computed once).

    ``first``/``last``: the frame opens/closes its drive; ``start``/``end``: row of its drive's
    first/last frame; ``code``: 0, 1, … per drive in order; ``count``: number of drives.
    """

    def __init__(self, segment, n: int):
        n = int(n)
        first = np.zeros(n, dtype=bool)
        if segment is not None:
            seg = np.asarray(segment)
            if seg.ndim != 1 or len(seg) != n:
                raise DrivefailError(f"segment: expected {n} ids (one per frame), got shape {seg.shape}")
            if n:
                first[1:] = seg[1:] != seg[:-1]
        if n:
            first[0] = True
        last = np.zeros(n, dtype=bool)
        if n:
            last[:-1] = first[1:]
            last[-1] = True
        idx = np.arange(n)
        self.n = n
        self.first, self.last = first, last
        self.start = np.maximum.accumulate(np.where(first, idx, 0)) if n else idx
        self.end = np.minimum.accumulate(np.where(last, idx, n)[::-1])[::-1] if n else idx
        self.code = np.cumsum(first) - 1
        self.count = int(first.sum())

    def settled(self, gap: int) -> np.ndarray:
        """Per frame: at least ``gap`` frames of its drive precede it (one byte a frame where
        ``start`` takes eight: the fresh onsets' gather; kept for the last gap asked)."""
        kept = self.__dict__.setdefault("_settled", {})
        if gap not in kept:
            since = np.arange(self.n) - self.start
            kept.clear()
            kept[gap] = since >= gap
        return kept[gap]

    @classmethod
    def of(cls, segment, n: int) -> "Segments":
        if isinstance(segment, Segments):
            if segment.n != n:
                raise DrivefailError(f"segment: expected {n} frames, got segments of {segment.n}")
            return segment
        return cls(segment, n)


def _shift(x: np.ndarray, seg: Segments, k: int, fill) -> np.ndarray:
    """x[t − k] within the drive (k > 0: the past, k < 0: the future); ``fill`` outside it."""
    n = len(x)
    out = np.empty(n, dtype=np.result_type(x, np.asarray(fill)))
    if abs(k) >= n:
        out[:] = fill
        return out
    if k > 0:
        out[k:] = x[:-k]
        out[:k] = fill
        first = np.flatnonzero(seg.first)
        for j in range(k):  # the first k rows of every drive (k is 1 or 2): O(drives)
            rows = first + j
            out[rows[rows <= seg.end[first]]] = fill
    elif k < 0:
        out[:k] = x[-k:]
        out[k:] = fill
        last = np.flatnonzero(seg.last)
        for j in range(-k):
            rows = last - j
            out[rows[rows >= seg.start[last]]] = fill
    else:
        out[:] = x
    return out


# --- episodes and onsets --------------------------------------------------------------------------

def episodes(flags, segment=None) -> tuple[np.ndarray, np.ndarray]:
    """Failure episodes, the maximal runs of g = 1 within a drive: ``(start, stop)`` row arrays.

    Episode i is rows ``start[i]:stop[i]`` (``stop`` exclusive, as a Python slice); a run that
    crosses into the next drive is two episodes.
    """
    g = _flags(flags)
    seg = Segments.of(segment, len(g))
    return _runs(g, seg)


def _runs(g: np.ndarray, seg: Segments, f: np.ndarray | None = None
          ) -> tuple[np.ndarray, np.ndarray]:
    # over the failing rows ``f`` only (a fraction of N): a run breaks at a gap or a new drive
    f = positive_rows(g) if f is None else f
    brk = np.diff(f) > 1
    brk |= seg.first[f[1:]]  # next to each other, yet the second opens a drive (a bool gather)
    return f[np.r_[True, brk]] if len(f) else f, (f[np.r_[brk, True]] + 1) if len(f) else f


def fresh_onsets(flags, segment=None, gap: int = HORIZON) -> np.ndarray:
    """Fresh onsets: frames t with g_t = 1 and g = 0 on the ``gap`` frames t − gap … t − 1, all of
    them inside t's drive (default 8 frames = 2 s). Boolean, one per frame.

    The start of a drive is not failure-free by assumption: an episode that begins in the first
    ``gap`` frames of a drive has no fresh onset (what came before the recording is unknown).
    ``gap=0``: every failing frame.
    """
    g = _flags(flags)
    return _fresh_onsets(positive_rows(g), Segments.of(segment, len(g)), _whole(gap, "gap"))


def _fresh_onsets(f: np.ndarray, seg: Segments, gap: int) -> np.ndarray:
    # over the failing rows ``f`` only: fresh when the previous failing row is more than ``gap``
    # back (a failure in the window would be it) and the window lies inside the drive
    fresh = seg.settled(gap)[f]
    fresh &= np.r_[True, np.diff(f) > gap]
    out = np.zeros(seg.n, dtype=bool)
    out[f[fresh]] = True
    return out


def _whole(v, name: str) -> int:
    if int(v) != v or v < 0:
        raise DrivefailError(f"{name}: expected a whole number of frames ≥ 0, got {v}")
    return int(v)


def _leads(lead_frames) -> tuple[np.ndarray, bool]:
    scalar = np.ndim(lead_frames) == 0
    leads = np.atleast_1d(np.asarray(lead_frames))
    for v in leads:
        _whole(v, "lead_frames")
    return leads.astype(np.int64), scalar


def onset_lead(alarms, onsets, segment=None) -> np.ndarray:
    """For every onset (in row order): frames from the last alarm strictly before it in the same
    drive to the onset (1 = the frame before), inf when no alarm precedes it in the drive."""
    a = _flags(alarms, "alarms")
    o = _flags(onsets, "onsets")
    _same_length(alarms=a, onsets=o)
    return _lead(np.flatnonzero(a), np.flatnonzero(o), Segments.of(segment, len(a)))


def _lead(alarm_rows: np.ndarray, rows: np.ndarray, seg: Segments) -> np.ndarray:
    """:func:`onset_lead` from the alarms' and the onsets' rows (ascending)."""
    # the last alarm strictly before each onset: a binary search in the alarms' rows
    j = np.searchsorted(alarm_rows, rows, side="left") - 1
    before = np.where(j >= 0, alarm_rows[np.maximum(j, 0)] if len(alarm_rows) else -1, -1)
    return np.where(before >= seg.start[rows], (rows - before).astype(np.float64), np.inf)


def onset_recall(alarms, onsets, segment=None, lead_frames=HORIZON):
    """Fraction of onsets with an alarm on at least one frame of [onset − L, onset − 1] in the
    same drive, for lead L = ``lead_frames`` (a number, or an array of leads → an array).

    ``onsets``: boolean per frame, usually :func:`fresh_onsets`. NaN without onsets.
    """
    leads, scalar = _leads(lead_frames)
    dist = onset_lead(alarms, onsets, segment)
    if len(dist) == 0:
        out = np.full(len(leads), np.nan)
    else:
        out = (dist[:, None] <= leads[None, :]).mean(axis=0)
    return float(out[0]) if scalar else out


def onset_reduction(scores, flags, budgets, segment=None, gap: int = HORIZON):
    """Fresh-onset reduction: the fraction of fresh onsets among the b·N frames ranked highest —
    ``Ranking(scores).reduction(fresh_onsets(flags, segment, gap), budgets)``, exactly."""
    ranking = scores if isinstance(scores, Ranking) else Ranking(scores)
    return ranking.reduction(fresh_onsets(flags, segment, gap), budgets)


# --- alarms ---------------------------------------------------------------------------------------

def budget_threshold(scores, budget: float) -> float:
    """The score cut of top-b alarms: the ⌈b·N⌉-th highest score (+inf at b = 0).

    Alarms are ``scores ≥ cut``: at least b·N frames (all frames tied with the cut alarm), the same
    tie group :meth:`Ranking.reduction` interpolates in.
    """
    ranking = scores if isinstance(scores, Ranking) else Ranking(scores)
    b, _ = _budgets(budget)
    if ranking.n == 0 or b[0] <= 0:
        return math.inf
    rank = min(max(int(np.ceil(b[0] * ranking.n)) - 1, 0), ranking.n - 1)
    return float(ranking.value_at(ranking.n - 1 - rank))  # a partition while few are asked


def _false_runs(start: np.ndarray, stop: np.ndarray, cum: np.ndarray, seg: Segments,
                horizon: int) -> np.ndarray:
    """Which alarm runs rows start:stop are false: no failure on start … stop − 1 + horizon
    (cut at the drive's end). ``cum``: cumulative failures with a leading 0."""
    if len(start) == 0:
        return np.zeros(0, dtype=bool)
    end = np.minimum(stop - 1 + horizon, seg.end[start])
    return cum[end + 1] - cum[start] == 0


def false_alarms(alarms, flags, segment=None, horizon: int = HORIZON) -> tuple[int, int]:
    """(alarm runs, false alarm runs). Consecutive alarming frames of a drive are one alarm; it is
    false when no frame from its first to ``horizon`` frames after its last fails."""
    a = _flags(alarms, "alarms")
    g = _flags(flags)
    _same_length(alarms=a, flags=g)
    horizon = _whole(horizon, "horizon")
    seg = Segments.of(segment, len(a))
    start, stop = _runs(a, seg)
    cum = np.concatenate(([0], np.cumsum(g)))
    return len(start), int(_false_runs(start, stop, cum, seg, horizon).sum())


def failure_free_hours(flags, fps: float = FPS) -> float:
    """Hours of driving outside failure episodes: frames with g = 0, times 1 / fps."""
    g = _flags(flags)
    return float(np.count_nonzero(~g)) / fps / 3600.0


def false_alarms_per_hour(alarms, flags, segment=None, horizon: int = HORIZON,
                          fps: float = FPS) -> float:
    """False alarm runs (:func:`false_alarms`) per hour of failure-free driving
    (:func:`failure_free_hours`). NaN when every frame fails."""
    hours = failure_free_hours(flags, fps)
    _, n_false = false_alarms(alarms, flags, segment, horizon)
    return n_false / hours if hours > 0 else math.nan


def false_alarm_curve(scores, flags, segment=None, horizon: int = HORIZON,
                      fps: float = FPS) -> tuple[np.ndarray, np.ndarray]:
    """False alarms per hour of the alarms ``scores ≥ v`` for every threshold v that matters:
    ``(v, rate)``, v the distinct scores ascending and then +inf (no alarm, rate 0).

    One sort, no loop over thresholds. An alarm run starting at row i exists for v in
    (s_{i−1}, s_i] (s_{i−1} = −inf at a drive's start); with f the first failure at or after i in
    the drive, it is true iff v ≤ c_i = min(s_i … s_{f−horizon}) (c_i = −inf without such f, and
    the empty minimum +inf when f − horizon < i). So row i starts a false alarm exactly for
    v in (max(s_{i−1}, c_i), s_i], and the count at v is a difference of two searches.
    """
    s = _vector(scores, "scores", finite=False).astype(np.float64)
    g = _flags(flags)
    _same_length(scores=s, flags=g)
    horizon = _whole(horizon, "horizon")
    n = len(s)
    values = np.append(np.unique(s), np.inf)
    hours = failure_free_hours(g, fps)
    if n == 0:
        return values, np.zeros(len(values))
    seg = Segments.of(segment, n)
    idx = np.arange(n)
    prev = _shift(s, seg, 1, -np.inf)
    nxt_fail = np.minimum.accumulate(np.where(g, idx, n)[::-1])[::-1]
    ahead = nxt_fail <= seg.end
    limit = nxt_fail - horizon
    m = np.where(ahead & (idx <= limit), s, np.inf)
    c = np.where(ahead, _group_suffix_min(m, nxt_fail), -np.inf)
    lo = np.maximum(prev, c)
    keep = lo < s
    hi_sorted, lo_sorted = np.sort(s[keep]), np.sort(lo[keep])
    count = (np.searchsorted(lo_sorted, values, side="left")
             - np.searchsorted(hi_sorted, values, side="left"))
    rate = count / hours if hours > 0 else np.full(len(values), np.nan)
    return values, rate


def _group_suffix_min(x: np.ndarray, group: np.ndarray) -> np.ndarray:
    """Minimum of x from each element to the end of its group (groups: runs of equal ids)."""
    n = len(x)
    values, rank = np.unique(x, return_inverse=True)
    rank = rank.reshape(-1).astype(np.int64)
    new = np.ones(n, dtype=bool)
    new[1:] = group[1:] != group[:-1]
    gid = np.cumsum(new) - 1
    q = (gid[-1] - gid)[::-1].astype(np.int64)  # group number along the reversed array
    # later groups (larger q) get keys below every earlier one: a running minimum never leaves
    # its group
    shift = q * (len(values) + 1)
    best = np.minimum.accumulate(rank[::-1] - shift) + shift
    return values[best][::-1]


def alarm_threshold_for_far(scores, flags, segment=None, far_per_hour: float = 1.0,
                            horizon: int = HORIZON, fps: float = FPS) -> float:
    """The lowest score threshold v such that the alarms ``scores ≥ w`` give at most
    ``far_per_hour`` false alarms per hour for v and for every stricter threshold w > v.

    Choose it on Dataset 2 and apply it to Dataset 3 — never choose it on the data it is scored
    on. +inf (never alarm) when even the highest score alone is too many alarms.
    """
    if not (np.isfinite(far_per_hour) and far_per_hour >= 0):
        raise DrivefailError(f"far_per_hour: expected a finite rate ≥ 0, got {far_per_hour}")
    values, rate = false_alarm_curve(scores, flags, segment, horizon, fps)
    if np.isnan(rate).all():
        raise DrivefailError("alarm_threshold_for_far: every frame fails — no failure-free "
                             "driving to count false alarms on")
    ok = (rate <= far_per_hour)[::-1]  # from +inf (always ok) down
    k = len(ok) if ok.all() else int(np.argmin(ok))
    return float(values[::-1][k - 1])


def f_beta(n_detected, n_missed, n_false, beta: float = F_BETA) -> float:
    """F_β of onset detection: (1 + β²)·TP / ((1 + β²)·TP + β²·FN + FP), TP = detected onsets,
    FN = missed onsets, FP = false alarm runs. β = 3: TP / (TP + 0.9·FN + 0.1·FP). NaN for 0/0."""
    b2 = beta * beta
    den = (1 + b2) * n_detected + b2 * n_missed + n_false
    return float((1 + b2) * n_detected / den) if den > 0 else math.nan


# --- the evidence blocks of metrics.json ------------------------------------------------------------

class _AlarmScore:
    """A score prepared for alarm runs at any threshold: a compare and a few passes over bytes
    per threshold, nothing stored per frame (at 10M frames a float64 copy and its two shifts
    were 240 MB per method)."""

    def __init__(self, ranking: Ranking, seg: Segments):
        self.ranking = ranking
        self.seg = seg
        self._runs: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def runs(self, v: float) -> tuple[np.ndarray, np.ndarray]:
        if v not in self._runs:
            # thresholds compare in float64 everywhere (a float32 score is widened per element)
            on = np.greater_equal(self.ranking.scores, np.float64(v))
            begins = on.copy()  # an alarm run begins where the frame before (same drive) is off
            begins[1:] &= ~on[:-1] | self.seg.first[1:]
            ends = on.copy()    # … and ends where the frame after is off
            ends[:-1] &= ~on[1:] | self.seg.last[:-1]
            self._runs[v] = (np.flatnonzero(begins), np.flatnonzero(ends) + 1)
        return self._runs[v]


class RunEvidence:
    """The event metrics and intervals of one frames table, as ``compute_metrics`` stores them.

    Built once per table; :meth:`threshold_entry` per failure threshold. Scores that do not depend
    on the threshold (MC dropout, the input heuristics) are sorted, prepared for alarms and binned
    for the bootstrap once; every method is scored on the same drive resamples.
    """

    def __init__(self, segment: Segments, fps: int, shared: Mapping[str, Ranking], *,
                 alarm_thresholds: Mapping | None = None, n_boot: int | None = None,
                 seed: int | None = None, leads_s=LEADS_S, alarm_budgets=ALARM_BUDGETS,
                 interval_budgets=None):
        from .bootstrap import N_BOOT, SEED, ClusterResamples

        self.seg, self.fps = segment, int(fps)
        self.gap = int(round(HORIZON_S * self.fps))
        self.horizon = self.gap
        self.leads_s = tuple(float(v) for v in leads_s)
        self.leads = np.array([int(round(v * self.fps)) for v in self.leads_s], dtype=np.int64)
        self.alarm_budgets = tuple(float(b) for b in alarm_budgets)
        # the budgets the reduction / gain intervals are given at (the curves' bands)
        self.interval_budgets = tuple(float(b) for b in (interval_budgets if interval_budgets
                                                        is not None else alarm_budgets))
        self.alarm_thresholds = _check_alarm_thresholds(alarm_thresholds)
        self.far_per_hour = (alarm_thresholds or {}).get("far_per_hour")
        self.n_boot = N_BOOT if n_boot is None else int(n_boot)
        self.seed = SEED if seed is None else int(seed)
        self.boot = ClusterResamples(segment.code, n_boot=self.n_boot, seed=self.seed)
        self._alarm = {name: _AlarmScore(r, segment) for name, r in shared.items()}
        self._bins = {}

    def config(self) -> dict:
        from .bootstrap import LEVEL

        return {
            "leads_s": list(self.leads_s), "onset_gap_s": self.gap / self.fps,
            "false_alarm_horizon_s": self.horizon / self.fps,
            "alarm_budgets": list(self.alarm_budgets), "f_beta": F_BETA,
            "far_per_hour": self.far_per_hour,
            "bootstrap": {"n_boot": self.n_boot, "seed": self.seed, "level": LEVEL,
                          "cluster": "drive", "budgets": list(self.interval_budgets)},
        }

    def _bins_for(self, name: str, ranking: Ranking, shared: bool):
        from .bootstrap import RankBins

        if shared and name in self._bins:
            return self._bins[name]
        bins = RankBins(self.boot, ranking, self.interval_budgets)
        if shared:
            self._bins[name] = bins
        return bins

    def threshold_entry(self, column: str, g: np.ndarray, rankings: Mapping[str, Ranking],
                        budgets: np.ndarray, table: Mapping[str, np.ndarray], *,
                        intervals: bool = True) -> dict:
        """``onset_reduction``, ``events`` and (``intervals``) ``intervals`` of one threshold, as
        plain floats (NaN where undefined)."""
        from .metrics import handover_table, horizon_flags

        seg = self.seg
        onsets = fresh_onsets(g, seg, self.gap)
        onset_rows = positive_rows(onsets)
        start, stop = _runs(g, seg)
        cum = np.concatenate(([0], np.cumsum(g)))
        hours = failure_free_hours(g, self.fps)
        onset_table = handover_table(onsets, budgets, rankings)
        labels = horizon_flags(onsets, m=self.horizon, segment=seg.code)
        lead_keys = [f"{v:g}" for v in self.leads_s]

        def summary(alarm: _AlarmScore, wmax: np.ndarray, v: float) -> tuple[dict, np.ndarray]:
            a_start, a_stop = alarm.runs(v)
            false = _false_runs(a_start, a_stop, cum, seg, self.horizon)
            n_false = int(false.sum())
            hits = wmax >= v  # (onsets, leads)
            per_drive[id(hits)] = np.bincount(self.boot.codes[a_start[false]],
                                              minlength=self.boot.n_clusters).astype(np.float64)
            tp = hits.sum(axis=0)
            miss = len(onset_rows) - tp
            recall = tp / len(onset_rows) if len(onset_rows) else np.full(len(self.leads), np.nan)
            return {
                "threshold": v, "n_alarms": int(len(a_start)), "n_false_alarms": n_false,
                "false_alarms_per_hour": n_false / hours if hours > 0 else math.nan,
                "onset_recall": dict(zip(lead_keys, map(float, recall))),
                "f3": {k: f_beta(int(t), int(f), n_false) for k, t, f in zip(lead_keys, tp, miss)},
            }, hits

        per_drive = {}  # id(hits) → false alarms per drive, for the intervals
        by_budget = {f"{b:g}": {} for b in self.alarm_budgets}
        fixed = {}
        warning = {}
        hits_budget = {k: {} for k in by_budget}
        hits_fixed = {}
        chosen = self.alarm_thresholds.get(column) or {}
        for name, ranking in rankings.items():
            alarm = self._alarm.get(name)
            if alarm is None or alarm.ranking is not ranking:
                alarm = _AlarmScore(ranking, seg)
            wmax = _window_max(ranking.scores, onset_rows, seg, self.leads)
            for b, key in zip(self.alarm_budgets, by_budget):
                by_budget[key][name], hits_budget[key][name] = summary(
                    alarm, wmax, budget_threshold(ranking, b))
            if name in chosen:
                v = math.inf if chosen[name] is None else float(chosen[name])
                fixed[name], hits_fixed[name] = summary(alarm, wmax, v)
            auroc, auprc = ranking.rank_metrics(labels)
            warning[name] = {"auroc": auroc, "auprc": auprc}
        self._per_drive, self._labels = per_drive, labels
        lengths = stop - start
        events = {
            "n_episodes": int(len(start)), "n_onsets": int(len(onset_rows)),
            "median_episode_frames": float(np.median(lengths)) if len(lengths) else math.nan,
            "failure_free_hours": hours,
            "onset_warning": warning,
            "by_budget": by_budget,
        }
        if chosen:
            events["at_alarm_threshold"] = fixed
        out = {"onset_reduction": onset_table, "events": events}
        if intervals:
            out["intervals"] = self._intervals(g, onset_rows, rankings, table, onset_table, budgets,
                                               hits_budget, hits_fixed, by_budget, fixed)
        return out

    def _intervals(self, g, onset_rows, rankings, table, onset_table, budgets, hits_budget,
                   hits_fixed, by_budget, fixed) -> dict:
        boot = self.boot
        ib = np.array(self.interval_budgets)
        keys = [f"{b:g}" for b in ib]
        hit = [np.flatnonzero(np.isclose(budgets, b)) for b in ib]
        if all(len(h) for h in hit):
            at = [int(h[0]) for h in hit]
            point = {m: np.asarray(v)[at] for m, v in table.items()}
            point_on = {m: np.asarray(v)[at] for m, v in onset_table.items()}
        else:
            from .metrics import handover_table

            onsets = np.zeros(len(g), dtype=bool)
            onsets[onset_rows] = True
            point, point_on = handover_table(g, ib, rankings), handover_table(onsets, ib, rankings)
        from .bootstrap import rank_metric_samples
        from .metrics import safety_gain

        rows_g = np.flatnonzero(g)
        red, red_on, gain = {}, {}, {}

        def pairs(lo, hi):
            return {k: [a, b] for k, a, b in zip(keys, lo, hi)}

        for name, ranking in rankings.items():
            bins = self._bins_for(name, ranking, name in self._alarm and
                                  self._alarm[name].ranking is ranking)
            for target, rows, est in ((red, rows_g, point[name]), (red_on, onset_rows, point_on[name])):
                lo, hi = boot.interval(bins.reduction_samples(rows), est)
                target[name] = pairs(lo, hi)
                if target is red:  # the gain over regular interval (which removes b in every
                    # resample) is increasing in the reduction: its interval's ends are the gains
                    # of the reduction interval's ends
                    gain[name] = pairs(safety_gain(lo, ib), safety_gain(hi, ib))
        for target, rows, est in ((red, rows_g, point), (red_on, onset_rows, point_on)):
            for name in ("regular_interval", "random", "oracle"):
                lo, hi = boot.interval(boot.baseline_samples(rows, ib, name), est[name])
                target[name] = pairs(lo, hi)
        lead_keys = [f"{v:g}" for v in self.leads_s]
        onset_code = boot.codes[onset_rows]
        onsets_drive = np.bincount(onset_code, minlength=boot.n_clusters).astype(np.float64)
        hours_drive = np.bincount(boot.codes, weights=(~g).astype(np.float64),
                                  minlength=boot.n_clusters) / self.fps / 3600.0
        w = boot.weights
        hours_r, onsets_r = w @ hours_drive, w @ onsets_drive

        def event_iv(hits, entry):
            """Onset recall, false alarms per hour and F3 of one alarm rule, per resample: sums
            over the drawn drives (the alarm threshold held fixed)."""
            est = np.array([entry["onset_recall"][k] for k in lead_keys])
            rec = pairs_l(*boot.interval(boot.ratio_samples(hits, onset_code), est))
            tp = np.zeros((boot.n_clusters, hits.shape[1]))
            for j in range(hits.shape[1]):
                tp[:, j] = np.bincount(onset_code, weights=hits[:, j].astype(np.float64),
                                       minlength=boot.n_clusters)
            nf_r = w @ self._per_drive[id(hits)]
            tp_r = w @ tp
            with np.errstate(invalid="ignore", divide="ignore"):
                far = np.where(hours_r > 0, nf_r / hours_r, np.nan)
                b2 = F_BETA * F_BETA
                den = (1 + b2) * tp_r + b2 * (onsets_r[:, None] - tp_r) + nf_r[:, None]
                f3 = np.where(den > 0, (1 + b2) * tp_r / den, np.nan)
            f3_est = np.array([entry["f3"][k] for k in lead_keys], dtype=np.float64)
            return rec, {"false_alarms_per_hour": list(boot.interval(far, entry["false_alarms_per_hour"])),
                         "f3": pairs_l(*boot.interval(f3, f3_est))}

        def pairs_l(lo, hi):
            return {k: [a, b] for k, a, b in zip(lead_keys, lo, hi)}

        recall, events = {"by_budget": {}}, {"by_budget": {}}
        for k in hits_budget:
            recall["by_budget"][k], events["by_budget"][k] = {}, {}
            for m in hits_budget[k]:
                recall["by_budget"][k][m], events["by_budget"][k][m] = event_iv(
                    hits_budget[k][m], by_budget[k][m])
        if fixed:
            recall["at_alarm_threshold"], events["at_alarm_threshold"] = {}, {}
            for m in hits_fixed:
                recall["at_alarm_threshold"][m], events["at_alarm_threshold"][m] = event_iv(
                    hits_fixed[m], fixed[m])
        warning = {}
        for name, ranking in rankings.items():
            est = ranking.rank_metrics(self._labels)
            samples = rank_metric_samples(boot, ranking, self._labels)
            lo, hi = boot.interval(samples, np.array(est))
            warning[name] = {"auroc": [lo[0], hi[0]], "auprc": [lo[1], hi[1]]}
        return {"reduction": red, "onset_reduction": red_on, "safety_gain": gain,
                "onset_recall": recall, "events": events, "onset_warning": warning}


def _check_alarm_thresholds(given) -> dict:
    """run.json's ``alarm_thresholds`` → ``{column: {method: threshold}}`` (None: never alarm)."""
    if given is None:
        return {}
    shape = '{"far_per_hour": F, "heads": {column: {method: threshold or null}}}'
    heads = given.get("heads") if isinstance(given, Mapping) else None
    if not isinstance(heads, Mapping) or not all(isinstance(v, Mapping) for v in heads.values()):
        raise DrivefailError(f"run.json: alarm_thresholds: expected {shape}, got {given!r:.200}")
    out = {}
    for column, methods in heads.items():
        out[column] = {}
        for method, v in methods.items():
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                  or math.isnan(v)):
                raise DrivefailError(f"run.json: alarm_thresholds: heads[{column!r}][{method!r}]: "
                                     f"expected a number or null, got {v!r}")
            out[column][method] = v
    return out


def _window_max(scores: np.ndarray, rows: np.ndarray, seg: Segments, leads: np.ndarray) -> np.ndarray:
    """(onsets, leads): the highest score on [row − L, row − 1] inside the drive (−inf if empty).

    An alarm ``score ≥ v`` precedes the onset within L frames iff this maximum is ≥ v.
    """
    out = np.full((len(rows), len(leads)), -np.inf)
    if len(rows) == 0 or len(leads) == 0:
        return out
    best = np.full(len(rows), -np.inf)
    start = seg.start[rows]
    upto = {}
    for k in range(1, int(leads.max()) + 1):
        at = rows - k
        valid = at >= start
        best = np.where(valid, np.maximum(best, scores[np.maximum(at, 0)]), best)
        upto[k] = best
    for j, lead in enumerate(leads):
        if lead > 0:
            out[:, j] = upto[int(lead)]
    return out


def alarm_thresholds(frames, heads, far_per_hour: float, *, fps: int = FPS) -> dict:
    """``run.json``'s ``alarm_thresholds``, chosen on a Dataset-2 frames table (same columns as
    ``frames.parquet``): for every head and method, :func:`alarm_threshold_for_far` of its score.

    Returns ``{"far_per_hour": …, "dataset": "2", "heads": {column: {method: threshold}}}``
    (a threshold that allows no alarm at all is None: never alarm). Pass Dataset 2, never 3.
    """
    import pandas as pd

    from .baselines import input_baselines, threshold_baselines
    from .metrics import failure_flags

    segment = pd.factorize(frames["drive_id"])[0]
    shared = {"mc_dropout": frames["mc_score"].to_numpy()} if "mc_score" in frames.columns else {}
    shared.update(input_baselines(frames, fps=fps))  # imported predictions have no mc_score
    out = {}
    for head in heads:
        t_a, t_s = float(head["t_a"]), float(head["t_s"])
        g = failure_flags(frames["steer_deg"], frames["steer_pred_deg"], frames["speed_kmh"],
                          frames["speed_pred_kmh"], t_a, t_s)
        scores = {"learned": frames[head["column"]].to_numpy(), **shared,
                  **threshold_baselines(frames, t_a, t_s, fps=fps)}
        horizon = int(round(HORIZON_S * fps))
        chosen = {name: alarm_threshold_for_far(s, g, segment, far_per_hour, horizon, fps)
                  for name, s in scores.items()}
        out[head["column"]] = {k: (v if math.isfinite(v) else None) for k, v in chosen.items()}
    return {"far_per_hour": float(far_per_hour), "dataset": "2", "heads": out}
