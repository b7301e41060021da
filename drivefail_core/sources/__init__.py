"""Drive loaders, one module per format, and the entry points that pick one.

``load_drive(path, format="auto", **options) -> Drive`` for one drive;
``load_drives(path, ...) -> list[Drive]`` for a file that holds several (a Drive360 CSV, one
drive per chapter); ``load_dataset(folder) -> (drives, splits)`` for a folder of drives with
``splits.json``. The formats and their options are documented in docs/formats.md.
"""
from __future__ import annotations

import inspect
from pathlib import Path

from ..constants import FRAME_S
from ..drive import Drive, parse_block_id
from ..errors import BadDataError, DrivefailError, NotFoundError
from . import comma2k19, drive360, native, udacity
from ._io import check_choice, existing_folder, read_json

FORMATS = {
    "native": native,
    "drive360": drive360,
    "comma2k19": comma2k19,
    "udacity": udacity,
}


def detect_format(path) -> str:
    """The format name of a drive path; DrivefailError if the path is missing or not recognised."""
    path = Path(path)
    if not path.exists():
        raise NotFoundError(f"{path}: no such file or folder")
    for name, looks_like in (("native", native.is_native), ("comma2k19", comma2k19.is_comma2k19),
                             ("udacity", udacity.is_udacity), ("drive360", drive360.is_drive360)):
        if looks_like(path):
            return name
    if path.is_file() and path.suffix.lower() == ".csv":
        from ._io import header_fields

        if {"t", "steer_deg", "speed_kmh"} & set(header_fields(path)):
            return "native"
    raise BadDataError(
        f"{path}: unknown drive format; expected a native drive folder (signals.parquet or "
        "signals.csv), a Drive360 CSV, a comma2k19 segment folder (processed_log/) or a Udacity "
        "interpolated.csv / driving_log.csv (see docs/formats.md)", path=path)


def _module(path, format: str):
    if format == "auto":
        format = detect_format(path)
    else:
        check_choice("format", format, ("auto", *FORMATS))
    if not Path(path).exists():
        raise NotFoundError(f"{path}: no such file or folder")
    return FORMATS[format]


def _call(mod, fn_name: str, path, options: dict):
    fn = getattr(mod, fn_name)
    known = [p for p in inspect.signature(fn).parameters if p != "path"]
    unknown = sorted(set(options) - set(known))
    if unknown:
        name = mod.__name__.rsplit(".", 1)[-1]
        raise BadDataError(f"{path}: option(s) {', '.join(unknown)} do not apply to {name} "
                           f"drives; {name} takes: {', '.join(known) or 'no options'}", path=path)
    return fn(Path(path), **options)


def load_drive(path, format: str = "auto", **options) -> Drive:
    """One drive at 4 Hz. ``options`` go to the format's loader (docs/formats.md), e.g.
    ``chapter=3`` for Drive360, ``speed_unit="kmh"``, ``camera="cameraFront"``."""
    return _call(_module(path, format), "load", path, options)


def load_drives(path, format: str = "auto", **options) -> list[Drive]:
    """Every drive in ``path``: all chapters of a Drive360 CSV, else ``[load_drive(path)]``."""
    mod = _module(path, format)
    if hasattr(mod, "load_all"):
        return _call(mod, "load_all", path, options)
    return [_call(mod, "load", path, options)]


def load_dataset(folder, **options) -> tuple[dict[str, Drive], dict[str, list[str]]]:
    """A dataset folder: one drive per sub-folder (any format) and ``splits.json``.

    Sub-folders in no known format are skipped unless ``splits.json`` names them (then their
    error is raised). Drive ids must be unique; the splits must be disjoint and name loaded ids.

    Returns ``({drive_id: Drive}, {"1": [ids], "2": [ids], "3": [ids]})``.
    """
    folder = existing_folder(folder, "dataset")
    split_file = folder / "splits.json"
    if not split_file.is_file():
        raise NotFoundError(f"{split_file}: missing; a dataset needs a split manifest "
                            '{"1": [drive ids], "2": [...], "3": [...]}')
    raw = read_json(split_file)
    drives, unknown = load_drive_folders(folder, **options)
    return drives, check_splits(raw, split_file, drives, unknown)


def load_drive_folders(folder, **options) -> tuple[dict[str, Drive], dict[str, DrivefailError]]:
    """The drives of a dataset folder, one sub-folder each (any format), without its
    ``splits.json``; and the sub-folders in no known format with the error that says why.
    Drive ids must be unique."""
    folder = existing_folder(folder, "dataset")
    drives: dict[str, Drive] = {}
    unknown: dict[str, DrivefailError] = {}  # sub-folders that are no drive (yet): see below
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        try:
            detect_format(sub)
        except DrivefailError as e:
            unknown[sub.name] = e
            continue
        for d in load_drives(sub, **options):
            if d.drive_id in drives:
                raise BadDataError(f"{sub}: drive id {d.drive_id!r} is also used by "
                                   f"{drives[d.drive_id].path}; drive ids must be unique", path=sub)
            drives[d.drive_id] = d
    if not drives:
        raise BadDataError(f"{folder}: no drive folders in this dataset", path=folder)
    return drives, unknown


def check_splits(raw: dict, where: Path, drives: dict, unknown: dict) -> dict[str, list[str]]:
    keys = sorted(map(str, raw))
    if keys != ["1", "2", "3"]:
        raise BadDataError(f"{where}: keys are {keys}; expected exactly \"1\", \"2\", \"3\" "
                           "(train driving model / train failure predictor / evaluate)", path=where)
    splits: dict[str, list[str]] = {}
    seen: dict[str, str] = {}
    blocks: dict[str, list[tuple[int, int, str]]] = {}  # parent id → its blocks' rows
    for k in ("1", "2", "3"):
        ids = raw[k]
        if not isinstance(ids, list) or not ids or not all(isinstance(i, str) for i in ids):
            raise BadDataError(f"{where}: split {k!r} must be a non-empty list of drive ids", path=where)
        for i in ids:
            if i in seen:
                raise BadDataError(f"{where}: drive {i!r} is in split {seen[i]!r} and {k!r}; "
                                   "the splits must be disjoint", path=where)
            if i not in drives and parse_block_id(i) is not None:
                _add_block(i, drives, blocks, where)
            if i not in drives and i in unknown:
                raise unknown[i]  # a folder of that name exists: say what is wrong with it
            if i not in drives:
                raise NotFoundError(f"{where}: split {k!r} names drive {i!r}, which is not in "
                                    f"{where.parent} (found: {', '.join(sorted(drives))})")
            seen[i] = k
        splits[k] = list(ids)
    whole = sorted(set(blocks) & set(seen))
    if whole:
        raise BadDataError(f"{where}: drive {whole[0]!r} is named whole and in blocks "
                           f"({blocks[whole[0]][0][2]!r}); the splits must be disjoint", path=where)
    return splits


def _add_block(name: str, drives: dict, blocks: dict, where: Path) -> None:
    """Put block ``name`` (``<drive_id>@<start_s>-<end_s>``, written by ``drivefail split
    --by time|area``) into ``drives``; its rows must lie in the drive and overlap no other block."""
    parent, a, b = parse_block_id(name)
    if parent not in drives:
        return  # not a block of a known drive: reported as an unknown drive
    n = len(drives[parent])
    if not 0 <= a < b <= n:
        raise BadDataError(f"{where}: block {name!r} spans rows {a}-{b}; drive {parent!r} has "
                           f"rows 0-{n} (t = 0 to {n * FRAME_S:g} s, end exclusive)", path=where)
    for lo, hi, other in blocks.get(parent, []):
        if a < hi and lo < b:
            raise BadDataError(f"{where}: blocks {other!r} and {name!r} share rows of drive "
                               f"{parent!r}; the splits must be disjoint", path=where)
    blocks.setdefault(parent, []).append((a, b, name))
    drives[name] = drives[parent].block(a, b, name)


def summarize_drive(drive: Drive) -> str:
    """One line for ``drivefail validate``: rows, duration, rate, GPS, frames."""
    rate = drive.meta.get("source_rate_hz")
    src = f", source {rate:.3g} Hz" if rate else ""
    if drive.video_path is not None:
        n = drive.meta.get("video_frames")
        frames = f"video yes ({drive.video_path.name}" + (f", {n} frames)" if n else ")")
    elif "image" in drive.signals.columns:
        frames = "frames yes (one image per row)"
    else:
        note = drive.meta.get("frames_note")
        frames = "video no" + (f" ({note})" if note else "")
    return (f"{drive.drive_id} [{drive.source}]: {len(drive)} rows, {drive.duration_s:.2f} s "
            f"at 4 Hz{src}, GPS {'yes' if drive.has_gps else 'no'}, {frames}")


__all__ = ["FORMATS", "detect_format", "load_drive", "load_drives", "load_dataset",
           "load_drive_folders",
           "summarize_drive"]
