"""The Drive: one continuous recording, resampled to 4 Hz, with a way to its frames.

Every source loader ends in :func:`make_drive`, so validation and resampling live in one place.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import BadDataError

from .constants import FPS, FRAME_S as STEP_S  # noqa: F401 - FPS is part of this module's API
CANONICAL = ("t", "steer_deg", "speed_kmh", "lat", "lon")
REQUIRED = ("t", "steer_deg", "speed_kmh")
MAX_GAP_S = 1.0  # NaN gaps up to this long are interpolated; longer ones are rejected
# Valid ranges, inclusive: the paper's ±720° steering-wheel range, a generous speed cap, WGS84.
RANGES = {
    "steer_deg": (-720.0, 720.0),
    "speed_kmh": (0.0, 400.0),
    "lat": (-90.0, 90.0),
    "lon": (-180.0, 180.0),
}


@dataclass
class Drive:
    """One drive at 4 Hz.

    ``signals``: DataFrame with ``t`` (s, from 0, step 0.25), ``steer_deg``, ``speed_kmh``,
    ``lat``, ``lon`` (NaN without GPS), ``scene_*`` where known, and — when the source has
    frames — ``frame`` (int index into ``video_path``) or ``image`` (path of one image per row).
    ``meta`` holds what the source said about itself, plus ``t0`` (the source clock at row 0)
    and ``source_rate_hz`` (median sampling rate before resampling).
    """

    drive_id: str
    signals: pd.DataFrame
    source: str = "native"
    path: Path | None = None
    video_path: Path | None = None
    meta: dict = field(default_factory=dict)

    @property
    def has_gps(self) -> bool:
        return bool(self.signals["lat"].notna().any())

    @property
    def has_frames(self) -> bool:
        return self.video_path is not None or "image" in self.signals.columns

    @property
    def duration_s(self) -> float:
        return float(self.signals["t"].iloc[-1]) if len(self.signals) else 0.0

    def __len__(self) -> int:
        return len(self.signals)

    def block(self, start_row: int, end_row: int, drive_id: str) -> "Drive":
        """Rows [start_row, end_row) as a drive of their own (a block of a long recording, see
        ``splitting.py``): ``t`` from 0 again, frames and video shared with this drive;
        ``meta`` gains ``block_of`` (this drive's id) and ``block_rows``."""
        sig = self.signals.iloc[start_row:end_row].reset_index(drop=True)
        sig["t"] = np.arange(len(sig)) * STEP_S
        meta = {**self.meta, "t0": self.meta.get("t0", 0.0) + start_row * STEP_S,
                "block_of": self.drive_id, "block_rows": [int(start_row), int(end_row)]}
        return Drive(drive_id=drive_id, signals=sig, source=self.source, path=self.path,
                     video_path=self.video_path, meta=meta)

    def read_frames(self, rows=None, size: tuple[int, int] | None = None) -> np.ndarray:
        """RGB uint8 frames (n, H, W, 3) for the given signal rows (all rows by default).

        ``size`` = (width, height) resizes each frame (cv2.INTER_AREA).
        """
        from .frames import read_frames_for_drive

        return read_frames_for_drive(self, rows, size)


# --- blocks: part of a recording, named in splits.json as ``<drive_id>@<start_s>-<end_s>`` ------

BLOCK_SEP = "@"


def block_id(drive_id: str, start_row: int, end_row: int) -> str:
    """The splits.json name of rows [start_row, end_row) of a drive: ``seg@12.5-30``, its
    times in seconds on the drive's 4 Hz clock, end exclusive."""
    return f"{drive_id}{BLOCK_SEP}{start_row * STEP_S:g}-{end_row * STEP_S:g}"


def parse_block_id(name: str) -> tuple[str, int, int] | None:
    """(drive id, start row, end row) of a block name; None when ``name`` is not one."""
    parent, sep, span = str(name).rpartition(BLOCK_SEP)
    start, dash, end = span.partition("-")
    if not sep or not parent or not dash:
        return None
    try:
        a, b = float(start), float(end)
    except ValueError:
        return None
    return parent, int(round(a / STEP_S)), int(round(b / STEP_S))


# --- make_drive ---------------------------------------------------------------------------------

def make_drive(df: pd.DataFrame, *, drive_id: str, source: str, file, video_path=None,
               meta: dict | None = None, row_label: str = "row") -> Drive:
    """Validate a signal table at any rate and resample it to 4 Hz.

    ``df`` has at least ``t`` (s, strictly increasing), ``steer_deg`` and ``speed_kmh``; optional
    ``lat``/``lon``, ``frame`` (video frame index), ``image`` (path per row) and ``scene_*``.
    Other columns are dropped. Errors name ``file``, the column and the row: the row is the
    label in ``df.index``, called ``row_label`` (loaders of text files set the index to the
    file's line numbers and pass ``row_label="line"``).

    Resampling: ``t`` = 0, 0.25, … over the drive's span; linear interpolation for continuous
    columns (float ``scene_*`` included), nearest sample for ``frame``, ``image`` and integer,
    boolean or text ``scene_*``. NaN gaps up to 1 s in the signals are filled (linearly; at the
    ends with the nearest value), longer gaps are rejected, as are time jumps longer than 1 s;
    ``lat``/``lon`` may be NaN throughout (no GPS), ``scene_*`` may be NaN anywhere (unknown).
    """
    where = str(file)
    if not isinstance(df, pd.DataFrame):
        raise BadDataError(f"{where}: expected a table of signals, got {type(df).__name__}", path=where)
    dup = df.columns[df.columns.duplicated()].unique().tolist()
    if dup:
        raise BadDataError(f"{where}: duplicate column(s) {', '.join(map(repr, dup))}; "
                           "each column must appear once", path=where)
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise BadDataError(f"{where}: missing column(s) {', '.join(map(repr, missing))}; "
                           f"expected at least {', '.join(REQUIRED)} "
                           f"(found: {', '.join(map(str, df.columns)) or 'none'})", path=where)
    n = len(df)
    if n == 0:
        raise BadDataError(f"{where}: no rows; a drive needs at least two samples", path=where)
    if n == 1:
        raise BadDataError(f"{where}: only one row; a drive needs at least two samples", path=where)
    labels = df.index

    def row(i: int):
        return labels[int(i)]

    numeric_cols = [c for c in df.columns if c in CANONICAL or c == "frame"]
    cols: dict[str, np.ndarray] = {}
    for c in numeric_cols:
        cols[c] = _numeric(df[c], c, where, row, row_label)
    for c in df.columns:
        if str(c).startswith("scene_"):
            cols[c] = df[c].to_numpy()
    if "image" in df.columns:
        cols["image"] = df["image"].to_numpy(dtype=object)
        bad = np.flatnonzero(pd.isna(cols["image"]))
        if bad.size:
            raise BadDataError(f"{where}: column 'image' is empty at {row_label} "
                               f"{row(bad[0])}; expected an image path per row", path=where, column='image')

    t = cols["t"]
    check_time(t, where, row, row_label)
    dt = np.diff(t)

    check_ranges(cols, where, row, row_label)

    if ("lat" in cols) != ("lon" in cols):
        raise BadDataError(f"{where}: has {'lat' if 'lat' in cols else 'lon'} without "
                           f"{'lon' if 'lat' in cols else 'lat'}; GPS needs both columns", path=where)
    if "lat" in cols:
        lat_ok, lon_ok = ~np.isnan(cols["lat"]), ~np.isnan(cols["lon"])
        if lat_ok.any() != lon_ok.any():
            empty = "lat" if not lat_ok.any() else "lon"
            raise BadDataError(f"{where}: column {empty!r} has no values but "
                               f"{'lon' if empty == 'lat' else 'lat'} has; GPS needs both", path=where, column=empty)
    # scene_* columns may be NaN ("not known here"), so only the signals must be gap-free
    continuous = [c for c in ("steer_deg", "speed_kmh", "lat", "lon") if c in cols]
    for c in continuous:
        x = cols[c]
        if c in ("lat", "lon") and np.isnan(x).all():
            continue  # no GPS at all is allowed: the columns stay NaN
        _check_gaps(t, x, c, where, row, row_label)
    if "frame" in cols:
        f = cols["frame"]
        _check_gaps(t, f, "frame", where, row, row_label)
        ok = ~np.isnan(f)
        bad = np.flatnonzero(ok & ((f < 0) | (f != np.round(f))))
        if bad.size:
            raise BadDataError(f"{where}: column 'frame' is {f[bad[0]]:g} at {row_label} "
                               f"{row(bad[0])}; expected a video frame index (integer >= 0)", path=where, column='frame')

    # --- resample to 4 Hz on t0 + k/4 ---
    t0 = float(t[0])
    n_out = int(np.floor((t[-1] - t0) / STEP_S + 1e-9)) + 1
    if n_out < 2:
        raise BadDataError(f"{where}: the drive spans {t[-1] - t0:.3f} s; at least "
                           f"{STEP_S:g} s (two samples at {FPS} Hz) is needed", path=where)
    rel = t - t0
    grid = np.arange(n_out) * STEP_S
    out = {"t": grid}
    for c in ("steer_deg", "speed_kmh", "lat", "lon"):
        out[c] = _linear(grid, rel, cols[c]) if c in cols else np.full(n_out, np.nan)
    nearest = _nearest_index(grid, rel)
    if "frame" in cols:
        f = cols["frame"]
        ok = ~np.isnan(f)
        # nearest *valid* sample, so short NaN gaps in frame take a neighbour's index
        idx = np.flatnonzero(ok)[_nearest_index(grid, rel[ok])]
        out["frame"] = f[idx].astype(np.int64)
    if "image" in cols:
        out["image"] = cols["image"][nearest]
    for c in cols:
        if not str(c).startswith("scene_"):
            continue
        x = cols[c]
        if x.dtype.kind == "f":  # linear, but unknown stays unknown where the nearest sample is
            out[c] = np.where(np.isnan(x[nearest]), np.nan, _linear(grid, rel, x))
        else:
            out[c] = x[nearest]

    signals = pd.DataFrame(out)
    m = dict(meta or {})
    m["t0"] = t0  # always recomputed: a meta dict copied from an earlier drive must not lie
    m["source_rate_hz"] = float(1.0 / np.median(dt))
    return Drive(drive_id=str(drive_id), signals=signals, source=source,
                 path=Path(file) if file is not None else None,
                 video_path=Path(video_path) if video_path is not None else None, meta=m)


def check_time(t: np.ndarray, where: str, row, row_label: str) -> None:
    """A time column must be set everywhere, strictly increasing, without jumps over 1 s."""
    bad = np.flatnonzero(np.isnan(t))
    if bad.size:
        raise BadDataError(f"{where}: column 't' is empty at {row_label} {row(bad[0])}; "
                           "every sample needs a time", path=where, column='t')
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = bad[0] + 1
        what = "repeats" if dt[bad[0]] == 0 else "goes backwards"
        raise BadDataError(f"{where}: time {what} at {row_label} {row(i)} "
                           f"(t = {t[i]:g} s after {t[i - 1]:g} s); "
                           "'t' must be strictly increasing", path=where)
    big = np.flatnonzero(dt > MAX_GAP_S)
    if big.size:
        i = big[0] + 1
        raise BadDataError(f"{where}: no samples from t = {t[i - 1]:g} s to {t[i]:g} s "
                           f"({dt[big[0]]:.2f} s, before {row_label} {row(i)}); "
                           f"gaps up to {MAX_GAP_S:g} s can be filled", path=where)


def check_ranges(cols: dict, where: str, row, row_label: str, names: dict | None = None) -> None:
    """Every value of the ``RANGES`` columns in ``cols`` within its range (NaN is a gap, not
    out of range). ``names`` maps a RANGES column to the one ``cols`` holds it under."""
    for c, (lo, hi) in RANGES.items():
        c = (names or {}).get(c, c)
        if c not in cols:
            continue
        x = cols[c]
        bad = np.flatnonzero((x < lo) | (x > hi))
        if bad.size:
            raise BadDataError(f"{where}: column {c!r} is {x[bad[0]]:g} at {row_label} "
                               f"{row(bad[0])}; expected {lo:g} to {hi:g}", path=where, column=c)


_BLANKS = ["", "nan", "na", "n/a", "null", "none"]  # spellings of "missing", not text


def _numeric(s: pd.Series, col: str, where: str, row, row_label: str) -> np.ndarray:
    """The column as float64; text names the column and the first bad row, inf is rejected."""
    if s.dtype == bool or s.dtype.kind == "b":
        raise BadDataError(f"{where}: column {col!r} holds true/false values; expected numbers", path=where, column=col)
    if s.dtype.kind in "mM":
        raise BadDataError(f"{where}: column {col!r} holds dates/durations; expected numbers "
                           "(for 't': seconds)", path=where, column=col)
    if s.dtype.kind in "iuf":
        x = s.to_numpy(dtype=np.float64, na_value=np.nan)
    else:
        conv = pd.to_numeric(s, errors="coerce")
        blank = s.astype(str).str.strip().str.lower().isin(_BLANKS).to_numpy()
        bad = np.flatnonzero(conv.isna().to_numpy() & s.notna().to_numpy() & ~blank)
        if bad.size:
            raise BadDataError(f"{where}: column {col!r} must be numeric, but {row_label} "
                               f"{row(bad[0])} holds {s.iloc[bad[0]]!r}", path=where, column=col)
        x = conv.to_numpy(dtype=np.float64, na_value=np.nan)
    bad = np.flatnonzero(np.isinf(x))
    if bad.size:
        raise BadDataError(f"{where}: column {col!r} is {x[bad[0]]} at {row_label} "
                           f"{row(bad[0])}; expected a finite number", path=where, column=col)
    return x


def _check_gaps(t: np.ndarray, x: np.ndarray, col: str, where: str, row, row_label: str) -> None:
    """Reject NaN stretches longer than MAX_GAP_S (measured between the valid neighbours)."""
    ok = ~np.isnan(x)
    if ok.all():
        return
    vi = np.flatnonzero(ok)
    if vi.size == 0:
        raise BadDataError(f"{where}: column {col!r} has no values; expected numbers", path=where, column=col)
    # stretch lengths in seconds: before the first valid, between valid neighbours, after the last
    starts = np.concatenate(([0], vi[:-1] + 1, [vi[-1] + 1]))
    ends = np.concatenate(([vi[0]], vi[1:], [len(x)]))  # exclusive: first valid after the gap
    t_from = np.concatenate(([t[0]], t[vi[:-1]], [t[vi[-1]]]))
    t_to = np.concatenate(([t[vi[0]]], t[vi[1:]], [t[-1]]))
    lens = t_to - t_from
    bad = np.flatnonzero((ends > starts) & (lens > MAX_GAP_S + 1e-9))
    if bad.size:
        b = bad[0]
        first, last = row(starts[b]), row(ends[b] - 1)
        rows = f"{row_label} {first}" if first == last else f"{row_label}s {first}-{last}"
        raise BadDataError(f"{where}: column {col!r} is empty at {rows}: no value for "
                           f"{lens[b]:.2f} s (t = {t_from[b]:g} s to {t_to[b]:g} s); "
                           f"gaps up to {MAX_GAP_S:g} s can be filled", path=where, column=col)


def _linear(grid: np.ndarray, rel: np.ndarray, x: np.ndarray) -> np.ndarray:
    ok = ~np.isnan(x)
    if not ok.any():
        return np.full(len(grid), np.nan)
    return np.interp(grid, rel[ok], x[ok])


def _nearest_index(grid: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """Index into ``rel`` (sorted) of the sample nearest to each grid time (ties: earlier)."""
    j = np.searchsorted(rel, grid)
    j = np.clip(j, 1, len(rel) - 1) if len(rel) > 1 else np.zeros_like(j)
    if len(rel) == 1:
        return j
    left = rel[j - 1]
    right = rel[j]
    return np.where(grid - left <= right - grid, j - 1, j)


def numeric_column(df: pd.DataFrame, col: str, file, row_label: str = "row") -> np.ndarray:
    """``df[col]`` as float64 with make_drive's errors (text and inf name the column and row).

    For loaders that compute with a column (unit conversion, clocks) before ``make_drive``.
    """
    if col not in df.columns:
        raise BadDataError(f"{file}: missing column {col!r}", path=file, column=col)
    labels = df.index
    return _numeric(df[col], col, str(file), lambda i: labels[int(i)], row_label)
