"""The "why and where" pages' numbers per run: hotspots, causes, episodes and notes, and the
display tables they show. Plain Python (no Streamlit): the pages call it, tests import it.

:func:`of` gives one :class:`WhyWhere` per :class:`~.analysis.RunAnalysis` (kept as long as the
analysis is), which caches what does not depend on the thresholds (the road cells, the condition
labels) and, per threshold and budget, the failures and the three tables (bounded caches,
:class:`~.memo.Memo`). Rows are rows of ``ana.frames``. Every figure comes from
``drivefail_core.hotspots`` / ``causes`` / ``triage``; this module only picks and formats.
"""
from __future__ import annotations

import math
import threading
import weakref

import numpy as np
import pandas as pd

from drivefail_core.causes import (EncodedConditions, cause_table, condition_columns, likely_cause,
                                   likely_causes)
from drivefail_core.constants import HORIZON, Threshold
from drivefail_core.events import Segments, budget_threshold
from drivefail_core.failures import FailureFrames
from drivefail_core.hotspots import hotspot_table, road_cells, stored_road_cells
from drivefail_core.triage import (episode_list, episode_table, parse_episode_key, with_causes,
                                   with_warnings)

from .analysis import cpu_pool
from .memo import Memo
from .present import pct

CAUSE_ROWS = 40                # the causes table shows this many rows, each with its intervals
HOTSPOT_SORTS = {               # the hotspot table's orders: label -> column (descending)
    # first (the default, hotspot_table's order): the failure rate's low end — a cell passed
    # once does not top the list, nor does the most-driven cell by its count
    "failure rate, surely (95 % low end)": "rate_lo",
    "failing frames": "failing_frames", "failure rate": "failure_rate",
    "failing passes": "failing_passes", "exposure (frames)": "frames",
    "exposure (passes)": "passes", "episodes": "episodes", "onsets warned": "warned",
    "lift": "lift",
}
MAP_CELLS = 400                 # cells drawn on the hotspot map at most (the top ones)
INLINE_FRAMES = 200_000         # up to this size a run's labels are made at once, beyond in a thread

_BY_ANALYSIS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


def of(ana) -> "WhyWhere":
    """The one :class:`WhyWhere` of ``ana`` (shared by every session, like ``ana``)."""
    with _LOCK:
        w = _BY_ANALYSIS.get(ana)
        if w is None:
            w = _BY_ANALYSIS[ana] = WhyWhere(ana)
        return w


def _key(threshold, budget) -> tuple:
    th = Threshold._make(threshold)
    return float(th.t_a_deg), float(th.t_s_kmh), round(float(budget), 6)


class WhyWhere:
    """Hotspots, causes and episodes of one run's analysis, cached per threshold and budget."""

    def __init__(self, ana):
        self.ana = ana
        self._once = Memo(6)
        self._tables = Memo(24)
        self._labels_ready = threading.Event()
        if ana.n <= INLINE_FRAMES:
            self._warm()
        else:  # a big run: road cells and condition labels in the background (seconds)
            threading.Thread(target=self._warm, name="why-warm", daemon=True).start()

    def _warm(self) -> None:
        self.encoded
        self._labels_ready.set()
        self.cells

    @property
    def labels_ready(self) -> bool:
        """Whether the condition labels are made (the explorer's likely cause waits for them
        only on small runs)."""
        return self._labels_ready.is_set()

    @property
    def cells(self):
        """The road cell of every frame (H3 or the metric grid), once per run."""
        ana = self.ana
        lat = ana.frames["lat"] if ana.has_gps else np.full(ana.n, np.nan)
        lon = ana.frames["lon"] if ana.has_gps else np.full(ana.n, np.nan)
        return self._once("cells", lambda: road_cells(lat, lon) if ana.run_path is None else
                          stored_road_cells(ana.run_path, lat, lon, ana.frames_stamp))

    @property
    def conditions(self) -> pd.DataFrame:
        """Every condition label per frame (``scene_*`` and derived), once per run."""
        return self._once("conditions", lambda: condition_columns(self.ana.frames_with(
            [c for c in self.ana.columns if c.startswith("scene_")])))

    @property
    def encoded(self) -> EncodedConditions:
        return self._once("encoded", lambda: EncodedConditions(self.conditions))

    @property
    def segments(self) -> Segments:
        return self.ana.segments

    def failures(self, threshold, budget: float) -> FailureFrames:
        """The failures of ``threshold`` with the alarms of ``budget``
        (``RunAnalysis.failure_frames``: shared with the run comparison)."""
        return self.ana.failure_frames(threshold, budget)

    def _quick_causes(self, threshold, budget: float) -> pd.DataFrame:
        """Rates and lift only (no reduction, no interval): what likely causes need."""
        return self._tables(("why-quick",) + _key(threshold, budget), lambda: cause_table(
            self.failures(threshold, budget), self.encoded, reductions=False, intervals=False))

    def _lifts(self, threshold, budget: float) -> pd.DataFrame:
        """What likely causes read (the values' lifts, which depend on the failures only): the
        first budget's :meth:`_quick_causes` serves every budget of the threshold, so a budget
        move on the episodes page counts no causes."""
        return self._tables(("why-lifts",) + _key(threshold, 0.0)[:2],
                            lambda: self._quick_causes(threshold, budget))

    def hotspots(self, threshold, budget: float) -> pd.DataFrame:
        return self._tables(("hot",) + _key(threshold, budget),
                            lambda: hotspot_table(self.failures(threshold, budget), self.cells))

    def causes(self, threshold, budget: float, attribute: str | None = None) -> pd.DataFrame:
        """The cause table: reductions for every row, bootstrap intervals for the first
        :data:`CAUSE_ROWS` (the rows shown) and for every value of ``attribute``."""
        extra = [attribute] if attribute else []
        return self._tables(("why", attribute) + _key(threshold, budget), lambda: cause_table(
            self.failures(threshold, budget), self.encoded, intervals=(CAUSE_ROWS, extra)))

    def episodes(self, threshold, budget: float) -> pd.DataFrame:
        def make():
            ff = self.failures(threshold, budget)

            def of_threshold():  # the likely causes worked out beside the rest of the table
                causes = cpu_pool().submit(lambda: likely_causes(
                    self._lifts(threshold, budget), self.encoded, ff.start))
                return with_causes(episode_table(ff, self.encoded, self.cells), causes.result())
            # all but the warnings depend on the threshold only: a budget move redoes those
            table = self._tables(("eps-of-threshold",) + _key(threshold, 0.0)[:2], of_threshold)
            return table if table.attrs["budget"] == ff.budget else with_warnings(table, ff)
        return self._tables(("eps",) + _key(threshold, budget), make)

    def episode_list(self, threshold, budget: float) -> pd.DataFrame:
        """Every episode with what a list is filtered and counted by (``triage.episode_list``):
        the episodes page reads this, and :meth:`episode_rows` for the rows it shows."""
        key = _key(threshold, budget)
        full = self._tables.peek(("eps",) + key)
        if full is not None:
            return full
        # the likely causes of the rows shown next need the threshold's cause rates: meanwhile
        cpu_pool().submit(self._lifts, threshold, budget)
        def make():
            ff = self.failures(threshold, budget)
            # all but the warnings depend on the threshold only: a budget move redoes those
            of_threshold = self._tables(("eps-list-of-threshold",) + key[:2],
                                        lambda: episode_list(ff))
            return (of_threshold if of_threshold.attrs["budget"] == ff.budget
                    else with_warnings(of_threshold, ff))
        return self._tables(("eps-list",) + key, make)

    def episode_rows(self, threshold, budget: float, episodes) -> pd.DataFrame:
        """The rows of :meth:`episodes` numbered ``episodes`` (:meth:`episode_list`'s index),
        made for them alone: at 10M frames a page's 2,000 of ~350,000."""
        idx = np.asarray(episodes, dtype=np.int64)
        key = _key(threshold, budget)
        full = self._tables.peek(("eps",) + key)
        if full is not None:
            return full.iloc[idx]

        def make():
            ff = self.failures(threshold, budget)
            table = episode_table(ff, self.encoded, self.cells, episodes=idx)
            return with_causes(table, likely_causes(self._lifts(threshold, budget),
                                                    self.encoded, ff.start[idx]))
        return self._tables(("eps-rows",) + key + (idx.tobytes(),), make)

    def listed_episodes(self, threshold, budget: float, notes: dict,
                        **filters) -> tuple[pd.DataFrame, pd.DataFrame]:
        """What the episodes page lists: (the episodes that pass ``filters`` — those of
        :func:`filter_episodes` — from :meth:`episode_list`, the first :data:`EPISODE_ROWS`
        of them made whole)."""
        passed = filter_episodes(self.episode_list(threshold, budget), notes, **filters)
        return passed, self.episode_rows(threshold, budget, passed.index[:EPISODE_ROWS])

    def likely_cause(self, threshold, budget: float, row: int) -> tuple[str, str, float] | None:
        """The frame's likely cause; None while a big run's labels are still being made."""
        if not self.labels_ready:
            return None
        # only the frame's own values matter: their lifts from the flags (the causes table's
        # rates, for these rows), not the whole table — a few gathers instead of ~100 bincounts
        enc, g = self.encoded, self.ana.flags(*Threshold._make(threshold))
        base = float(g.mean())
        rows = []
        for attr in enc.attributes:
            if attr.startswith("scene_"):
                j = int(enc.codes[attr][int(row)])
                members = enc.rows(attr, j)
                rate = float(g[members].mean()) if len(members) else math.nan
                rows.append((attr, str(enc.values[attr][j]), True,
                             rate / base if base > 0 else math.nan))
        table = pd.DataFrame(rows, columns=["attribute", "value", "ground_truth", "lift"])
        return likely_cause(table, enc, [row])[0]

    def ordered_hotspots(self, threshold, budget: float, sort: str) -> pd.DataFrame:
        """The hotspot table in the order of :func:`hotspot_display` (cached)."""
        col = HOTSPOT_SORTS.get(sort, "failing_frames")
        table = self.hotspots(threshold, budget)
        return self._tables(("order", col) + _key(threshold, budget), lambda: table.sort_values(
            [col, "failing_frames", "cell"], ascending=[False, False, True], kind="stable",
            na_position="last").reset_index(drop=True))

    def worst_row(self, start: int, n_frames: int, threshold, budget: float) -> int:
        """The row of an episode (``n_frames`` from ``start``) with the largest error ÷
        threshold: the frame "more like this" searches from."""
        ratio = self.failures(threshold, budget).error_ratio()[int(start):int(start) + int(n_frames)]
        return int(start) + int(np.argmax(ratio))

    def embeddings(self, run):
        """The run's stored embeddings (None without), read once per version of the file."""
        from drivefail_core.similar import EMBED_FILE, read_embeddings

        try:
            stamp = (run.path / EMBED_FILE).stat().st_mtime_ns
        except OSError:
            return None
        return self._once(("emb", stamp), lambda: read_embeddings(run))

    def similar(self, run, row: int, threshold, budget: float, k: int = 6,
                failing_only: bool = True) -> pd.DataFrame | None:
        """The frames most like ``row`` (other drives, or the same drive beyond ±10 s), with
        their cosine similarity, drive, time and whether they fail; None without embeddings."""
        from drivefail_core.similar import nearest

        emb = self.embeddings(run)
        if emb is None:
            return None
        ana = self.ana
        g = self.failures(threshold, budget).g
        rows, sim = nearest(emb, int(row), ana.drive_codes, ana.time_s, k=k,
                            candidates=g if failing_only else None)
        return pd.DataFrame({"row": rows, "similarity": sim,
                             "drive_id": [ana.drive_ids[ana.drive_codes[r]] for r in rows],
                             "t": ana.time_s[rows], "fails": g[rows]})

    def cell_rows(self, cell: str) -> np.ndarray:
        """Rows of the frames in road cell ``cell`` (empty when unknown)."""
        cells = self.cells
        try:
            code = cells.ids.index(cell)
        except ValueError:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(cells.codes == code)

    def bands(self, threshold, budget: float, rows) -> tuple[np.ndarray, np.ndarray]:
        """(failing, alarm) per row of ``rows``: the explorer's bands over its time slider —
        the same flags and alarms as :class:`FailureFrames`, from the analysis' caches."""
        ana, th = self.ana, Threshold._make(threshold)
        g = ana.flags(*th)[rows]
        col = ana.hazard_choice(*th).column
        if col is None:
            return g, np.zeros(len(g), dtype=bool)
        cut = budget_threshold(ana.ranking(col), float(budget))
        return g, ana.score(col)[rows] >= cut


# -- display -------------------------------------------------------------------------------------

def interval_text(v, lo, hi, digits: int = 1) -> str:
    """``12.3 % [10.1, 14.6]``: a rate with its 95 % interval (n/a when undefined)."""
    if v is None or v != v:
        return "n/a"
    if lo != lo or hi != hi:
        return pct(v, digits)
    return f"{pct(v, digits)} [{100 * lo:.{digits}f}, {100 * hi:.{digits}f}]"


def base_rate_text(table: pd.DataFrame) -> str:
    """The base rate of a hotspot or cause table, with its Wilson interval."""
    from drivefail_core.rates import wilson_interval

    k, n = table.attrs.get("n_failing", 0), table.attrs.get("n_frames", 0)
    lo, hi = wilson_interval(k, n)
    return (f"base rate {interval_text(table.attrs.get('base_rate', math.nan), lo, hi)} "
            f"({k:,} of {n:,} frames fail)")


def hotspot_display(table: pd.DataFrame, sort: str, limit: int = 200) -> pd.DataFrame:
    """The hotspot table for ``st.dataframe``, ordered by ``sort`` (a :data:`HOTSPOT_SORTS`
    label), rates with their intervals as text beside the numbers."""
    col = HOTSPOT_SORTS.get(sort, "failing_frames")
    t = table.sort_values([col, "failing_frames", "cell"], ascending=[False, False, True],
                          kind="stable", na_position="last").head(limit)
    return pd.DataFrame({
        "cell": t["cell"], "failing frames": t["failing_frames"], "frames": t["frames"],
        "failure rate [95 %]": [interval_text(*v) for v in zip(t.failure_rate, t.rate_lo, t.rate_hi)],
        "lift": t["lift"].round(2), "passes": t["passes"], "failing passes": t["failing_passes"],
        "pass rate [95 %]": [interval_text(*v) for v in zip(t.pass_rate, t.pass_lo, t.pass_hi)],
        "drives": t["drives"], "episodes": t["episodes"], "onsets": t["onsets"],
        "warned [95 %]": [f"{w}/{o} " + interval_text(s, lo, hi, 0) if o else "no onset"
                          for w, o, s, lo, hi in zip(t.warned, t.onsets, t.warned_share,
                                                     t.warned_lo, t.warned_hi)],
    }).reset_index(drop=True)


def cause_display(table: pd.DataFrame, attribute: str | None = None,
                  limit: int = CAUSE_ROWS) -> pd.DataFrame:
    """The cause table for ``st.dataframe`` (one attribute's values when given)."""
    t = table if attribute is None else table[table["attribute"] == attribute]
    t = t.head(limit)
    return pd.DataFrame({
        "attribute": t["attribute"], "value": t["value"],
        "ground truth": np.where(t["ground_truth"], "yes", "derived"),
        "frames": t["frames"], "failing": t["failing_frames"],
        "failure rate [95 %]": [interval_text(*v) for v in zip(t.failure_rate, t.rate_lo, t.rate_hi)],
        "lift": t["lift"].round(2),
        "onsets warned [95 %]": [f"{w}/{o} " + interval_text(r, lo, hi, 0) if o else "no onset"
                                 for w, o, r, lo, hi in zip(t.warned, t.onsets, t.onset_recall,
                                                            t.recall_lo, t.recall_hi)],
        "failures removed [95 %]": [interval_text(*v, 0) for v in zip(t.reduction, t.reduction_lo,
                                                                       t.reduction_hi)],
    }).reset_index(drop=True)


EPISODE_FILTERS = ("all", "missed", "warned", "tagged")
EPISODE_ROWS = 2000             # the episode list shows this many (a big run has tens of thousands)


def filter_episodes(table: pd.DataFrame, notes: dict, *, drives=(), which: str = "all",
                    min_duration_s: float = 0.0, tag: str = "") -> pd.DataFrame:
    """Episodes of ``drives`` (all when empty), ``which`` of :data:`EPISODE_FILTERS`, at least
    ``min_duration_s`` long, with ``tag`` (any tag when empty and ``which`` is "tagged")."""
    t = table
    if drives:
        t = t[t["drive_id"].isin(list(drives))]
    if which == "missed":
        t = t[~t["warned"]]
    elif which == "warned":
        t = t[t["warned"]]
    if min_duration_s > 0:
        t = t[t["duration_s"] >= min_duration_s]
    if which == "tagged" or tag:
        tagged = [parse_episode_key(k) for k, n in notes.items()
                  if n["tags"] and (not tag or tag in n["tags"])]
        t = t[episode_in(t, [k for k in tagged if k is not None])]
    return t


def episode_in(table: pd.DataFrame, keys) -> np.ndarray:
    """Whether each episode of ``table`` is one of ``keys`` ((drive id, frame) pairs, as
    ``triage.parse_episode_key`` reads an episode key)."""
    if not len(table) or not len(keys):
        return np.zeros(len(table), dtype=bool)
    drive = table["drive_id"]
    if not isinstance(drive.dtype, pd.CategoricalDtype):
        drive = drive.astype(str).astype("category")
    # one integer per (drive, frame): the drive's code above the frame's bits
    code = drive.cat.categories.get_indexer([str(d) for d, _ in keys]).astype(np.int64)
    frame = np.array([f for _, f in keys], dtype=np.int64)
    wanted = (code << 32) + frame
    at = (drive.cat.codes.to_numpy().astype(np.int64) << 32) + table["frame"].to_numpy(np.int64)
    return np.isin(at, wanted[code >= 0])


def find_episode(table: pd.DataFrame, key: str) -> np.ndarray:
    """The index (episode numbers) of ``table``'s episode ``key``: empty when it has none."""
    parsed = parse_episode_key(key) if key else None
    return table.index[episode_in(table, [parsed] if parsed else [])].to_numpy()


def episode_display(table: pd.DataFrame, notes: dict) -> pd.DataFrame:
    """The episode table for ``st.dataframe``: lead time or "missed", tags and a note's start."""
    return pd.DataFrame({
        "episode": table["key"], "drive": table["drive_id"], "start (s)": table["start_s"],
        "duration (s)": table["duration_s"],
        "worst steering error (°)": table["worst_steer_err_deg"].round(1),
        "worst speed error (km/h)": table["worst_speed_err_kmh"].round(1),
        "warning": [f"{v:.2f} s ahead" if w else "missed"
                    for w, v in zip(table["warned"], table["lead_s"])],
        "conditions": table["conditions"], "likely cause": table["cause"],
        "hotspot": table["cell"],
        "tags": ["; ".join(notes.get(k, {}).get("tags", [])) for k in table["key"]],
        "note": [notes.get(k, {}).get("note", "")[:80] for k in table["key"]],
    }).reset_index(drop=True)


def episode_sentence(table: pd.DataFrame) -> str:
    """How many episodes the predictor warned of (plain text), with a Wilson interval."""
    from drivefail_core.rates import wilson_interval

    n, k = len(table), int(table["warned"].sum())
    if not n:
        return "No failure episode at these thresholds."
    lo, hi = wilson_interval(k, n)
    lead = table.loc[table["warned"], "lead_s"]
    return (f"{n:,} failure episodes; the predictor warned of {k:,} "
            f"({interval_text(k / n, lo, hi, 0)}) up to {HORIZON / 4:g} s ahead"
            + (f", median lead {lead.median():.2f} s" if len(lead) else "") + ".")


def table_csv(table: pd.DataFrame, run_id: str, threshold, budget: float) -> bytes:
    """A hotspot, cause or episode table as CSV (numbers as fractions), each row saying which
    run, thresholds and alarm budget it is of."""
    from .present import _csv

    th = Threshold._make(threshold)
    out = table.copy()
    out.insert(0, "run", run_id)
    out.insert(1, "t_a_deg", th.t_a_deg)
    out.insert(2, "t_s_kmh", th.t_s_kmh)
    out.insert(3, "alarm_budget", float(budget))
    return _csv(out)


def notes_csv(notes: dict) -> bytes:
    """The run's notes as CSV (:func:`drivefail_core.triage.notes_table`), formula-safe."""
    from drivefail_core.triage import notes_table

    from .present import _csv

    return _csv(notes_table(notes))


BAND_PX = (6, 6)   # heights of the alarm and failure rows of the explorer's band


def band_image(failing: np.ndarray, alarms: np.ndarray, cursor: int | None = None,
               width: int = 1000) -> np.ndarray:
    """The explorer's bands under its time slider, as an RGB image ``width`` px wide: the top
    row orange where the predictor alarms, the bottom row red where the model fails, a dark
    tick at ``cursor`` (an index into the rows). A pixel is lit when any of its frames is."""
    from .present import HAZARD_RGB, MC_RGB

    n = len(failing)
    img = np.full((sum(BAND_PX), width, 3), 235, dtype=np.uint8)
    if n == 0:
        return img
    px = (np.arange(n) * width // n).astype(np.int64)
    for flags, (top, bottom), rgb in ((alarms, (0, BAND_PX[0]), MC_RGB),
                                      (failing, (BAND_PX[0], sum(BAND_PX)), HAZARD_RGB)):
        lit = np.bincount(px[np.asarray(flags, bool)], minlength=width)[:width] > 0
        img[top:bottom, lit] = rgb
    if cursor is not None:
        x = int(min(max(cursor, 0), n - 1) * width // n)
        img[:, max(x - 1, 0):x + 2] = (20, 20, 20)
    return img


def band_caption(budget: float) -> str:
    return (f"Orange: the predictor alarms (top {budget:.0%} of frames); red: the model fails; "
            "black: this frame.")


def cause_text(cause: tuple | None) -> str | None:
    """The likely cause of a frame as a line (plain text), None without ground truth."""
    if cause is None:
        return None
    attr, value, lv = cause
    if not attr:
        return None
    return f"Likely cause (ground truth): {attr} = {value}" + (
        f", {lv:.1f}× the base failure rate" if lv == lv else "")
