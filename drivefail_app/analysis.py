"""Numbers per run, for the app: what a slider move asks, vectorised and cached per run.

:class:`RunAnalysis` is built once per run (the app keeps it in a resource cache, shared by all
sessions). Building it does the work that does not depend on the thresholds: absolute errors, one
sort per score column (a :class:`~drivefail_core.metrics.Ranking`, made on first use), and the
map grid (:class:`~.mapgrid.MapGrid`). A threshold or budget query afterwards is a handful of O(N)
numpy passes — no sort, no Python loop over frames.

The handover curves come from :func:`drivefail_core.metrics.handover_table`, the one place
``metrics.json`` is computed from too, so the app shows what the run store holds.
"""
from __future__ import annotations

import bisect
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from functools import cache, cached_property
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from drivefail_core import buffers
from drivefail_core.background import lowest_priority
from drivefail_core.baselines import (MC_SIGMA_COLUMNS, THRESHOLD_BASELINES,
                                      consecutive_segments, learned_scores, method_scores,
                                      previous_errors, shared_scores, threshold_baselines)
from drivefail_core.constants import (ENSEMBLE_COLUMN, FPS, HORIZON, LEARNED_COLUMNS, K,
                                      METRICS_HORIZONS_S, PAPER_THRESHOLDS, Threshold)
from drivefail_core.causes import category_codes
from drivefail_core.errors import BadDataError, NotFoundError
from drivefail_core.events import Segments, budget_threshold, fresh_onsets
from drivefail_core.failures import FailureFrames, nearest_head
from drivefail_core.metrics import (FEW_BUDGETS, Ranking, handover_table, horizon_flags, safety_gain,
                                    warning_metrics)
from drivefail_core.runs import BUDGETS, MetricsTable, threshold_metrics
from drivefail_core.paper import PAPER_GAIN_BUDGETS

from .mapgrid import MAX_POINTS, MapGrid, MapLayer
from .memo import Later, Memo, mask_key

CURVE_BUDGETS = np.linspace(0.0, 1.0, 101)
# the score columns every threshold's handover methods read besides the head's (baselines.method_scores)
METHOD_SCORE_COLUMNS = ("mc_score", ENSEMBLE_COLUMN, *MC_SIGMA_COLUMNS)
SORTED_AHEAD_HEADS = 16  # the heads nearest a paper threshold the warm-up also sorts (10M: 40 MB each)
HEADS_AHEAD_BYTES = 2**30  # head columns the warm-up reads ahead (10M frames: 25 float32 heads)
REQUIRED = ("drive_id", "t", "steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh")
# above this many frames, what the budget page must compute from the frames (the evidence of a
# threshold or drive selection metrics.json does not hold, its warning metrics: 1–15 s at 10M)
# is made in the background (``wait=False``) while the page shows the rest; a deployment may
# move the line (DRIVEFAIL_LATER_FRAMES: a faster server computes more in the rerun)
TABLE_BUDGETS = 8  # a table's budgets (the paper's 7, the evidence's 3), counted in the caller's thread
LATER_FRAMES = int(os.environ.get("DRIVEFAIL_LATER_FRAMES", 300_000))
PENDING = "pending"  # evidence()'s source while that is under way
EAGER = REQUIRED + ("lat", "lon")  # read when a run opens; other columns on first use
SIGNALS = ("steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh")
STRIP_OFFSETS = tuple(range(1 - K, 1)) + (FPS, HORIZON)  # the k frames the model saw, t + 1 s, 2 s


@dataclass(frozen=True)
class HazardChoice:
    """Which hazard head answers a threshold: ``column`` None when the run has no head at all;
    ``threshold`` the one the chosen head was trained for; ``exact`` when that is the one asked."""

    column: str | None
    threshold: Threshold | None
    exact: bool


def choose_head(heads: list[dict], t_a: float, t_s: float) -> HazardChoice:
    """The hazard head for [t_a, t_s]: the exact one if trained, else the nearest on log-scaled
    axes (a head for [7°, 3 km/h] is as near to [3.5°, 3] as to [14°, 3])."""
    best = nearest_head(heads, t_a, t_s)
    if best is None:
        return HazardChoice(None, None, False)
    th = Threshold.of(best["t_a"], best["t_s"])
    return HazardChoice(best["column"], th, th.isclose(t_a, t_s))


def with_current(thresholds, current) -> list[Threshold]:
    """``thresholds`` (the paper's three) and ``current`` after them when it is not among them:
    every table of the app includes the thresholds the user is looking at."""
    out = [Threshold._make(th) for th in thresholds]
    current = Threshold._make(current)
    return out + ([] if any(th.isclose(*current) for th in out) else [current])


def head_fields(choice: HazardChoice) -> dict:
    """Which head scored a threshold, as numbers and one word, for tables and CSVs:
    ``head_match`` exact / nearest / none, the head's own thresholds and its column."""
    if choice.column is None:
        return {"head_match": "none", "head_t_a_deg": np.nan, "head_t_s_kmh": np.nan,
                "head_column": ""}
    return {"head_match": "exact" if choice.exact else "nearest",
            "head_t_a_deg": float(choice.threshold.t_a_deg),
            "head_t_s_kmh": float(choice.threshold.t_s_kmh), "head_column": choice.column}


WARNING_KEYS = ("precision", "recall", "f1", "auroc", "auprc")


def metrics_entry(metrics: dict, threshold) -> dict | None:
    """metrics.json's entry of ``threshold`` (``thresholds[i]``), or None."""
    th = Threshold._make(threshold)
    for entry in (metrics or {}).get("thresholds", []):
        if th.isclose(entry.get("t_a", -1), entry.get("t_s", -1)):
            return entry
    return None


def metrics_warning(metrics: dict, threshold) -> dict | None:
    """metrics.json's warning metrics of ``threshold`` (horizon "1" → {precision, …}), or None."""
    entry = metrics_entry(metrics, threshold)
    return (entry.get("warning") or None) if entry else None


def _has_curve_intervals(entry: dict, metrics: dict) -> bool:
    """Whether a stored entry has intervals at every budget (runs written before had them at
    10 / 25 / 40 % only: the app then computes them from the frames)."""
    budgets = ((metrics or {}).get("evidence") or {}).get("bootstrap", {}).get("budgets") or []
    return "intervals" in entry and len(budgets) == len(BUDGETS)


@cache
def cpu_pool() -> ThreadPoolExecutor:
    """The threads a view's independent parts run in beside the script's (a curve's rankings
    sort there; NumPy's sorts release the GIL): one per core, two at most — the browser and the
    other sessions need the rest. A job here waits at most on a job submitted before it (one
    already running: the queue is first in, first out), never on a later one."""
    return ThreadPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1)),
                              thread_name_prefix="drivefail-cpu")


def _score_key(name: str, col, t_a: float, t_s: float):
    """Cache key of a method's score: its column where it is one, else name and threshold."""
    from drivefail_core.baselines import INPUT_BASELINES
    from drivefail_core.constants import ENSEMBLE_COLUMN, LEARNED_COLUMNS

    prefix = dict(LEARNED_COLUMNS).get(name)
    if prefix is not None:
        return prefix + str(col)
    if name == "mc_dropout":
        return "mc_score"
    if name == "ensemble":
        return ENSEMBLE_COLUMN
    if name in INPUT_BASELINES:
        return name
    return (name, float(t_a), float(t_s))


def hazard_for_threshold(run, t_a: float, t_s: float) -> tuple[np.ndarray | None, HazardChoice]:
    """P(Hazardous) per row of ``run.frames`` for [t_a, t_s] (architecture.md's contract), and
    which head gave it. None when the run has no hazard head."""
    choice = choose_head(run.hazard_heads, t_a, t_s)
    if choice.column is None:
        return None, choice
    return run.read_columns([choice.column]).column(0).to_numpy().astype(np.float64), choice


class RunAnalysis:
    """Per-run precomputation behind every interactive view.

    ``frames`` has the ``frames.parquet`` columns of docs/design.md; ``hazard_heads`` is
    ``run.json["hazard_heads"]``. The frames are sorted by (drive, time) once, here; ``row``
    numbers in results refer to that order (``self.frames``). Threshold parameters are ``t_a``
    (steering, °) and ``t_s`` (speed, km/h); times are ``time_s``.

    Out of core (:meth:`from_run`): ``frames`` holds only :data:`EAGER` columns, ``drive_id``
    as a categorical; ``columns`` names every column of the run and ``load(column)`` reads one
    more (an array in the run's row order) the first time a view asks for it
    (:meth:`column`): a score, ``mc_score``, ``video``.
    """

    def __init__(self, frames: pd.DataFrame, hazard_heads: list[dict] | None = None,
                 *, source: str = "frames.parquet", columns=None, load=None, cache=None,
                 keep: bool = False):
        self.columns = list(frames.columns) if columns is None else list(columns)
        self._load = load
        # where columns read whole and sorted scores are kept for later reads that map them
        # (the run: ``Run.keep_arrays``, ``keep_sorted``, ``kept_sorted``); ``keep``: whether
        # this process writes there (a shared deployment only reads what is kept)
        self._cache = cache
        self._keeps = cache is not None and keep
        self.run_path, self.frames_stamp = None, ""  # set by from_run
        missing = [c for c in REQUIRED if c not in frames.columns]
        if missing:
            raise BadDataError(f"{source}: missing column(s) {', '.join(missing)}; "
                               f"expected {', '.join(REQUIRED)}", path=source, column=missing[0])
        if len(frames) == 0:
            raise BadDataError(f"{source}: no frames (expected one row per evaluated frame)",
                               path=source)
        codes, uniques = _drive_codes(frames["drive_id"])
        time_s = frames["t"].to_numpy(dtype=np.float64)
        same = codes[1:] == codes[:-1]
        in_order = bool(np.all((codes[1:] > codes[:-1]) | (same & (time_s[1:] >= time_s[:-1]))))
        self._order = None
        if not in_order:  # run stores write (drive, time) order already; sort only when not
            order = self._order = np.lexsort((time_s, codes))
            frames, codes, time_s = frames.take(order), codes[order], time_s[order]
        self.frames = frames = frames.reset_index(drop=True)
        self.n = len(frames)
        self.source = source
        signals = [frames[c].to_numpy(dtype=np.float64) for c in SIGNALS]  # no 2-D copy
        # a NaN or inf makes the sum one (a finite sum: all finite, one pass without a mask)
        with np.errstate(over="ignore", invalid="ignore"):
            sums = [v.sum() for v in signals]
        first_bad = [(int(np.argmin(ok)), i) for i, ok in
                     enumerate(np.isfinite(v) if not np.isfinite(t) else None
                               for v, t in zip(signals, sums)) if ok is not None and not ok.all()]
        if first_bad:
            row, i = min(first_bad)
            col = SIGNALS[i]
            raise BadDataError(f"{source}: column {col} has a NaN/inf value in row {row} "
                               "(expected finite numbers)", path=source, column=col, row=row)
        self.steer_err_deg = _abs_difference(signals[0], signals[1])
        self.speed_err_kmh = _abs_difference(signals[2], signals[3])
        self.drive_codes = codes.astype(np.int32, copy=False)
        self.drive_ids: list[str] = [str(u) for u in uniques]
        self.time_s = time_s
        names = set(self.columns)
        self.heads = [dict(h) for h in (hazard_heads or []) if h.get("column") in names]
        if not self.heads:  # runs written before hazard_heads: take the paper-named columns
            self.heads = [{"column": th.column, "t_a": th.t_a_deg, "t_s": th.t_s_kmh,
                           "kind": "paper"} for th in PAPER_THRESHOLDS if th.column in names]
        self.has_mc = "mc_score" in names
        self.has_video = {"video", "video_frame"} <= names
        self.has_gps = {"lat", "lon"} <= set(frames.columns) and _any_number(frames["lat"].to_numpy())
        nan = None if self.has_gps else np.full(self.n, np.nan)  # 80 MB at 10M: only without GPS
        self.map = MapGrid(frames["lat"].to_numpy() if self.has_gps else nan,
                           frames["lon"].to_numpy() if self.has_gps else nan, self.drive_codes,
                           store=cache if self._order is None else None, keep=keep)
        self._columns = Memo(8)
        self._ahead_columns: dict[str, np.ndarray] = {}  # head columns the warm-up read ahead
        self._ahead_rankings: dict[str, Ranking] = {}  # … and the nearest heads, sorted
        self._flags = Memo(8)
        self._ahead = Memo(8)
        self._rankings = Memo(16)
        self._scores = Memo(64)
        self._galleries = Memo(16)  # tables per threshold, rows per head
        self._warnings = Memo(16)
        self._methods = Memo(16)
        self._per_threshold_scores = Memo(8)
        self._onsets = Memo(16)
        self._failures = Memo(4)  # per threshold: its failures and what hangs on them
        self._failures_at = Memo(8)  # per (threshold, budget): the alarms
        self._evidence = Memo(16)
        self._alarms = Memo(8)
        self._metrics_tables = Memo(1)
        self._tables = Memo(48)  # curves, per-threshold rows of the gain and headline tables, summaries
        self._method_frames = Memo(2)  # out of core: a few score columns beside the eager ones
        self._history = None
        self._later = Later()
        self._writes: list[threading.Thread] = []  # kept columns being written (wait_kept)

    @classmethod
    def from_run(cls, run, *, keep_derived: bool = True) -> "RunAnalysis":
        """The analysis of an opened run (``drivefail_core.runs.Run``), reading only the
        :data:`EAGER` columns now (``drive_id`` dictionary-encoded: no string per frame) and any
        other column when a view first needs it — a 10M-frame run opens in a few GB.
        ``keep_derived``: derived per-run data (the road cells; the float columns read whole
        and the heads' sorted scores, ``cache/columns/``) may be kept in the run folder for the
        next session (off in a shared deployment, which writes nothing but maps what is kept)."""
        eager = [c for c in EAGER if c in run.columns]
        frames = pd.DataFrame(run.read_arrays(eager, dictionary=True), copy=False)

        def load(column: str, drive_ids=None) -> np.ndarray:
            if drive_ids is None:
                return run.read_arrays([column])[column]
            return run.read_columns([column], drive_ids).column(0).to_numpy()
        ana = cls(frames, run.hazard_heads, source=str(run.frames_path), columns=run.columns,
                  load=load, cache=run, keep=keep_derived)
        if keep_derived:  # where per-run derived data is kept (road cells), and of which frames
            stat = Path(run.frames_path).stat()
            ana.run_path, ana.frames_stamp = Path(run.path), f"{stat.st_ino}:{stat.st_mtime_ns}"
        return ana

    def column(self, name: str) -> np.ndarray:
        """Column ``name`` in this analysis' row order: from ``frames`` when loaded, else read
        once (the last few kept)."""
        if name in self.frames.columns:
            return self.frames[name].to_numpy()
        ahead = self._ahead_columns.get(name)
        if ahead is not None:
            return ahead
        return self._columns(name, lambda: self._read(name))

    def _read(self, name: str, drive_id=None) -> np.ndarray:
        if self._load is None or name not in self.columns:
            raise NotFoundError(f"{self.source}: no column {name!r}")
        if drive_id is not None:  # one drive's rows, in time order (as the store keeps them)
            return np.asarray(self._load(name, [str(drive_id)]))
        raw = self._load(name)
        v = np.asarray(raw)
        if self._keeps and not isinstance(raw, np.memmap):
            # kept off the critical path: the next read of it (this process or the next) maps it
            t = threading.Thread(target=self._keep_in_background, args=({name: v},),
                                 name="keep-column", daemon=True)
            self._writes = [w for w in self._writes if w.is_alive()] + [t]
            t.start()
        return v if self._order is None else v[self._order]

    def wait_kept(self) -> None:
        """Wait for the background writes of kept columns and map sets started so far."""
        for t in list(self._writes):
            t.join()
        self.map.wait_kept()

    def _keep_in_background(self, arrays: dict) -> None:
        lowest_priority()  # a write nothing waits for
        self._keep_now(arrays)

    def _keep_now(self, arrays: dict) -> None:
        try:
            self._cache.keep_arrays(arrays)
        except OSError:
            pass  # a full disk: the Parquet files still answer

    def _keep_sorted(self, column: str, ranking: Ranking) -> None:
        if self._keeps and not isinstance(ranking.sorted, np.memmap):
            try:
                self._cache.keep_sorted(column, ranking.sorted)
            except OSError:
                pass

    def _keep_eager(self) -> None:
        """Keep the eager float columns (the next opening of the run maps them)."""
        if not self._keeps or self._order is not None:  # frames reordered: not the run's rows
            return
        self._keep_now({c: self.frames[c].to_numpy() for c in self.frames.columns
                        if self.frames[c].dtype.kind == "f"})  # those kept already: skipped

    def drive_column(self, name: str, drive_id: str) -> np.ndarray:
        """Column ``name`` of one drive's rows (:meth:`drive_rows`), reading only that drive."""
        rows = self.drive_rows(drive_id)
        if name in self.frames.columns or self._load is None:
            return self.column(name)[rows]
        return self._read(name, drive_id)

    def warm(self, max_points=(MAX_POINTS["pydeck", "toggle"], MAX_POINTS["pydeck", "side"]),
             pause=lambda: None) -> None:
        """Do the per-run work of the first clicks ahead (the map grids and roads, rankings of
        every method at the paper thresholds, their fresh onsets, the other heads' columns);
        the app runs it in a background thread. ``pause()`` is called before each step (the app
        waits there while a page script runs: at 10M frames the steps are ~10 s of CPU)."""
        buffers.POOL.stock(self.n, np.float32)  # a new threshold's persistence and its sort
        if self.has_gps:  # the map's other layout first: a click away from the first page
            self.map.road_paths()
            for m in max_points:
                pause()
                self.map.grid(None, m)
        for th in PAPER_THRESHOLDS:
            pause()
            col = self.hazard_choice(*th).column
            if col is not None:
                self.ranking(col)
            for name, r in self.handover_scores(*th).items():  # the budget page's curves: sorted
                pause()
                if self.n > LATER_FRAMES and name not in THRESHOLD_BASELINES:
                    # the scores every threshold ranks: kept for the run (the recent rankings
                    # are few), with their cuts, so that a new threshold's curves sort nothing
                    # but its own scores
                    self._ahead_rankings[_score_key(name, col, *th)] = r.prepare().keep_cuts(
                        CURVE_BUDGETS)
                r.prepare(self.flags(*th))
            self.onsets(*th)
        if self.has_mc:
            self.ranking("mc_score")
        pause()
        self._keep_eager()
        self._read_heads_ahead(pause=pause)

    def _read_heads_ahead(self, max_bytes: int | None = None, pause=lambda: None) -> None:
        """Keep the score columns every threshold's handover methods read (MC dropout, the
        ensemble, the σ scores: read again otherwise once the few recent columns let them go),
        then read the other hazard heads' columns now, nearest to a paper threshold first, up to
        ``max_bytes`` (every float32 head of a 10M-frame run): a threshold move onto one of
        them then waits on no disk read (0.1–0.4 s a column at 10M)."""
        if self._load is None:
            return

        def distance(h):
            return min((math.log(h["t_a"] / th.t_a_deg)) ** 2 + (math.log(h["t_s"] / th.t_s_kmh)) ** 2
                       for th in PAPER_THRESHOLDS)
        left = HEADS_AHEAD_BYTES if max_bytes is None else max_bytes
        shared = [c for c in METHOD_SCORE_COLUMNS if c in self.columns]
        heads = [h["column"] for h in sorted(self.heads, key=distance)]
        rest = []  # the heads not held: kept in the run folder only (a move onto one maps it)
        for i, col in enumerate(shared + heads):
            if col not in self._ahead_columns and col not in self.frames.columns:
                pause()
                v = self.column(col)
                v.flags.writeable = False
                self._ahead_columns[col] = v  # kept for the run's life, beside the few recent
            left -= self.column(col).nbytes
            if left <= 0:
                rest = (shared + heads)[i + 1:]
                break
        # the heads a threshold move near a paper one lands on: sorted now, kept for the run
        for col in heads[:SORTED_AHEAD_HEADS]:
            if col in self._ahead_columns or col in self.frames.columns:
                pause()
                self._ahead_rankings[col] = r = self.ranking(col).prepare()
                self._keep_sorted(col, r)
        if not self._keeps or self._order is not None:
            return
        # every other head, kept in the run folder (its values, and sorted): a move onto one
        # maps both, this session and the next, instead of reading and sorting it (~0.3 s at 10M)
        for col in (h for h in heads if h not in self._ahead_rankings):
            pause()
            if col in rest:
                v = self._load(col)  # mapped when kept already: then nothing to write
                if not isinstance(v, np.memmap):
                    self._keep_now({col: v})
            else:
                v = self.column(col)
            if self._cache.kept_sorted(col) is None:
                self._keep_sorted(col, Ranking(v, name=col).prepare())

    # -- selection ------------------------------------------------------------------------------
    def drive_mask(self, drive_ids=None) -> np.ndarray | None:
        """Boolean mask of the frames of ``drive_ids`` (None or empty: all frames → None)."""
        if not drive_ids:
            return None
        wanted = np.isin(np.asarray(self.drive_ids, dtype=object), list(drive_ids))
        return wanted[self.drive_codes]

    def drive_rows(self, drive_id: str) -> np.ndarray:
        """Row numbers of one drive, in time order."""
        try:
            code = self.drive_ids.index(str(drive_id))
        except ValueError:
            raise NotFoundError(f"{self.source}: no drive {drive_id!r} in this run "
                                f"(drives: {', '.join(self.drive_ids[:5])}…)") from None
        # the needles in the codes' own dtype: Python ints would cast all 10M codes (14 ms)
        lo, hi = np.searchsorted(self.drive_codes,
                                 np.array([code, code + 1], dtype=self.drive_codes.dtype))
        return np.arange(lo, hi)

    @cached_property
    def segments(self) -> Segments:
        """Where each frame's drive starts and ends (``events.Segments``), made once per run."""
        return Segments(self.drive_codes, self.n)

    # -- thresholds -----------------------------------------------------------------------------
    def flags(self, t_a: float, t_s: float) -> np.ndarray:
        """g_t = (|A − Â| ≥ T_a) OR (|S − Ŝ| ≥ T_s) per frame (≥, as docs/design.md says)."""
        def make():
            g = buffers.empty(self.n, bool)  # kept per threshold: memory touched before
            np.greater_equal(self.steer_err_deg, float(t_a), out=g)
            g |= self.speed_err_kmh >= float(t_s)
            g.flags.writeable = False
            return g
        return self._flags((float(t_a), float(t_s)), make)

    def flags_ahead(self, t_a: float, t_s: float, m: int = HORIZON) -> np.ndarray:
        """g_[t, t+m] per frame: a failure at t or in the next ``m`` frames of the same drive
        (``metrics.horizon_flags``) — what a 2-s-ahead verdict is judged against."""
        def make():
            h = horizon_flags(self.flags(t_a, t_s), m=int(m), segment=self.drive_codes)
            h.flags.writeable = False
            return h
        return self._ahead((float(t_a), float(t_s), int(m)), make)

    def outcome(self, row: int, t_a: float, t_s: float, m: int = HORIZON) -> dict:
        """What actually happened at frame ``row`` and in its ``m``-frame window (same drive):
        ``failed_now``, ``failed_ahead`` and ``first_failure_s`` (the first failing frame's time
        in [t, t + m], None without one)."""
        g = self.flags(t_a, t_s)
        rows = self.drive_rows(self.drive_ids[self.drive_codes[row]])
        end = min(int(row) + int(m), int(rows[-1]))
        hits = np.flatnonzero(g[int(row):end + 1])
        return {"failed_now": bool(g[row]), "failed_ahead": bool(len(hits)),
                "first_failure_s": float(self.time_s[int(row) + hits[0]]) if len(hits) else None}

    def error_ratios(self, rows, t_a: float, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """|A − Â| / T_a and |S − Ŝ| / T_s of ``rows``: a frame fails where either is ≥ 1."""
        return self.steer_err_deg[rows] / float(t_a), self.speed_err_kmh[rows] / float(t_s)

    def _selected_flags(self, t_a: float, t_s: float, mask) -> np.ndarray:
        g = self.flags(t_a, t_s)
        if mask is None:
            return g
        g = g[mask]
        g.flags.writeable = False  # a curve's rankings keep their positives for these flags
        return g

    def n_failures(self, t_a: float, t_s: float, mask=None) -> int:
        return int(np.count_nonzero(self._selected_flags(t_a, t_s, mask)))

    def failure_rate(self, t_a: float, t_s: float, mask=None) -> float:
        g = self._selected_flags(t_a, t_s, mask)
        return float(g.mean()) if len(g) else float("nan")

    def hazard_choice(self, t_a: float, t_s: float) -> HazardChoice:
        """The exact head for [t_a, t_s] if the run has one, else the nearest on log-scaled axes."""
        return choose_head(self.heads, t_a, t_s)

    def hazard_score(self, t_a: float, t_s: float) -> np.ndarray | None:
        """P(Hazardous) per frame from the head chosen by :meth:`hazard_choice`."""
        col = self.hazard_choice(t_a, t_s).column
        return None if col is None else self.score(col)

    def score(self, column: str) -> np.ndarray:
        """A score column as floats: float32 stays float32 (exact, and half the memory and
        sort time of float64 at 10M frames), anything else float64 (converted once per run)."""
        def make():
            v = np.asarray(self.column(column))  # one read, shared with method_frames
            if v.dtype != np.float32:
                v = v.astype(np.float64, copy=False)
            v.flags.writeable = False
            return v
        return self._scores(column, make)

    # -- rankings and handover ------------------------------------------------------------------
    def ranking(self, column: str, mask=None) -> Ranking:
        """``column`` sorted once per run (and per drive selection), for any threshold."""
        if mask is None and column in self._ahead_rankings:
            return self._ahead_rankings[column]

        def make():
            v = self.score(column)
            if mask is not None:
                return Ranking(v[mask], name=f"{self.source}: {column}")
            return Ranking(v, name=f"{self.source}: {column}",
                           sorted_scores=self._kept_sorted(column, v))
        return self._rankings((column, mask_key(mask)), make)

    def _kept_sorted(self, key, values: np.ndarray) -> np.ndarray | None:
        """Run column ``key``'s scores sorted in an earlier session (or this one's warm-up),
        mapped from the run folder; None when not kept, or not of ``values``' type."""
        if self._cache is None or self._order is not None or key not in self.columns:
            return None
        kept = self._cache.kept_sorted(key)
        return kept if kept is not None and kept.dtype == values.dtype else None

    def handover_scores(self, t_a: float, t_s: float, mask=None,
                        methods=None) -> dict[str, Ranking]:
        """The run's handover scores for [t_a, t_s], in metrics.json's order: the learned head's
        (and, for a paper head, the signals-only and "now" heads), MC dropout and its
        threshold-aware σ score, the ensemble, and the input heuristics
        (``baselines.method_scores``). Each is sorted once per run, threshold (where it depends
        on it) and drive selection. ``methods``: only these (None: all)."""
        col = self.hazard_choice(t_a, t_s).column
        learned = dict(LEARNED_COLUMNS)
        if methods is not None and set(methods) <= set(learned):
            # learned heads only (the map page's sentence): their columns, without computing
            # the heuristics (a second at 10M frames) — the same Rankings as below
            return {name: self._rank(prefix + col, self.score(prefix + col), mask)
                    for name, prefix in LEARNED_COLUMNS
                    if name in methods and col and prefix + col in self.columns}
        if methods is not None and not set(methods) & set(THRESHOLD_BASELINES):
            # none of the threshold's own scores (persistence, σ): the gain table of a new
            # threshold then waits on no pass over the frames (~50–90 ms at 10M)
            free = {**learned_scores(self.method_frames(col), col or ""), **self._shared()}
            return {name: self._rank(_score_key(name, col, t_a, t_s), v, mask)
                    for name, v in free.items() if name in methods}
        scores = {}
        for name, (key, values) in self._method_arrays(col, t_a, t_s).items():
            if methods is None or name in methods:
                scores[name] = self._rank(key, values, mask)
        return scores

    def _method_arrays(self, col, t_a: float, t_s: float) -> dict:
        """{method: (cache key, scores)} of ``baselines.method_scores``; the key names the
        column, or the method and threshold for the scores computed from the signals."""
        def make():
            past, errors = self._past()
            # no head: "" names no column, so the learned scores are left out
            scores = method_scores(self.method_frames(col), col or "", float(t_a), float(t_s),
                                   segment=past, errors=errors, shared=self._shared(),
                                   per_threshold=self._threshold_scores(t_a, t_s))
            return {name: (_score_key(name, col, t_a, t_s), v) for name, v in scores.items()}
        return self._methods((col, float(t_a), float(t_s)), make)

    def _threshold_scores(self, t_a: float, t_s: float) -> dict:
        """``baselines.threshold_baselines`` at [t_a, t_s] (persistence, the σ score): one per
        threshold, whatever head stands in for it."""
        def make():
            past, errors = self._past()
            return threshold_baselines(self.method_frames(None), float(t_a), float(t_s),
                                       segment=past, errors=errors)
        return self._per_threshold_scores((float(t_a), float(t_s)), make)

    def _sort_methods(self, labels, t_a: float, t_s: float, mask, methods, then=()) -> None:
        """What a whole curve reads, on every core: each method's scores sorted, and the scores
        of its positives. A threshold's own scores (persistence, the σ score: a pass over the
        frames, then a sort of them all) are one job, started first; the other methods are
        sorted once per run, so mostly their positives are sorted, meanwhile, on the other core
        (at 10M frames the job is ~140 ms, the rest ~100: ~150 ms together, not ~250).
        ``then``: more jobs for the pool, queued after the sorts (waited for too)."""
        col = self.hazard_choice(t_a, t_s).column

        def wanted(scores: dict) -> list[Ranking]:
            return [self._rank(_score_key(name, col, t_a, t_s), v, mask)
                    for name, v in scores.items() if methods is None or name in methods]

        def own() -> None:
            for r in wanted(self._threshold_scores(t_a, t_s)):
                r.prepare(labels)
        pool = cpu_pool()
        job = (pool.submit(own) if methods is None or set(methods) & set(THRESHOLD_BASELINES)
               else None)
        free = wanted({**learned_scores(self.method_frames(col), col or ""), **self._shared()})
        # the full sorts first (the longest jobs first: the other core takes the short ones)
        jobs = [pool.submit(r.prepare, labels)
                for r in sorted(free, key=lambda r: "sorted" in r.__dict__)]
        jobs += [pool.submit(f) for f in then]
        for j in ([job] if job is not None else []) + jobs:
            j.result()

    def _past(self):
        """The heuristics' history: consecutive stretches and the previous frame's errors."""
        if self._history is None:
            past = consecutive_segments(self.frames, FPS)
            self._history = (past, previous_errors(self.frames, past))
        return self._history

    def _shared(self) -> dict:
        return self._scores(("shared",), lambda: shared_scores(
            self.method_frames(None), segment=self._past()[0]))

    def method_frames(self, column: str | None) -> pd.DataFrame:
        """``frames`` with the score columns the handover methods of head ``column`` read
        (``baselines.method_scores``): all of them in memory; out of core (:meth:`from_run`)
        the eager columns plus just those, read on first use."""
        wanted = list(METHOD_SCORE_COLUMNS)
        if column:
            wanted += [prefix + column for _, prefix in LEARNED_COLUMNS]
        return self.frames_with(wanted)

    def frames_with(self, columns) -> pd.DataFrame:
        """``frames`` plus those of ``columns`` the run has (read on first use out of core;
        the last two such tables kept)."""
        extra = tuple(c for c in columns if c in self.columns and c not in self.frames.columns)
        if not extra:
            return self.frames
        # the read columns themselves beside the eager ones, not copies (80 MB each at 10M)
        return self._method_frames(extra, lambda: pd.concat(
            [self.frames, pd.DataFrame({c: self.column(c) for c in extra},
                                       index=self.frames.index, copy=False)], axis=1))

    def _rank(self, key, values, mask) -> Ranking:
        if mask is None and key in self._ahead_rankings:
            return self._ahead_rankings[key]

        def make():
            v = np.asarray(values)
            if v.dtype != np.float32:
                v = v.astype(np.float64, copy=False)
            if mask is not None:
                return Ranking(v[mask], name=f"{self.source}: {key}")
            return Ranking(v, name=f"{self.source}: {key}", sorted_scores=self._kept_sorted(key, v))
        return self._rankings((key, mask_key(mask)), make)

    def alarms(self, column: str, budget: float) -> tuple[float, np.ndarray, np.ndarray]:
        """(cut, alarm per frame, their rows) of the top ``budget`` of frames by head
        ``column`` (``events.budget_threshold``: every frame tied with the cut alarms): what
        ``FailureFrames`` takes, kept per head and budget — the thresholds a head answers share
        them."""
        def make():
            ranking = self.ranking(column)
            cut = budget_threshold(ranking, budget)
            flags = buffers.empty(len(ranking.scores), bool)
            np.greater_equal(ranking.scores, cut, out=flags)
            flags.flags.writeable = False
            rows = np.flatnonzero(flags)
            rows.flags.writeable = False
            return cut, flags, rows
        return self._alarms((column, round(float(budget), 6)), make)

    def onsets(self, t_a: float, t_s: float, mask=None) -> np.ndarray:
        """Fresh onsets of the failures at [t_a, t_s] in the selected frames
        (``events.fresh_onsets``, per drive)."""
        def make():
            g = self._selected_flags(t_a, t_s, mask)
            seg = self.segments if mask is None else self.drive_codes[mask]
            o = fresh_onsets(g, seg)
            o.flags.writeable = False
            return o
        return self._onsets((float(t_a), float(t_s), mask_key(mask)), make)

    def failure_frames(self, threshold, budget: float) -> FailureFrames:
        """The failures of ``threshold`` (made once per threshold from this analysis's errors,
        flags and onsets) with the head's alarms at ``budget`` (a budget move redoes only
        those): what the why-and-where pages and the run comparison read."""
        th = Threshold._make(threshold)
        col = self.hazard_choice(*th).column
        key = (float(th.t_a_deg), float(th.t_s_kmh))

        def alarms(b):  # the head's alarms (per head and budget), in the CPU pool meanwhile
            return None if col is None else cpu_pool().submit(self.alarms, col, b)

        def base():
            head_alarms = alarms(budget)
            return FailureFrames(
                self.frames, th, col, budget, segments=self.segments,
                ranking=None if col is None else self.ranking(col),
                errors=(self.steer_err_deg, self.speed_err_kmh), flags=self.flags(*th),
                onsets=self.onsets(*th), alarms=head_alarms and head_alarms.result)
        ff = self._failures(key, base)

        def at_budget():
            if ff.budget == round(float(budget), 6):
                return ff
            head_alarms = alarms(budget)
            return ff.at_budget(budget, head_alarms and head_alarms.result)
        return self._failures_at(key + (round(float(budget), 6),), at_budget)

    def onset_curves(self, t_a: float, t_s: float, budgets=CURVE_BUDGETS,
                     mask=None) -> pd.DataFrame:
        """Fraction of **fresh onsets** in the handed-over frames at each budget, per method:
        metrics.json's ``onset_reduction`` (``handover_table`` with the onsets as labels)."""
        return self._curves("onsets", self.onsets(t_a, t_s, mask), t_a, t_s, budgets, mask)

    def _curves(self, kind, labels, t_a, t_s, budgets, mask, methods=None) -> pd.DataFrame:
        budgets = np.asarray(budgets, dtype=np.float64)
        if len(budgets) <= FEW_BUDGETS:  # a point (a slider): counted, not kept
            return self._curve_table(labels, t_a, t_s, budgets, mask, methods)
        key = self._curve_key(kind, t_a, t_s, budgets, mask, methods)
        # the failures' curves leave a core free for a moment (the threshold's own scores are
        # being sorted on the other): the same failures' fresh onsets then, which the onset
        # curves (and every why-and-where page) read next, and every method's onset positives
        then = ((lambda: self._onset_positives(t_a, t_s, mask, methods)),) if kind == "failures" else ()
        return self._tables(key, lambda: self._curve_table(labels, t_a, t_s, budgets, mask,
                                                           methods, then)).copy()

    @staticmethod
    def _curve_key(kind, t_a, t_s, budgets, mask, methods) -> tuple:
        return (kind, float(t_a), float(t_s), tuple(np.asarray(budgets, dtype=np.float64)),
                mask_key(mask), None if methods is None else tuple(methods))

    def _onset_positives(self, t_a, t_s, mask, methods) -> None:
        """The fresh onsets at [t_a, t_s] and each method's scores of them, sorted (not the
        scores themselves: the threshold's own are being sorted meanwhile)."""
        onsets = self.onsets(t_a, t_s, mask)
        for r in self.handover_scores(t_a, t_s, mask, methods).values():
            r.prepare(onsets, scores=False)

    def _curve_table(self, labels, t_a, t_s, budgets, mask, methods, then=()) -> pd.DataFrame:
        if len(budgets) > TABLE_BUDGETS or then:  # a whole curve: the methods' sorts, on every core
            self._sort_methods(labels, t_a, t_s, mask, methods, then)
        scores = self.handover_scores(t_a, t_s, mask, methods)
        # a table's few budgets on sorted scores are counted here: queued behind a new
        # threshold's curves in the pool, the budget page's gain table waited ~170 ms at 10M
        # frames for what it counts in ~30
        if FEW_BUDGETS < len(budgets) <= TABLE_BUDGETS and not then and not all(
                "sorted" in r.__dict__ for r in scores.values()):
            self._sort_methods(labels, t_a, t_s, mask, methods)
        table = handover_table(labels, budgets, scores=scores)
        return pd.DataFrame({"budget": budgets, **table})

    # -- the evidence: events and intervals -----------------------------------------------------
    def evidence(self, metrics: dict, t_a: float, t_s: float, mask=None, *,
                 intervals: bool = False, wait: bool = True) -> tuple[dict | None, str]:
        """metrics.json's entry for [t_a, t_s] (reductions, ``onset_reduction``, ``events`` and
        ``intervals``) and where it comes from: ``"metrics.json"`` when the run stored it for
        that threshold and head and all drives are shown; else ``"frames"``, computed with
        ``runs.threshold_metrics`` on the selected frames — with the drive-bootstrap
        ``intervals`` only when ``intervals`` (a few seconds on a large run; kept). None
        without a hazard head."""
        choice = self.hazard_choice(t_a, t_s)
        if choice.column is None:
            return None, "frames"
        stored = metrics_entry(metrics, (t_a, t_s)) if mask is None else None
        if (stored and stored.get("column") == choice.column and "events" in stored
                and _has_curve_intervals(stored, metrics)):
            return stored, "metrics.json"
        key = (float(t_a), float(t_s), mask_key(mask), bool(intervals))
        if not intervals:  # a stored or computed entry with intervals serves too
            done = self._evidence.peek((float(t_a), float(t_s), mask_key(mask), True))
            if done is not None:
                return done, "frames"

        def make():
            head = {"column": choice.column, "t_a": float(t_a), "t_s": float(t_s), "kind": "paper"}
            if mask is not None:  # the selected drives: their own history, scores and sorts
                frames = self.method_frames(choice.column)[mask]
                return threshold_metrics(frames, head, {"fps": FPS}, intervals=intervals)
            # all drives: what this analysis keeps already — history, shared scores' sorts, the
            # threshold's failures and every method's ranking (the same numbers, seconds less)
            return self._metrics_table().entry(head, evidence=True, intervals=intervals,
                                               flags=self.flags(t_a, t_s),
                                               rankings=self.handover_scores(t_a, t_s))
        entry = self._made(self._evidence, key, make, wait)
        return (entry, "frames") if entry is not None else (None, PENDING)

    def _metrics_table(self) -> MetricsTable:
        """``runs.MetricsTable`` of all frames, on this analysis's own parts (one per run)."""
        def make():
            shared = {name: self._rank(_score_key(name, None, 0.0, 0.0), v, None)
                      for name, v in self._shared().items()}
            return MetricsTable(self.frames, {"fps": FPS}, segment=self.drive_codes,
                                history=self._past(), shared=shared)
        return self._metrics_tables(None, make)

    def _made(self, memo: Memo, key, make, wait: bool):
        """``memo(key, make)``, or on a large run without ``wait`` the value once the background
        made it (None until then)."""
        if wait or self.n <= LATER_FRAMES:
            return memo(key, make)
        return self._later(memo, key, make)

    def later_idle(self) -> bool:
        """Nothing of this run is being made in the background (``wait=False``)."""
        return self._later.idle()

    def start_curves(self, t_a: float, t_s: float, mask=None) -> None:
        """Begin the curves of [t_a, t_s] (failures, then fresh onsets) on a thread of their
        own, so that a page draws its first lines meanwhile; its own calls then wait for these
        values (:class:`Memo`). A large run's new threshold only: elsewhere they take a few ms."""
        if self.n <= LATER_FRAMES or self._tables.peek(self._curve_key(
                "onsets", t_a, t_s, CURVE_BUDGETS, mask, None)) is not None:
            return
        threading.Thread(target=lambda: (self.reduction_curves(t_a, t_s, mask=mask),
                                         self.onset_curves(t_a, t_s, mask=mask)),
                         name="drivefail-curves", daemon=True).start()

    def reduction_curves(self, t_a: float, t_s: float, budgets=CURVE_BUDGETS,
                         mask=None, methods=None) -> pd.DataFrame:
        """Fraction of failures removed at each budget, per handover method (``budget`` column,
        then one column per method the run has: ``metrics.handover_table``; ``methods``: only
        these scores, beside the score-blind ones)."""
        return self._curves("failures", self._selected_flags(t_a, t_s, mask), t_a, t_s, budgets,
                            mask, methods)

    def handover_mask(self, t_a: float, t_s: float, budget: float, mask=None) -> np.ndarray:
        """Frames driven by the human at ``budget``: the ⌊b·N⌉ most hazardous by the learned head
        (ties at the cut filled in frame order). O(N) compares on the cached sort, no argsort."""
        out = np.zeros(self.n, dtype=bool)
        col = self.hazard_choice(t_a, t_s).column
        if col is None or budget <= 0:
            return out
        r = self.ranking(col, mask)
        k = int(round(min(budget, 1.0) * r.n))
        if k == 0:
            return out
        s = self.score(col)
        cut = r.value_at(r.n - k)  # the k-th highest score (a partition until a curve sorts)
        out = s > cut
        if mask is not None:
            out &= mask
        need = k - int(out.sum())
        if need > 0:  # fill from the tie group at the cut, in frame order
            ties = s == cut
            if mask is not None:
                ties &= mask
            out[np.flatnonzero(ties)[:need]] = True
        return out

    def gains(self, thresholds=PAPER_THRESHOLDS, budgets=PAPER_GAIN_BUDGETS,
              methods=("learned", "mc_dropout"), mask=None) -> pd.DataFrame:
        """Safety gains over regular intervals, one row per (threshold, method, budget), all
        numbers (fractions): ``t_a_deg``, ``t_s_kmh``, ``label``, the head that scored it
        (:func:`head_fields`), ``method``, ``budget``, ``reduction``, ``regular_interval``,
        ``gain`` (NaN where the run has no such method)."""
        budgets = np.asarray(budgets, dtype=np.float64)
        return self._per_threshold("gains", self._gain_rows, thresholds, budgets, mask,
                                   tuple(methods))

    def _gain_rows(self, th: Threshold, budgets, mask, methods) -> pd.DataFrame:
        cur = self.reduction_curves(*th, budgets, mask, methods)
        head = head_fields(self.hazard_choice(*th))
        regular = cur["regular_interval"].to_numpy()
        return pd.concat([pd.DataFrame({
            "t_a_deg": float(th.t_a_deg), "t_s_kmh": float(th.t_s_kmh), "label": th.label,
            **head, "method": method, "budget": budgets, "reduction": red,
            "regular_interval": regular, "gain": safety_gain(red, regular)})
            for method, red in ((m, cur[m].to_numpy() if m in cur else np.full(len(budgets), np.nan))
                                for m in methods)], ignore_index=True)

    def headline_table(self, thresholds=PAPER_THRESHOLDS, budgets=PAPER_GAIN_BUDGETS,
                       mask=None) -> pd.DataFrame:
        """What each safety gain rests on, one row per (threshold, budget): the failure rate
        (the base rate), what the learned predictor and the oracle remove, learned ÷ oracle,
        the learned gain and the oracle's (fractions; NaN without a head or failures)."""
        budgets = np.asarray(budgets, dtype=np.float64)
        return self._per_threshold("headline", self._headline_rows, thresholds, budgets, mask)

    def _headline_rows(self, th: Threshold, budgets, mask) -> pd.DataFrame:
        cur = self.reduction_curves(*th, budgets, mask, ("learned",))
        learned = cur["learned"].to_numpy() if "learned" in cur else np.full(len(budgets), np.nan)
        oracle, regular = cur["oracle"].to_numpy(), cur["regular_interval"].to_numpy()
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = learned / oracle
        return pd.DataFrame({
            "t_a_deg": float(th.t_a_deg), "t_s_kmh": float(th.t_s_kmh), "label": th.label,
            "failure_rate": self.failure_rate(*th, mask), "budget": budgets,
            "learned": learned, "oracle": oracle, "of_oracle": ratio,
            "gain": safety_gain(learned, regular), "oracle_gain": safety_gain(oracle, regular)})

    def _per_threshold(self, name: str, rows, thresholds, budgets, mask, *more) -> pd.DataFrame:
        """``rows(threshold, budgets, mask, *more)`` of every threshold, kept per threshold: a
        move to a new threshold computes its rows only (the paper thresholds' cost nothing;
        recomputing them would sort their positives again on the rankings they share)."""
        return pd.concat([self._tables((name, *th, tuple(budgets), mask_key(mask), *more),
                                       lambda th=th: rows(th, budgets, mask, *more))
                          for th in map(Threshold._make, thresholds)], ignore_index=True)

    def gain_table(self, thresholds=PAPER_THRESHOLDS, budgets=PAPER_GAIN_BUDGETS,
                   method: str = "learned", mask=None) -> pd.DataFrame:
        """The paper's Table 2 layout: rows = manual-driving budget, columns = thresholds;
        values = safety gain of ``method`` over regular intervals (fractions, +0.25 = +25 %)."""
        return gain_pivot(self.gains(thresholds, budgets, (method,), mask), method)

    # -- as a warning system --------------------------------------------------------------------
    def warning_table(self, t_a: float, t_s: float, horizons_s=METRICS_HORIZONS_S,
                      mask=None, *, wait: bool = True) -> pd.DataFrame | None:
        """Precision / recall / F1 / AUROC / AUPRC of the head for [t_a, t_s] (warn at P ≥ 0.5)
        against ``horizon_flags`` at each horizon, computed from the frames (the selected
        drives); the same equations as metrics.json's ``warning``. None without a head.
        Kept per (thresholds, horizons, drives): a return to a threshold costs nothing.
        ``wait=False``: None also while it is made in the background (as :meth:`evidence`)."""
        col = self.hazard_choice(t_a, t_s).column
        if col is None:
            return None
        key = (float(t_a), float(t_s), tuple(float(h) for h in horizons_s), mask_key(mask))
        return self._made(self._warnings, key,
                          lambda: self._warning_table(t_a, t_s, col, horizons_s, mask), wait)

    def _warning_table(self, t_a, t_s, col, horizons_s, mask) -> pd.DataFrame:
        score, rank = self.score(col), self.ranking(col, mask)
        rows = []
        for h in horizons_s:
            labels = self.flags_ahead(t_a, t_s, int(round(FPS * float(h))))
            w = warning_metrics(score if mask is None else score[mask],
                                labels if mask is None else labels[mask], 0.5, ranking=rank)
            rows.append({"horizon_s": float(h), **{k: w[k] for k in WARNING_KEYS}})
        return pd.DataFrame(rows)

    def warnings(self, metrics: dict, thresholds, horizons_s=METRICS_HORIZONS_S,
                 mask=None) -> pd.DataFrame:
        """The warning metrics of every threshold, one row per (threshold, horizon), numbers
        only: from ``metrics`` (the run's metrics.json) when it holds that threshold and all
        drives are shown, else computed from the frames (:meth:`warning_table`); ``source``
        says which, the head columns (:func:`head_fields`) which head scored it."""
        return self.warnings_soon(metrics, thresholds, horizons_s, mask, wait=True)[0]

    def warnings_soon(self, metrics: dict, thresholds, horizons_s=METRICS_HORIZONS_S,
                      mask=None, *, wait: bool = False) -> tuple[pd.DataFrame, list[str]]:
        """:meth:`warnings` without waiting on a large run: the table of the thresholds ready,
        and the labels of those being made in the background."""
        parts, pending = [], []
        for th in map(Threshold._make, thresholds):
            stored = metrics_warning(metrics, th) if mask is None else None
            if stored:
                table = pd.DataFrame([{"horizon_s": float(h), **{k: _num(v.get(k))
                                                                  for k in WARNING_KEYS}}
                                      for h, v in sorted(stored.items(), key=lambda kv: float(kv[0]))])
                source = "metrics.json"
            else:
                table = self.warning_table(*th, horizons_s, mask, wait=wait)
                source = "frames"
                if table is None and self.hazard_choice(*th).column is not None:
                    pending.append(th.label)
            if table is None:
                continue
            head = head_fields(self.hazard_choice(*th))
            parts.append(table.assign(t_a_deg=float(th.t_a_deg), t_s_kmh=float(th.t_s_kmh),
                                      label=th.label, **head, source=source))
        cols = ["t_a_deg", "t_s_kmh", "label", *head_fields(HazardChoice(None, None, False)),
                "source", "horizon_s", *WARNING_KEYS]
        return (pd.concat(parts, ignore_index=True)[cols] if parts else pd.DataFrame(columns=cols),
                pending)

    # -- run at a glance ------------------------------------------------------------------------
    def summary(self, mask=None) -> dict:
        """Drives, frames, hours and km (speed integrated over the 1/FPS frame period); kept
        per selection (a copy: callers may change it)."""
        def make():
            sel = slice(None) if mask is None else mask
            speed = self.frames["speed_kmh"].to_numpy(dtype=np.float64)[sel]
            n = int(len(speed))
            drives = int(np.count_nonzero(np.bincount(self.drive_codes[sel],
                                                      minlength=len(self.drive_ids)))) if n else 0
            return {"drives": drives, "frames": n, "hours": n / FPS / 3600.0,
                    "km": float(speed.sum()) / FPS / 3600.0}
        return dict(self._tables(("summary", mask_key(mask)), make))

    def mae(self, mask=None) -> dict:
        sel = slice(None) if mask is None else mask
        speed_kmh = float(self.speed_err_kmh[sel].mean())
        return {"steer_deg": float(self.steer_err_deg[sel].mean()), "speed_kmh": speed_kmh,
                "speed_ms": speed_kmh / 3.6}

    # -- maps -----------------------------------------------------------------------------------
    def map_layer(self, t_a: float, t_s: float, *, budget: float | None = None, mask=None,
                  max_points: int = 20_000) -> MapLayer:
        """Safe/Hazardous points for one map, thinned by aggregation when there are too many,
        with the tooltip fields of each point's frame: ``drive``, ``t`` (s), ``se``/``ve``
        (steering/speed error), ``p`` (P(hazardous), null when unknown).

        ``budget``: the paper's Fig. 3 right column — the ``budget`` most hazardous frames by the
        learned head are human-driven (category Human-driven), so they count as Safe.
        """
        if budget:
            hand = self.handover_mask(t_a, t_s, budget, mask)
            layer = self.map.layer(self.flags(t_a, t_s) & ~hand, hand, mask=mask,
                                   max_points=max_points)
        else:  # nobody handed over: no per-frame pass for it
            layer = self.map.layer(self.flags(t_a, t_s), None, mask=mask, max_points=max_points)
        rows = layer.points["row"].to_numpy()
        score = self.hazard_score(t_a, t_s)
        p = np.round(score[rows], 2) if score is not None else np.full(len(rows), np.nan)
        # short numbers (the browser formats them), no per-point strings: a small JSON
        layer.points = layer.points.assign(
            drive=np.asarray(self.drive_ids, dtype=object)[self.drive_codes[rows]],
            t=np.round(self.time_s[rows], 2), se=np.round(self.steer_err_deg[rows], 1),
            ve=np.round(self.speed_err_kmh[rows], 1),
            p=pd.array(p, dtype="Float64"))  # NaN → null in JSON (NaN is not JSON)
        return layer

    # -- frame explorer -------------------------------------------------------------------------
    def signals_at(self, row: int) -> dict[str, float]:
        """Human and model steering and speed of one frame (the overlay's gauges)."""
        return {c: float(self.frames[c].iat[row]) for c in SIGNALS}

    def video_of(self, drive_id: str) -> str | None:
        """The drive's video path as ``frames.parquet`` names it (inside the run), or None."""
        if not self.has_video:
            return None
        v = self.drive_column("video", drive_id)
        v = [str(x) for x in v if isinstance(x, str) and x]
        return v[0] if v else None

    def video_frames_of(self, rows) -> tuple[int, ...] | None:
        """The video frame numbers of ``rows``; None when the run or one of the rows has none."""
        if not self.has_video:
            return None
        vf = self.column("video_frame")[rows].astype(np.float64)
        return tuple(int(v) for v in vf) if np.isfinite(vf).all() else None

    def time_index(self, rows: np.ndarray, time_s: float | None) -> int:
        """Index into ``rows`` (one drive) of the first frame at or after ``time_s``."""
        t = self.time_s[rows]
        return int(np.clip(np.searchsorted(t, (time_s or 0.0) - 1e-9), 0, len(t) - 1))

    def step_time(self, drive_id: str, time_s: float | None, delta_rows: int) -> float:
        """The time ``delta_rows`` frames from ``time_s`` in the drive (clipped to its ends)."""
        rows = self.drive_rows(drive_id)
        t = self.time_s[rows]
        i = int(np.clip(np.searchsorted(t, time_s or 0.0) + delta_rows, 0, len(t) - 1))
        return float(t[i])

    def hottest_time(self, drive_id: str, t_a: float, t_s: float) -> float:
        """The drive's most hazardous moment by the predictor (by steering error without one)."""
        rows = self.drive_rows(drive_id)
        score = self.hazard_score(t_a, t_s)
        key = score[rows] if score is not None else self.steer_err_deg[rows]
        return float(self.time_s[rows][int(np.nanargmax(key))])

    def strip(self, rows: np.ndarray, i: int) -> list[tuple[int, int]]:
        """(offset, row) of the frame strip around index ``i`` of ``rows`` (one drive): the k
        frames the model saw, then t + 1 s and t + 2 s; offsets outside the drive left out."""
        return [(o, int(rows[i + o])) for o in STRIP_OFFSETS if 0 <= i + o < len(rows)]

    def gallery(self, t_a: float, t_s: float, mask=None) -> pd.DataFrame:
        """The paper's Fig. 6: one frame per (predicted class × confidence).

        Predicted Hazardous when P ≥ 0.5. Confidence |P − 0.5| · 2: high = the most confident
        frame of that class, medium = the one nearest the middle of the class's range, low = the
        one nearest the decision boundary. Rows missing from the run are left out.

        The verdict looks 2 s ahead, so it is judged against its own window: ``failed`` = a
        failure at t … t + 2 s in the same drive (``horizon_flags``, m = HORIZON),
        ``first_failure_s`` the first one's time (NaN without); ``failed_now`` the frame itself.
        """
        return self._galleries((float(t_a), float(t_s), mask_key(mask)),
                               lambda: self._gallery(t_a, t_s, mask))

    def _gallery(self, t_a: float, t_s: float, mask) -> pd.DataFrame:
        cols = ["verdict", "confidence", "row", "p_hazard", "drive_id", "t", "failed",
                "first_failure_s", "failed_now"]
        column = self.hazard_choice(t_a, t_s).column
        if column is None:
            return pd.DataFrame(columns=cols)
        picks = []
        for verdict, level, r in self._gallery_rows(column, mask):
            out = self.outcome(r, t_a, t_s)
            picks.append((verdict, level, r, float(self.score(column)[r]),
                          self.drive_ids[self.drive_codes[r]], float(self.time_s[r]),
                          out["failed_ahead"],
                          np.nan if out["first_failure_s"] is None else out["first_failure_s"],
                          out["failed_now"]))
        return pd.DataFrame(picks, columns=cols)

    def _gallery_rows(self, column: str, mask) -> list[tuple[str, str, int]]:
        """(verdict, confidence, row) of the gallery's frames: they depend on the head's scores
        and the selection only, so the thresholds one head answers share them (six O(N) passes
        at 10M frames, kept) and only the outcomes are judged per threshold."""
        def make():
            p = self.score(column)
            r = self.ranking(column) if mask is None else None
            if r is not None and "sorted" in r.__dict__:  # sorted already (kept, or ahead)
                picks = _gallery_picks(p, r.sorted)
                if picks is not None:
                    return picks
            return _gallery_scan(p, np.isfinite(p) if mask is None else (np.isfinite(p) & mask))
        return self._galleries(("rows", column, mask_key(mask)), make)


def _gallery_scan(p: np.ndarray, sel: np.ndarray) -> list[tuple[str, str, int]]:
    """The gallery's (verdict, level, row) among the frames ``sel``, by passes over them."""
    rows = []
    for verdict, cls in (("Safe", sel & (p < 0.5)), ("Hazardous", sel & (p >= 0.5))):
        idx = np.flatnonzero(cls)
        if not len(idx):
            continue
        conf = np.abs(p[idx] - 0.5) * 2
        targets = {"high": conf.max(), "medium": (conf.max() + conf.min()) / 2,
                   "low": conf.min()}
        free = np.ones(len(idx), dtype=bool)  # never show one frame twice
        for level, target in targets.items():
            dist = np.where(free, np.abs(conf - target), np.inf)
            j = int(np.argmin(dist))  # O(N): no sort of the class
            free[j] = False
            rows.append((verdict, level, int(idx[j])))
    return rows


def _gallery_picks(p: np.ndarray, asc: np.ndarray) -> list[tuple[str, str, int]] | None:
    """:func:`_gallery_scan` of all frames from ``asc``, the scores ``p`` sorted: each pick's
    scores found by binary search (confidence |p − 0.5|·2 is monotone along ``asc`` within a
    class, and its distance to a target falls, then rises), then the first rows holding them by
    one pass over ``p`` for all six, stopped once found (at 10M frames ~40 ms against ~240). The
    same rows: the same arithmetic on the same values, ties to the lowest row; None where a
    pick's frames were all picked already (the scan answers then)."""
    def conf(x):
        return np.abs(x - 0.5) * 2

    def at(v, side):  # in the scores' own type (a Python float would convert them all)
        return int(np.searchsorted(asc, asc.dtype.type(v), side=side))
    lo, hi, mid = at(-np.inf, "right"), at(np.inf, "left"), at(0.5, "left")  # finite: [lo, hi)
    wanted = []  # (verdict, level, lowest score, highest score) of each pick's frames
    for verdict, (a, b) in (("Safe", (lo, min(mid, hi))), ("Hazardous", (max(mid, lo), hi))):
        if a >= b:
            continue
        cls = asc[a:b]
        ends = conf(cls[[0, -1]])
        c_max, c_min = ends.max(), ends.min()
        sign = -1 if verdict == "Safe" else 1  # along cls confidence falls (Safe) or rises
        for level, target in (("high", c_max), ("medium", (c_max + c_min) / 2), ("low", c_min)):
            def away(i, target=target):  # the distance to the target, as the scan reckons it
                return np.abs(conf(cls[i:i + 1]) - target)[0]
            cut = bisect.bisect_left(range(len(cls)), sign * target,
                                     key=lambda i: sign * conf(cls[i:i + 1])[0])
            near = [i for i in (cut - 1, cut) if 0 <= i < len(cls)]
            best = min(away(i) for i in near)
            first, last = min(i for i in near if away(i) == best), max(i for i in near
                                                                       if away(i) == best)
            # that distance's plateau: before cut the distance falls towards it, after it rises
            if first < cut:
                first = bisect.bisect_left(range(cut), -best, key=lambda i: -away(i))
            if last >= cut:
                last = cut + bisect.bisect_right(range(len(cls) - cut), best,
                                                 key=lambda j: away(cut + j)) - 1
            wanted.append((verdict, level, cls[first], cls[last]))
    found = _first_rows(p, [(v_lo, v_hi) for _, _, v_lo, v_hi in wanted], 3)
    rows, picked = [], {"Safe": [], "Hazardous": []}
    for (verdict, level, _, _), at in zip(wanted, found):
        free = [r for r in at if r not in picked[verdict]]  # ≤ 2 picked before: 3 suffice
        if not free:
            return None
        picked[verdict].append(free[0])
        rows.append((verdict, level, free[0]))
    return rows


GALLERY_BLOCK = 1 << 16  # frames per block of _first_rows (each block's compares in the cache)


def _first_rows(p: np.ndarray, ranges, k: int) -> list[list[int]]:
    """The first ``k`` rows of ``p`` with a score in each [lo, hi] of ``ranges``: one pass,
    block by block, stopped once every range has them."""
    out: list[list[int]] = [[] for _ in ranges]
    pending = set(range(len(ranges)))
    for start in range(0, len(p), GALLERY_BLOCK):
        if not pending:
            break
        block = p[start:start + GALLERY_BLOCK]
        for i in sorted(pending):
            v_lo, v_hi = ranges[i]
            hit = (block == v_lo) if v_lo == v_hi else ((block >= v_lo) & (block <= v_hi))
            if hit.any():
                out[i] += (start + np.flatnonzero(hit)[:k - len(out[i])]).tolist()
                if len(out[i]) >= k:
                    pending.discard(i)
    return out


def _drive_codes(drive: pd.Series) -> tuple[np.ndarray, list]:
    """Per-frame drive code in sorted order of the drive ids, and the ids (``pd.factorize``
    with ``sort=True``; a categorical column is recoded through its categories, no string per
    frame)."""
    if not isinstance(drive.dtype, pd.CategoricalDtype):
        codes, uniques = pd.factorize(drive.astype(str), sort=True)
        return codes, list(uniques)
    codes, ids = category_codes(drive)
    if (codes < 0).any():
        raise BadDataError(f"column drive_id: empty at row {int(np.flatnonzero(codes < 0)[0])}",
                           column="drive_id", row=int(np.flatnonzero(codes < 0)[0]))
    return codes, ids


def _any_number(values: np.ndarray) -> bool:
    """Whether ``values`` holds a number that is not NaN: the first few thousand looked at first
    (a run with GPS has it from its first frames), all of them only when those are all NaN."""
    head = values[:4096]
    return bool((~np.isnan(head)).any() or (~np.isnan(values[4096:])).any())


def _abs_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a − b| in one new array (at 10M frames a second one is 80 MB more to touch on opening)."""
    out = np.subtract(a, b)
    return np.abs(out, out=out)


def gain_pivot(gains: pd.DataFrame, method: str = "learned") -> pd.DataFrame:
    """Rows of :meth:`RunAnalysis.gains` in the paper's Table 2 layout: rows = budget ("10.0%"),
    columns = threshold labels (in the order given), values = gain (fractions)."""
    g = gains[gains["method"] == method]
    labels = list(dict.fromkeys(g["label"]))
    table = g.pivot(index="budget", columns="label", values="gain")[labels]
    table.index = pd.Index([f"{b:.1%}" for b in table.index], name="Manual driving")
    table.columns.name = None
    return table


def _num(v) -> float:
    return float("nan") if v is None else float(v)


# -- the evidence of one threshold (a metrics.json entry), as tables --------------------------------
BLIND = ("regular_interval", "random", "oracle")
EVIDENCE_BUDGETS = (0.10, 0.25, 0.40)  # the tables' budgets: metrics.json's alarm budgets


def _iv(entry: dict, *path) -> tuple[float, float]:
    """[lo, hi] at ``path`` inside ``entry["intervals"]`` (NaN, NaN where absent or null)."""
    node = entry.get("intervals") or {}
    for k in path:
        node = node.get(k) if isinstance(node, dict) else None
        if node is None:
            return math.nan, math.nan
    return _num(node[0]), _num(node[1])


def _at(values, i: int | None) -> float:
    return _num(values[i]) if i is not None and values is not None else math.nan


def _budget_index(b: float) -> int | None:
    """Index of budget ``b`` in metrics.json's ``budgets`` (None when it is not one)."""
    hit = np.flatnonzero(np.isclose(BUDGETS, b))
    return int(hit[0]) if len(hit) else None


def curve_bands(entry: dict | None, key: str = "reduction") -> pd.DataFrame:
    """The 95 % bands of one curve family (``"reduction"`` or ``"onset_reduction"``) of a
    metrics.json entry: one row per (method, budget) with ``lo``, ``hi`` (fractions); empty
    without intervals."""
    cols = ["method", "budget", "lo", "hi"]
    node = ((entry or {}).get("intervals") or {}).get(key) or {}
    rows = [(m, float(b), _num(v[0]), _num(v[1])) for m, by in node.items() for b, v in by.items()]
    out = pd.DataFrame(rows, columns=cols)
    return out.sort_values(["method", "budget"], kind="stable").reset_index(drop=True)


def methods_table(entry: dict, budgets=EVIDENCE_BUDGETS) -> pd.DataFrame:
    """Every method of a metrics.json entry at ``budgets``: failures and fresh onsets removed,
    the safety gain over regular intervals and the share of the oracle, each with its 95 %
    interval (NaN where the entry has none), beside the failure rate and the oracle."""
    red, onset = entry["reduction"], entry.get("onset_reduction") or {}
    at = {b: _budget_index(b) for b in budgets}
    rows = []
    order = list(entry.get("safety_gain") or red)  # the methods in metrics.json's order
    for m in [k for k in order if k not in BLIND] + list(BLIND):
        if m not in red:
            continue
        for b in budgets:
            k = f"{b:g}"
            r, o = _at(red[m], at[b]), _at(onset.get(m), at[b])
            oracle = _at(red.get("oracle"), at[b])
            g = _at(entry.get("safety_gain", {}).get(m), at[b])
            if g != g and r == r:  # null in metrics.json: an infinite gain (nothing left)
                g = float(safety_gain(r, b))
            rows.append({"method": m, "budget": float(b), "reduction": r,
                         "reduction_lo": _iv(entry, "reduction", m, k)[0],
                         "reduction_hi": _iv(entry, "reduction", m, k)[1],
                         "onset_reduction": o, "onset_lo": _iv(entry, "onset_reduction", m, k)[0],
                         "onset_hi": _iv(entry, "onset_reduction", m, k)[1],
                         "gain": g, "gain_lo": _gain_end(entry, m, k, 0, b),
                         "gain_hi": _gain_end(entry, m, k, 1, b),
                         "of_oracle": r / oracle if oracle and oracle == oracle else math.nan,
                         "oracle": oracle, "failure_rate": _num(entry.get("failure_rate"))})
    return pd.DataFrame(rows)


def _gain_end(entry, m, k, i, b) -> float:
    """One end of the gain's interval; a null end whose reduction end is 1 is +inf."""
    v = _iv(entry, "safety_gain", m, k)[i]
    if v != v:
        r = _iv(entry, "reduction", m, k)[i]
        if r == r:
            return float(safety_gain(r, b))
    return v


def events_table(entry: dict, budget: float = 0.25) -> pd.DataFrame:
    """Per method, the event metrics of the top-``budget`` alarms of a metrics.json entry: onset
    recall at 0.5 / 1 / 2 / 3 s, false alarms per hour, F3 at 2 s, and the onset AUROC / AUPRC,
    each with ``_lo`` / ``_hi`` (NaN where the entry has no intervals)."""
    ev = entry.get("events") or {}
    key = f"{budget:g}"
    alarms = (ev.get("by_budget") or {}).get(key) or {}
    rows = []
    for m, a in alarms.items():
        row = {"method": m}
        for lead, v in a["onset_recall"].items():
            c = f"recall_{lead.replace('.', 'p')}"
            row[c] = _num(v)
            row[c + "_lo"], row[c + "_hi"] = _iv(entry, "onset_recall", "by_budget", key, m, lead)
        row["far"] = _num(a.get("false_alarms_per_hour"))
        row["far_lo"], row["far_hi"] = _iv(entry, "events", "by_budget", key, m, "false_alarms_per_hour")
        row["f3"] = _num(a["f3"].get("2"))
        row["f3_lo"], row["f3_hi"] = _iv(entry, "events", "by_budget", key, m, "f3", "2")
        w = (ev.get("onset_warning") or {}).get(m, {})
        for k in ("auroc", "auprc"):
            row[k] = _num(w.get(k))
            row[k + "_lo"], row[k + "_hi"] = _iv(entry, "onset_warning", m, k)
        rows.append(row)
    return pd.DataFrame(rows)


def base_rates(entry: dict) -> dict:
    """The counts a gain rests on: failure rate and failing frames, episodes, fresh onsets,
    median episode length, hours of failure-free driving."""
    ev = entry.get("events") or {}
    return {"failure_rate": _num(entry.get("failure_rate")), "n_failures": entry.get("n_failures", 0),
            "n_episodes": ev.get("n_episodes", 0), "n_onsets": ev.get("n_onsets", 0),
            "median_episode_frames": ev.get("median_episode_frames"),
            "failure_free_hours": ev.get("failure_free_hours")}
