"""``drivefail split``: a dataset's ``splits.json`` (Datasets 1, 2, 3 in equal thirds) by drive,
by time or by area, and how much Dataset 3 overlaps the other two.

- ``drive``: whole drives, shuffled by the seed, a third of them each.
- ``time``: every recording cut into 3·j blocks of equal length, ``BLOCK_GAP`` rows apart (a
  label looks the 2 s horizon ahead and a window 1 s back, so no block sees another's rows);
  each run of three consecutive blocks goes to Datasets 1, 2, 3 in a seeded order, so each gets
  a third of every recording.
- ``area``: GPS positions cut into three strips of equal driving time across the direction the
  drives spread most; each strip is one dataset (in a seeded order), and a drive crossing strips
  gives a block per stretch inside one, less ``BLOCK_GAP`` rows on each side of a crossing. So
  Dataset 3 covers places Datasets 1 and 2 never drive, but for the borders between strips.

Blocks are named ``<drive_id>@<start_s>-<end_s>`` (``drive.block_id``); ``load_dataset`` cuts
them. The overlap is the share of Dataset 3's driven distance within ``CELL_M`` of a position
Datasets 1 or 2 drove (a cell and its eight neighbours), like ``dataset.json``'s ``overlap`` of
the simulated world, which counts shared streets of the network instead.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import atomic
from .constants import FIRST_T, FPS, FRAME_S
from .drive import Drive, block_id
from .errors import BadDataError, DrivefailError
from .sources import load_drive_folders
from .training.data import VAL_GAP

METHODS = ("drive", "time", "area")
BLOCK_GAP = VAL_GAP  # rows between blocks: the 2 s horizon (8) + the 1 s window (4)
BLOCK_S = 120.0  # --by time: the blocks' length to aim at
MIN_BLOCK_S = 10.0  # a shorter block holds too few windows to train and validate on
CELL_M = 25.0  # the overlap's resolution
EARTH_M_PER_DEG = 111_320.0


def _equal_thirds(ids: list, seed: int) -> dict[str, list]:
    rng = np.random.default_rng([int(seed), 0x5B11])
    order = [ids[i] for i in rng.permutation(len(ids))]
    cuts = [round(len(order) * k / 3) for k in range(4)]
    return {str(k + 1): sorted(order[cuts[k]:cuts[k + 1]]) for k in range(3)}


def by_drive(drives: dict[str, Drive], seed: int) -> dict[str, list[str]]:
    if len(drives) < 3:
        raise DrivefailError(f"--by drive: {len(drives)} drive(s); three datasets need at least 3 "
                             "(cut long recordings with --by time)")
    return _equal_thirds(sorted(drives), seed)


def by_time(drives: dict[str, Drive], seed: int, block_s: float = BLOCK_S) -> dict[str, list[str]]:
    if not block_s > 0:
        raise DrivefailError(f"--block-s {block_s:g}: expected a positive length in seconds")
    rng = np.random.default_rng([int(seed), 0x71E])
    min_rows = int(round(MIN_BLOCK_S * FPS))
    out: dict[str, list[str]] = {"1": [], "2": [], "3": []}
    for did in sorted(drives):
        n = len(drives[did])
        j = max(1, int(round(n * FRAME_S / (3 * block_s))))
        length = (n - (3 * j - 1) * BLOCK_GAP) // (3 * j)
        if length < min_rows:
            raise BadDataError(f"drive {did!r}: {n * FRAME_S:g} s is too short to cut into 3 "
                               f"blocks of at least {MIN_BLOCK_S:g} s, {BLOCK_GAP * FRAME_S:g} s "
                               "apart", path=drives[did].path)
        for q in range(j):
            for k, split in enumerate(rng.permutation(3)):
                a = (3 * q + k) * (length + BLOCK_GAP)
                out[str(split + 1)].append(block_id(did, a, a + length))
    return out


def _project(lat: np.ndarray, lon: np.ndarray, lat0: float) -> np.ndarray:
    """Metres east and north (equirectangular: exact enough over a city)."""
    return np.c_[lon * EARTH_M_PER_DEG * np.cos(np.radians(lat0)), lat * EARTH_M_PER_DEG]


def by_area(drives: dict[str, Drive], seed: int) -> dict[str, list[str]]:
    no_gps = [d for d in sorted(drives) if drives[d].signals[["lat", "lon"]].isna().any(axis=None)]
    if no_gps:
        raise BadDataError(f"--by area: drive {no_gps[0]!r} has no GPS on every row; split it "
                           "--by time or --by drive", path=drives[no_gps[0]].path, column="lat")
    ids = sorted(drives)
    lat0 = float(np.mean([drives[d].signals["lat"].mean() for d in ids]))
    xy = {d: _project(drives[d].signals["lat"].to_numpy(), drives[d].signals["lon"].to_numpy(),
                      lat0) for d in ids}
    every = np.concatenate(list(xy.values()))
    centred = every - every.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]  # the direction of most spread
    cuts = np.quantile(centred @ axis, [1 / 3, 2 / 3])  # equal driving time per strip
    to_split = np.random.default_rng([int(seed), 0xA5EA]).permutation(3)
    min_rows = int(round(MIN_BLOCK_S * FPS))
    out: dict[str, list[str]] = {"1": [], "2": [], "3": []}
    for d in ids:
        strip = np.searchsorted(cuts, (xy[d] - every.mean(axis=0)) @ axis)
        edges = np.r_[0, np.flatnonzero(np.diff(strip)) + 1, len(strip)]
        for a, b in zip(edges[:-1], edges[1:]):
            n = len(strip)  # away from both crossings: neither side drives the border
            a, b = (a if a == 0 else a + BLOCK_GAP), (b if b == n else b - BLOCK_GAP)
            if b - a < min_rows:
                continue
            name = d if (a, b) == (0, n) else block_id(d, a, b)
            out[str(to_split[strip[a]] + 1)].append(name)
    empty = [k for k, v in out.items() if not v]
    if empty:
        raise BadDataError(f"--by area: no stretch of at least {MIN_BLOCK_S:g} s inside the "
                           f"area of Dataset {empty[0]}; the drives cover too little ground to "
                           "split by area")
    return out


def gps_overlap(drives: dict[str, Drive], splits: dict[str, list[str]]) -> dict | None:
    """``dataset3_km`` driven in Dataset 3, ``also_driven_in_1_2_km`` of it within ``CELL_M`` of
    Datasets 1 and 2, and the ``share``; None without GPS."""
    tracks = {k: [drives[i].signals[["lat", "lon"]].to_numpy(np.float64) for i in v]
              for k, v in splits.items()}
    if any(np.isnan(t).all() for v in tracks.values() for t in v):
        return None
    lat0 = float(np.nanmean(np.concatenate([t[:, 0] for v in tracks.values() for t in v])))
    seen = set()
    for k in ("1", "2"):
        for t in tracks[k]:
            t = t[~np.isnan(t).any(axis=1)]
            c = np.floor(_project(t[:, 0], t[:, 1], lat0) / CELL_M).astype(np.int64)
            for dx in (-1, 0, 1):  # the neighbours too: a road beside a cell edge is the same road
                for dy in (-1, 0, 1):
                    seen.update(map(tuple, c + (dx, dy)))
    total = shared = 0.0
    for t in tracks["3"]:
        xy = _project(t[:, 0], t[:, 1], lat0)  # a NaN row makes its two steps NaN: skipped
        step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        mid = np.floor((xy[1:] + xy[:-1]) / 2 / CELL_M)
        ok = np.isfinite(step)
        hit = np.array([tuple(m) in seen for m in mid[ok].astype(np.int64)], bool)
        total += step[ok].sum()
        shared += step[ok][hit].sum() if hit.size else 0.0
    return {"dataset3_km": round(total / 1000, 3), "also_driven_in_1_2_km": round(shared / 1000, 3),
            "share": round(shared / total, 4) if total else 0.0, "cell_m": CELL_M}


def split_dataset(folder, by: str, seed: int = 0, *, block_s: float = BLOCK_S,
                  force: bool = False) -> dict:
    """Write ``<folder>/splits.json`` split ``by`` drive, time or area; returns the splits,
    the minutes per dataset and the overlap (``gps_overlap``)."""
    from .sources import check_splits

    if by not in METHODS:
        raise DrivefailError(f"--by {by!r}: expected one of {', '.join(METHODS)}")
    folder = Path(folder)
    target = folder / "splits.json"
    drives, unknown = load_drive_folders(folder)
    if target.exists() and not force:
        raise DrivefailError(f"{target}: exists; pass --force to replace it")
    splits = {"drive": lambda: by_drive(drives, seed), "time": lambda: by_time(drives, seed, block_s),
              "area": lambda: by_area(drives, seed)}[by]()
    check_splits(splits, target, drives, unknown)  # what load_dataset will check; adds blocks
    minutes = {k: round(sum(len(drives[i]) for i in v) * FRAME_S / 60, 2) for k, v in splits.items()}
    short = [i for v in splits.values() for i in v if len(drives[i]) <= FIRST_T]
    if short:
        raise BadDataError(f"drive {short[0]!r}: too short to evaluate ({FIRST_T} rows or fewer)")
    atomic.write_json(target, splits)
    return {"splits": splits, "minutes": minutes, "overlap": gps_overlap(drives, splits),
            "gap_s": BLOCK_GAP * FRAME_S if by != "drive" else None, "path": target}


def summary_line(by: str, seed: int, result: dict) -> str:
    """What ``drivefail split`` prints."""
    s, m = result["splits"], result["minutes"]
    line = (f"wrote {result['path']} (--by {by}, seed {seed}): Datasets 1 / 2 / 3 hold "
            f"{' / '.join(str(len(s[k])) for k in '123')} drives or blocks, "
            f"{' / '.join(f'{m[k]:g}' for k in '123')} min")
    if result["gap_s"] and by == "time":
        line += f"; blocks are {result['gap_s']:g} s apart, no row shared"
    ov = result["overlap"]
    if ov is None:
        return line + "; no GPS, so no overlap of places to report"
    return (line + f"; Dataset 3 shares {100 * ov['share']:.0f} % of its "
            f"{ov['dataset3_km']:g} km with Datasets 1 and 2 (within {ov['cell_m']:g} m)")
