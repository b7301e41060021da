"""Udacity: Self-Driving Car Challenge 2 ``interpolated.csv`` and the simulator's ``driving_log.csv``.

Challenge 2 (``index,timestamp,width,height,frame_id,filename,angle,torque,speed,lat,long,alt``):
``angle`` is the steering-wheel angle in radians, ``speed`` m/s, ``timestamp`` ns; the rows of
one camera are kept (``camera="center"`` → ``frame_id == "center_camera"``) and the leading
rows of zeros (written before the CAN and GPS streams start) are skipped. ``filename`` is
relative to the CSV's folder.

Simulator (``center,left,right,steering,throttle,brake,speed``, with or without that header):
``steering`` is normalised to [-1, 1] and scaled by ``steer_scale_deg`` (default 25, the
simulator's maximum steering angle — it has no steering wheel), ``speed`` is mph, no GPS.
Time comes from the image names (``center_2016_12_01_13_30_48_287.jpg``), or from ``rate_hz``
when given. Image paths recorded on another machine are found as ``IMG/<name>`` beside the CSV.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..drive import Drive, make_drive, numeric_column
from ..errors import BadDataError, DrivefailError
from ._io import attach_images, header_fields, read_csv, resolve_images

CHALLENGE_FILE = "interpolated.csv"
SIM_FILE = "driving_log.csv"
CHALLENGE_COLS = ("timestamp", "frame_id", "filename", "angle", "speed")
SIM_COLS = ("center", "left", "right", "steering", "throttle", "brake", "speed")
IMAGE_EXT = (".jpg", ".jpeg", ".png")
MPH_TO_KMH = 1.609344


def _kind(path: Path) -> str | None:
    """'challenge', 'sim' or None for a CSV file."""
    fields = header_fields(path)
    if {"frame_id", "filename", "angle"} <= set(fields):
        return "challenge"
    if fields[:len(SIM_COLS)] == list(SIM_COLS):
        return "sim"
    if len(fields) == len(SIM_COLS) and fields[0].lower().endswith(IMAGE_EXT):
        return "sim"
    return None


def _csv_in(folder: Path) -> Path | None:
    """The Udacity CSV of a folder, if it has one."""
    return next((folder / n for n in (CHALLENGE_FILE, SIM_FILE) if (folder / n).is_file()), None)


def _csv_of(path: Path) -> Path:
    path = Path(path)
    if not path.is_dir():
        return path
    csv = _csv_in(path)
    if csv is None:
        raise BadDataError(f"{path}: no {CHALLENGE_FILE} or {SIM_FILE} in this folder", path=path)
    return csv


def is_udacity(path: Path) -> bool:
    path = Path(path)
    if path.is_dir():
        return _csv_in(path) is not None
    return path.suffix.lower() == ".csv" and _kind(path) is not None


def load(path, *, camera: str = "center", steer_scale_deg: float = 25.0,
         rate_hz: float | None = None, drive_id: str | None = None) -> Drive:
    csv = _csv_of(path)
    kind = _kind(csv)
    if kind is None:
        if csv.name == SIM_FILE:
            kind = "sim"  # let the reader say what is wrong with it
        elif csv.name == CHALLENGE_FILE:
            kind = "challenge"
        else:
            raise BadDataError(f"{csv}: not a Udacity CSV; expected the Challenge 2 header "
                               f"({','.join(CHALLENGE_COLS)},…) or the simulator's columns "
                               f"{','.join(SIM_COLS)}", path=csv)
    did = drive_id or (csv.parent.name if csv.name in (CHALLENGE_FILE, SIM_FILE) else csv.stem)
    if kind == "challenge":
        return _challenge(csv, camera, did)
    return _sim(csv, camera, steer_scale_deg, rate_hz, did)


def _challenge(csv: Path, camera: str, did: str) -> Drive:
    df = read_csv(csv, low_memory=False)
    missing = [c for c in CHALLENGE_COLS if c not in df.columns]
    if missing:
        raise BadDataError(f"{csv}: missing column(s) {missing}; a Challenge 2 "
                           "interpolated.csv has index,timestamp,width,height,frame_id,"
                           "filename,angle,torque,speed,lat,long,alt", path=csv)
    cams = sorted(map(str, df["frame_id"].dropna().unique()))
    part = df[df["frame_id"].astype(str) == f"{camera}_camera"]
    if part.empty:
        raise BadDataError(f"{csv}: no rows with frame_id '{camera}_camera'; "
                           f"frame_id values: {', '.join(cams) or 'none'}", path=csv)
    values = {c: numeric_column(part, c, csv, "line")
              for c in ("angle", "speed", "torque", "lat", "long") if c in part.columns}
    zero = np.logical_and.reduce([np.nan_to_num(v, nan=0.0) == 0 for v in values.values()])
    first = int(np.argmin(zero)) if not zero.all() else len(zero)
    if first == len(zero):
        raise BadDataError(f"{csv}: every {camera}_camera row is zero; no recorded signals", path=csv)
    part = part.iloc[first:]
    values = {c: v[first:] for c, v in values.items()}
    ts = pd.to_numeric(part["timestamp"], errors="coerce")
    if ts.isna().any():
        numeric_column(part, "timestamp", csv, "line")  # raises naming the line
        i = int(np.flatnonzero(ts.isna().to_numpy())[0])
        raise BadDataError(f"{csv}: column 'timestamp' is empty at line {part.index[i]}", path=csv, column='timestamp')
    # subtract in integers: ns since 1970 do not fit a float64 exactly
    ts_int = ts.to_numpy().astype(np.int64) if ts.dtype.kind in "iu" else ts.to_numpy()
    out = pd.DataFrame({
        "t": (ts_int - ts_int[0]) / 1e9,
        "steer_deg": np.degrees(values["angle"]),
        "speed_kmh": values["speed"] * 3.6,
    }, index=part.index)
    if "lat" in values and "long" in values:
        out["lat"], out["lon"] = values["lat"], values["long"]
    meta = {"udacity": "challenge2", "camera": camera, "t0_ns": int(ts_int[0])}
    attach_images(out, meta, resolve_images(part["filename"], csv.parent, csv))
    return _make(out, did, csv, meta, {"steer_deg": "angle", "speed_kmh": "speed"})


def _sim(csv: Path, camera: str, steer_scale_deg: float, rate_hz, did: str) -> Drive:
    if camera not in ("center", "left", "right"):
        raise BadDataError(f"camera {camera!r}: the simulator records center, left, right")
    has_header = header_fields(csv)[:len(SIM_COLS)] == list(SIM_COLS)
    df = read_csv(csv, header=0 if has_header else None, low_memory=False)
    if df.shape[1] != len(SIM_COLS):
        raise BadDataError(f"{csv}: {df.shape[1]} column(s); a simulator driving_log.csv has "
                           f"{len(SIM_COLS)}: {','.join(SIM_COLS)}", path=csv)
    df.columns = list(SIM_COLS)
    images = df[camera].astype(str).str.strip()
    names = images.str.replace("\\", "/", regex=False).str.rsplit("/", n=1).str[-1]
    if rate_hz is not None:
        if not rate_hz > 0:
            raise BadDataError(f"rate_hz must be > 0 (got {rate_hz!r})")
        t = np.arange(len(df)) / float(rate_hz)
    else:
        t = _times_from_names(names, csv, df.index)
    out = pd.DataFrame({
        "t": t,
        "steer_deg": numeric_column(df, "steering", csv, "line") * float(steer_scale_deg),
        "speed_kmh": numeric_column(df, "speed", csv, "line") * MPH_TO_KMH,
    }, index=df.index)
    meta = {"udacity": "simulator", "camera": camera, "steer_scale_deg": float(steer_scale_deg)}
    images.name = camera
    attach_images(out, meta, resolve_images(images, csv.parent, csv, candidates="IMG/" + names))
    return _make(out, did, csv, meta, {"steer_deg": "steering", "speed_kmh": "speed"})


def _times_from_names(names: pd.Series, csv: Path, index) -> np.ndarray:
    parts = names.str.extract(r"(\d{4})_(\d\d)_(\d\d)_(\d\d)_(\d\d)_(\d\d)_(\d{3})")
    bad = parts.isna().any(axis=1).to_numpy()
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BadDataError(f"{csv}: image name {names.iloc[i]!r} (line {index[i]}) holds no "
                           "time (expected *_YYYY_MM_DD_HH_MM_SS_mmm.jpg); pass rate_hz=…", path=csv)
    stamp = pd.to_datetime(parts[0] + "-" + parts[1] + "-" + parts[2] + " " + parts[3] + ":"
                           + parts[4] + ":" + parts[5] + "." + parts[6],
                           format="%Y-%m-%d %H:%M:%S.%f", errors="coerce")
    if stamp.isna().any():
        i = int(np.flatnonzero(stamp.isna().to_numpy())[0])
        raise BadDataError(f"{csv}: image name {names.iloc[i]!r} (line {index[i]}) holds an "
                           "invalid date", path=csv)
    ns = stamp.to_numpy().astype("datetime64[ns]").astype(np.int64)
    return (ns - ns[0]) / 1e9


def _make(out: pd.DataFrame, did: str, csv: Path, meta: dict, names: dict) -> Drive:
    try:
        return make_drive(out, drive_id=did, source="udacity", file=csv, meta=meta,
                          row_label="line")
    except DrivefailError as e:
        msg = str(e)
        for ours, theirs in names.items():
            msg = msg.replace(f"'{ours}'", f"'{theirs}' ({ours})")
        raise BadDataError(msg, path=csv, column=getattr(e, 'column', None),
                           row=getattr(e, 'row', None)) from None
