"""The native drive folder (docs/design.md): signals.parquet | signals.csv, video.mp4, drive.json.

Frames are aligned to the signals by the ``frame`` column when there is one, else by time:
video frame i is at ``video_t0 + i / fps`` on the signals' clock (``video_t0`` from drive.json,
default the first ``t``; ``fps`` from drive.json, default the video's own).
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from .. import atomic
from ..drive import Drive, make_drive
from ..errors import BadDataError
from ..frames import probe_video
from ._io import read_csv, read_json, read_parquet

SIGNAL_FILES = ("signals.parquet", "signals.csv")


def is_native(path: Path) -> bool:
    path = Path(path)
    if path.is_dir():
        return any((path / n).is_file() for n in SIGNAL_FILES)
    return path.suffix.lower() == ".parquet"


def load(path, *, drive_id: str | None = None) -> Drive:
    """A native drive folder, or a bare signals table (.parquet or .csv with native columns)."""
    path = Path(path)
    if path.is_dir():
        folder = path
        signals_file = next((folder / n for n in SIGNAL_FILES if (folder / n).is_file()), None)
        if signals_file is None:
            raise BadDataError(f"{folder}: no signals.parquet or signals.csv in this folder", path=folder)
        bundled = True
    else:
        folder, signals_file, bundled = path.parent, path, path.name in SIGNAL_FILES

    if signals_file.suffix.lower() == ".parquet":
        df, row_label = read_parquet(signals_file), "row"
    else:
        df, row_label = read_csv(signals_file), "line"

    meta = {}
    if bundled and (folder / "drive.json").is_file():
        meta = read_json(folder / "drive.json")
    video = None
    if bundled:
        name = meta.get("video", "video.mp4")
        if not isinstance(name, str):
            raise BadDataError(f"{folder / 'drive.json'}: 'video' must be a file name")
        if (folder / name).is_file():
            video = folder / name
        elif "video" in meta:
            raise BadDataError(f"{folder / 'drive.json'}: names video {name!r}, "
                               f"which is not in {folder}")

    did = drive_id or meta.get("drive_id") or (folder.name if bundled else signals_file.stem)
    if video is None and "frame" in df.columns:
        df = df.drop(columns="frame")  # frame indices mean nothing without their video
    drive = make_drive(df, drive_id=str(did), source=str(meta.get("source", "native")),
                       file=signals_file, video_path=video, meta=meta, row_label=row_label)
    if video is not None:
        _align_video(drive, video, meta, folder)
    return drive


def _align_video(drive: Drive, video: Path, meta: dict, folder: Path) -> None:
    n_frames, video_fps, _, _ = probe_video(video)
    sig = drive.signals
    if "frame" not in sig.columns:
        fps = meta.get("fps", video_fps)
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not fps > 0:
            raise BadDataError(f"{video}: frame rate unknown (got {fps!r}); put \"fps\" in "
                               f"{folder / 'drive.json'} or a 'frame' column in the signals", path=video)
        t0 = meta.get("video_t0", drive.meta["t0"])
        if isinstance(t0, bool) or not isinstance(t0, (int, float)):
            raise BadDataError(f"{folder / 'drive.json'}: 'video_t0' must be a time in seconds "
                               f"on the signals' clock (got {t0!r})")
        frame = np.round((sig["t"].to_numpy() + drive.meta["t0"] - float(t0)) * fps)
        # a last sample that falls a frame past the end is a rounding matter, not a mismatch
        if frame.min() < -1 or frame.max() > n_frames:
            raise BadDataError(
                f"{video}: the signals run from {sig['t'].iloc[0]:g} s to {sig['t'].iloc[-1]:g} s "
                f"but the video covers {n_frames / fps:.2f} s ({n_frames} frames at {fps:g} fps); "
                "trim the signals or give 'frame' indices", path=video)
        sig["frame"] = np.clip(frame, 0, n_frames - 1).astype(np.int64)
        drive.meta.setdefault("fps", float(fps))
    else:
        bad = np.flatnonzero(sig["frame"].to_numpy() >= n_frames)
        if bad.size:
            i = bad[0]
            raise BadDataError(f"{video}: has {n_frames} frames, but the signals ask for frame "
                               f"{int(sig['frame'].iloc[i])} at t = {sig['t'].iloc[i]:g} s", path=video)
        drive.meta.setdefault("fps", video_fps)
    drive.meta["video_frames"] = n_frames


def write_native_drive(folder, signals: pd.DataFrame, meta: dict | None = None,
                       video_src=None, *, move_video: bool = False) -> Path:
    """Write a native drive folder atomically: signals.parquet + drive.json (+ video.mp4).

    The folder appears complete or not at all (built beside it, then renamed); an existing
    folder is replaced. ``video_src`` is copied (or moved with ``move_video=True``).
    """
    folder = Path(folder)
    with atomic.staged_dir(folder) as tmp:
        signals.to_parquet(tmp / "signals.parquet", index=False)
        m = {"drive_id": folder.name, **(meta or {})}
        (tmp / "drive.json").write_text(json.dumps(m, indent=2, default=_json_default),
                                        encoding="utf-8")
        if video_src is not None:
            (shutil.move if move_video else shutil.copyfile)(str(video_src), tmp / "video.mp4")
    return folder


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
