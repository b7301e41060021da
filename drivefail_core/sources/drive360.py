"""Drive360 CSVs (Hecker et al.; the ICCV 2019 learning-to-drive starter kit layout).

Columns: ``chapter`` (a continuous drive segment: each chapter is one Drive, never crossed),
``canSteering`` (steering-wheel degrees), ``canSpeed`` (unit undocumented; its mean of about
13.4 suggests m/s, so m/s is the default and ``speed_unit="kmh"`` overrides), optional
``hereMmLatitude`` / ``hereMmLongitude`` (map-matched GPS), image columns ``cameraFront``,
``cameraRear``, ``cameraLeft``, ``cameraRight``, ``tomtom`` with paths relative to a data
folder. Rows are 10 Hz in file order within a chapter (``rate_hz`` overrides); a ``t`` column in
seconds, if present, is used instead.

API: ``load(path, chapter=N)`` one chapter (``chapter`` may be omitted when the CSV holds only
one); ``load_all(path)`` every chapter, in order of first appearance.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..drive import Drive, make_drive, numeric_column
from ..errors import BadDataError, DrivefailError, NotFoundError
from ._io import attach_images, check_choice, header_fields, read_csv, resolve_images

REQUIRED = ("chapter", "canSteering", "canSpeed")
CAMERAS = ("cameraFront", "cameraRear", "cameraLeft", "cameraRight", "tomtom")
SPEED_UNITS = {"ms": 3.6, "m/s": 3.6, "kmh": 1.0, "km/h": 1.0, "mph": 1.609344}


def _csv_of(path: Path) -> Path:
    path = Path(path)
    if path.is_file():
        return path
    found = [p for p in sorted(path.glob("*.csv")) if _is_drive360_csv(p)]
    if len(found) != 1:
        raise NotFoundError(f"{path}: {'no' if not found else len(found)} Drive360 CSV files in "
                            "this folder; pass the CSV itself")
    return found[0]


def _is_drive360_csv(path: Path) -> bool:
    return path.suffix.lower() == ".csv" and {"canSteering", "canSpeed"} <= set(header_fields(path))


def is_drive360(path: Path) -> bool:
    path = Path(path)
    if path.is_file():
        return _is_drive360_csv(path)
    return path.is_dir() and sum(_is_drive360_csv(p) for p in path.glob("*.csv")) == 1


def _read(path: Path, speed_unit: str):
    csv = _csv_of(path)
    check_choice("speed_unit", speed_unit, SPEED_UNITS)
    df = read_csv(csv, low_memory=False)
    dup = df.columns[df.columns.duplicated()].unique().tolist()
    missing = [c for c in REQUIRED if c not in df.columns]
    if dup or missing:
        what = f"duplicate column(s) {dup}" if dup else f"missing column(s) {missing}"
        raise BadDataError(f"{csv}: {what}; a Drive360 CSV needs {', '.join(REQUIRED)}", path=csv)
    if df.empty:
        raise BadDataError(f"{csv}: no rows; expected Drive360 samples", path=csv)
    chapter = numeric_column(df, "chapter", csv, "line")
    if np.isnan(chapter).any():
        i = int(np.flatnonzero(np.isnan(chapter))[0])
        raise BadDataError(f"{csv}: column 'chapter' is empty at line {df.index[i]}", path=csv, column='chapter')
    return csv, df, chapter


def chapters(path) -> list:
    """The chapter numbers of a Drive360 CSV, in order of first appearance."""
    _, _, chapter = _read(Path(path), "ms")
    return [_label(c) for c in pd.unique(chapter)]


def load(path, *, chapter=None, speed_unit: str = "ms", camera: str | None = "cameraFront",
         data_root=None, rate_hz: float = 10.0) -> Drive:
    """One chapter as a Drive. ``camera=None`` skips images; ``data_root`` is the folder the
    image paths are relative to (default: the CSV's folder)."""
    csv, df, ch = _read(Path(path), speed_unit)
    present = [_label(c) for c in pd.unique(ch)]
    if chapter is None:
        if len(present) > 1:
            shown = ", ".join(map(str, present[:10])) + (", …" if len(present) > 10 else "")
            raise BadDataError(f"{csv}: holds {len(present)} chapters ({shown}); pass "
                               "chapter=N to load one, or load_drives() for all", path=csv)
        chapter = present[0]
    try:
        want = float(chapter)
    except (TypeError, ValueError):
        raise BadDataError(f"chapter {chapter!r}: expected a chapter number") from None
    if want not in set(ch.tolist()):
        raise BadDataError(f"{csv}: no chapter {chapter}; chapters are "
                           + ", ".join(map(str, present[:20])), path=csv)
    return _chapter(csv, df[ch == want], _label(want), speed_unit, camera, data_root, rate_hz)


def load_all(path, *, speed_unit: str = "ms", camera: str | None = "cameraFront",
             data_root=None, rate_hz: float = 10.0) -> list[Drive]:
    """Every chapter of a Drive360 CSV as its own Drive."""
    csv, df, ch = _read(Path(path), speed_unit)
    return [_chapter(csv, part, _label(c), speed_unit, camera, data_root, rate_hz)
            for c, part in df.groupby(ch, sort=False)]


def _label(c):
    c = float(c)
    return int(c) if c.is_integer() else c


def _chapter(csv: Path, part: pd.DataFrame, chapter, speed_unit, camera, data_root,
             rate_hz) -> Drive:
    if "t" in part.columns:
        t = numeric_column(part, "t", csv, "line")
    else:
        if not rate_hz or rate_hz <= 0:
            raise BadDataError(f"rate_hz must be > 0 (got {rate_hz!r})")
        t = np.arange(len(part)) / float(rate_hz)
    out = pd.DataFrame({
        "t": t,
        "steer_deg": numeric_column(part, "canSteering", csv, "line"),
        "speed_kmh": numeric_column(part, "canSpeed", csv, "line") * SPEED_UNITS[speed_unit],
    }, index=part.index)
    if "hereMmLatitude" in part.columns and "hereMmLongitude" in part.columns:
        out["lat"] = numeric_column(part, "hereMmLatitude", csv, "line")
        out["lon"] = numeric_column(part, "hereMmLongitude", csv, "line")
    meta = {"chapter": chapter, "speed_unit": speed_unit, "csv": str(csv)}
    if camera is not None:
        if camera not in part.columns:
            if camera != "cameraFront":
                raise BadDataError(f"{csv}: no image column {camera!r}; image columns here: "
                                   + (", ".join(c for c in CAMERAS if c in part.columns)
                                        or "none"), path=csv, column=camera)
        else:
            root = Path(data_root) if data_root is not None else csv.parent
            # the starter kit joins data_dir + path, so a path may start with "/"
            attach_images(out, meta, resolve_images(
                part[camera], root, csv, candidates=part[camera].astype(str).str.lstrip("/\\")))
    try:
        drive = make_drive(out, drive_id=f"{csv.stem}_chapter{chapter}", source="drive360",
                           file=f"{csv} (chapter {chapter})", meta=meta, row_label="line")
    except DrivefailError as e:
        # make_drive names steer_deg/speed_kmh; say which Drive360 column that is
        msg = str(e).replace("'steer_deg'", "'canSteering' (steer_deg)")
        msg = msg.replace("'speed_kmh'", f"'canSpeed' (speed_kmh, read as {speed_unit})")
        raise BadDataError(msg, path=csv, column=getattr(e, 'column', None),
                           row=getattr(e, 'row', None)) from None
    drive.path = csv
    return drive
