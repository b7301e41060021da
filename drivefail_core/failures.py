"""One threshold's failures over a run's frames, as the "why and where" analyses read them:
failing frames, fresh onsets, alarms at a budget, episodes — computed once, shared by
:mod:`.hotspots`, :mod:`.causes`, :mod:`.triage` and :mod:`.compare`.

Every array is per row of ``frames`` (which must be in drive, time order, as ``frames.parquet``
is written). Definitions are those of ``docs/evaluation.md``: failures are
:func:`~drivefail_core.metrics.failure_flags`, onsets :func:`~drivefail_core.events.fresh_onsets`,
alarms the top-b frames by the hazard head (:func:`~drivefail_core.events.budget_threshold`).
"""
from __future__ import annotations

import copy
import math

import numpy as np
import pandas as pd

from .constants import ALARM_BUDGET, FPS, HORIZON, Threshold
from .errors import BadDataError
from .events import Segments, _fresh_onsets, _lead, _runs, budget_threshold
from .metrics import Ranking, positive_rows

__all__ = ["FailureFrames", "nearest_head", "head_column"]


def nearest_head(heads: list[dict], t_a: float, t_s: float) -> dict | None:
    """The hazard head (a ``run.json["hazard_heads"]`` entry) for [t_a, t_s]: the exact one if
    trained, else the nearest on log-scaled axes (a head for [7°, 3 km/h] is as near to
    [3.5°, 3] as to [14°, 3]); None without heads. The one rule (architecture.md)."""
    if not heads:
        return None
    la, ls = math.log(float(t_a)), math.log(float(t_s))
    return min(heads, key=lambda h: (math.log(h["t_a"]) - la) ** 2 + (math.log(h["t_s"]) - ls) ** 2)


def head_column(heads: list[dict], threshold) -> str | None:
    """The column of :func:`nearest_head` for ``threshold`` (None without heads)."""
    head = nearest_head(heads, *Threshold._make(threshold))
    return None if head is None else head["column"]


class FailureFrames:
    """Failures of one threshold, the onsets and the alarms of one score at one budget.

    ``g`` failing frames (``failing_rows`` their rows); ``onsets`` fresh onsets (``onset_rows``);
    ``alarms`` score ≥ ``alarm_threshold`` (the top ``budget`` of frames; all False without a
    score; ``alarm_rows``); ``lead`` per onset (row order) the
    frames since the last alarm before it (inf: none in the drive); ``start``/``stop`` the
    failure episodes (rows, stop exclusive). ``segments`` (an :class:`~.events.Segments` of the
    drives) and ``ranking`` (a :class:`~.metrics.Ranking` of the score column, which ``frames``
    then need not hold) may be given when the caller has them already (the app's per-run
    caches), and so may ``alarms`` — ``(alarm_threshold, alarms, their rows)`` of that score
    at ``budget``, which depend on the head and the budget, not the threshold; or a function
    that returns them, called after the failures' own passes (so they can be made meanwhile).
    What is not given is computed.
    """

    def __init__(self, frames: pd.DataFrame, threshold, column: str | None, budget: float, *,
                 segments: Segments | None = None, ranking: Ranking | None = None,
                 errors: tuple[np.ndarray, np.ndarray] | None = None,
                 flags: np.ndarray | None = None, onsets: np.ndarray | None = None,
                 alarms: tuple[float, np.ndarray, np.ndarray] | None = None):
        f = self.frames = frames
        # with the errors given, the signals need not be in ``frames`` (a comparison of two
        # 10M-frame runs keeps their errors only)
        needed = ("drive_id",) if errors is not None else (
            "drive_id", "steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh")
        for col in needed:
            if col not in f.columns:
                raise BadDataError(f"frames: missing column {col}", column=col)
        self.threshold = Threshold._make(threshold)
        self.budget = float(budget)
        if segments is None:
            codes, uniques = pd.factorize(f["drive_id"].astype(str))
            segments = Segments(codes, len(f))
            if len(uniques) != segments.count:
                raise BadDataError("frames: each drive's rows must be contiguous (drive, time "
                                   "order)", column="drive_id")
        self.seg = segments
        if errors is None:
            errors = (np.abs(f["steer_deg"].to_numpy(np.float64)
                             - f["steer_pred_deg"].to_numpy(np.float64)),
                      np.abs(f["speed_kmh"].to_numpy(np.float64)
                             - f["speed_pred_kmh"].to_numpy(np.float64)))
        self.steer_err_deg, self.speed_err_kmh = errors
        self.g = flags if flags is not None else (
            (self.steer_err_deg >= self.threshold.t_a_deg)
            | (self.speed_err_kmh >= self.threshold.t_s_kmh))   # failure_flags, on the errors
        self.failing_rows = positive_rows(self.g)  # once per threshold (shared when read-only)
        self.onsets = onsets if onsets is not None else _fresh_onsets(self.failing_rows, self.seg,
                                                                      HORIZON)
        self.onset_rows = positive_rows(self.onsets)  # … and these
        # the score column: in ``frames``, or given as its ``ranking`` (then frames need not
        # carry it: no table made only to hold it)
        has = column is not None and (ranking is not None or column in f.columns)
        self.column = column if has else None
        if self.column is not None:
            self.ranking = ranking if ranking is not None else Ranking(f[self.column])
            self.score = self.ranking.scores
        else:
            self.ranking, self.score = None, None
        self.start, self.stop = _runs(self.g, self.seg, self.failing_rows)   # the episodes
        self._drive = None
        self.per_threshold: dict = {}  # what depends on the threshold only, shared by at_budget
        self._alarm(self.budget, alarms)

    def _alarm(self, budget: float, alarms=None) -> None:
        self.budget = float(budget)
        if callable(alarms):
            alarms = alarms()
        if alarms is not None and self.ranking is not None:
            self.alarm_threshold, self.alarms, self.alarm_rows = alarms
        else:
            if self.ranking is not None:
                self.alarm_threshold = budget_threshold(self.ranking, self.budget)
                self.alarms = self.score >= self.alarm_threshold
            else:
                self.alarm_threshold = math.inf
                self.alarms = np.zeros(len(self.g), dtype=bool)
            self.alarm_rows = np.flatnonzero(self.alarms)  # once per budget: leads, warnings
        self.lead = _lead(self.alarm_rows, self.onset_rows, self.seg)

    def at_budget(self, budget: float, alarms=None) -> "FailureFrames":
        """The same failures with the alarms of another budget: only the alarms and the leads
        are redone (the failures, onsets, episodes and ``per_threshold`` are shared)."""
        out = copy.copy(self)
        out._alarm(budget, alarms)
        return out

    @property
    def drive(self) -> np.ndarray:
        """The drive id of every row, as text (made on first use)."""
        if self._drive is None:
            col = self.frames["drive_id"]
            if isinstance(col.dtype, pd.CategoricalDtype):   # a gather, not a string per row
                names = np.asarray(col.cat.categories.astype(str), dtype=object)
                self._drive = names[col.cat.codes.to_numpy()]
            else:
                self._drive = col.astype(str).to_numpy()
        return self._drive

    def drive_of(self, rows) -> np.ndarray:
        """The drive id of ``rows``, as text (a gather of those rows only)."""
        if self._drive is not None:
            return self._drive[rows]
        col = self.frames["drive_id"]
        if isinstance(col.dtype, pd.CategoricalDtype):
            names = np.asarray(col.cat.categories.astype(str), dtype=object)
            return names[col.cat.codes.to_numpy()[rows]]
        return col.iloc[rows].astype(str).to_numpy()

    def drive_codes(self, rows) -> tuple[np.ndarray, np.ndarray]:
        """(drive ids as text, each of ``rows``' index into them): :meth:`drive_of` without a
        text per row."""
        col = self.frames["drive_id"]
        if isinstance(col.dtype, pd.CategoricalDtype):
            return (np.asarray(col.cat.categories.astype(str), dtype=object),
                    col.cat.codes.to_numpy()[rows])
        names, codes = np.unique(self.drive_of(rows), return_inverse=True)
        return names, codes.reshape(-1)

    @classmethod
    def of_run(cls, run, threshold, budget: float = ALARM_BUDGET) -> "FailureFrames":
        """For an opened run (``open_run``): its frames, the head for ``threshold``."""
        return cls(run.frames, threshold, head_column(run.hazard_heads, threshold), budget)

    @property
    def n(self) -> int:
        return len(self.g)

    def warned(self, lead_frames: int = HORIZON) -> np.ndarray:
        """Per onset (row order): an alarm on one of the ``lead_frames`` frames before it."""
        return self.lead <= lead_frames

    def error_ratio(self) -> np.ndarray:
        """max(|A − Â| / T_a, |S − Ŝ| / T_s) per frame: ≥ 1 where the frame fails."""
        return np.maximum(self.steer_err_deg / self.threshold.t_a_deg,
                          self.speed_err_kmh / self.threshold.t_s_kmh)

    @property
    def fps(self) -> int:
        return FPS
