"""Failure episodes to triage, and the analyst's tags and notes on them.

:func:`episode_table` lists every failure episode of a threshold — drive, start, duration, worst
errors, the predictor's warning lead time (or "missed"), conditions, hotspot cell, likely cause.
:func:`episode_list` is its few columns a list is filtered and counted by, for every episode; an
:func:`episode_table` of chosen ``episodes`` then makes just those rows whole (a page shows a few
thousand of a big run's hundreds of thousands).

Notes are kept in the run folder, one JSON file per episode under ``notes/`` (schema in
``docs/run-store.md``), each written atomically (:mod:`.atomic`). A change is a read-merge-write
under an exclusive file lock (``notes/.lock``), and tags are added or removed one by one, so two
sessions tagging the same episode keep both tags; notes written at the same moment keep the
last. Files whose names start with ``.`` are never notes.
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from .atomic import locked, write_json
from .runs import NOTES_DIR
from .constants import FPS, HORIZON
from .errors import BadDataError, DrivefailError
from .causes import EncodedConditions, LikelyCauses, unique_codes
from .failures import FailureFrames

__all__ = ["episode_table", "episode_list", "episode_warnings", "parse_episode_key", "with_warnings", "with_causes", "episode_key", "read_notes", "update_note", "notes_table",
           "notes_json", "NOTES_DIR", "NOTE_SCHEMA", "EPISODE_COLUMNS"]

NOTE_SCHEMA = 1
MAX_TAG_CHARS = 40
MAX_TAGS = 20
MAX_NOTE_CHARS = 4000
CONDITION_ATTRS = ("scene_hazard", "scene_weather", "scene_light", "scene_road")

EPISODE_COLUMNS = (
    "key", "drive_id", "row", "frame", "start_s", "duration_s", "frames",
    "worst_steer_err_deg", "worst_speed_err_kmh", "warned", "lead_s", "conditions", "cell",
    "cause")
# what a list of episodes is filtered and counted by (drive, duration, warned): cheap for all
LIST_COLUMNS = ("drive_id", "row", "frame", "duration_s", "frames", "warned", "lead_s")


def episode_key(drive_id: str, frame: int) -> str:
    """An episode's id in notes and links: ``<drive id>@<frame of its first failing frame>``."""
    return f"{drive_id}@{int(frame)}"


def parse_episode_key(key: str) -> tuple[str, int] | None:
    """(drive id, frame) of an :func:`episode_key`; None when ``key`` is not one."""
    drive_id, at, frame = str(key).rpartition("@")
    if not at or not drive_id or not frame.isdigit():
        return None
    return drive_id, int(frame)


def episode_keys(drive_ids, frames) -> np.ndarray:
    """:func:`episode_key` of many episodes at once (Arrow's string kernels, no Python loop)."""
    if not len(drive_ids):
        return np.zeros(0, dtype=object)
    return _arrow_keys(drive_ids, frames).to_numpy(zero_copy_only=False).astype(object)


def _arrow_keys(drive_ids, frames):
    import pyarrow as pa
    import pyarrow.compute as pc

    d = drive_ids if isinstance(drive_ids, (pa.Array, pa.ChunkedArray)) else pa.array(
        np.asarray(drive_ids, dtype=object), type=pa.string())
    fr = pc.cast(pa.array(np.asarray(frames, dtype=np.int64)), pa.string())
    return pc.binary_join_element_wise(d, fr, "@")


_TEXT_DTYPE = pd.Series(["a"]).dtype  # pandas' own text column: "str" (pandas 3) or object


def _text_column(texts):
    """An Arrow string array as the column pandas makes of text (no Python string per row)."""
    if _TEXT_DTYPE == object:
        return texts.to_numpy(zero_copy_only=False).astype(object)
    return pd.array(texts, dtype=_TEXT_DTYPE)


def _gathered(values, codes):
    """``values[codes]`` (a few distinct texts, a code per row) as Arrow strings."""
    import pyarrow as pa
    import pyarrow.compute as pc

    return pc.take(pa.array([str(v) for v in values], type=pa.string()),
                   pa.array(np.asarray(codes, dtype=np.int64)))


def _categorical(values, codes, *, distinct: bool = False) -> pd.Categorical:
    """``values[codes]`` (texts, a code per row) as a categorical column: a code per row, no
    text per row (a million episodes: a gather of integers). Its categories are the distinct
    texts, sorted, whatever order ``values`` came in — or ``values`` as they are when the
    caller knows them ``distinct`` (a run's road cells: ~100,000 names, not sorted again)."""
    texts = np.asarray([str(v) for v in values], dtype=object)
    codes = np.asarray(codes, dtype=np.int64)
    if not distinct:
        texts, inverse = np.unique(texts, return_inverse=True)
        codes = inverse.reshape(-1)[codes]
    return pd.Categorical.from_codes(codes, categories=pd.Index(texts, dtype=_TEXT_DTYPE))


def episode_warnings(ff: FailureFrames, lead_frames: int = HORIZON,
                     episodes=None) -> tuple[np.ndarray, np.ndarray]:
    """Per failure episode of ``ff`` (or those of ``episodes``, their numbers): (warned, lead_s)
    — an alarm on one of the ``lead_frames`` frames before its first frame (same drive), and the
    time from the earliest such alarm to the start (NaN: missed)."""
    start, n = (ff.start if episodes is None else ff.start[episodes]), ff.n
    lo = np.maximum(start - int(lead_frames), ff.seg.start[start]) if len(start) else start
    # the first alarm at or after each window's start (n: none): a binary search in the alarms
    alarm_rows = ff.alarm_rows
    j = np.searchsorted(alarm_rows, lo, side="left")
    first = np.append(alarm_rows, n)[j]
    warned = first < start
    return warned, np.where(warned, (start - first) / FPS, np.nan)


def with_warnings(table: pd.DataFrame, ff: FailureFrames) -> pd.DataFrame:
    """``table`` (an :func:`episode_table` of ``ff``'s threshold, at any budget) with the
    warnings of ``ff``'s alarms: what a budget move changes, without remaking the rest."""
    lead_frames = int(table.attrs.get("lead_frames", HORIZON))
    if len(table) != len(ff.start) or not np.array_equal(table["row"].to_numpy(), ff.start):
        raise DrivefailError("with_warnings: the table is not of these failure episodes")
    warned, lead_s = episode_warnings(ff, lead_frames)
    out = table.copy()
    out["warned"], out["lead_s"] = warned, lead_s
    out.attrs.update(table.attrs, n_warned=int(warned.sum()), budget=ff.budget, column=ff.column)
    return out


def _combinations(codes: list[np.ndarray], sizes: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The distinct combinations of per-row codes (attributes × rows) and each row's index into
    them: ``np.unique(np.stack(codes), axis=1, return_inverse=True)``, by one integer key per
    row (a sort of integers, not of columns) when the combinations fit in one."""
    stacked = np.stack(codes).astype(np.int64)
    radix = [max(int(n), 1) + 1 for n in sizes]  # + 1: a missing value's code −1
    if math.prod(radix) >= 2**62:
        combos, inverse = np.unique(stacked, axis=1, return_inverse=True)
        return combos, inverse.reshape(-1)
    key = np.zeros(stacked.shape[1], dtype=np.int64)
    for row, r in zip(stacked, radix):
        key = key * r + (row + 1)
    uniq, first, inverse = unique_codes(key, math.prod(radix))
    return stacked[:, first], inverse.reshape(-1)


def _cause_column(causes, n: int) -> pd.Categorical:
    """The ``cause`` column of ``n`` episodes (see :func:`episode_table`)."""
    if isinstance(causes, LikelyCauses):  # a text per distinct answer, a code per episode
        return _categorical([_cause_text(c) for c in causes.distinct], causes.codes)
    if causes:  # a tuple per episode, one per (attribute, value) repeated: a text per tuple
        distinct = list(dict.fromkeys(causes))
        at = {c: i for i, c in enumerate(distinct)}
        return _categorical([_cause_text(c) for c in distinct],
                            np.fromiter((at[c] for c in causes), dtype=np.int64, count=len(causes)))
    return _categorical([""], np.zeros(n, dtype=np.int64))


def with_causes(table: pd.DataFrame, causes) -> pd.DataFrame:
    """``table`` (an :func:`episode_table`) with its ``cause`` column made from ``causes`` (as
    :func:`episode_table` takes them), so that they can be worked out beside the rest."""
    out = table.copy()
    out["cause"] = _cause_column(causes, len(out))
    return out


def _cause_text(cause) -> str:
    return "" if not cause[0] else f"{cause[0]} = {cause[1]}"


def episode_list(ff: FailureFrames, lead_frames: int = HORIZON) -> pd.DataFrame:
    """Every failure episode of ``ff`` with :data:`LIST_COLUMNS` only: :func:`episode_table`'s
    values, without its keys, worst errors, conditions, cells and causes (at 10M frames ~50
    against ~160 ms, and no causes). The index numbers the episodes, as ``episodes`` of
    :func:`episode_table` takes them."""
    return _episode_frame(_episode_base(ff, lead_frames, None), LIST_COLUMNS, ff, lead_frames,
                          None)


def _episode_base(ff: FailureFrames, lead_frames: int, episodes) -> dict:
    start = ff.start if episodes is None else ff.start[episodes]
    stop = ff.stop if episodes is None else ff.stop[episodes]
    f = ff.frames
    warned, lead_s = episode_warnings(ff, lead_frames, episodes)
    frame = (f["frame"].to_numpy()[start] if "frame" in f.columns else start - ff.seg.start[start])
    drive_names, drive_codes = ff.drive_codes(start)
    return {"start": start, "stop": stop, "drive_names": drive_names, "drive_codes": drive_codes,
            "drive_id": _categorical(drive_names, drive_codes), "row": start,
            "frame": np.asarray(frame).astype(np.int64), "duration_s": (stop - start) / FPS,
            "frames": stop - start, "warned": warned, "lead_s": lead_s}


def _episode_frame(cols: dict, names, ff: FailureFrames, lead_frames: int, episodes) -> pd.DataFrame:
    table = pd.DataFrame({c: cols[c] for c in names}, columns=list(names),
                         index=None if episodes is None else np.asarray(episodes, dtype=np.int64))
    table.attrs.update(n_episodes=len(table), n_warned=int(cols["warned"].sum()), budget=ff.budget,
                       column=ff.column, lead_frames=int(lead_frames))
    return table


def episode_table(ff: FailureFrames, conditions: pd.DataFrame | None = None, cells=None,
                  causes=None, lead_frames: int = HORIZON, episodes=None) -> pd.DataFrame:
    """One row per failure episode (columns :data:`EPISODE_COLUMNS`), in drive and time order.

    ``warned``: an alarm on one of the ``lead_frames`` frames before the episode's first frame
    (same drive); ``lead_s``: from the earliest such alarm to the start (NaN: missed).
    ``conditions``: the start frame's values of :data:`CONDITION_ATTRS` (where the run has them;
    :func:`~.causes.condition_columns`' table or its :class:`~.causes.EncodedConditions`);
    ``cell``: its hotspot cell (a :class:`~.hotspots.CellIndex`); ``cause``: per episode the
    ``(attribute, value, lift)`` of :func:`~.causes.likely_cause` at its start, or
    :func:`~.causes.likely_causes`' codes of them. ``episodes``: only these (numbers in drive
    and time order, ascending, the index of :func:`episode_list`; ``causes`` then of them), the
    rows of the whole table at that index, made for them alone."""
    if episodes is not None:
        episodes = np.asarray(episodes, dtype=np.int64)
    cols = _episode_base(ff, lead_frames, episodes)
    f, start, stop = ff.frames, cols["start"], cols["stop"]
    # everything below reads the episodes' rows only, never a pass over all frames
    t = f["t"].to_numpy(np.float64)[start] if "t" in f.columns else start / FPS
    worst_a = worst_s = np.zeros(0)
    if len(start):  # the failing rows are the episodes' rows, back to back, in order
        at = np.concatenate(([0], np.cumsum(stop - start)[:-1]))
        failing = (ff.failing_rows if episodes is None else
                   np.repeat(start - at, stop - start) + np.arange(int((stop - start).sum())))
        worst_a = np.maximum.reduceat(ff.steer_err_deg[failing], at)
        worst_s = np.maximum.reduceat(ff.speed_err_kmh[failing], at)
    no_text = np.zeros(len(start), dtype=np.int64)
    cond_text = _categorical([""], no_text)
    if conditions is not None:
        encoded = isinstance(conditions, EncodedConditions)
        names = conditions.attributes if encoded else list(conditions.columns)
        attrs = [a for a in CONDITION_ATTRS if a in names]
        if attrs and len(start):
            # the text is made once per combination of values, not once per episode
            values, codes = [], []
            for a in attrs:
                if encoded:
                    values.append(conditions.values[a])
                    codes.append(conditions.codes[a][start])
                else:
                    c, v = pd.factorize(conditions[a].to_numpy(dtype=object)[start])
                    values.append(np.asarray(v, dtype=object))
                    codes.append(c)
            combos, inverse = _combinations(codes, [len(v) for v in values])
            texts = [", ".join(f"{a.removeprefix('scene_')} {v[j]}" for a, v, j in
                               zip(attrs, values, combo) if str(v[j]) not in ("", "none", "nan"))
                     for combo in combos.T]
            cond_text = _categorical(texts, inverse.reshape(-1))
    if cells is not None and len(cells.ids) and episodes is not None:
        # a few rows: their own cells' names, not all of a run's (~100,000 at 10M)
        used, inverse = np.unique(cells.codes[start], return_inverse=True)
        cell = _categorical([cells.ids[c] if c >= 0 else "" for c in used], inverse.reshape(-1))
    elif cells is not None and len(cells.ids):
        code = cells.codes[start]
        cell = _categorical(list(cells.ids) + [""], np.where(code < 0, len(cells.ids), code),
                            distinct=True)
    else:
        cell = _categorical([""], no_text)
    # text columns with a few distinct values are categorical (codes); the key is one per episode
    cols.update(key=_text_column(_arrow_keys(_gathered(cols["drive_names"], cols["drive_codes"]),
                                             cols["frame"])),
                start_s=t, worst_steer_err_deg=worst_a, worst_speed_err_kmh=worst_s,
                conditions=cond_text, cell=cell, cause=_cause_column(causes, len(start)))
    return _episode_frame(cols, EPISODE_COLUMNS, ff, lead_frames, episodes)


# --- notes -----------------------------------------------------------------------------------------

def _notes_dir(run_path) -> Path:
    return Path(run_path) / NOTES_DIR


def _note_file(run_path, key: str) -> Path:
    return _notes_dir(run_path) / (hashlib.sha1(key.encode()).hexdigest()[:20] + ".json")


def _check_note(obj, path) -> dict:
    if (not isinstance(obj, dict) or obj.get("schema") != NOTE_SCHEMA
            or not isinstance(obj.get("key"), str) or not isinstance(obj.get("tags"), list)
            or not isinstance(obj.get("note"), str)):
        raise BadDataError(f"{path}: not a drivefail note (expected schema {NOTE_SCHEMA} with "
                           "key, tags, note)", path=path)
    return obj


def read_notes(run_path) -> dict[str, dict]:
    """Every note of the run, by episode key (an unreadable note file raises BadDataError
    naming it)."""
    folder = _notes_dir(run_path)
    out = {}
    if not folder.is_dir():
        return out
    for p in sorted(folder.glob("*.json")):
        if p.name.startswith("."):
            continue
        try:
            obj = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise BadDataError(f"{p}: unreadable note ({e})", path=p) from None
        note = _check_note(obj, p)
        out[note["key"]] = note
    return out


def _clean_tag(tag) -> str:
    t = " ".join(str(tag).split())
    if not t or len(t) > MAX_TAG_CHARS:
        raise DrivefailError(f"tag {str(tag)[:50]!r}: expected 1 to {MAX_TAG_CHARS} characters")
    return t


def update_note(run_path, key: str, *, drive_id: str, frame: int, threshold=None,
                add_tags=(), remove_tags=(), note: str | None = None) -> dict:
    """Change one episode's note under the lock: add and remove tags, replace the text when
    ``note`` is given. Returns the note as saved. A note with no tags and no text is removed."""
    if not isinstance(key, str) or key != episode_key(drive_id, frame):
        raise DrivefailError(f"note key {key!r}: expected {episode_key(drive_id, frame)!r}")
    add = [_clean_tag(t) for t in add_tags]
    remove = {_clean_tag(t) for t in remove_tags}
    if note is not None and len(note) > MAX_NOTE_CHARS:
        raise DrivefailError(f"note: at most {MAX_NOTE_CHARS} characters, got {len(note)}")
    path = _note_file(run_path, key)
    with locked(path.parent):
        current = None
        if path.exists():
            current = _check_note(json.loads(path.read_text(encoding="utf-8")), path)
        tags = list(current["tags"]) if current else []
        tags = [t for t in tags if t not in remove] + [t for t in add if t not in tags and t not in remove]
        if len(tags) > MAX_TAGS:
            raise DrivefailError(f"episode {key}: at most {MAX_TAGS} tags")
        text = (current["note"] if current else "") if note is None else note
        saved = {"schema": NOTE_SCHEMA, "key": key, "drive_id": str(drive_id), "frame": int(frame),
                 "threshold": ([float(v) for v in threshold] if threshold is not None
                               else current.get("threshold") if current else None),
                 "tags": tags, "note": text,
                 "created": current.get("created") if current else _now(), "updated": _now()}
        if not tags and not text.strip():
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
        else:
            write_json(path, saved)
    return saved


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


NOTE_FIELDS = ("key", "drive_id", "frame", "threshold", "tags", "note", "created", "updated")


def notes_table(notes: dict[str, dict]) -> pd.DataFrame:
    """The notes as a table (``tags`` joined with "; ", ``threshold`` as "t_a/t_s")."""
    rows = []
    for n in notes.values():
        th = n.get("threshold")
        rows.append({"key": n["key"], "drive_id": n.get("drive_id", ""), "frame": n.get("frame"),
                     "threshold": "" if not th else f"{th[0]:g}/{th[1]:g}",
                     "tags": "; ".join(n["tags"]), "note": n["note"],
                     "created": n.get("created", ""), "updated": n.get("updated", "")})
    return pd.DataFrame(rows, columns=list(NOTE_FIELDS))


def notes_json(notes: dict[str, dict]) -> bytes:
    """``{"schema": 1, "notes": [note, …]}`` in key order (the files' own contents)."""
    return json.dumps({"schema": NOTE_SCHEMA, "notes": [notes[k] for k in sorted(notes)]},
                      ensure_ascii=False, indent=2).encode("utf-8")
