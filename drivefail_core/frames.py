"""Reading frames: from a video (OpenCV) or from one image file per row. RGB uint8 out.

Also the training cache of a drive's frames (centre square, resized, CHW), decoded once with the
same reader and kept under ``<models>/cache/``.
"""
from __future__ import annotations

import hashlib
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable, Iterator

# FFmpeg's own log lines ("moov atom not found") would break the one-line error contract; the
# errors raised here say what is wrong. Set OPENCV_FFMPEG_LOGLEVEL yourself to see them.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

import cv2  # noqa: E402
import numpy as np

from . import atomic
from .errors import BadDataError, DrivefailError, NotFoundError

Transform = Callable[[np.ndarray], np.ndarray]  # one RGB (H, W, 3) frame → what is kept of it

# Seeking costs a decode from the previous key frame; sequential decoding costs one grab per frame
# in the span. Decode sequentially when the wanted frames are at least this dense in their span
# (or the container cannot seek reliably, like a raw .hevc stream).
SEQUENTIAL_DENSITY = 1 / 24
RAW_STREAMS = {".hevc", ".h265", ".h264", ".264", ".265"}


def probe_video(path, count: bool = True) -> tuple[int, float, int, int]:
    """(n_frames, fps, width, height) of a video; NotFoundError if it is missing, BadDataError if
    it cannot be decoded.

    Containers without a frame count (raw streams) are counted by grabbing every frame, unless
    ``count=False`` (then n_frames is -1: the caller knows it from elsewhere).
    """
    path = Path(path)
    if not path.is_file():
        raise NotFoundError(f"{path}: video not found")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise BadDataError(f"{path}: not a readable video (OpenCV cannot open it)", path=path)
        ok, img = cap.read()
        if not ok or img is None:
            raise BadDataError(f"{path}: not a readable video (no frame could be decoded)",
                               path=path)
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


def read_video_frames(path, indices, size: tuple[int, int] | None = None,
                      transform: Transform | None = None) -> np.ndarray:
    """Frames ``indices`` (any order, repeats allowed) of a video as RGB uint8 (n, H, W, 3).

    ``size`` = (width, height) resizes (cv2.INTER_AREA); ``transform`` maps each RGB frame as it
    is decoded (so only its output is kept: the training cache decodes whole drives this way).
    Each distinct frame is decoded once: sequentially through the span when the wanted frames are
    dense, by seeking when few.
    """
    path = Path(path)
    idx = np.asarray(indices, dtype=np.int64).ravel()
    if idx.size == 0:
        w, h = size if size else probe_video(path)[2:]
        return np.zeros((0, h, w, 3), np.uint8)
    if (idx < 0).any():
        raise BadDataError(f"{path}: frame index {int(idx[idx < 0][0])} is negative", path=path)
    if not path.is_file():
        raise NotFoundError(f"{path}: video not found")
    wanted, inverse = np.unique(idx, return_inverse=True)
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise BadDataError(f"{path}: not a readable video (OpenCV cannot open it)", path=path)
    try:
        span = int(wanted[-1] - wanted[0] + 1)
        sequential = (len(wanted) >= SEQUENTIAL_DENSITY * span
                      or path.suffix.lower() in RAW_STREAMS)
        decoded = (_sequential if sequential else _seeking)(cap, path, wanted)
        frames = _stack(decoded, len(wanted), lambda img: _prepare(img, size, transform))
    finally:
        cap.release()
    if len(wanted) == len(idx) and (idx == wanted).all():
        return frames  # already sorted and distinct: skip a copy of every frame
    return frames[inverse]


def _prepare(img: np.ndarray, size, transform: Transform | None = None) -> np.ndarray:
    """BGR from OpenCV → RGB, resized to ``size`` (w, h) if given, then ``transform``."""
    if size is not None and (img.shape[1], img.shape[0]) != tuple(size):
        img = cv2.resize(img, tuple(int(v) for v in size), interpolation=cv2.INTER_AREA)
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return img if transform is None else transform(img)


def _stack(images: Iterator[np.ndarray], n: int, prepare: Transform) -> np.ndarray:
    """``n`` decoded images through ``prepare``, into one array (allocated at the first)."""
    out = None
    for k, img in enumerate(images):
        img = prepare(img)
        if out is None:
            out = np.empty((n,) + img.shape, np.uint8)
        out[k] = img
    return out


def _sequential(cap, path, wanted) -> Iterator[np.ndarray]:
    """BGR frames ``wanted`` (sorted, distinct), decoding front to back through their span."""
    pos = 0
    if wanted[0] > 0 and path.suffix.lower() not in RAW_STREAMS:
        cap.set(cv2.CAP_PROP_POS_FRAMES, int(wanted[0]))
        pos = int(wanted[0])
    for target in wanted:
        while pos < target:  # skip without converting: grab() only demuxes + decodes
            if not cap.grab():
                _past_end(path, target, pos)
            pos += 1
        ok, img = cap.read()
        if not ok:
            _past_end(path, target, pos)
        pos += 1
        yield img


def _seeking(cap, path, wanted) -> Iterator[np.ndarray]:
    """BGR frames ``wanted``, seeking to each."""
    for target in wanted:
        cap.set(cv2.CAP_PROP_POS_FRAMES, int(target))
        ok, img = cap.read()
        if not ok:
            _past_end(path, target, None)
        yield img


def _past_end(path, target, pos):
    at = f" (decoding stopped at frame {pos})" if pos is not None else ""
    raise BadDataError(f"{path}: frame {int(target)} could not be read{at}; "
                       "the video is shorter than its signals say, or damaged", path=path)


def read_image_files(paths, size: tuple[int, int] | None = None,
                     transform: Transform | None = None) -> np.ndarray:
    """One image file per entry (any order) as RGB uint8 (n, H, W, 3); each file read once.
    ``size`` and ``transform`` as for :func:`read_video_frames`."""
    paths = np.asarray(paths, dtype=object).ravel()
    if paths.size == 0:
        w, h = size if size else (0, 0)
        return np.zeros((0, h, w, 3), np.uint8)
    uniq, inverse = np.unique(paths.astype(str), return_inverse=True)

    def one(p: str) -> np.ndarray:
        img = cv2.imread(p, cv2.IMREAD_COLOR)
        if img is None:
            if not Path(p).is_file():
                raise NotFoundError(f"{p}: image not found")
            raise BadDataError(f"{p}: image not readable", path=p)
        return _prepare(img, size, transform)

    if len(uniq) > 8:  # JPEG decoding releases the GIL: a few threads cut the wall time
        with ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 1)) as pool:
            imgs = list(pool.map(one, uniq))
    else:
        imgs = [one(p) for p in uniq]
    shape = imgs[0].shape
    for p, img in zip(uniq, imgs):
        if img.shape != shape:
            raise BadDataError(f"{p}: image is {img.shape[1]}x{img.shape[0]}, the others "
                               f"{shape[1]}x{shape[0]}; pass size=(w, h) to resize", path=p)
    return np.stack(imgs)[inverse]


def read_frames_for_drive(drive, rows=None, size: tuple[int, int] | None = None,
                          transform: Transform | None = None) -> np.ndarray:
    """RGB uint8 frames (n, H, W, 3) for signal rows of ``drive`` (all rows when None);
    ``size`` and ``transform`` as for :func:`read_video_frames`."""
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
            raise BadDataError(f"drive {drive.drive_id}: has a video but no 'frame' column",
                               path=drive.path, column="frame")
        return read_video_frames(drive.video_path, sig["frame"].to_numpy()[rows], size, transform)
    if "image" in sig.columns:
        return read_image_files(sig["image"].to_numpy()[rows], size, transform)
    raise BadDataError(f"drive {drive.drive_id}: has no video or images "
                       f"(source {drive.source}, {drive.path})", path=drive.path)


# --- the training cache: every frame of a drive decoded once, as (n, 3, size, size) uint8 -------

def _square(img: np.ndarray, size: int) -> np.ndarray:
    """Centre crop to a square (270×270 from 480×270), resize to ``size``; HWC → CHW."""
    h, w = img.shape[:2]
    s = min(h, w)
    y, x = (h - s) // 2, (w - s) // 2
    img = cv2.resize(img[y:y + s, x:x + s], (size, size), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img.transpose(2, 0, 1))


def _cache_key(drive, size: int) -> str:
    """File name of a drive's cache: changes when its video/images or frame indices change."""
    h = hashlib.sha1(f"{drive.drive_id}|{size}|{drive.source}".encode())
    src = drive.video_path or drive.path
    if src is not None and Path(src).exists():
        st = Path(src).stat()
        h.update(f"{Path(src).resolve()}|{st.st_size}|{st.st_mtime_ns}".encode())
    for col in ("frame", "image"):
        if col in drive.signals.columns:
            h.update(drive.signals[col].astype(str).str.cat(sep="|").encode())
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in drive.drive_id)[:60]
    return f"{safe}-{size}-{h.hexdigest()[:12]}.npy"


def _save_npy(path: Path, arr: np.ndarray) -> None:
    with open(path, "wb") as f:  # a file object: np.save would add ".npy" to a bare path
        np.save(f, arr)


def drive_frames(drive, size: int, cache_dir: Path | None) -> np.ndarray:
    """(n_rows, 3, size, size) uint8 for every row of ``drive``, cached in ``cache_dir``."""
    if not drive.has_frames:
        raise BadDataError(f"drive {drive.drive_id} ({drive.path}): has no video or images; "
                           "the driving model needs camera frames", path=drive.path)
    path = Path(cache_dir) / _cache_key(drive, size) if cache_dir is not None else None
    if path is not None and path.is_file():
        try:
            arr = np.load(path, mmap_mode="r")
            if arr.shape == (len(drive), 3, size, size) and arr.dtype == np.uint8:
                return arr
        except (OSError, ValueError):
            pass  # a damaged cache file is rebuilt below
    arr = read_frames_for_drive(drive, transform=lambda img: _square(img, size))
    if path is not None:
        atomic.write_with(path, lambda p: _save_npy(p, arr))
    return arr


def load_frames(drives: list, size: int, cache_dir: Path | None,
                desc: str = "frames") -> list[np.ndarray]:
    """All drives' frame caches (decoding in parallel threads: OpenCV releases the GIL)."""
    from tqdm.auto import tqdm

    workers = max(1, min(len(drives), os.cpu_count() or 1))
    with ThreadPoolExecutor(workers) as pool, \
            tqdm(total=len(drives), desc=desc, unit="drive", leave=False) as bar:
        futures = [pool.submit(drive_frames, d, size, cache_dir) for d in drives]
        out = []
        for f in futures:
            out.append(f.result())
            bar.update()
    return out
