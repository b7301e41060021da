"""A run's float columns kept as raw ``.npy`` files in its folder, read back memory-mapped.

The Parquet files are the run's truth; reading a float column out of them decodes and copies it
into new memory (at 10M frames: 0.13–0.3 s per 40 MB head, 1.5 s for the app's seven eager
signals, most of it the first touch of fresh pages on these VMs). The same values as a raw file
in the page cache are mapped instead, in milliseconds, and shared by every process that opens
the run. So the app keeps what it reads whole (``Run.keep_arrays``, from its warm-up, off the
critical path) and ``Run.read_arrays`` maps what is kept.

Layout: ``<run>/cache/columns/<key>/<column>.npy``, ``key`` naming the frames they are of (their
path's inode and mtime, and the row count): a run rewritten is a new folder, so its cache goes
with it; a key that no longer matches is never read and is removed at the next keep. A file that
does not load whole, with the run's length and the column's type, is not used. Files are written
through :func:`~drivefail_core.atomic.write_with`; a read-only run folder keeps nothing.
"""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np

from . import atomic

CACHE_DIR = "cache/columns"
_SAFE_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,120}$")  # a column name as a file name


def frames_key(frames_path: Path, n_frames: int) -> str:
    """Which frames a cache holds: the frames' path's inode and mtime, and their row count."""
    st = Path(frames_path).stat()
    return f"{st.st_ino}-{st.st_mtime_ns}-{int(n_frames)}"


KINDS = ("", "sorted")  # a column's values in row order; the same values in ascending order
DERIVED = "derived"     # named sets of arrays a reader made of the frames (the app's map grid)
SMALL_BYTES = 1 << 20   # smaller files are read whole (a 0-d array cannot be mapped)


def _file(run_path: Path, key: str, column: str, kind: str = "") -> Path | None:
    if not _SAFE_NAME.match(column):
        return None  # not a plain name: never kept (no path out of the cache folder)
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {KINDS}, got {kind!r}")
    return Path(run_path) / CACHE_DIR / key / kind / f"{column}.npy"


def mapped(run_path: Path, key: str, columns, dtypes: dict, n: int,
           kind: str = "") -> dict[str, np.ndarray]:
    """The ``columns`` kept under ``key`` (``kind`` "sorted": their values in ascending order),
    memory-mapped read-only; a column missing, of another length or type (``dtypes[column]``),
    or not loading whole is left out."""
    out = {}
    for c in columns:
        path = _file(run_path, key, c, kind)
        if path is None or not path.is_file():
            continue
        try:
            v = np.load(path, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError, EOFError):
            continue  # damaged or half there: the Parquet files answer
        if v.shape == (n,) and v.dtype == np.dtype(dtypes[c]):
            out[c] = v
    return out


def keep(run_path: Path, key: str, arrays: dict, kind: str = "") -> list[str]:
    """Write ``arrays`` (``{column: 1-D values}``) not kept yet under ``key`` (and ``kind``);
    remove the caches of other keys. Returns the columns written; nothing where the folder is
    read-only."""
    root = Path(run_path) / CACHE_DIR
    written = []
    try:
        for old in root.iterdir() if root.is_dir() else ():
            if old.name != key and not old.name.startswith("."):
                shutil.rmtree(old, ignore_errors=True)  # of frames no longer there
        for c, v in arrays.items():
            path = _file(run_path, key, c, kind)
            if path is None or path.is_file():
                continue
            values = np.ascontiguousarray(v)

            def save(tmp: Path, values=values) -> None:
                with open(tmp, "wb") as f:
                    np.save(f, values, allow_pickle=False)
            atomic.write_with(path, save)
            written.append(c)
    except PermissionError:
        pass  # a read-only run folder (a shared deployment): nothing kept, nothing lost
    return written


def _derived_dir(run_path: Path, key: str, name: str) -> Path | None:
    if not _SAFE_NAME.match(name):
        return None
    return Path(run_path) / CACHE_DIR / key / DERIVED / name


def mapped_derived(run_path: Path, key: str, name: str) -> dict[str, np.ndarray] | None:
    """The arrays :func:`keep_derived` kept as ``name`` under ``key`` (large ones mapped
    read-only), or None when there are none or one does not load whole."""
    folder = _derived_dir(run_path, key, name)
    if folder is None or not (folder / "done").is_file():
        return None
    out = {}
    try:
        for path in sorted(folder.glob("*.npy")):
            big = path.stat().st_size >= SMALL_BYTES
            out[path.stem] = np.load(path, mmap_mode="r" if big else None, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    return out


def keep_derived(run_path: Path, key: str, name: str, arrays: dict) -> bool:
    """Keep ``arrays`` (``{name: array}``, numbers only) as the set ``name`` under ``key``: each
    file atomic, and the set readable only once its last file is written (a ``done`` mark).
    False where the folder is read-only or the name is not a plain one."""
    folder = _derived_dir(run_path, key, name)
    if folder is None or any(not _SAFE_NAME.match(a) for a in arrays):
        return False
    try:
        keep(run_path, key, {})  # caches of other frames go first
        for a, v in arrays.items():
            values = np.asarray(v, order="C")  # 0-d stays 0-d

            def save(tmp: Path, values=values) -> None:
                with open(tmp, "wb") as f:
                    np.save(f, values, allow_pickle=False)
            atomic.write_with(folder / f"{a}.npy", save)
        atomic.write_bytes(folder / "done", b"")
    except PermissionError:
        return False
    return True
