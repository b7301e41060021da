"""What the app asks on a slider move, vectorised and cached per run.

:class:`RunAnalysis` is built once per run (the app keeps it in a resource cache). Building it does
the work that does not depend on the thresholds: absolute errors, one descending sort per score
column, projected GPS and map cells. Every threshold or budget query afterwards is a handful of
O(N) numpy passes (no sort, no Python loop over frames), a few milliseconds on a million frames.

The reduction numbers follow ``DESIGN.md`` exactly (``failure_reduction``: ties in the score take
the expected value over random tie order), so the app shows what ``metrics.json`` holds.
"""
from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .errors import DrivefailError
from .metrics import Ranking, safety_gain
from .paper import PAPER_GAIN_BUDGETS as GAIN_BUDGETS, PAPER_THRESHOLDS
from .roads import road_paths
from .runs import hazard_column

FPS = 4
CURVE_BUDGETS = np.linspace(0.0, 1.0, 101)
METHODS = ("learned", "mc_dropout", "regular_interval", "random", "oracle")
METHOD_LABELS = {
    "learned": "Failure prediction (learned)",
    "mc_dropout": "MC dropout uncertainty",
    "regular_interval": "Regular intervals",
    "random": "Random",
    "oracle": "Oracle (upper bound)",
}
TOOLTIP_HTML = ("<b>{verdict}</b> · {drive} · t = {t} s<br/>steer error {se}° · speed error "
                "{ve} km/h<br/>P(hazardous) {p}<br/>{n_frames} frame(s) here, {n_hazardous} hazardous")
REQUIRED = ("drive_id", "t", "steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh")
SAFE_RGB = (30, 160, 70)
HAZARD_RGB = (220, 35, 35)
HUMAN_RGB = (40, 110, 230)


@dataclass(frozen=True)
class HazardChoice:
    column: str | None     # None: the run has no hazard head at all
    t_a: float | None      # thresholds the chosen head was trained for
    t_s: float | None
    exact: bool

    def describe(self) -> str:
        if self.column is None:
            return "this run has no hazard head"
        if self.exact:
            return f"hazard head trained for [{self.t_a:g}°, {self.t_s:g} km/h]"
        return (f"no head for these thresholds: using the nearest head, trained for "
                f"[{self.t_a:g}°, {self.t_s:g} km/h]")


@dataclass
class MapLayer:
    """What one map sends to the browser.

    ``points`` has ``lon``, ``lat``, ``r``, ``g``, ``b``, ``radius_m``, ``n_frames``,
    ``n_hazardous``, ``row`` (the frame a click opens) and the tooltip fields of that frame:
    ``drive``, ``t`` (s), ``se``/``ve`` (steering/speed error), ``p`` (P(hazardous), null when
    unknown), ``verdict``; see :data:`TOOLTIP_HTML`. Hazardous points come
    last so they are drawn on top. When ``aggregated``, each point is a square cell of
    ``cell_m`` metres, red if *any* of its frames is hazardous — hazardous frames are never dropped.
    """

    points: pd.DataFrame
    aggregated: bool
    cell_m: float
    n_frames: int
    n_hazardous: int
    n_handed_over: int
    n_no_gps: int

    def tooltips(self) -> np.ndarray:
        """The tooltip text per point, for engines without templates (folium)."""
        pts = self.points
        p = pts["p"].astype("float64").map(lambda v: "n/a" if v != v else f"{v:.2f}")
        text = (pts["verdict"] + " · " + pts["drive"].astype(str) + " · t = "
                + pts["t"].map("{:.2f} s".format) + "<br>steer error " + pts["se"].map("{:.1f}°".format)
                + " · speed error " + pts["ve"].map("{:.1f} km/h".format) + "<br>P(hazardous) " + p)
        if self.aggregated:
            text = (pts["n_frames"].map("{:,} frames".format) + ", "
                    + pts["n_hazardous"].map("{:,} hazardous".format) + "<br>shown: " + text)
        return text.to_numpy(dtype=object)

    def note(self) -> str:
        parts = []
        if self.aggregated:
            parts.append(
                f"{self.n_frames:,} frames drawn as {len(self.points):,} cells of {self.cell_m:g} m; "
                f"a cell is red when any of its frames is hazardous "
                f"({self.n_hazardous:,} hazardous frames, none hidden)")
        else:
            parts.append(f"all {self.n_frames:,} frames drawn ({self.n_hazardous:,} hazardous)")
        if self.n_handed_over:
            parts.append(f"{self.n_handed_over:,} frames handed to the human driver")
        if self.n_no_gps:
            parts.append(f"{self.n_no_gps:,} frames without GPS not on the map")
        return "; ".join(parts) + "."


def choose_head(heads: list[dict], t_a: float, t_s: float) -> HazardChoice:
    """The hazard head for [t_a, t_s]: the exact one if trained, else the nearest on log-scaled
    axes (a head for [7°, 3 km/h] is as near to [3.5°, 3] as to [14°, 3])."""
    if not heads:
        return HazardChoice(None, None, None, False)
    la, ls = math.log(float(t_a)), math.log(float(t_s))
    best = min(heads, key=lambda h: (math.log(h["t_a"]) - la) ** 2 + (math.log(h["t_s"]) - ls) ** 2)
    exact = math.isclose(best["t_a"], t_a) and math.isclose(best["t_s"], t_s)
    return HazardChoice(best["column"], float(best["t_a"]), float(best["t_s"]), exact)


def hazard_for_threshold(run, t_a: float, t_s: float) -> tuple[np.ndarray | None, HazardChoice]:
    """P(Hazardous) per row of ``run.frames`` for [t_a, t_s] (architecture.md's contract), and
    which head gave it. None when the run has no hazard head."""
    choice = choose_head(run.hazard_heads, t_a, t_s)
    if choice.column is None:
        return None, choice
    return run.frames[choice.column].to_numpy(dtype=np.float64), choice


class RunAnalysis:
    """Per-run precomputation behind every interactive view.

    ``frames`` has the ``frames.parquet`` columns of DESIGN.md; ``hazard_heads`` is
    ``run.json["hazard_heads"]``. The frames are sorted by (drive, t) once, here; ``row`` numbers in
    results refer to that order (``self.frames``).
    """

    def __init__(self, frames: pd.DataFrame, hazard_heads: list[dict] | None = None,
                 *, source: str = "frames.parquet"):
        missing = [c for c in REQUIRED if c not in frames.columns]
        if missing:
            raise DrivefailError(f"{source}: missing column(s) {', '.join(missing)}; "
                                 f"expected {', '.join(REQUIRED)}")
        if len(frames) == 0:
            raise DrivefailError(f"{source}: no frames (expected one row per evaluated frame)")
        codes, uniques = pd.factorize(frames["drive_id"].astype(str), sort=True)
        t = frames["t"].to_numpy(dtype=np.float64)
        same = codes[1:] == codes[:-1]
        in_order = bool(np.all((codes[1:] > codes[:-1]) | (same & (t[1:] >= t[:-1]))))
        if not in_order:  # run stores write (drive, t) order already; sort only when not
            order = np.lexsort((t, codes))
            frames, codes, t = frames.take(order), codes[order], t[order]
        frames = frames.reset_index(drop=True)
        self.frames = frames
        self.n = len(frames)
        self.source = source
        cols = {}
        for c in ("steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh"):
            v = frames[c].to_numpy(dtype=np.float64)
            bad = ~np.isfinite(v)
            if bad.any():
                raise DrivefailError(f"{source}: column {c} has a NaN/inf value in row "
                                     f"{int(np.flatnonzero(bad)[0])} (expected finite numbers)")
            cols[c] = v
        self.steer_err_deg = np.abs(cols["steer_deg"] - cols["steer_pred_deg"])
        self.speed_err_kmh = np.abs(cols["speed_kmh"] - cols["speed_pred_kmh"])
        self.drive_codes = codes.astype(np.int32)
        self.drive_ids: list[str] = [str(u) for u in uniques]
        self.t_s = t
        self.heads = [dict(h) for h in (hazard_heads or []) if h.get("column") in frames.columns]
        if not self.heads:  # runs written before hazard_heads: take the paper-named columns
            for t_a, t_s in PAPER_THRESHOLDS:
                c = hazard_column(t_a, t_s)
                if c in frames.columns:
                    self.heads.append({"column": c, "t_a": t_a, "t_s": t_s, "kind": "paper"})
        self.has_mc = "mc_score" in frames.columns
        self.has_gps = {"lat", "lon"} <= set(frames.columns) and bool(
            frames["lat"].notna().any())
        self._rankings: dict[str, Ranking] = {}
        self._flags: OrderedDict = OrderedDict()
        self._cell_cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._grids: dict = {}
        self._scores: dict[str, np.ndarray] = {}
        self._roads = None
        self._lock = threading.Lock()  # one analysis is shared by every app session of the run
        self._xy = None

    def warm(self, max_points=(10_000, 6_000)) -> None:
        """Do the per-run work of the first clicks ahead (rankings of the paper heads and MC
        dropout, the map grids and roads); the app runs it in a background thread."""
        for t_a, t_s in PAPER_THRESHOLDS:
            col = self.hazard_choice(t_a, t_s).column
            if col is not None:
                self.ranking(col)
        if self.has_mc:
            self.ranking("mc_score")
        if self.has_gps:
            self.road_paths()
            for m in max_points:
                self._grid(None, m)

    # -- selection ------------------------------------------------------------------------------
    def drive_mask(self, drive_ids=None) -> np.ndarray | None:
        """Boolean mask of the frames of ``drive_ids`` (None or empty: all frames → None)."""
        if not drive_ids:
            return None
        wanted = np.zeros(len(self.drive_ids), dtype=bool)
        index = {d: i for i, d in enumerate(self.drive_ids)}
        for d in drive_ids:
            if d in index:
                wanted[index[d]] = True
        return wanted[self.drive_codes]

    def drive_rows(self, drive_id: str) -> np.ndarray:
        """Row numbers of one drive, in time order."""
        try:
            code = self.drive_ids.index(str(drive_id))
        except ValueError:
            raise DrivefailError(f"{self.source}: no drive {drive_id!r} in this run "
                                 f"(drives: {', '.join(self.drive_ids[:5])}…)") from None
        lo, hi = np.searchsorted(self.drive_codes, [code, code + 1])
        return np.arange(lo, hi)

    # -- thresholds -----------------------------------------------------------------------------
    def flags(self, t_a: float, t_s: float) -> np.ndarray:
        """g_t = (|A − Â| ≥ T_a) OR (|S − Ŝ| ≥ T_s) per frame (≥, as DESIGN.md says)."""
        key = (float(t_a), float(t_s))
        with self._lock:
            g = self._flags.get(key)
            if g is not None:
                self._flags.move_to_end(key)
                return g
        g = (self.steer_err_deg >= key[0]) | (self.speed_err_kmh >= key[1])
        g.flags.writeable = False
        with self._lock:
            self._flags[key] = g
            while len(self._flags) > 8:
                self._flags.popitem(last=False)
        return g

    def failure_rate(self, t_a: float, t_s: float, mask=None) -> float:
        g = self.flags(t_a, t_s)
        if mask is not None:
            g = g[mask]
        return float(g.mean()) if len(g) else float("nan")

    def hazard_choice(self, t_a: float, t_s: float) -> HazardChoice:
        """The exact head for [t_a, t_s] if the run has one, else the nearest on log-scaled axes."""
        return choose_head(self.heads, t_a, t_s)

    def hazard_score(self, t_a: float, t_s: float) -> np.ndarray | None:
        """P(Hazardous) per frame from the head chosen by :meth:`hazard_choice`."""
        col = self.hazard_choice(t_a, t_s).column
        return None if col is None else self.score(col)

    def score(self, column: str) -> np.ndarray:
        """A score column as float64 (converted once per run)."""
        v = self._scores.get(column)
        if v is None:
            v = self.frames[column].to_numpy(dtype=np.float64)
            v.flags.writeable = False
            self._scores[column] = v
        return v

    # -- rankings and reduction curves ------------------------------------------------------------
    def ranking(self, column: str, mask=None) -> Ranking:
        """``column`` sorted once per run (and per drive selection), for any threshold."""
        key = (column, None if mask is None else hash(mask.tobytes()))
        r = self._rankings.get(key)
        if r is None:
            v = self.score(column)
            r = Ranking(v if mask is None else v[mask], name=f"{self.source}: {column}")
            with self._lock:
                self._rankings[key] = r
                while len(self._rankings) > 16:
                    self._rankings.pop(next(iter(self._rankings)))
        return r

    def _reduction_for(self, column: str, g: np.ndarray, budgets, mask) -> np.ndarray:
        return self.ranking(column, mask).reduction(g if mask is None else g[mask], budgets)

    def reduction_curves(self, t_a: float, t_s: float, budgets=CURVE_BUDGETS,
                         mask=None) -> pd.DataFrame:
        """Fraction of failures removed at each budget, per method (columns = METHODS present)."""
        budgets = np.asarray(budgets, dtype=np.float64)
        g = self.flags(t_a, t_s)
        gs = g if mask is None else g[mask]
        total = int(gs.sum())
        out = {"budget": budgets}
        col = self.hazard_choice(t_a, t_s).column
        if col is not None:
            out["learned"] = self._reduction_for(col, g, budgets, mask)
        if self.has_mc:
            out["mc_dropout"] = self._reduction_for("mc_score", g, budgets, mask)
        nan = np.full(len(budgets), np.nan)
        out["regular_interval"] = budgets.copy() if total else nan
        out["random"] = budgets.copy() if total else nan
        # oracle: failure_reduction(g, g, b) = min(b·N, F) / F (the F failures form the top tie group)
        out["oracle"] = np.minimum(budgets * len(gs), total) / total if total else nan
        return pd.DataFrame(out)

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
        cut = r.sorted[r.n - k]  # the k-th highest score
        out = s > cut
        if mask is not None:
            out &= mask
        need = k - int(out.sum())
        if need > 0:
            ties = s == cut
            if mask is not None:
                ties &= mask
            out[np.flatnonzero(ties)[:need]] = True
        return out

    def gain_table(self, thresholds=PAPER_THRESHOLDS, budgets=GAIN_BUDGETS,
                   method: str = "learned", mask=None) -> pd.DataFrame:
        """The paper's Table 2 layout: rows = manual-driving budget, columns = thresholds;
        values = safety gain of ``method`` over regular intervals (fractions, +0.25 = +25 %)."""
        data = {}
        for t_a, t_s in thresholds:
            cur = self.reduction_curves(t_a, t_s, budgets, mask)
            label = f"[{t_a:g}°, {t_s:g} km/h]"
            data[label] = (safety_gain(cur[method], cur["regular_interval"])
                           if method in cur else np.full(len(budgets), np.nan))
        index = pd.Index([f"{b:.1%}" for b in budgets], name="Manual driving")
        return pd.DataFrame(data, index=index)

    # -- run at a glance ------------------------------------------------------------------------
    def summary(self, mask=None) -> dict:
        """Drives, frames, hours and km (speed integrated over the 1/FPS frame period)."""
        sel = slice(None) if mask is None else mask
        speed = self.frames["speed_kmh"].to_numpy(dtype=np.float64)[sel]
        n = int(len(speed))
        drives = int(len(np.unique(self.drive_codes[sel]))) if n else 0
        return {"drives": drives, "frames": n, "hours": n / FPS / 3600.0,
                "km": float(speed.sum()) / FPS / 3600.0}

    def mae(self, mask=None) -> dict:
        sel = slice(None) if mask is None else mask
        speed_kmh = float(self.speed_err_kmh[sel].mean())
        return {"steer_deg": float(self.steer_err_deg[sel].mean()), "speed_kmh": speed_kmh,
                "speed_ms": speed_kmh / 3.6}

    # -- maps -----------------------------------------------------------------------------------
    def road_paths(self) -> list[np.ndarray]:
        """Road outlines from all the run's GPS traces (cached; the same for every threshold)."""
        if self._roads is None:
            if not self.has_gps:
                self._roads = []
            else:
                self._roads = road_paths(self.frames["lat"].to_numpy(), self.frames["lon"].to_numpy(),
                                         self.drive_codes)
        return self._roads

    def view_centre(self, mask=None, width_px: int = 900, height_px: int = 560
                    ) -> tuple[float, float, float]:
        """(lat, lon, zoom) that fits the selected frames' GPS into a map of that size
        (deck.gl/MapLibre web-Mercator: 512·2^zoom pixels round the world)."""
        _, _, ok, lat, lon = self._project()
        sel = ok if mask is None else ok & mask
        if not sel.any():
            return 0.0, 0.0, 1.0
        la, lo = lat[sel], lon[sel]
        lat_c = float((la.min() + la.max()) / 2)
        d_lon = max(float(np.ptp(lo)), 1e-5)
        d_lat = max(float(np.ptp(la)), 1e-5) / math.cos(math.radians(lat_c))  # Mercator stretch
        zoom = min(math.log2(width_px * 360 / (512 * d_lon)),
                   math.log2(height_px * 360 / (512 * d_lat))) - 0.2  # a margin
        return lat_c, float((lo.min() + lo.max()) / 2), float(np.clip(zoom, 1, 18))

    def _project(self):
        """Equirectangular metres around the run's mean position (enough for city-sized runs)."""
        if self._xy is None:
            lat = self.frames["lat"].to_numpy(dtype=np.float64) if self.has_gps else np.full(self.n, np.nan)
            lon = self.frames["lon"].to_numpy(dtype=np.float64) if self.has_gps else np.full(self.n, np.nan)
            ok = np.isfinite(lat) & np.isfinite(lon)
            lat0 = float(np.mean(lat[ok])) if ok.any() else 0.0
            lon0 = float(np.mean(lon[ok])) if ok.any() else 0.0
            k = 111_320.0
            x = (lon - lon0) * k * math.cos(math.radians(lat0))
            y = (lat - lat0) * k
            self._xy = (x, y, ok, lat, lon)
        return self._xy

    def _cells(self, cell_m: float):
        """Per-frame cell id on a square grid of ``cell_m`` metres (cached per size)."""
        c = self._cell_cache.get(cell_m)
        if c is None:
            x, y, ok, _, _ = self._project()
            ix = np.where(ok, np.floor(np.nan_to_num(x) / cell_m), 0).astype(np.int64)
            iy = np.where(ok, np.floor(np.nan_to_num(y) / cell_m), 0).astype(np.int64)
            key = (ix << 32) ^ (iy & 0xFFFFFFFF)
            _, inverse = np.unique(key, return_inverse=True)
            c = (inverse.astype(np.int64).ravel(), np.int64(inverse.max() + 1))
            self._cell_cache[cell_m] = c
        return c

    def _grid(self, mask, max_points: int) -> dict:
        """The selection's map grid, cached per (drives, max_points): the finest square grid with
        at most ``max_points`` occupied cells, each frame's cell, and per cell its frame count,
        mean position and a default representative frame. None of it depends on thresholds."""
        x, y, ok, lat, lon = self._project()
        sel = ok if mask is None else (ok & mask)
        key = (max_points, None if mask is None else hash(mask.tobytes()))
        grid = self._grids.get(key)
        if grid is not None:
            return grid
        rows = np.flatnonzero(sel)
        grid = {"sel": sel, "rows": rows, "aggregated": len(rows) > max_points, "cell_m": 0.0,
                "n_no_gps": int((~ok if mask is None else (~ok & mask)).sum())}
        if grid["aggregated"]:
            cell_m = 5.0
            while True:
                cell, n_cells = self._cells(cell_m)
                counts = np.bincount(cell[rows], minlength=n_cells)
                if np.count_nonzero(counts) <= max_points or cell_m > 50_000:
                    break
                cell_m *= 2
            cells = np.flatnonzero(counts)
            w = counts[cells].astype(np.float64)
            cell_sel = cell[rows]
            rep = np.full(n_cells, -1, dtype=np.int64)
            rep[cell_sel] = rows  # one of each cell's frames (which duplicate wins is irrelevant)
            grid.update(cell_m=cell_m, cell=cell, n_cells=n_cells, cells=cells,
                        counts=counts[cells], rep=rep,
                        lon=np.round(np.bincount(cell_sel, weights=lon[rows], minlength=n_cells)[cells] / w, 6),
                        lat=np.round(np.bincount(cell_sel, weights=lat[rows], minlength=n_cells)[cells] / w, 6))
        with self._lock:
            self._grids[key] = grid
            while len(self._grids) > 8:
                self._grids.pop(next(iter(self._grids)))
        return grid

    def map_layer(self, t_a: float, t_s: float, *, budget: float | None = None, mask=None,
                  max_points: int = 20_000, show_handover: bool = False) -> MapLayer:
        """Safe/Hazardous points for one map, thinned by aggregation when there are too many.

        ``budget``: the paper's Fig. 3 right column — the ``budget`` most hazardous frames by the
        learned head are human-driven, so they count as Safe (``show_handover`` draws them blue).
        Per threshold or budget this costs a few O(N) boolean passes and bincounts of the
        hazardous and handed-over frames only; the grid itself is cached per selection.
        """
        grid = self._grid(mask, max_points)
        sel, rows = grid["sel"], grid["rows"]
        g = self.flags(t_a, t_s)
        hand = (self.handover_mask(t_a, t_s, budget, mask) if budget
                else np.zeros(self.n, dtype=bool))
        haz = g & ~hand
        score = self.hazard_score(t_a, t_s)
        haz_rows = np.flatnonzero(haz & sel)
        hand_rows = np.flatnonzero(hand & sel)
        n_sel, n_haz, n_hand = len(rows), len(haz_rows), len(hand_rows)
        if not grid["aggregated"]:
            return MapLayer(self._point_frame(rows, haz, hand, score, show_handover, None, None),
                            False, 0.0, n_sel, n_haz, n_hand, grid["n_no_gps"])
        cell, n_cells, cells = grid["cell"], grid["n_cells"], grid["cells"]
        haz_counts = np.bincount(cell[haz_rows], minlength=n_cells)[cells]
        hand_counts = np.bincount(cell[hand_rows], minlength=n_cells)[cells]
        rep = grid["rep"].copy()
        rep[cell[haz_rows]] = haz_rows  # a cell with hazardous frames opens one of them
        pts = self._point_frame(rep[cells], haz_counts > 0, hand_counts > 0, score,
                                show_handover, grid["counts"], haz_counts, sort=False)
        pts["lon"], pts["lat"] = grid["lon"], grid["lat"]
        pts["radius_m"] = grid["cell_m"] * 0.6
        pts = pts.sort_values("n_hazardous", kind="stable").reset_index(drop=True)
        return MapLayer(pts, True, grid["cell_m"], n_sel, n_haz, n_hand, grid["n_no_gps"])

    def _point_frame(self, rows, haz, hand, score, show_handover, counts, haz_counts,
                     sort: bool = True) -> pd.DataFrame:
        """Points DataFrame for ``rows``; ``haz``/``hand`` are per-row when counts is given,
        else per-frame masks indexed by ``rows``."""
        if counts is None:
            h, m = haz[rows], hand[rows]
        else:
            h, m = np.asarray(haz), np.asarray(hand)
        colour = np.where(h[:, None], np.array(HAZARD_RGB), np.array(SAFE_RGB))
        if show_handover:
            colour = np.where((m & ~h)[:, None], np.array(HUMAN_RGB), colour)
        p = np.round(score[rows], 2) if score is not None else np.full(len(rows), np.nan)
        # tooltip fields as short numbers (the browser formats them: {drive}, {t}, {se}, …);
        # no per-point strings built here, and a small JSON for the map
        pts = pd.DataFrame({
            "lon": np.round(self._project()[4][rows], 6), "lat": np.round(self._project()[3][rows], 6),
            "r": colour[:, 0], "g": colour[:, 1], "b": colour[:, 2],
            "radius_m": 4.0,
            "n_frames": 1 if counts is None else counts,
            "n_hazardous": h.astype(np.int64) if haz_counts is None else haz_counts,
            "row": rows,
            "drive": np.asarray(self.drive_ids, dtype=object)[self.drive_codes[rows]],
            "t": np.round(self.t_s[rows], 2),
            "se": np.round(self.steer_err_deg[rows], 1),
            "ve": np.round(self.speed_err_kmh[rows], 1),
            "p": pd.array(p, dtype="Float64"),  # NaN → null in JSON (NaN is not JSON)
            "verdict": np.where(h, "Hazardous", np.where(m, "Human-driven", "Safe")),
        })
        if sort:
            pts = pts.sort_values("n_hazardous", kind="stable").reset_index(drop=True)
        return pts

    # -- frame explorer -------------------------------------------------------------------------
    def hazard_spans(self, rows: np.ndarray, t_a: float, t_s: float) -> list[tuple[float, float]]:
        """(t_start, t_end) of each run of hazardous frames among ``rows`` (one drive, in order)."""
        g = self.flags(t_a, t_s)[rows].astype(np.int8)
        if not g.any():
            return []
        edges = np.diff(np.concatenate(([0], g, [0])))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
        t = self.t_s[rows]
        half = 0.5 / FPS
        return list(zip((t[starts] - half).tolist(), (t[stops] + half).tolist()))

    def gallery(self, t_a: float, t_s: float, mask=None) -> pd.DataFrame:
        """The paper's Fig. 6: one frame per (predicted class × confidence).

        Predicted Hazardous when P ≥ 0.5. Confidence |P − 0.5| · 2: high = the most confident
        frame of that class, medium = the one nearest the middle of the class's range, low = the
        one nearest the decision boundary. Rows missing from the run are left out.
        """
        p = self.hazard_score(t_a, t_s)
        cols = ["verdict", "confidence", "row", "p_hazard", "drive_id", "t", "failed"]
        if p is None:
            return pd.DataFrame(columns=cols)
        sel = np.isfinite(p) if mask is None else (np.isfinite(p) & mask)
        g = self.flags(t_a, t_s)
        picks = []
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
                r = int(idx[j])
                picks.append((verdict, level, r, float(p[r]), self.frames["drive_id"].iat[r],
                              float(self.t_s[r]), bool(g[r])))
        return pd.DataFrame(picks, columns=cols)


# -- words and tables for the budget page ---------------------------------------------------------

def _pct(v: float) -> str:
    return "n/a" if v != v else f"{v:.0%}"


def reading_sentence(curves_row: dict, budget: float) -> str:
    """One sentence that reads the curves at ``budget``, e.g. "With 25 % manual driving the
    predictor removes 61 % of failures; regular intervals remove 25 %"."""
    if all(curves_row.get(k, np.nan) != curves_row.get(k, np.nan) for k in METHODS):
        return "There are no failures at these thresholds, so there is nothing to remove."
    head = f"With {budget:.0%} manual driving"
    parts = []
    if "learned" in curves_row:
        parts.append(f"{head} the failure predictor removes {_pct(curves_row['learned'])} of failures")
    else:
        parts.append(f"{head} (this run has no failure predictor)")
    if "mc_dropout" in curves_row:
        parts.append(f"MC-dropout uncertainty removes {_pct(curves_row['mc_dropout'])}")
    parts.append(f"regular intervals remove {_pct(curves_row['regular_interval'])}")
    text = "; ".join(parts)
    if "learned" in curves_row:
        gain = float(safety_gain(curves_row["learned"], curves_row["regular_interval"]))
        if gain == gain and np.isfinite(gain):
            text += f" — a safety gain of {gain:+.1%} over regular intervals"
    return text + "."


def curves_csv(curves: pd.DataFrame, t_a: float, t_s: float, run_id: str) -> bytes:
    """The reduction curves as CSV (one row per budget), with the thresholds and run in columns."""
    out = curves.copy()
    out.insert(0, "t_s_kmh", float(t_s))
    out.insert(0, "t_a_deg", float(t_a))
    out.insert(0, "run_id", run_id)
    return out.to_csv(index=False, float_format="%.6g").encode()


def warning_table(metrics: dict, t_a: float, t_s: float) -> pd.DataFrame | None:
    """Precision / recall / F1 (and AUROC/AUPRC) per horizon from metrics.json, or None."""
    for th in metrics.get("thresholds", []) if metrics else []:
        if math.isclose(th.get("t_a", -1), t_a) and math.isclose(th.get("t_s", -1), t_s):
            w = th.get("warning")
            if not w:
                return None
            rows = []
            for horizon, vals in sorted(w.items(), key=lambda kv: float(kv[0])):
                rows.append({"horizon": f"{float(horizon):g} s", **{k: vals.get(k) for k in
                             ("precision", "recall", "f1", "auroc", "auprc") if k in vals}})
            return pd.DataFrame(rows).set_index("horizon")
    return None
