"""Where the driving model fails: frames aggregated into road cells and ranked.

A cell is an H3 hexagon (resolution :data:`~.constants.HOTSPOT_H3_RES`) when the ``h3`` package
is installed, else a square of :data:`~.constants.HOTSPOT_GRID_M` metres on a local grid. Per
cell: exposure (frames, separate **passes** — maximal runs of a drive's frames in the cell — and
drives), failing frames and failing passes with their Wilson intervals and lift over the base
rate, failure episodes that start there, fresh onsets and how many the predictor warned of
(an alarm in the 2 s before the onset, alarms at the top-b budget). Definitions:
``docs/evaluation.md`` ("Hotspots").
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd

from .atomic import write_with
from .constants import HORIZON, HOTSPOT_GRID_M, HOTSPOT_H3_RES
from .failures import FailureFrames
from .rates import lift, wilson_interval

__all__ = ["CellIndex", "road_cells", "stored_road_cells", "hotspot_table", "HOTSPOT_COLUMNS"]

EARTH_M_PER_DEG = 111_320.0
CELLS_FILE = "cache/road_cells.npz"  # in the run folder: a rewrite of the run drops it
ROUND_DEG = 1e-5     # coordinates are rounded to ~1 m before the H3 lookup (one per place)


def _h3():
    try:
        import h3
        import h3.api.basic_int  # noqa: F401  (the integer API road_cells uses)
    except ImportError:
        return None
    return h3


@dataclass
class CellIndex:
    """The road cell of every frame: ``codes`` (−1 without GPS), ``ids`` (text per code),
    ``kind`` "h3" or "grid", and each cell's centre (``lat``, ``lon``)."""

    codes: np.ndarray
    ids: list[str]
    kind: str
    lat: np.ndarray
    lon: np.ndarray
    grid_m: float = HOTSPOT_GRID_M
    origin: tuple[float, float] = (0.0, 0.0)   # grid: (lat0, lon0) of the projection

    @cached_property
    def id_column(self) -> pd.Categorical:
        """``ids`` as a categorical whose categories are in text order: tables sort by cell
        with an integer sort of codes, in the order a sort of the texts gives."""
        ids = np.asarray(self.ids, dtype=object)
        order = np.argsort(ids, kind="stable")
        rank = np.empty(len(ids), dtype=np.int64)
        rank[order] = np.arange(len(ids))
        return pd.Categorical.from_codes(rank, categories=pd.Index(ids[order], dtype=str))

    def boundary(self, code: int) -> list[tuple[float, float]]:
        """The cell's outline as [(lon, lat), …] (closed), for map polygons."""
        if self.kind == "h3":
            return [(lo, la) for la, lo in _h3().cell_to_boundary(self.ids[code])]
        lat0, lon0 = self.origin
        k = math.cos(math.radians(lat0)) * EARTH_M_PER_DEG
        i, j = (int(v) for v in self.ids[code].split(":")[1:])
        x0, y0 = i * self.grid_m, j * self.grid_m
        corners = [(x0, y0), (x0 + self.grid_m, y0), (x0 + self.grid_m, y0 + self.grid_m),
                   (x0, y0 + self.grid_m)]
        return [(lon0 + x / k, lat0 + y / EARTH_M_PER_DEG) for x, y in corners]


def road_cells(lat, lon, *, resolution: int = HOTSPOT_H3_RES, grid_m: float = HOTSPOT_GRID_M,
               use_h3: bool | None = None) -> CellIndex:
    """The cell of every frame (H3 when available and ``use_h3`` is not False)."""
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    ok = np.isfinite(lat) & np.isfinite(lon)
    codes = np.full(len(lat), -1, dtype=np.int64)
    h3 = _h3() if use_h3 is not False else None
    if not ok.any():
        return CellIndex(codes, [], "h3" if h3 else "grid", np.zeros(0), np.zeros(0), grid_m)
    if h3 is not None:
        qa = np.round(lat[ok] / ROUND_DEG).astype(np.int64)
        qo = np.round(lon[ok] / ROUND_DEG).astype(np.int64)
        key = (qa + 9_000_000) * 40_000_000 + (qo + 18_000_000)   # one int per ~1 m place
        places, inverse = np.unique(key, return_inverse=True)
        p_lat = (places // 40_000_000 - 9_000_000) * ROUND_DEG
        p_lon = (places % 40_000_000 - 18_000_000) * ROUND_DEG
        res, to_cell = int(resolution), h3.api.basic_int.latlng_to_cell   # ints: 2× the text API
        cell_int = np.fromiter((to_cell(a, b, res) for a, b in zip(p_lat.tolist(), p_lon.tolist())),
                               dtype=np.uint64, count=len(places))
        uniq, place_code = np.unique(cell_int, return_inverse=True)
        codes[ok] = place_code[inverse.reshape(-1)]
        ids = [h3.int_to_str(int(c)) for c in uniq]
        centres = np.array([h3.cell_to_latlng(c) for c in ids])
        return CellIndex(codes, ids, "h3", centres[:, 0], centres[:, 1], grid_m)
    lat0, lon0 = float(np.floor(lat[ok].min())), float(np.floor(lon[ok].min()))
    k = math.cos(math.radians(lat0)) * EARTH_M_PER_DEG
    i = np.floor((lon[ok] - lon0) * k / grid_m).astype(np.int64)
    j = np.floor((lat[ok] - lat0) * EARTH_M_PER_DEG / grid_m).astype(np.int64)
    pairs, inverse = np.unique(np.column_stack([i, j]), axis=0, return_inverse=True)
    codes[ok] = inverse.reshape(-1)
    ids = [f"grid:{a}:{b}" for a, b in pairs]
    c_lat = lat0 + (pairs[:, 1] + 0.5) * grid_m / EARTH_M_PER_DEG
    c_lon = lon0 + (pairs[:, 0] + 0.5) * grid_m / k
    return CellIndex(codes, ids, "grid", c_lat, c_lon, grid_m, (lat0, lon0))


def stored_road_cells(run_path, lat, lon, stamp: str, **kw) -> CellIndex:
    """:func:`road_cells`, kept in the run folder (:data:`CELLS_FILE`) for the next session:
    a fleet run's cells take seconds to find (one H3 lookup per place), once. ``stamp`` says
    which frames they are of (their count and files; the caller's row order); a file of other
    frames, settings or an unreadable one is made again. A read-only run folder is not written."""
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    use_h3 = kw.get("use_h3")
    kind = "h3" if (_h3() is not None and use_h3 is not False) else "grid"
    key = (f"{stamp}|n={len(lat)}|{kind}|res={kw.get('resolution', HOTSPOT_H3_RES)}"
           f"|grid={kw.get('grid_m', HOTSPOT_GRID_M)}")
    path = Path(run_path) / CELLS_FILE
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) == key and len(z["codes"]) == len(lat):
                return CellIndex(z["codes"].astype(np.int64), z["ids"].tolist(), kind,
                                 z["lat"], z["lon"], float(z["grid_m"]), tuple(z["origin"]))
    except (OSError, KeyError, ValueError):
        pass  # none yet, or not readable: make them
    cells = road_cells(lat, lon, **kw)

    def save(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, key=np.array(key), codes=cells.codes.astype(np.int32),
                     ids=np.array(cells.ids, dtype=str), lat=cells.lat, lon=cells.lon,
                     grid_m=np.array(cells.grid_m), origin=np.array(cells.origin))
    try:
        write_with(path, save)
    except OSError:
        pass  # a read-only run (a shared deployment): made per process instead
    return cells


HOTSPOT_COLUMNS = (
    "cell", "lat", "lon", "frames", "passes", "drives", "failing_frames", "failure_rate",
    "rate_lo", "rate_hi", "lift", "failing_passes", "pass_rate", "pass_lo", "pass_hi",
    "episodes", "onsets", "warned", "warned_share", "warned_lo", "warned_hi", "worst_row")


class _Exposure:
    """What does not depend on the threshold: rows with a cell grouped by cell, the passes, and
    drives per cell (cached on the CellIndex per drive segmentation)."""

    def __init__(self, cells: CellIndex, seg_code: np.ndarray):
        codes, n_cells = cells.codes, len(cells.ids)
        self.rows = rows = np.flatnonzero(codes >= 0)
        c = self.c = codes[rows]
        self.frames = np.bincount(c, minlength=n_cells)
        new = np.ones(len(rows), dtype=bool)
        if len(rows) > 1:  # a new pass where the cell or the drive changes, or GPS was missing
            new[1:] = (c[1:] != c[:-1]) | (seg_code[rows[1:]] != seg_code[rows[:-1]]) \
                | (np.diff(rows) > 1)
        self.pass_id = np.cumsum(new) - 1
        self.pass_cell = c[new]
        self.passes = np.bincount(self.pass_cell, minlength=n_cells)
        pairs = np.unique(seg_code[rows].astype(np.int64) * max(n_cells, 1) + c)
        self.drives = np.bincount(pairs % max(n_cells, 1), minlength=n_cells)
        self.order = np.argsort(c, kind="stable")      # rows grouped by cell
        self.ordered_rows = rows[self.order]
        self.group_start = np.searchsorted(c[self.order], np.arange(n_cells))


def _exposure(cells: CellIndex, seg_code: np.ndarray) -> _Exposure:
    kept = cells.__dict__.get("_exposure")
    # the same segmentation: the same array (the app's), else equal codes (no 80 MB key at 10M)
    if kept is None or not (kept[0] is seg_code or np.array_equal(kept[0], seg_code)):
        kept = cells.__dict__["_exposure"] = (seg_code, _Exposure(cells, seg_code))
    return kept[1]


def _cell_max(ex: _Exposure, values: np.ndarray, n_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Per cell the largest of ``values`` and the first row holding it (−1 for a cell without
    frames), kept on ``ex`` for this array (the run's errors: once per run)."""
    kept = ex.__dict__.setdefault("_max", {})
    hit = kept.get(id(values))
    if hit is not None and hit[0] is values:
        return hit[1], hit[2]
    top = np.full(n_cells, -np.inf)
    worst = np.full(n_cells, -1, dtype=np.int64)
    if len(ex.rows):
        v = values[ex.ordered_rows]
        filled = ex.group_start < len(v)
        starts = ex.group_start[filled]
        group_top = np.maximum.reduceat(v, starts)
        cell_of = ex.c[ex.order]
        is_top = v == np.repeat(group_top, np.diff(np.append(starts, len(v))))
        # the first hit per cell (rows within a cell are in row order: a stable sort)
        first = np.flatnonzero(is_top & np.r_[True, ~(is_top[:-1] & (cell_of[1:] == cell_of[:-1]))])
        hit_cells = cell_of[first]
        _, idx = np.unique(hit_cells, return_index=True)
        worst[hit_cells[idx]] = ex.ordered_rows[first[idx]]
        top[np.flatnonzero(filled)] = group_top
    kept[id(values)] = (values, top, worst)
    return top, worst


def _by_cell(ff: FailureFrames, cells: CellIndex, ex: _Exposure) -> dict:
    """What a hotspot table needs of the threshold alone (its failures, episodes, onsets and
    worst frames per cell): once per threshold, kept in ``ff.per_threshold`` for every budget."""
    kept = ff.per_threshold.get("hotspots")
    if kept is not None and kept[0] is cells:
        return kept[1]
    codes, n_cells = cells.codes, len(cells.ids)
    rows, c = ex.rows, ex.c
    # the failing frames among those with a cell, as positions in ``rows`` (every frame has
    # one in a run with GPS throughout: the threshold's own failing rows, no pass over N)
    f = ff.failing_rows if len(rows) == ff.n else np.flatnonzero(ff.g[rows])
    failing = np.bincount(c[f], minlength=n_cells)              # the failing frames' cells only
    pass_fail = np.zeros(len(ex.pass_cell), dtype=bool)
    pass_fail[ex.pass_id[f]] = True                              # a pass with a failing frame
    failing_passes = np.bincount(ex.pass_cell[pass_fail], minlength=n_cells)
    ep_cells = codes[ff.start]
    episodes = np.bincount(ep_cells[ep_cells >= 0], minlength=n_cells)
    on_cells = codes[ff.onset_rows]
    keep = on_cells >= 0
    onsets = np.bincount(on_cells[keep], minlength=n_cells)
    # the worst frame per cell (the largest error ratio max(|A−Â|/T_a, |S−Ŝ|/T_s)): the frame
    # of the cell's largest steering error or of its largest speed error, whichever ratio is
    # larger (the earlier on a tie) — per cell maxima made once per run, not a pass per threshold
    a_max, a_row = _cell_max(ex, ff.steer_err_deg, n_cells)
    s_max, s_row = _cell_max(ex, ff.speed_err_kmh, n_cells)
    with np.errstate(divide="ignore", invalid="ignore"):
        ra, rs = a_max / ff.threshold.t_a_deg, s_max / ff.threshold.t_s_kmh
    worst = np.where((ra > rs) | ((ra == rs) & (a_row <= s_row)), a_row, s_row)
    part = {"n_failing": len(f), "failing": failing, "failing_passes": failing_passes, "episodes": episodes,
            "on_cells": on_cells, "keep": keep, "onsets": onsets, "worst": worst}
    ff.per_threshold["hotspots"] = (cells, part)
    return part


def hotspot_table(ff: FailureFrames, cells: CellIndex, lead_frames: int = HORIZON) -> pd.DataFrame:
    """One row per road cell with frames (columns :data:`HOTSPOT_COLUMNS`), most failing frames
    first (ties: higher failure rate first). ``attrs["base_rate"]`` is the failure rate of all
    frames with GPS. ``worst_row``: the cell's frame with the largest error ratio (the one to
    open in the explorer)."""
    n_cells = len(cells.ids)
    ex = _exposure(cells, ff.seg.code)
    rows = ex.rows
    frames, passes, drives = ex.frames, ex.passes, ex.drives
    part = _by_cell(ff, cells, ex)
    n_failing, failing, failing_passes = part["n_failing"], part["failing"], part["failing_passes"]
    episodes, onsets, worst = part["episodes"], part["onsets"], part["worst"]
    on_cells, keep = part["on_cells"], part["keep"]
    warned = np.bincount(on_cells[keep], weights=ff.warned(lead_frames)[keep],
                         minlength=n_cells).astype(np.int64)

    base = n_failing / len(rows) if len(rows) else math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = failing / frames
        pass_rate = failing_passes / passes
        share = np.where(onsets > 0, warned / np.maximum(onsets, 1), np.nan)
    # the failure rate's interval with the cell's passes as its sample size: the frames of one
    # pass are not independent (a failure lasts seconds), a pass is what repeats
    rate_lo, rate_hi = wilson_interval(rate * passes, passes)
    pass_lo, pass_hi = wilson_interval(failing_passes, passes)
    w_lo, w_hi = wilson_interval(warned, onsets)
    table = pd.DataFrame({
        "cell": cells.id_column, "lat": cells.lat, "lon": cells.lon, "frames": frames,
        "passes": passes, "drives": drives, "failing_frames": failing, "failure_rate": rate,
        "rate_lo": rate_lo, "rate_hi": rate_hi, "lift": lift(rate, base),
        "failing_passes": failing_passes, "pass_rate": pass_rate, "pass_lo": pass_lo,
        "pass_hi": pass_hi, "episodes": episodes, "onsets": onsets, "warned": warned,
        "warned_share": share, "warned_lo": w_lo, "warned_hi": w_hi, "worst_row": worst,
    }, columns=list(HOTSPOT_COLUMNS))
    # ranked by the low end of the failure rate's interval: a place that surely fails often, not
    # the most-driven one (most failing frames) nor one passed once (highest raw rate)
    table = table[table["frames"] > 0].sort_values(
        ["rate_lo", "failing_frames", "cell"], ascending=[False, False, True],
        kind="stable").reset_index(drop=True)
    table.attrs.update(base_rate=base, cell_kind=cells.kind, n_frames=int(len(rows)),
                       n_failing=int(n_failing), alarm_budget=ff.budget, column=ff.column)
    return table
