"""Small readers shared by the loaders: tables and JSON with errors that name the file."""
from __future__ import annotations

import contextlib
import csv
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import BadDataError, NotFoundError


def read_csv(path: Path, **kw) -> pd.DataFrame:
    """A CSV as a DataFrame whose index is the file's line number of each row (header = line 1).

    Use with ``make_drive(..., row_label="line")`` so errors point at the line to fix.
    """
    try:
        df = pd.read_csv(path, **kw)
    except pd.errors.EmptyDataError:
        raise BadDataError(f"{path}: empty file; expected a CSV table of signals", path=path) from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as e:
        raise BadDataError(f"{path}: not a readable CSV table ({_first_line(e)})", path=path) from None
    first = 1 if kw.get("header", "infer") is None else 2
    if first == 2:  # pandas renames a repeated name to "name.1": catch it in the raw header
        names = _raw_header(path)
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise BadDataError(f"{path}: duplicate column(s) {', '.join(map(repr, dup))} in "
                               "the header; each column must appear once", path=path)
    df.index = np.arange(first, first + len(df))
    return df


@contextlib.contextmanager
def readable(path, what: str = "Parquet file"):
    """Any error reading ``path`` becomes one BadDataError naming it (pyarrow raises many types)."""
    try:
        yield
    except Exception as e:  # noqa: BLE001
        raise BadDataError(f"{path}: not a readable {what} ({_first_line(e)})", path=path) from None


def existing_folder(path, what: str) -> Path:
    """``path`` as a Path; NotFoundError naming it when it is no folder."""
    path = Path(path)
    if not path.is_dir():
        raise NotFoundError(f"{path}: no such {what} folder")
    return path


def check_choice(what: str, value, allowed) -> None:
    """A user's option must be one of ``allowed``."""
    if value not in allowed:
        raise BadDataError(f"unknown {what} {value!r}; expected one of {', '.join(allowed)}")


def read_parquet(path: Path) -> pd.DataFrame:
    with readable(path):
        df = pd.read_parquet(path)
    return df.reset_index(drop=True)


def read_json(path: Path) -> dict:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise BadDataError(f"{path}: not readable JSON ({_first_line(e)})", path=path) from None
    if not isinstance(data, dict):
        raise BadDataError(f"{path}: expected a JSON object {{...}}, got {type(data).__name__}", path=path)
    return data


def header_fields(path: Path) -> list[str]:
    """The first line of a text file split on commas ([] if unreadable or binary)."""
    try:
        with open(path, "rb") as f:
            line = f.readline(65536)
    except OSError:
        return []
    try:
        text = line.decode("utf-8-sig")
    except UnicodeDecodeError:
        return []
    return [p.strip().strip('"') for p in text.strip().split(",")]


_LISTINGS: dict[str, tuple[int, frozenset]] = {}


def _listdir(d: str) -> frozenset:
    """Names in folder ``d`` (empty if it is not one), cached until the folder changes."""
    try:
        mtime = os.stat(d).st_mtime_ns
    except OSError:
        return frozenset()
    hit = _LISTINGS.get(d)
    if hit is None or hit[0] != mtime:
        if len(_LISTINGS) > 4096:
            _LISTINGS.clear()
        try:
            hit = (mtime, frozenset(os.listdir(d)))
        except OSError:
            hit = (mtime, frozenset())
        _LISTINGS[d] = hit
    return hit[1]


def _raw_header(path: Path) -> list[str]:
    try:
        with open(path, newline="", encoding="utf-8-sig", errors="replace") as f:
            return [c.strip() for c in next(csv.reader(f), [])]
    except (OSError, csv.Error):
        return []


def _first_line(e: Exception) -> str:
    s = str(e).strip().splitlines()
    return s[0] if s else type(e).__name__


def attach_images(out: pd.DataFrame, meta: dict, resolved: tuple) -> None:
    """Put :func:`resolve_images`' result on a drive: the ``image`` column, or why there is none."""
    paths, note = resolved
    if paths is not None:
        out["image"] = paths
    else:
        meta["frames_note"] = note


def resolve_images(rel: pd.Series, root: Path, where, row_label: str = "line",
                   candidates=None) -> tuple[np.ndarray | None, str | None]:
    """Absolute image paths for a column of paths relative to ``root``.

    Returns (paths, None) when every image exists, (None, note) when none does (a signals-only
    drive: the CSV came without its images), and raises naming the first missing row when only
    some exist. ``candidates`` maps the column to a second guess per row (e.g. IMG/<basename>).
    Existence is checked by listing each distinct folder once, not one stat per row.
    """
    if rel.isna().any():
        i = int(np.flatnonzero(rel.isna().to_numpy())[0])
        raise BadDataError(f"{where}: image column {rel.name!r} is empty at {row_label} "
                           f"{rel.index[i]}", path=where)
    guesses = [rel.astype(str)]
    if candidates is not None:
        guesses.append(candidates.astype(str))
    found = np.zeros(len(rel), bool)
    paths = np.empty(len(rel), dtype=object)
    base = str(root).rstrip("/") + "/"
    for g in guesses:
        if found.all():
            break
        full = g.where(g.str.startswith("/"), base + g)  # absolute paths stay as they are
        split = full.str.rsplit("/", n=1)
        dirs, names = split.str[0], split.str[-1]
        exists = np.zeros(len(g), bool)
        # one listing and one hashed membership test per folder, not a stat per row
        for d, idx in dirs.groupby(dirs.to_numpy(), sort=False).indices.items():
            exists[idx] = names.iloc[idx].isin(_listdir(d)).to_numpy()
        norm = {d: os.path.normpath(d) for d in dirs.unique()}
        take = exists & ~found
        if take.any():
            paths[take] = (dirs[take].map(norm) + "/" + names[take]).to_numpy(dtype=object)
        found |= exists
    if found.all():
        return paths, None
    if not found.any():
        return None, f"{rel.name} images not found under {root}"
    i = int(np.flatnonzero(~found)[0])
    raise NotFoundError(f"{where}: image {rel.iloc[i]!r} ({row_label} {rel.index[i]}) not found "
                        f"under {root}, though other images are there")
