"""Map geometry of a run: projected GPS, road outlines, and the points one map sends.

A map layer is a table of points, each with a category code — :data:`SAFE`, :data:`HUMAN_DRIVEN`
or :data:`HAZARDOUS` — never a colour (:mod:`.present` picks colours). A large selection is
aggregated into square cells of the finest grid that fits the map's point budget; a cell is
Hazardous when any of its frames is, so no hazardous frame is ever hidden. The grid of a drive
selection does not depend on the thresholds and is built once; a threshold or budget move costs
bincounts of the hazardous and handed-over frames only.

The roads are drawn from the run's own GPS traces (:func:`road_paths`), so maps read offline.
Vectorised: the only Python loops are over road pieces and grid sizes, never over frames.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
import pandas as pd

from drivefail_core.background import lowest_priority

from .memo import Memo, mask_key

GRID_ARRAYS = ("sel", "rows", "cell", "cells", "counts", "rep", "lon", "lat")  # of a kept grid
GRID_NUMBERS = ("aggregated", "cell_m", "n_cells", "n_no_gps")
KEPT_VERSION = 1  # of the grids and outlines kept in run folders: raise it when their making changes

SAFE, HUMAN_DRIVEN, HAZARDOUS = 0, 1, 2   # a point's category
EARTH_M_PER_DEG = 111_320.0               # metres per degree of latitude
ROAD_TOL_M = 1.5                          # how far a road outline may stray from the frames
FIRST_CELL_M = 5.0                        # the finest aggregation grid; then 10, 20, 40 m …
MAX_LEVEL = 14                            # … up to 5 m · 2^14 ≈ 82 km cells
# what one map sends at most (more frames are aggregated into cells), by page layout: two maps
# side by side share a smaller budget so the page opens about as fast as one map. The same for
# both engines, so pydeck and folium draw the same points (keyed (engine, layout) for callers)
LAYOUT_POINTS = {"toggle": 8_000, "side": 5_000}
MAX_POINTS = {(engine, layout): n for engine in ("pydeck", "folium")
              for layout, n in LAYOUT_POINTS.items()}


def road_paths(lat, lon, segment, *, max_vertices: int = 10_000, gap_m: float = 60.0,
               tol_m: float | None = None) -> list[np.ndarray]:
    """Polylines ``[(lon, lat), …]`` along the frames, split at each new ``segment`` (drive) and
    at GPS gaps longer than ``gap_m``; with ``tol_m``, simplified so that no frame is further
    than ``tol_m`` metres from its piece (:func:`simplify`); then thinned to about
    ``max_vertices`` vertices in all (every k-th vertex, keeping each piece's ends). Frames are
    expected in (segment, time) order.
    """
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    segment = np.asarray(segment)
    ok = np.isfinite(lat) & np.isfinite(lon)
    every = bool(ok.all())  # then no gathers: at 10M frames each is a new 80 MB array
    idx = None if every else np.flatnonzero(ok)
    n = len(lat) if every else len(idx)
    if n < 2:
        return []
    la, lo, sg = (lat, lon, segment) if every else (lat[idx], lon[idx], segment[idx])
    k = math.cos(math.radians(float(np.mean(la))))
    step_m = np.diff(lo)  # in place from here: metres between consecutive frames
    step_m *= k
    np.hypot(step_m, np.diff(la), out=step_m)
    step_m *= EARTH_M_PER_DEG
    # a new piece starts after a drive change, a long jump, or a skipped (no-GPS) frame run
    new_piece = sg[1:] != sg[:-1]
    new_piece |= step_m > gap_m
    if not every:
        new_piece |= np.diff(idx) > 8
    starts = np.concatenate(([0], np.flatnonzero(new_piece) + 1))
    ends = np.concatenate((starts[1:] - 1, [n - 1]))
    ends_mask = np.zeros(n, dtype=bool)
    ends_mask[starts] = True
    ends_mask[ends] = True
    pre = max(1, n // (4 * max_vertices)) if tol_m is not None else 1
    if pre > 1:  # a long run: every pre-th frame first
        pre_keep = np.zeros(n, dtype=bool)
        pre_keep[::pre] = True
        kept = np.flatnonzero(pre_keep | ends_mask)
    else:
        kept = np.arange(n)
    if tol_m is not None:  # a frame every few metres: straight stretches need two vertices
        kept = kept[simplify(lo[kept] * k * EARTH_M_PER_DEG, la[kept] * EARTH_M_PER_DEG,
                             ends_mask[kept], tol_m)]
    stride = max(1, int(math.ceil(len(kept) / max_vertices)))
    keep = np.zeros(n, dtype=bool)
    keep[kept[::stride]] = True
    keep |= ends_mask
    kept = np.flatnonzero(keep)
    xy = np.round(np.column_stack((lo[kept], la[kept])), 5)  # ~1 m: plenty for an outline
    cuts = np.searchsorted(kept, starts[1:])
    return [p for p in np.split(xy, cuts) if len(p) >= 2]


def simplify(x, y, fixed, tol_m: float, max_rounds: int = 64) -> np.ndarray:
    """Which vertices of the polyline ``(x, y)`` (metres) to keep so that every vertex dropped
    is within ``tol_m`` of the kept line; ``fixed`` vertices (piece ends) are always kept.

    Rounds of halving, vectorised: each round offers every other kept vertex for removal and
    drops it when all original vertices between its kept neighbours lie within ``tol_m`` of the
    chord joining them (so the bound holds for the final line, not only per round)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    keep = np.ones(len(x), dtype=bool)
    for _ in range(max_rounds):
        kept = np.flatnonzero(keep)
        pos = np.arange(1, len(kept) - 1, 2)
        pos = pos[~fixed[kept[pos]]]
        if not len(pos):
            break
        a, b, cand = kept[pos - 1], kept[pos + 1], kept[pos]
        lens = b - a - 1
        owner = np.repeat(np.arange(len(cand)), lens)
        inner = a[owner] + 1 + (np.arange(lens.sum()) - np.repeat(np.cumsum(lens) - lens, lens))
        ax, ay = x[a][owner], y[a][owner]
        dx, dy = x[b][owner] - ax, y[b][owner] - ay
        px, py = x[inner] - ax, y[inner] - ay
        seg2 = dx * dx + dy * dy
        t = np.clip(np.divide(px * dx + py * dy, seg2, out=np.zeros_like(seg2), where=seg2 > 0),
                    0.0, 1.0)
        dist = np.hypot(px - t * dx, py - t * dy)
        worst = np.zeros(len(cand))
        np.maximum.at(worst, owner, dist)
        drop = worst <= tol_m
        if not drop.any():
            break
        keep[cand[drop]] = False
    return keep


def road_segments(paths: list[np.ndarray]) -> np.ndarray:
    """The outlines as line segments ``(lon0, lat0, lon1, lat1)``, one row each: a map draws
    segments at once where long paths take seconds to tessellate on a CPU-only browser."""
    if not paths:
        return np.zeros((0, 4))
    return np.vstack([np.hstack((p[:-1], p[1:])) for p in paths])


@dataclass
class MapLayer:
    """What one map sends to the browser.

    ``points`` has ``lon``, ``lat``, ``category`` (:data:`SAFE`, :data:`HUMAN_DRIVEN`,
    :data:`HAZARDOUS`), ``n_frames``, ``n_hazardous`` and ``row`` (the frame a click opens), plus
    any per-frame fields the caller adds. Hazardous points come last so they are drawn on top.
    When ``aggregated``, each point is a square cell of ``cell_m`` metres, Hazardous if *any* of
    its frames is — hazardous frames are never dropped.
    """

    points: pd.DataFrame
    aggregated: bool
    cell_m: float
    n_frames: int
    n_hazardous: int
    n_handed_over: int
    n_no_gps: int

    def nearest_row(self, lat: float, lon: float) -> int:
        """The frame of the point nearest to a clicked position."""
        pts = self.points
        d = (pts["lat"].to_numpy() - lat) ** 2 + (pts["lon"].to_numpy() - lon) ** 2
        return int(pts["row"].iat[int(np.argmin(d))])


def categories(hazardous: np.ndarray, handed: np.ndarray) -> np.ndarray:
    """Category per point: Hazardous wins over human-driven, which wins over Safe."""
    return np.where(hazardous, HAZARDOUS, np.where(handed, HUMAN_DRIVEN, SAFE)).astype(np.int8)


class MapGrid:
    """The map side of one run: GPS per frame (NaN where none), in the run's frame order.

    ``segment`` (one id per frame, e.g. the drive code) splits the road outlines. ``store``:
    where the whole run's grids and road outlines are kept for the next session — an object
    with ``kept_derived(name)`` and ``keep_derived(name, arrays)`` (the run: ``Run``), or None;
    ``keep``: whether to write there too (not in a shared deployment).
    """

    def __init__(self, lat, lon, segment, store=None, keep: bool = False):
        self.lat = np.asarray(lat, dtype=np.float64)
        self.lon = np.asarray(lon, dtype=np.float64)
        self.segment = np.asarray(segment)
        self.ok = np.isfinite(self.lat) & np.isfinite(self.lon)
        self.n = len(self.lat)
        self.has_gps = bool(self.ok.any())
        self.every = bool(self.ok.all())  # every frame has GPS: its arrays are read as they are
        self._roads: list[np.ndarray] | None = None
        self._base: tuple[np.ndarray, np.ndarray] | None = None
        self._cells = Memo(16)
        self._grids = Memo(8)
        self._boxes = Memo(8)
        self._store, self._keeps = store, store is not None and keep
        self._writes: list[threading.Thread] = []  # keeps under way (wait_kept)

    def _kept(self, name: str) -> dict | None:
        return None if self._store is None else self._store.kept_derived(name)

    def _keep_later(self, name: str, arrays: dict) -> None:
        """Keep ``arrays`` in the run folder from a background thread (a write nothing waits for)."""
        if not self._keeps:
            return

        def write():
            lowest_priority()
            try:
                self._store.keep_derived(name, arrays)
            except OSError:
                pass  # a full disk: made again next session
        t = threading.Thread(target=write, name="keep-map", daemon=True)
        self._writes = [w for w in self._writes if w.is_alive()] + [t]
        t.start()

    def wait_kept(self) -> None:
        """Wait for the writes :meth:`_keep_later` started (``drivefail_app.prepare``)."""
        for t in list(self._writes):
            t.join()

    def road_paths(self) -> list[np.ndarray]:
        """Road outlines from all the run's GPS traces (cached; the same for every threshold)."""
        if self._roads is None:
            name = f"road-paths-v{KEPT_VERSION}-{ROAD_TOL_M:g}m"
            kept = self._kept(name) if self.has_gps else None
            if kept is not None and kept["ends"].ndim == 1 and kept["xy"].ndim == 2:
                self._roads = np.split(np.asarray(kept["xy"]), np.asarray(kept["ends"])[:-1])
            else:
                self._roads = (road_paths(self.lat, self.lon, self.segment, tol_m=ROAD_TOL_M)
                               if self.has_gps else [])
                if self._roads:
                    self._keep_later(name, {
                        "xy": np.concatenate(self._roads),
                        "ends": np.cumsum([len(p) for p in self._roads])})
        return self._roads

    def view_centre(self, mask=None, width_px: int = 900, height_px: int = 560
                    ) -> tuple[float, float, float]:
        """(lat, lon, zoom) that fits the selected frames' GPS into a map of that size
        (deck.gl/MapLibre web-Mercator: 512·2^zoom pixels round the world)."""
        box = self.bounds(mask)
        if box is None:
            return 0.0, 0.0, 1.0
        lat_lo, lat_hi, lon_lo, lon_hi = box
        lat_c = (lat_lo + lat_hi) / 2
        d_lon = max(lon_hi - lon_lo, 1e-5)
        d_lat = max(lat_hi - lat_lo, 1e-5) / math.cos(math.radians(lat_c))  # Mercator stretch
        zoom = min(math.log2(width_px * 360 / (512 * d_lon)),
                   math.log2(height_px * 360 / (512 * d_lat))) - 0.2  # a margin
        return lat_c, (lon_lo + lon_hi) / 2, float(np.clip(zoom, 1, 18))

    def bounds(self, mask=None) -> tuple[float, float, float, float] | None:
        """(lat min, lat max, lon min, lon max) of the selected frames with GPS, None if none
        (kept per selection: four passes over the run, ~100 ms at 10M frames, on every rerun)."""
        def make():
            if mask is None and self.every:  # no copies (at 10M frames 2 × 80 MB, ~0.3 s cold)
                la, lo = self.lat, self.lon
            else:
                sel = self.ok if mask is None else self.ok & mask
                if not sel.any():
                    return None
                la, lo = self.lat[sel], self.lon[sel]
            return float(la.min()), float(la.max()), float(lo.min()), float(lo.max())
        return self._boxes(mask_key(mask), make)

    def _base_cells(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame (ix, iy) on the finest grid (``FIRST_CELL_M``), from 0 (int32, cached);
        the grid of level L (cells of FIRST_CELL_M·2^L) is (ix >> L, iy >> L) — nested grids."""
        if self._base is None:
            # equirectangular metres around the mean position (enough for city-sized runs)
            every = self.every
            lat, lon = (self.lat, self.lon) if every else (self.lat[self.ok], self.lon[self.ok])
            lat0 = float(np.mean(lat)) if len(lat) else 0.0
            k = EARTH_M_PER_DEG * math.cos(math.radians(lat0)) / FIRST_CELL_M

            def cells(v, scale):
                c = np.multiply(v, scale)
                np.floor(c, out=c)  # in place: at 10M frames each new 80 MB is ~0.1 s cold
                if len(c):
                    c -= c.min()  # cells from 0: a bounded key range
                if every:
                    return c.astype(np.int32)
                out = np.zeros(self.n, dtype=np.int32)
                out[self.ok] = c
                return out
            self._base = (cells(lon, k), cells(lat, EARTH_M_PER_DEG / FIRST_CELL_M))
            self._base_max = (int(self._base[0].max(initial=0)), int(self._base[1].max(initial=0)))
        return self._base

    def _keys(self, level: int, rows=None) -> tuple[np.ndarray, int]:
        """A cell key per frame (of ``rows``) at ``level``, < the returned bound."""
        ix, iy = self._base_cells()
        if rows is not None and len(rows) < self.n:  # all frames: no gather
            ix, iy = ix[rows], iy[rows]
        nx, ny = ((m >> level) + 1 for m in self._base_max)
        # in int32 where the keys fit: half the memory of every pass
        key = np.right_shift(ix, level, dtype=np.int32 if nx * ny < 2**31 else np.int64)
        key *= ny
        key += iy >> level
        return key, nx * ny

    def _occupied(self, level: int, rows: np.ndarray) -> int:
        """Occupied cells of ``rows`` at ``level``, counted directly (one pass over the rows)."""
        return len(_distinct(*self._keys(level, rows)))

    def _level(self, rows: np.ndarray, max_points: int) -> int:
        """The finest level whose grid has at most ``max_points`` occupied cells (MAX_LEVEL at
        most). One pass over the frames finds their occupied finest cells; the coarser levels
        are counted on those cells only (the grids are nested), in a binary search (occupancy
        only falls as cells grow)."""
        self._base_cells()

        def bound(level: int) -> int:
            return ((self._base_max[0] >> level) + 1) * ((self._base_max[1] >> level) + 1)
        # the first pass at the finest level whose grid a bincount covers (no sort of N keys)
        first = next((lv for lv in range(MAX_LEVEL + 1) if bound(lv) <= _bincount_max(len(rows))),
                     MAX_LEVEL)
        fine = _distinct(*self._keys(first, rows))
        if len(fine) <= max_points and first > 0:  # tightly packed: look finer, with a sort
            first = 0
            fine = _distinct(*self._keys(0, rows))
        ny0 = (self._base_max[1] >> first) + 1
        fx, fy = fine // ny0, fine % ny0

        def occupied(level: int) -> int:
            ny = (self._base_max[1] >> level) + 1
            return len(_distinct((fx >> (level - first)) * ny + (fy >> (level - first)),
                                 bound(level)))
        lo, hi = first, MAX_LEVEL
        while lo < hi:
            mid = (lo + hi) // 2
            if occupied(mid) <= max_points:
                hi = mid
            else:
                lo = mid + 1
        return lo

    def _cell_ids(self, cell_m: float) -> tuple[np.ndarray, int]:
        """Per-frame cell id on a square grid of ``cell_m`` metres, and the number of cells."""
        def make():
            level = int(round(math.log2(cell_m / FIRST_CELL_M)))
            key, bound = self._keys(level)
            if bound <= _bincount_max(len(key)):
                ids = np.cumsum(_present(key, bound), dtype=np.int32)
                ids -= 1
                inverse = ids[key]
                n_cells = int(ids[-1] + 1) if len(ids) else 0
            else:
                inverse = np.searchsorted(_distinct(key, bound), key).astype(np.int32)
                n_cells = int(inverse.max() + 1) if len(inverse) else 0
            return inverse.ravel(), n_cells
        return self._cells(cell_m, make)

    def grid(self, mask, max_points: int) -> dict:
        """The selection's map grid, cached per (drives, max_points): the finest square grid with
        at most ``max_points`` occupied cells, each frame's cell, and per cell its frame count,
        mean position and a default representative frame. None of it depends on thresholds."""
        return self._grids((max_points, mask_key(mask)), lambda: self._stored_grid(mask, max_points))

    def _stored_grid(self, mask, max_points: int) -> dict:
        """The whole run's grid as an earlier session kept it (mapped), else made (and kept):
        at 10M frames 0.7 s of a cold first map page."""
        if mask is not None:
            return self._make_grid(mask, max_points)
        name = f"map-grid-v{KEPT_VERSION}-{FIRST_CELL_M:g}m-{MAX_LEVEL}-{int(max_points)}"
        kept = self._kept(name)
        if (kept is not None and set(GRID_ARRAYS) | set(GRID_NUMBERS) <= set(kept)
                and len(kept["sel"]) == self.n and len(kept["cell"]) in (0, self.n)):
            grid = {k: kept[k] for k in GRID_ARRAYS}
            grid.update(aggregated=bool(kept["aggregated"]), cell_m=float(kept["cell_m"]),
                        n_cells=int(kept["n_cells"]), n_no_gps=int(kept["n_no_gps"]))
            if not grid["aggregated"]:  # a grid of points: only these are read
                grid = {k: grid[k] for k in ("sel", "rows", "aggregated", "cell_m", "n_no_gps")}
            return grid
        grid = self._make_grid(None, max_points)
        empty = np.zeros(0, dtype=np.int64)
        self._keep_later(name, {**{k: grid.get(k, empty) for k in GRID_ARRAYS},
                                **{k: np.asarray(grid.get(k, 0)) for k in GRID_NUMBERS}})
        return grid

    def _make_grid(self, mask, max_points: int) -> dict:
        sel = self.ok if mask is None else (self.ok & mask)
        rows = np.flatnonzero(sel)
        grid = {"sel": sel, "rows": rows, "aggregated": len(rows) > max_points, "cell_m": 0.0,
                "n_no_gps": int((~self.ok if mask is None else (~self.ok & mask)).sum())}
        if not grid["aggregated"]:
            return grid
        cell_m = FIRST_CELL_M * 2 ** self._level(rows, max_points)  # the finest grid that fits
        cell, n_cells = self._cell_ids(cell_m)
        every = len(rows) == self.n  # all frames: no gathers (each a new array of 10M, cold)
        cell_sel = cell if every else cell[rows]
        counts = np.bincount(cell_sel, minlength=n_cells)
        cells = np.flatnonzero(counts)
        w = counts[cells].astype(np.float64)
        rep = np.full(n_cells, -1, dtype=np.int64)
        rep[cell_sel] = rows  # one of each cell's frames (which duplicate wins is irrelevant)

        def mean(v):
            return np.round(np.bincount(cell_sel, weights=v if every else v[rows],
                                        minlength=n_cells)[cells] / w, 6)
        grid.update(cell_m=cell_m, cell=cell, n_cells=n_cells, cells=cells, counts=counts[cells],
                    rep=rep, lon=mean(self.lon), lat=mean(self.lat))
        return grid

    def layer(self, hazardous: np.ndarray, handed: np.ndarray | None, *, mask=None,
              max_points: int = 20_000) -> MapLayer:
        """The points of one map: per frame (or cell) its category from the per-frame masks
        ``hazardous`` and ``handed`` (frames driven by the human; None: none), at most
        ``max_points``."""
        grid = self.grid(mask, max_points)
        sel, rows = grid["sel"], grid["rows"]
        every = len(rows) == self.n  # all frames selected: no mask pass
        haz_rows = np.flatnonzero(hazardous if every else hazardous & sel)
        if handed is None:  # ``None``: no frame handed over
            handed = np.zeros(self.n, dtype=bool) if not grid["aggregated"] else None
            hand_rows = np.zeros(0, dtype=np.int64)
        else:
            hand_rows = np.flatnonzero(handed if every else handed & sel)
        counts = (len(rows), len(haz_rows), len(hand_rows), grid["n_no_gps"])
        if not grid["aggregated"]:
            h = hazardous[rows]
            pts = pd.DataFrame({"lon": np.round(self.lon[rows], 6),
                                "lat": np.round(self.lat[rows], 6),
                                "category": categories(h, handed[rows]), "n_frames": 1,
                                "n_hazardous": h.astype(np.int64), "row": rows})
            return MapLayer(_hazardous_last(pts), False, 0.0, *counts)
        cell, n_cells, cells = grid["cell"], grid["n_cells"], grid["cells"]
        haz_counts = np.bincount(cell[haz_rows], minlength=n_cells)[cells]
        hand_counts = (np.bincount(cell[hand_rows], minlength=n_cells)[cells] if len(hand_rows)
                       else np.zeros(len(cells), dtype=np.int64))
        rep = grid["rep"].copy()
        rep[cell[haz_rows]] = haz_rows  # a cell with hazardous frames opens one of them
        pts = pd.DataFrame({"lon": grid["lon"], "lat": grid["lat"],
                            "category": categories(haz_counts > 0, hand_counts > 0),
                            "n_frames": grid["counts"], "n_hazardous": haz_counts,
                            "row": rep[cells]})
        return MapLayer(_hazardous_last(pts), True, grid["cell_m"], *counts)


def _bincount_max(n: int) -> int:
    """The largest key bound whose values are flagged for ``n`` keys (else a sort)."""
    return max(2 * n, 1 << 22)


def _present(key: np.ndarray, bound: int) -> np.ndarray:
    """A flag per value in [0, bound): whether ``key`` holds it (a byte per value where a
    bincount takes eight: at 10M frames and a 20M bound, 65 ms against 140)."""
    seen = np.zeros(bound, dtype=bool)
    seen[key] = True
    return seen


def _distinct(key: np.ndarray, bound: int) -> np.ndarray:
    """The distinct values of ``key`` (all in [0, bound)), sorted: flags of the values when the
    bound is small next to the keys, else a sort (numpy 2's hashing ``np.unique`` is far
    slower here)."""
    if bound <= _bincount_max(len(key)):
        return np.flatnonzero(_present(key, bound))
    k = np.sort(key)
    return k[np.concatenate(([True], k[1:] != k[:-1]))] if len(k) else k


def _hazardous_last(pts: pd.DataFrame) -> pd.DataFrame:
    return pts.sort_values("n_hazardous", kind="stable").reset_index(drop=True)
