"""Road outlines from a run's own GPS, so that maps read offline (no tiles, no OSM download).

The drives of a run trace the roads they took; drawn as thin grey lines under the Safe/Hazardous
points they give the map its streets. Vectorised: the only Python loop is over path pieces
(one per drive or GPS gap), never over frames.
"""
from __future__ import annotations

import math

import numpy as np

EARTH_M_PER_DEG = 111_320.0


def road_paths(lat, lon, segment, *, max_vertices: int = 10_000, gap_m: float = 60.0
               ) -> list[np.ndarray]:
    """Polylines ``[(lon, lat), …]`` along the frames, split at each new ``segment`` (drive) and
    at GPS gaps longer than ``gap_m``; thinned to about ``max_vertices`` vertices in all (every
    k-th frame, keeping each piece's ends). Frames are expected in (segment, time) order.
    """
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    segment = np.asarray(segment)
    ok = np.isfinite(lat) & np.isfinite(lon)
    idx = np.flatnonzero(ok)
    if len(idx) < 2:
        return []
    la, lo, sg = lat[idx], lon[idx], segment[idx]
    k = math.cos(math.radians(float(np.mean(la))))
    step_m = np.hypot(np.diff(lo) * k, np.diff(la)) * EARTH_M_PER_DEG
    # a new piece starts after a drive change, a long jump, or a skipped (no-GPS) frame run
    new_piece = (sg[1:] != sg[:-1]) | (step_m > gap_m) | (np.diff(idx) > 8)
    starts = np.concatenate(([0], np.flatnonzero(new_piece) + 1))
    ends = np.concatenate((starts[1:] - 1, [len(idx) - 1]))
    stride = max(1, int(math.ceil(len(idx) / max_vertices)))
    keep = np.zeros(len(idx), dtype=bool)
    keep[::stride] = True
    keep[starts] = True
    keep[ends] = True
    kept = np.flatnonzero(keep)
    xy = np.round(np.column_stack((lo[kept], la[kept])), 5)  # ~1 m: plenty for an outline
    cuts = np.searchsorted(kept, starts[1:])
    return [p for p in np.split(xy, cuts) if len(p) >= 2]
