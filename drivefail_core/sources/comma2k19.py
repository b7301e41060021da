"""comma2k19 segment folders (``<route>/<segment>/``, the route name often holds a ``|``).

Arrays are ``.npy`` files without an extension: ``processed_log/CAN/speed/{t,value}`` (m/s,
value (N, 1)), ``processed_log/CAN/steering_angle/{t,value}`` (steering-wheel degrees),
optional ``processed_log/GNSS/live_gnss_ublox/{t,value}`` (lat, lon, speed, UTC ms, altitude,
bearing), optional ``global_pose/frame_times`` (the 20 fps video clock) + ``video.hevc``.
All clocks are the same boot clock in seconds. Speed and GPS are interpolated onto the speed
samples' times, where steering and speed overlap; make_drive then resamples to 4 Hz.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..drive import Drive, STEP_S, make_drive
from ..errors import BadDataError, NotFoundError
from ..frames import probe_video

SPEED = "processed_log/CAN/speed"
STEER = "processed_log/CAN/steering_angle"
GNSS = "processed_log/GNSS/live_gnss_ublox"
FRAME_TIMES = "global_pose/frame_times"


def is_comma2k19(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / "processed_log" / "CAN").is_dir()


def _array(folder: Path, rel: str, ndim: tuple[int, ...]) -> np.ndarray:
    f = folder / rel
    if not f.is_file():
        raise NotFoundError(f"{f}: missing; a comma2k19 segment needs {rel}")
    try:
        a = np.load(f, allow_pickle=False)
    except Exception as e:  # not .npy: numpy raises ValueError/OSError/EOFError/...
        raise BadDataError(f"{f}: not a numpy array file ({str(e).splitlines()[0]})", path=f) from None
    if a.ndim not in ndim or a.dtype.kind not in "iuf":
        raise BadDataError(f"{f}: array of shape {a.shape} and type {a.dtype}; expected a "
                           f"numeric array with {' or '.join(map(str, ndim))} dimension(s)", path=f)
    return a.astype(np.float64)


def _stream(folder: Path, rel: str, cols: int | None) -> tuple[np.ndarray, np.ndarray]:
    t = _array(folder, rel + "/t", (1,))
    v = _array(folder, rel + "/value", (1, 2))
    if len(v) != len(t):
        raise BadDataError(f"{folder / rel}: 'value' has {len(v)} rows but 't' has {len(t)}; "
                           "expected one value per time")
    if v.ndim == 2 and cols is not None and v.shape[1] < cols:
        raise BadDataError(f"{folder / rel}/value: {v.shape[1]} column(s); expected {cols}")
    if len(t) < 2:
        raise BadDataError(f"{folder / rel}/t: {len(t)} sample(s); expected a recording")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise BadDataError(f"{folder / rel}/t: not a finite time at index {bad[0]}")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        raise BadDataError(f"{folder / rel}/t: time does not increase at index {back[0] + 1} "
                           f"({t[back[0] + 1]:.6f} after {t[back[0]]:.6f})")
    return t, v


def load(path, *, drive_id: str | None = None, video: bool = True) -> Drive:
    """One segment as a Drive; ``video=False`` ignores a ``video.hevc`` (signals only)."""
    folder = Path(path)
    t_sp, v_sp = _stream(folder, SPEED, 1)
    t_st, v_st = _stream(folder, STEER, 1)
    speed_ms = v_sp[:, 0] if v_sp.ndim == 2 else v_sp
    steer_deg = v_st[:, 0] if v_st.ndim == 2 else v_st
    lo, hi = max(t_sp[0], t_st[0]), min(t_sp[-1], t_st[-1])
    keep = (t_sp >= lo) & (t_sp <= hi)
    if keep.sum() < 2:
        raise BadDataError(f"{folder}: the speed and steering recordings do not overlap in time", path=folder)
    t = t_sp[keep]
    df = pd.DataFrame({"t": t,
                       "steer_deg": np.interp(t, t_st, steer_deg),
                       "speed_kmh": speed_ms[keep] * 3.6})
    if (folder / GNSS / "t").is_file():
        t_g, v_g = _stream(folder, GNSS, 2)
        lat, lon = v_g[:, 0].copy(), v_g[:, 1].copy()
        no_fix = (lat == 0) & (lon == 0)  # ublox reports 0, 0 before its first fix
        fix = ~no_fix & np.isfinite(lat) & np.isfinite(lon)
        inside = (t >= t_g[fix][0]) & (t <= t_g[fix][-1]) if fix.any() else np.zeros(len(t), bool)
        df["lat"] = np.where(inside, np.interp(t, t_g[fix], lat[fix]) if fix.any() else 0, np.nan)
        df["lon"] = np.where(inside, np.interp(t, t_g[fix], lon[fix]) if fix.any() else 0, np.nan)

    route = folder.parent.name
    did = drive_id or f"{route}_{folder.name}".replace("|", "_")
    meta = {"route": route, "segment": folder.name}
    video_path = folder / "video.hevc"
    use_video = video and video_path.is_file()
    drive = make_drive(df, drive_id=did, source="comma2k19", file=folder / SPEED,
                       video_path=video_path if use_video else None, meta=meta)
    if use_video:
        _align_video(drive, folder, video_path)
    return drive


def _align_video(drive: Drive, folder: Path, video_path: Path) -> None:
    frame_times = _array(folder, FRAME_TIMES, (1,))
    probe_video(video_path, count=False)  # a damaged video fails here, not on the first read
    t_abs = drive.signals["t"].to_numpy() + drive.meta["t0"]
    j = np.clip(np.searchsorted(frame_times, t_abs), 1, len(frame_times) - 1)
    j = np.where(t_abs - frame_times[j - 1] <= frame_times[j] - t_abs, j - 1, j)
    off = np.abs(frame_times[j] - t_abs)
    if off.max() > STEP_S:
        i = int(off.argmax())
        raise BadDataError(f"{folder / FRAME_TIMES}: no video frame within {STEP_S:g} s of "
                           f"t = {drive.signals['t'].iloc[i]:g} s (the video covers "
                           f"{frame_times[0] - drive.meta['t0']:.2f} s to "
                           f"{frame_times[-1] - drive.meta['t0']:.2f} s of the drive)")
    drive.signals["frame"] = j.astype(np.int64)
    drive.meta["video_frames"] = int(len(frame_times))
    drive.meta["fps"] = float(1.0 / np.median(np.diff(frame_times)))
