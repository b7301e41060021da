"""Another driving model's predictions as data: one table per drive, validated like a drive and
aligned to its 4 Hz grid with the loaders' rules (docs/formats.md, "Prediction tables").

A table is ``<drive_id>.csv`` or ``<drive_id>.parquet`` with ``t`` (s on the drive's 4 Hz clock,
0 = its first row), ``t_source`` (s on the recording's own clock, e.g. comma2k19's boot clock)
or ``frame`` (its 4 Hz row), ``steer_pred_deg`` and ``speed_pred_kmh``, at any rate. As in ``make_drive``: text, infinities and out-of-range values are rejected, time must be
strictly increasing without jumps over 1 s, NaN stretches up to 1 s are filled linearly and
longer ones rejected; values are interpolated linearly onto the rows the evaluation needs
(FIRST_T … n−1), so the table must reach to within 1 s of both ends of those rows and hold no
time outside the drive. A block of a recording (``drive@a-b`` in splits.json) reads its
recording's table.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .constants import FIRST_T, FRAME_S
from .drive import BLOCK_SEP, MAX_GAP_S, Drive, _check_gaps, _linear, _numeric, check_ranges, check_time
from .errors import BadDataError, NotFoundError
from .sources._io import existing_folder, read_csv, read_parquet

PRED_COLUMNS = ("steer_pred_deg", "speed_pred_kmh")
CLOCKS = ("t", "t_source", "frame")  # a table gives exactly one
SUFFIXES = (".csv", ".parquet")
# the drive columns whose valid ranges the predictions share (drive.RANGES)
RANGE_NAMES = {"steer_deg": "steer_pred_deg", "speed_kmh": "speed_pred_kmh"}
TIME_TOLERANCE_S = FRAME_S / 2  # a time this close to the drive's span is still inside it


def read_table(path: Path) -> tuple[pd.DataFrame, str]:
    """A prediction table and the label of its rows in errors (``line`` of a CSV, ``row``)."""
    if path.suffix.lower() == ".csv":
        return read_csv(path), "line"
    return read_parquet(path), "row"


def align(df: pd.DataFrame, drive: Drive, file, row_label: str = "row") -> dict[str, np.ndarray]:
    """``steer_pred_deg`` and ``speed_pred_kmh`` of the table ``df`` on rows FIRST_T … n−1 of
    ``drive``. Errors name ``file``, the column and the row (``df.index`` label)."""
    where = str(file)
    labels = df.index

    def row(i):
        return labels[int(i)]

    has = [c for c in CLOCKS if c in df.columns]
    missing = [c for c in PRED_COLUMNS if c not in df.columns] + ([] if has else ["t or frame"])
    if missing:
        raise BadDataError(f"{where}: missing column(s) {', '.join(map(repr, missing))}; expected "
                           f"'t' (s) or 'frame', and {', '.join(PRED_COLUMNS)} (found: "
                           f"{', '.join(map(str, df.columns)) or 'none'})", path=where,
                           column=missing[0])
    if len(has) > 1:
        raise BadDataError(f"{where}: has both {has[0]!r} and {has[1]!r}; give one clock: 't' "
                           "(s from the drive's start), 't_source' (s on the recording's own "
                           "clock) or 'frame' (the drive's 4 Hz row)", path=where, column=has[1])
    if len(df) < 2:
        raise BadDataError(f"{where}: {len(df)} row(s); expected predictions for drive "
                           f"{drive.drive_id!r}, {len(drive) - FIRST_T} rows at 4 Hz", path=where)
    clock = has[0]
    x = _numeric(df[clock], clock, where, row, row_label)
    if clock == "frame":
        bad = np.flatnonzero(~np.isnan(x) & (x != np.round(x)))
        if bad.size:
            raise BadDataError(f"{where}: column 'frame' is {x[bad[0]]:g} at {row_label} "
                               f"{row(bad[0])}; expected the drive's 4 Hz row (an integer)",
                               path=where, column="frame", row=row(bad[0]))
    # every clock onto the drive's: t_source counts from the recording's first sample (meta t0)
    t = {"frame": x * FRAME_S, "t": x, "t_source": x - float(drive.meta.get("t0", 0.0))}[clock]
    check_time(t, where, row, row_label)
    span = (0.0, drive.duration_s)
    out = np.flatnonzero((t < span[0] - TIME_TOLERANCE_S) | (t > span[1] + TIME_TOLERANCE_S))
    if out.size:
        i = out[0]
        what = {"frame": f"frame {x[i]:g}", "t": f"t = {t[i]:g} s",
                "t_source": f"t_source = {x[i]:.3f} s (t = {t[i]:g} s)"}[clock]
        raise BadDataError(f"{where}: {what} at {row_label} {row(i)} is outside drive "
                           f"{drive.drive_id!r}, which runs from t = 0 to {span[1]:g} s "
                           f"(frames 0-{len(drive) - 1})", path=where, column=clock, row=row(i))
    cols = {c: _numeric(df[c], c, where, row, row_label) for c in PRED_COLUMNS}
    check_ranges(cols, where, row, row_label, RANGE_NAMES)
    for c, v in cols.items():
        _check_gaps(t, v, c, where, row, row_label)
    grid = drive.signals["t"].to_numpy(np.float64)[FIRST_T:]
    if len(grid) == 0:
        raise BadDataError(f"drive {drive.drive_id!r}: {len(drive)} rows; evaluation needs more "
                           f"than {FIRST_T}", path=drive.path)
    # the ends are filled with the nearest value, as make_drive fills a drive's NaN ends
    if t[0] > grid[0] + MAX_GAP_S + 1e-9 or t[-1] < grid[-1] - MAX_GAP_S - 1e-9:
        raise BadDataError(f"{where}: wrong length: {len(df)} rows from t = {t[0]:g} to "
                           f"{t[-1]:g} s; drive {drive.drive_id!r} needs predictions from t = "
                           f"{grid[0]:g} to {grid[-1]:g} s (frames {FIRST_T}-{len(drive) - 1}), "
                           f"within {MAX_GAP_S:g} s of each end", path=where, column=clock)
    return {c: _linear(grid, t, v) for c, v in cols.items()}


def table_path(folder: Path, drive_id: str) -> Path:
    """The one prediction table of ``drive_id`` in ``folder``."""
    found = [folder / f"{drive_id}{s}" for s in SUFFIXES if (folder / f"{drive_id}{s}").is_file()]
    if not found:
        raise NotFoundError(f"{folder / drive_id}.csv (or .parquet): missing; --predictions needs "
                            "one table per drive of Datasets 2 and 3")
    if len(found) > 1:
        raise BadDataError(f"{found[0]} and {found[1].name}: two tables for drive {drive_id!r}; "
                           "keep one", path=found[0])
    return found[0]


def load_predictions(folder, drives: dict[str, Drive], ids: list[str]) -> dict[str, dict]:
    """Predictions per drive of ``ids`` (rows FIRST_T … n−1, like
    ``training.driving_predictions``), from the tables in ``folder``. Every table named for a
    drive is read and checked, a table for a drive the dataset lacks is an error, and nothing is
    returned until all are good."""
    folder = existing_folder(folder, "predictions")
    stray = sorted(p.name for p in folder.iterdir() if p.suffix.lower() in SUFFIXES
                   and not p.name.startswith(".") and p.stem not in drives)
    if stray:
        raise BadDataError(f"{folder / stray[0]}: no drive {Path(stray[0]).stem!r} in the dataset "
                           f"(drives: {', '.join(sorted(d for d in drives if BLOCK_SEP not in d)[:8])})",
                           path=folder / stray[0])
    whole: dict[str, dict] = {}
    out = {}
    for i in ids:
        d = drives[i]
        parent = d.meta.get("block_of")
        if parent is None:
            path = table_path(folder, i)
            df, label = read_table(path)
            out[i] = align(df, d, path, label)
            continue
        if parent not in whole:  # a block: its recording's table, on the recording's grid
            path = table_path(folder, parent)
            df, label = read_table(path)
            rec = drives[parent]
            whole[parent] = {c: np.r_[np.full(FIRST_T, np.nan), v]
                             for c, v in align(df, rec, path, label).items()}
        a, b = d.meta["block_rows"]
        out[i] = {c: v[a + FIRST_T:b] for c, v in whole[parent].items()}
    return out
