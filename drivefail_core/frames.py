"""Reading frames: from a video (OpenCV) or from one image file per row. RGB uint8 out."""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

# FFmpeg's own log lines ("moov atom not found") would break the one-line error contract; the
# errors raised here say what is wrong. Set OPENCV_FFMPEG_LOGLEVEL yourself to see them.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

import cv2  # noqa: E402
import numpy as np

from .errors import DrivefailError

# Seeking costs a decode from the previous key frame; sequential decoding costs one grab per frame
# in the span. Decode sequentially when the wanted frames are at least this dense in their span
# (or the container cannot seek reliably, like a raw .hevc stream).
SEQUENTIAL_DENSITY = 1 / 24
RAW_STREAMS = {".hevc", ".h265", ".h264", ".264", ".265"}


def probe_video(path, count: bool = True) -> tuple[int, float, int, int]:
    """(n_frames, fps, width, height) of a video; DrivefailError if it cannot be decoded.

    Containers without a frame count (raw streams) are counted by grabbing every frame, unless
    ``count=False`` (then n_frames is -1: the caller knows it from elsewhere).
    """
    path = Path(path)
    if not path.is_file():
        raise DrivefailError(f"{path}: video not found")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise DrivefailError(f"{path}: not a readable video (OpenCV cannot open it)")
        ok, img = cap.read()
        if not ok or img is None:
            raise DrivefailError(f"{path}: not a readable video (no frame could be decoded)")
        h, w = img.shape[:2]
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        if (n <= 0 or path.suffix.lower() in RAW_STREAMS) and not count:
            n = -1
        elif n <= 0 or path.suffix.lower() in RAW_STREAMS:
            n = 1
            while cap.grab():
                n += 1
    finally:
        cap.release()
    return n, fps, w, h


def read_video_frames(path, indices, size: tuple[int, int] | None = None) -> np.ndarray:
    """Frames ``indices`` (any order, repeats allowed) of a video as RGB uint8 (n, H, W, 3).

    ``size`` = (width, height) resizes (cv2.INTER_AREA). Each distinct frame is decoded once:
    sequentially through the span when the wanted frames are dense, by seeking when few.
    """
    path = Path(path)
    idx = np.asarray(indices, dtype=np.int64).ravel()
    if idx.size == 0:
        w, h = size if size else probe_video(path)[2:]
        return np.zeros((0, h, w, 3), np.uint8)
    if (idx < 0).any():
        raise DrivefailError(f"{path}: frame index {int(idx[idx < 0][0])} is negative")
    wanted, inverse = np.unique(idx, return_inverse=True)
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise DrivefailError(f"{path}: not a readable video (OpenCV cannot open it)")
    try:
        span = int(wanted[-1] - wanted[0] + 1)
        sequential = (len(wanted) >= SEQUENTIAL_DENSITY * span
                      or path.suffix.lower() in RAW_STREAMS)
        frames = (_read_sequential if sequential else _read_seeking)(cap, path, wanted, size)
    finally:
        cap.release()
    if len(wanted) == len(idx) and (idx == wanted).all():
        return frames  # already sorted and distinct: skip a copy of every frame
    return frames[inverse]


def _prepare(img: np.ndarray, size) -> np.ndarray:
    if size is not None and (img.shape[1], img.shape[0]) != tuple(size):
        img = cv2.resize(img, tuple(int(v) for v in size), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _read_sequential(cap, path, wanted, size) -> np.ndarray:
    out = None
    pos = 0
    if wanted[0] > 0 and path.suffix.lower() not in RAW_STREAMS:
        cap.set(cv2.CAP_PROP_POS_FRAMES, int(wanted[0]))
        pos = int(wanted[0])
    for k, target in enumerate(wanted):
        while pos < target:  # skip without converting: grab() only demuxes + decodes
            if not cap.grab():
                _past_end(path, target, pos)
            pos += 1
        ok, img = cap.read()
        if not ok:
            _past_end(path, target, pos)
        pos += 1
        img = _prepare(img, size)
        if out is None:
            out = np.empty((len(wanted),) + img.shape, np.uint8)
        out[k] = img
    return out


def _read_seeking(cap, path, wanted, size) -> np.ndarray:
    out = None
    for k, target in enumerate(wanted):
        cap.set(cv2.CAP_PROP_POS_FRAMES, int(target))
        ok, img = cap.read()
        if not ok:
            _past_end(path, target, None)
        img = _prepare(img, size)
        if out is None:
            out = np.empty((len(wanted),) + img.shape, np.uint8)
        out[k] = img
    return out


def _past_end(path, target, pos):
    at = f" (decoding stopped at frame {pos})" if pos is not None else ""
    raise DrivefailError(f"{path}: frame {int(target)} could not be read{at}; "
                         "the video is shorter than its signals say, or damaged")


def read_image_files(paths, size: tuple[int, int] | None = None) -> np.ndarray:
    """One image file per entry (any order) as RGB uint8 (n, H, W, 3); each file read once."""
    paths = np.asarray(paths, dtype=object).ravel()
    if paths.size == 0:
        w, h = size if size else (0, 0)
        return np.zeros((0, h, w, 3), np.uint8)
    uniq, inverse = np.unique(paths.astype(str), return_inverse=True)

    def one(p: str) -> np.ndarray:
        img = cv2.imread(p, cv2.IMREAD_COLOR)
        if img is None:
            raise DrivefailError(f"{p}: image not found or not readable")
        return _prepare(img, size)

    if len(uniq) > 8:  # JPEG decoding releases the GIL: a few threads cut the wall time
        with ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 1)) as pool:
            imgs = list(pool.map(one, uniq))
    else:
        imgs = [one(p) for p in uniq]
    shape = imgs[0].shape
    for p, img in zip(uniq, imgs):
        if img.shape != shape:
            raise DrivefailError(f"{p}: image is {img.shape[1]}x{img.shape[0]}, the others "
                                 f"{shape[1]}x{shape[0]}; pass size=(w, h) to resize")
    return np.stack(imgs)[inverse]


def read_frames_for_drive(drive, rows=None, size: tuple[int, int] | None = None) -> np.ndarray:
    """RGB uint8 frames (n, H, W, 3) for signal rows of ``drive`` (all rows when None)."""
    sig = drive.signals
    if rows is None:
        rows = np.arange(len(sig))
    else:
        rows = np.asarray(rows).ravel()
        rows = np.flatnonzero(rows) if rows.dtype == bool else rows.astype(np.int64)
    if rows.size and (rows.min() < -len(sig) or rows.max() >= len(sig)):
        raise DrivefailError(f"drive {drive.drive_id}: rows must be within 0..{len(sig) - 1}")
    if drive.video_path is not None:
        if "frame" not in sig.columns:
            raise DrivefailError(f"drive {drive.drive_id}: has a video but no 'frame' column")
        return read_video_frames(drive.video_path, sig["frame"].to_numpy()[rows], size)
    if "image" in sig.columns:
        return read_image_files(sig["image"].to_numpy()[rows], size)
    raise DrivefailError(f"drive {drive.drive_id}: has no video or images "
                         f"(source {drive.source}, {drive.path})")
