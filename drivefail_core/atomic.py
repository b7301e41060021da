"""Atomic writes: a file or a folder appears whole or not at all, and a reader never sees half.

Every write of the project that must survive a kill goes through here: runs, drive folders,
datasets, checkpoints, caches, stamps, notes. Files are written beside the target and renamed;
folders are built in a hidden temp folder and swapped in with one ``renameat2(RENAME_EXCHANGE)``
(Linux), or two renames elsewhere, whose left-aside previous version :func:`recover` puts back.
"""
from __future__ import annotations

import contextlib
import ctypes
import json
import os
import shutil
import sys
import uuid
from pathlib import Path
from typing import Callable, Iterator

TMP_PREFIX, OLD_PREFIX = ".tmp-", ".old-"


def _fsync(path: Path) -> None:
    if os.name == "posix":  # files and folders alike
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def fsync_tree(folder: Path) -> None:
    """Data on disk before the swap, so that a crash cannot expose a folder of empty files."""
    for p in sorted(Path(folder).rglob("*"), reverse=True) + [Path(folder)]:
        _fsync(p)


def _tmp_name(final: Path) -> Path:
    return final.parent / f"{TMP_PREFIX}{final.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def write_with(path, write: Callable[[Path], None], *, fsync: bool = True) -> Path:
    """Write ``path`` atomically: ``write(tmp)`` fills a temp file beside it, which is renamed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path)
    try:
        write(tmp)
        if fsync:
            _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


def write_bytes(path, data: bytes, **kw) -> Path:
    return write_with(path, lambda p: p.write_bytes(data), **kw)


def write_text(path, text: str, **kw) -> Path:
    return write_with(path, lambda p: p.write_text(text, encoding="utf-8"), **kw)


def write_json(path, obj, *, indent: int | None = 2, **kw) -> Path:
    """Strict JSON (NaN is not JSON: convert it to null before)."""
    return write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n", **kw)


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two existing paths (Linux renameat2 RENAME_EXCHANGE); False if unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    return renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def swap_dir(tmp: Path, final: Path) -> None:
    """Make folder ``tmp`` be ``final`` in one step; the previous ``final`` is removed after."""
    tmp, final = Path(tmp), Path(final)
    if not final.exists():
        os.rename(tmp, final)
        return
    if _exchange(tmp, final):  # tmp now holds the previous version
        shutil.rmtree(tmp, ignore_errors=True)
        return
    # Portable fallback: two renames. A writer killed between them leaves the previous version
    # as OLD_PREFIX<name>-…, which recover() puts back.
    old = final.parent / f"{OLD_PREFIX}{final.name}-{uuid.uuid4().hex[:8]}"
    os.rename(final, old)
    os.rename(tmp, final)
    shutil.rmtree(old, ignore_errors=True)


def recover(parent: Path, name: str | None = None) -> None:
    """Put back a previous version left aside by a writer killed between its two renames."""
    parent = Path(parent)
    if not parent.is_dir():
        return
    for old in sorted(parent.glob(f"{OLD_PREFIX}{name or ''}*")):
        was = old.name[len(OLD_PREFIX):].rsplit("-", 1)[0]
        if (name is None or was == name) and not (parent / was).exists():
            with contextlib.suppress(OSError):
                os.rename(old, parent / was)


def _pid_alive(pid: int) -> bool:
    if os.name != "posix":
        return True  # cannot tell cheaply: keep it
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale_temps(parent: Path, name: str) -> None:
    """Remove temp folders of ``name`` left by writers that are no longer running."""
    for tmp in Path(parent).glob(f"{TMP_PREFIX}{name}-*"):
        try:
            pid = int(tmp.name.rsplit("-", 2)[-2])
        except (ValueError, IndexError):
            continue
        if pid != os.getpid() and not _pid_alive(pid):
            shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def locked(folder) -> Iterator[Path]:
    """Hold an exclusive ``flock`` on ``folder/.lock`` (made if missing): one writer at a time
    (read-merge-write of notes; a run rewrite carrying them over). Not POSIX: no lock."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "a+") as fh:
        try:
            import fcntl
        except ImportError:  # not POSIX: one writer per folder is assumed
            yield folder
            return
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield folder
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _carry(old: Path, new: Path) -> None:
    """Copy the files of ``old`` (not those starting with ".") into ``new``."""
    new.mkdir(parents=True, exist_ok=True)
    for p in old.iterdir():
        if p.is_file() and not p.name.startswith("."):
            shutil.copy2(p, new / p.name)


@contextlib.contextmanager
def staged_dir(final, keep: tuple[str, ...] = ()) -> Iterator[Path]:
    """Build folder ``final`` in a temp folder beside it; on a clean exit it replaces ``final``
    in one step (fsynced first), on an error the temp folder is removed and ``final`` is kept.
    ``keep``: sub-folders of the previous ``final`` that the new one carries over (what people
    wrote into it, e.g. notes), copied under their :func:`locked` lock, held through the swap,
    so a write to them is either copied or lands in the new folder.

        with staged_dir(out) as tmp:
            (tmp / "a.json").write_text(...)
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    recover(final.parent, final.name)
    clean_stale_temps(final.parent, final.name)
    tmp = _tmp_name(final)
    tmp.mkdir()
    try:
        yield tmp
        with contextlib.ExitStack() as held:
            for name in keep:
                if (final / name).is_dir():
                    held.enter_context(locked(final / name))
                    _carry(final / name, tmp / name)
            fsync_tree(tmp)
            swap_dir(tmp, final)
            _fsync(final.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
