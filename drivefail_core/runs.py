"""The run store: ``<data root>/runs/<run_id>/`` — write atomically, read + validate, list.

A run folder holds ``run.json`` (what was run), ``frames/`` (one row per evaluated frame: a
Parquet dataset of ``part-<shard>-<k>.parquet`` files, whole drives per file, with column
statistics; runs written before it have one ``frames.parquet``, which still opens) and
``metrics.json``, plus ``media/`` and ``models/`` as the run needs. :func:`compute_metrics`
is the only place ``metrics.json`` is computed, so a run's metrics can always be reproduced from
its frames with the public API (see docs/run-store.md).

Writers build the whole run in a hidden temp folder beside the target and swap it into place in
one step; a writer killed at any point leaves the previous version (or nothing) — never half a run.
"""
from __future__ import annotations

import json
import math
import os
import re
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from functools import cached_property
from pathlib import Path

import numpy as np
import pandas as pd

from . import atomic, column_cache
from .atomic import OLD_PREFIX, TMP_PREFIX  # noqa: F401 - part of the run store's layout
from .sources._io import read_json, readable
from .errors import DrivefailError, BadDataError, IncompleteError, NotFoundError
from .constants import (FPS, FRAME_PART_ROWS, FRAME_ROW_GROUP_ROWS, HORIZON, METRICS_HORIZONS_S,
                        PAPER_THRESHOLDS, Threshold)
from .metrics import (
    Ranking, failure_flags, handover_table, horizon_flags, mae, safety_gain, warning_metrics,
)

RUN_JSON, FRAMES, METRICS = "run.json", "frames.parquet", "metrics.json"
FRAMES_DIR = "frames"  # the partitioned frames dataset; FRAMES is the single file of older runs
NOTES_DIR = "notes"    # the analysts' notes (triage): a rewrite of the run carries them over
# Budgets of metrics.json: 0, 5, …, 100 % (the gain table reads 10 … 40 %).
BUDGETS = tuple(round(0.05 * i, 2) for i in range(21))
FRAME_COLUMNS = ("drive_id", "frame", "t", "lat", "lon", "steer_deg", "steer_pred_deg",
                 "speed_kmh", "speed_pred_kmh")
# MC dropout needs a driving model with dropout: runs of imported predictions have no mc_score
OPTIONAL_COLUMNS = ("mc_score",)
FINITE_COLUMNS = ("t", "steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh", "mc_score")
_RUN_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")


def hazard_column(t_a: float, t_s: float) -> str:
    """Column name of the hazard head for threshold [t_a deg, t_s km/h]: ``hazard_ta5_ts2``."""
    return Threshold.of(t_a, t_s).column


# --- metrics.json ---------------------------------------------------------------------------------

def _json_list(values) -> list:
    """Floats for JSON: NaN/inf (undefined: no failures, or none left) become null."""
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, dtype=np.float64)]


def _json_float(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _json_tree(obj):
    """Nested dicts / lists of numbers for JSON: NaN/inf → null, numpy scalars → Python."""
    if isinstance(obj, dict):
        return {str(k): _json_tree(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_json_tree(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _json_float(obj)
    return obj


# Heads whose entry gets the event-level evidence (``onset_reduction``, ``events``,
# ``intervals``): the run's own heads. Grid heads only serve the app's sliders; a run with no
# head of these kinds gets the evidence for every head.
EVIDENCE_KINDS = ("paper",)


def compute_metrics(frames: pd.DataFrame, meta: dict) -> dict:
    """``metrics.json`` of a run from its ``frames.parquet`` table and its ``run.json`` dict.

    MAE (steering deg, speed km/h and m/s); for every hazard head in ``meta["hazard_heads"]``:
    failure rate, failure reduction over ``BUDGETS`` for every score the frames hold for it
    (``baselines.method_scores``: the learned head, the signals-only ablation and the "now"
    heads, MC dropout and its threshold-aware σ score, the ensemble, the input heuristics),
    regular-interval and random handover (their expectation = the budget) and the oracle; the
    safety gain of each score over regular interval; and the warning metrics of the head at each horizon in
    ``meta["metrics_horizons_s"]`` (default 1, 2, 3 s), labels ``horizon_flags(g, m=fps·s,
    segment=drive_id)``, decision at 0.5. Then the event-level evidence (``events.py``):
    ``onset_reduction``, ``events`` (episodes, fresh onsets, onset recall, false alarms per
    hour, F3, onset AUROC/AUPRC; alarms at the top-b budgets and at
    ``meta["alarm_thresholds"]`` when given) and ``intervals`` (95 % drive bootstrap,
    ``bootstrap.py``) for the heads of ``EVIDENCE_KINDS``; the settings in ``evidence``.
    NaN/inf → null.
    """
    heads = _check_heads(meta.get("hazard_heads"), RUN_JSON)
    _check_frames(frames, heads, FRAMES)
    table = MetricsTable(frames, meta)
    kinds = {h["kind"] for h in heads}
    evidence_kinds = set(EVIDENCE_KINDS) if kinds & set(EVIDENCE_KINDS) else kinds
    thresholds = [table.entry(head, evidence=head["kind"] in evidence_kinds) for head in heads]
    a, ap, s, sp = table.signals
    speed_mae_kmh = mae(s, sp)
    return {
        "n_frames": int(len(frames)),
        "n_drives": int(table.segment.max() + 1) if len(frames) else 0,
        "mae": {"steer_deg": _json_float(mae(a, ap)), "speed_kmh": _json_float(speed_mae_kmh),
                "speed_ms": _json_float(speed_mae_kmh / 3.6)},
        "budgets": list(BUDGETS),
        "thresholds": thresholds,
        "evidence": _json_tree({**table.evidence.config(), "methods": list(table.methods),
                                "kinds": sorted(evidence_kinds)}),
    }


def threshold_metrics(frames: pd.DataFrame, head: dict, meta: dict | None = None, *,
                      intervals: bool = True) -> dict:
    """One entry of ``metrics.json``'s ``thresholds`` for ``head`` (``column``, ``t_a``, ``t_s``,
    ``kind``) from any frames table — e.g. a selection of a run's drives — with the event
    evidence (``onset_reduction``, ``events``) and, with ``intervals``, its bootstrap intervals:
    exactly what :func:`compute_metrics` writes for that head. ``meta``: run.json (``fps``,
    ``alarm_thresholds``, ``metrics_horizons_s``)."""
    return MetricsTable(frames, meta or {}).entry(
        {"kind": "paper", **head}, evidence=True, intervals=intervals)


class MetricsTable:
    """What every threshold of one frames table shares: signals, the heuristics' history, the
    threshold-free scores (sorted once) and the event evidence's resamples; :meth:`entry` per
    threshold gives what :func:`compute_metrics` stores for it.

    A caller that keeps these for the same frames already (the app's per-run analysis) passes
    them, and the table uses them as they are: ``segment`` (one drive id or code per frame),
    ``history`` (``baselines.consecutive_segments`` and ``previous_errors``), ``shared``
    (``baselines.shared_scores`` as Rankings).
    """

    def __init__(self, frames: pd.DataFrame, meta: dict, *, segment=None, history=None,
                 shared: Mapping[str, Ranking] | None = None):
        from .baselines import consecutive_segments, previous_errors, shared_scores
        from .events import RunEvidence, Segments

        self.frames = frames
        self.fps = fps = int(meta.get("fps", FPS))
        self.horizons_s = meta.get("metrics_horizons_s", list(METRICS_HORIZONS_S))
        self.budgets = np.array(BUDGETS)
        self.signals = tuple(frames[c].to_numpy() for c in
                             ("steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh"))
        self.segment = (pd.factorize(frames["drive_id"])[0] if segment is None
                        else np.asarray(segment))
        if history is None:
            past = consecutive_segments(frames, fps)  # the heuristics' history: no gap in t
            history = (past, previous_errors(frames, past))
        self.past, self.errors = history
        if shared is None:
            shared = {k: Ranking(v, name=k) for k, v in
                      shared_scores(frames, fps=fps, segment=self.past).items()}
        self.shared = dict(shared)
        self.evidence = RunEvidence(Segments(self.segment, len(frames)), fps, self.shared,
                                    alarm_thresholds=meta.get("alarm_thresholds"),
                                    interval_budgets=BUDGETS)
        self.methods: dict = {}

    def entry(self, head: dict, *, evidence: bool, intervals: bool = True, flags=None,
              rankings: Mapping[str, Ranking] | None = None) -> dict:
        """``metrics.json``'s entry for ``head``. ``flags`` (its failures) and ``rankings``
        (``baselines.method_scores`` as Rankings, in that order) where the caller has them."""
        from .baselines import method_scores

        g = (failure_flags(*self.signals, head["t_a"], head["t_s"]) if flags is None
             else flags)
        if rankings is None:
            scores = method_scores(self.frames, head["column"], head["t_a"], head["t_s"],
                                   fps=self.fps, segment=self.past, errors=self.errors,
                                   shared=self.shared)
            rankings = {k: v if isinstance(v, Ranking) else Ranking(v, name=k)
                        for k, v in scores.items()}
        rank = rankings["learned"]
        self.methods.update(dict.fromkeys(rankings))
        table = handover_table(g, self.budgets, rankings)
        warning = {}
        for h in self.horizons_s:
            labels = horizon_flags(g, m=int(round(self.fps * h)), segment=self.segment)
            w = warning_metrics(rank.scores, labels, 0.5, ranking=rank)
            warning[f"{h:g}"] = {k: _json_float(v) for k, v in w.items()}
        entry = {
            "t_a": float(head["t_a"]), "t_s": float(head["t_s"]),
            "column": head["column"], "kind": head["kind"],
            "n_failures": int(g.sum()),
            "failure_rate": _json_float(g.mean()) if len(g) else None,
            "reduction": {m: _json_list(v) for m, v in table.items()},
            "safety_gain": {m: _json_list(safety_gain(table[m], table["regular_interval"]))
                            for m in rankings},
            "warning": warning,
        }
        if evidence:
            ev = self.evidence.threshold_entry(head["column"], g, rankings, self.budgets, table,
                                               intervals=intervals)
            entry["onset_reduction"] = {m: _json_list(v) for m, v in ev["onset_reduction"].items()}
            entry["events"] = _json_tree(ev["events"])
            if intervals:
                entry["intervals"] = _json_tree(ev["intervals"])
        return entry


# --- validation -----------------------------------------------------------------------------------

def _check_heads(heads, where) -> list[dict]:
    if not isinstance(heads, list) or not heads:
        raise BadDataError(f"{where}: expected 'hazard_heads', a non-empty list of "
                           '{"column", "t_a", "t_s"}', path=where)
    out = []
    for i, h in enumerate(heads):
        if not isinstance(h, dict) or not {"column", "t_a", "t_s"} <= set(h):
            raise BadDataError(f"{where}: hazard_heads[{i}] must have 'column', 't_a', 't_s', got {h!r}", path=where)
        try:
            t_a, t_s = float(h["t_a"]), float(h["t_s"])
        except (TypeError, ValueError):
            raise BadDataError(f"{where}: hazard_heads[{i}]: t_a/t_s must be numbers", path=where) from None
        if not (math.isfinite(t_a) and math.isfinite(t_s) and t_a >= 0 and t_s >= 0):
            raise BadDataError(f"{where}: hazard_heads[{i}]: t_a/t_s must be finite and ≥ 0", path=where)
        kind = h.get("kind") or ("paper" if (t_a, t_s) in PAPER_THRESHOLDS else "grid")
        out.append({**h, "t_a": t_a, "t_s": t_s, "kind": kind})
    cols = [h["column"] for h in out]
    if len(set(cols)) != len(cols):
        raise BadDataError(f"{where}: hazard_heads name a column twice: {cols}", path=where)
    return out


def _check_frames(frames: pd.DataFrame, heads: list[dict], where) -> None:
    if not isinstance(frames, pd.DataFrame):
        raise BadDataError(f"{where}: expected a pandas DataFrame, got {type(frames).__name__}", path=where)
    required = list(FRAME_COLUMNS) + [h["column"] for h in heads]
    missing = [c for c in required if c not in frames.columns]
    if missing:
        raise BadDataError(f"{where}: missing column(s) {', '.join(missing)}", path=where)
    if frames.columns.duplicated().any():
        raise BadDataError(f"{where}: duplicate column(s) "
                           f"{', '.join(frames.columns[frames.columns.duplicated()])}", path=where)
    if len(frames) == 0:
        raise BadDataError(f"{where}: no rows (expected one row per evaluated frame)", path=where)
    if frames["drive_id"].isna().any():
        raise BadDataError(f"{where}: column drive_id: empty at row {int(np.flatnonzero(frames['drive_id'].isna())[0])}", path=where)
    numeric = [c for c in FRAME_COLUMNS + OPTIONAL_COLUMNS if c != "drive_id" and
               c in frames.columns] + [h["column"] for h in heads]
    for c in numeric:
        if not pd.api.types.is_numeric_dtype(frames[c]) or pd.api.types.is_bool_dtype(frames[c]):
            raise BadDataError(f"{where}: column {c}: expected numbers, got {frames[c].dtype}", path=where)
    for c in (c for c in FINITE_COLUMNS if c in frames.columns):
        v = frames[c].to_numpy(dtype=np.float64)
        bad = ~np.isfinite(v)
        if bad.any():
            raise BadDataError(f"{where}: column {c}: expected finite numbers, got {v[bad][0]} "
                               f"at row {int(np.flatnonzero(bad)[0])}", path=where)
    for h in heads:
        v = frames[h["column"]].to_numpy(dtype=np.float64)
        bad = ~((v >= 0) & (v <= 1))
        if bad.any():
            raise BadDataError(f"{where}: column {h['column']}: expected probabilities in [0, 1], "
                               f"got {v[bad][0]} at row {int(np.flatnonzero(bad)[0])}", path=where)
    if "video" in frames.columns:
        has_video = frames["video"].notna().to_numpy() & (frames["video"].astype(str) != "").to_numpy()
        if has_video.any():
            if "video_frame" not in frames.columns:
                raise BadDataError(f"{where}: column video is set but column video_frame is missing", path=where)
            vf = pd.to_numeric(frames["video_frame"], errors="coerce").to_numpy(dtype=np.float64)
            bad = has_video & ~((vf >= 0) & (np.floor(vf) == vf))
            if bad.any():
                row = int(np.flatnonzero(bad)[0])
                raise BadDataError(f"{where}: column video_frame: expected a frame index ≥ 0 where "
                                   f"video is set, got {frames['video_frame'].iloc[row]!r} at row {row}", path=where)
            per_drive = frames.loc[has_video].groupby("drive_id", sort=False)["video"].nunique()
            if (per_drive > 1).any():
                raise BadDataError(f"{where}: column video: drive {per_drive.index[per_drive > 1][0]!r} "
                                   "names more than one video (expected one video per drive)", path=where)
    # Each drive is one contiguous block in time order: horizon windows rely on it.
    seg = pd.factorize(frames["drive_id"])[0]
    if len(seg) > 1:
        new_block = np.flatnonzero(seg[1:] != seg[:-1]) + 1
        starts = seg[np.concatenate(([0], new_block))]
        if len(np.unique(starts)) != len(starts):
            dup = pd.Series(starts).duplicated().to_numpy()
            row = int(np.concatenate(([0], new_block))[np.flatnonzero(dup)[0]])
            raise BadDataError(f"{where}: drive {frames['drive_id'].iloc[row]!r} is split: its rows "
                               f"must be contiguous (again at row {row})", path=where)
        t = frames["t"].to_numpy(dtype=np.float64)
        back = (np.diff(t) <= 0) & (seg[1:] == seg[:-1])
        if back.any():
            row = int(np.flatnonzero(back)[0]) + 1
            raise BadDataError(f"{where}: column t: expected strictly increasing time within drive "
                               f"{frames['drive_id'].iloc[row]!r}, got {t[row]} after {t[row - 1]} at row {row}", path=where)


def _check_run_id(run_id: str) -> str:
    if not isinstance(run_id, str) or not _RUN_ID.match(run_id):
        raise BadDataError(f"run id {run_id!r}: expected letters, digits, '.', '_' or '-' "
                           "(starting with a letter or digit, at most 128)")
    return run_id


# --- writing --------------------------------------------------------------------------------------

def _version() -> str:
    from . import __version__

    return __version__


def _dump_json(obj, path: Path) -> None:
    path.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def _run_meta(run_id: str, meta) -> dict:
    """run.json of a run being written: the writer's ``meta`` with the defaults filled in."""
    _check_run_id(run_id)
    if not isinstance(meta, dict):
        raise BadDataError(f"{RUN_JSON}: expected a dict of run settings, got {type(meta).__name__}", path=RUN_JSON)
    meta = {
        "run_id": run_id,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "drivefail_version": _version(),
        "source": "unknown", "splits": {}, "config": {},
        "fps": FPS, "horizon": HORIZON, "mc_passes": None,
        "metrics_horizons_s": list(METRICS_HORIZONS_S),
        **meta,
    }
    meta["run_id"] = run_id
    meta["hazard_heads"] = _check_heads(meta.get("hazard_heads"), RUN_JSON)
    return meta


def _check_media(media: dict | None, frames: pd.DataFrame) -> dict:
    media = dict(media or {})
    for rel, src in media.items():
        relp = Path(rel)
        if (relp.is_absolute() or ".." in relp.parts or relp.as_posix() in (RUN_JSON, FRAMES, METRICS)
                or relp.parts[:1] == (FRAMES_DIR,)):
            raise BadDataError(f"media: {rel!r} must be a path inside the run (like media/x.mp4)")
        if not Path(src).is_file():
            raise NotFoundError(f"media: source file {src} for {rel!r} not found")
    if "video" in frames.columns:
        named = set(frames["video"].dropna().astype(str)) - {""}
        missing = sorted(v for v in named if v not in {Path(r).as_posix() for r in media})
        if missing:
            raise BadDataError(f"{FRAMES}: column video names {missing[0]!r}, which is not in the "
                               f"run's media ({len(missing)} missing)", path=FRAMES)
    return media


def _copy_media(folder: Path, media: dict) -> None:
    for rel, src in media.items():
        dst = folder / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)


def write_frame_parts(folder, frames: pd.DataFrame, shard: int = 0) -> list[Path]:
    """Write ``frames`` as ``<folder>/frames/part-<shard>-<k>.parquet``: whole drives per file
    in the table's order, at most ``FRAME_PART_ROWS`` rows a file (a longer drive has a file of
    its own), row groups of ``FRAME_ROW_GROUP_ROWS`` with min/max statistics, so a reader of some
    drives or columns skips the rest. Files sort in row order (shard, then k)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(folder) / FRAMES_DIR
    out.mkdir(parents=True, exist_ok=True)
    frames = frames.reset_index(drop=True)
    table = pa.Table.from_pandas(frames, preserve_index=False)
    codes = pd.factorize(frames["drive_id"])[0]
    starts = np.concatenate(([0], np.flatnonzero(codes[1:] != codes[:-1]) + 1, [len(frames)]))
    cuts, first = [0], 0
    for lo, hi in zip(starts[:-1], starts[1:]):  # close a file before a drive that overfills it
        if hi - first > FRAME_PART_ROWS and lo > first:
            cuts.append(int(lo))
            first = int(lo)
    cuts.append(len(frames))
    paths = []
    for k, (lo, hi) in enumerate(zip(cuts[:-1], cuts[1:])):
        p = out / f"part-{int(shard):05d}-{k:05d}.parquet"
        pq.write_table(table.slice(lo, hi - lo), p, row_group_size=FRAME_ROW_GROUP_ROWS,
                       write_statistics=True)
        paths.append(p)
    return paths


def write_run(data_root, run_id: str, frames: pd.DataFrame, meta: dict,
              media: dict | None = None) -> Path:
    """Write run ``run_id`` under ``<data_root>/runs/``, replacing an existing one atomically
    (its analysts' ``notes/`` are carried over).

    ``frames``: the frames table (docs/design.md's columns + one column per hazard head);
    ``meta``: run.json (must have ``hazard_heads``; ``run_id``, ``created``,
    ``drivefail_version``, ``fps`` 4, ``horizon`` 8, ``metrics_horizons_s`` [1, 2, 3] are
    filled in when absent); ``media``: ``{relative path in the run: source file}`` to copy in
    (e.g. ``{"media/d1.mp4": Path(...)}``). Every ``video`` named in ``frames`` must be among
    them. Returns the run folder. :func:`write_run_sharded` is the same, written by many
    processes.
    """
    meta = _run_meta(run_id, meta)
    frames = frames.reset_index(drop=True)
    metrics = compute_metrics(frames, meta)  # validates frames too
    media = _check_media(media, frames)
    runs_dir = Path(data_root) / "runs"
    with atomic.staged_dir(runs_dir / run_id, keep=(NOTES_DIR,)) as tmp:
        _copy_media(tmp, media)
        write_frame_parts(tmp, frames)
        _dump_json(meta, tmp / RUN_JSON)
        _dump_json(metrics, tmp / METRICS)
    return runs_dir / run_id


def write_run_sharded(data_root, run_id: str, frames: pd.DataFrame, meta: dict | None,
                      media: dict | None, shards) -> Path:
    """:func:`write_run` by every process of a ``torch.distributed`` group at once: each passes
    the frames of its own drives (``shards.rank`` r's drives come after rank r−1's) and its
    media, and writes ``frames/part-<r>-*.parquet`` into one staging folder; rank 0 (whose
    ``meta`` counts, the others may pass None) then reads the whole dataset back, computes
    ``metrics.json`` and swaps the run in — one commit, as from one process. The folder must be
    on a file system every rank sees. ``shards``: a :class:`~.sharding.Shards`."""
    _check_run_id(run_id)
    final = Path(data_root) / "runs" / run_id
    frames = frames.reset_index(drop=True)

    def write_mine(tmp: Path) -> None:
        if len(frames):  # a rank may have no drive
            _copy_media(tmp, _check_media(media, frames))
            write_frame_parts(tmp, frames, shard=shards.rank)

    if shards.rank != 0:
        err = shards.run_all(write_mine, Path(shards.broadcast(None)))
        err = shards.run_all(lambda: None) or err  # rank 0 reads, computes and commits
        if err is not None:
            raise err
        return final

    def commit() -> None:
        # every rank writes first: none waits on a raise
        with atomic.staged_dir(final, keep=(NOTES_DIR,)) as tmp:
            err = shards.run_all(write_mine, Path(shards.broadcast(str(tmp))))
            if err is not None:
                raise err
            full_meta = _run_meta(run_id, meta)
            whole = read_frame_parts(tmp)
            _dump_json(full_meta, tmp / RUN_JSON)
            _dump_json(compute_metrics(whole, full_meta), tmp / METRICS)  # validates all frames
    err = shards.run_all(commit)
    if err is not None:
        raise err
    return final


# --- reading --------------------------------------------------------------------------------------

def _load_json(path: Path) -> dict:
    if not path.is_file():
        raise IncompleteError(f"{path}: missing (not a complete run)")
    return read_json(path)


def frame_files(run_path) -> list[Path]:
    """The frames files of a run folder, in row order: ``frames/part-*.parquet``, or the one
    ``frames.parquet`` of a run written before the partitioned layout."""
    run_path = Path(run_path)
    folder = run_path / FRAMES_DIR
    if folder.is_dir():
        parts = sorted(folder.glob("part-*.parquet"))
        if not parts:
            raise IncompleteError(f"{folder}: no part-*.parquet (not a complete run)")
        return parts
    if not (run_path / FRAMES).is_file():
        raise IncompleteError(f"{run_path / FRAMES_DIR}: missing (not a complete run)")
    return [run_path / FRAMES]


def read_frame_parts(run_path) -> pd.DataFrame:
    """All frames of a run folder (or of one being staged) as one table, in row order."""
    files = frame_files(run_path)
    with readable(files[0].parent):
        return _frames_dataset(files).to_table().to_pandas()


def _frames_dataset(files: list[Path], schema=None, dictionary=()):
    """One ``pyarrow.dataset`` over the files, in their order (the parts' schemas unified);
    the ``dictionary`` columns read dictionary-encoded."""
    import pyarrow as pa
    import pyarrow.dataset as pads
    import pyarrow.parquet as pq

    if schema is None:
        schema = pa.unify_schemas([pq.read_schema(p) for p in files])
    fmt = pads.ParquetFileFormat(read_options=pads.ParquetReadOptions(
        dictionary_columns=set(dictionary))) if dictionary else "parquet"
    return pads.dataset([str(p) for p in files], schema=schema, format=fmt)


def _numpy_of(col):
    """A ``pyarrow.ChunkedArray`` as NumPy; dictionary-encoded as a ``pd.Categorical`` of the
    files' own dictionaries, unified across row groups (no string per row)."""
    import pyarrow as pa

    if not pa.types.is_dictionary(col.type):
        return col.to_numpy()
    col = col.unify_dictionaries()
    cats = col.chunk(0).dictionary.to_pylist() if col.num_chunks else []
    codes = (np.concatenate([c.indices.to_numpy(zero_copy_only=False) for c in col.chunks])
             if col.num_chunks else np.zeros(0, np.int32))
    return pd.Categorical.from_codes(codes, categories=cats)


class Run:
    """One run folder, validated on open; ``frames`` loads lazily."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_dir():
            raise NotFoundError(f"{self.path}: run folder not found")
        self.meta = _load_json(self.path / RUN_JSON)
        self.hazard_heads = _check_heads(self.meta.get("hazard_heads"), self.path / RUN_JSON)
        # a run is its folder: a copy under a new name is that name (run.json keeps the original)
        self.run_id = self.path.name
        self.metrics = _load_json(self.path / METRICS)
        for key in ("mae", "budgets", "thresholds"):
            if key not in self.metrics:
                raise BadDataError(f"{self.path / METRICS}: missing key {key!r}")
        self._frames_schema()

    def _frames_schema(self) -> None:
        import pyarrow.parquet as pq

        self.frame_files = frame_files(self.path)
        schemas, n = [], 0
        for p in self.frame_files:
            with readable(p):
                meta = pq.read_metadata(p)
            names = set(meta.schema.names)
            missing = [c for c in FRAME_COLUMNS if c not in names]
            missing += [h["column"] for h in self.hazard_heads if h["column"] not in names]
            if missing:
                raise BadDataError(f"{p}: missing column(s) {', '.join(missing)}"
                                   + (" (named in run.json hazard_heads)" if any(
                                         c.startswith("hazard") for c in missing) else ""), path=p)
            schemas.append(meta.schema.to_arrow_schema())
            n += meta.num_rows
        try:
            import pyarrow as pa

            self.schema = pa.unify_schemas(schemas)
        except Exception as e:  # noqa: BLE001 - pyarrow raises several kinds
            raise BadDataError(f"{self.frames_path}: the parts' columns disagree ({e})",
                               path=self.frames_path) from None
        self.n_frames = n

    @property
    def frames_path(self) -> Path:
        """``frames/`` (the partitioned dataset), or ``frames.parquet`` of an older run."""
        return self.path / (FRAMES_DIR if (self.path / FRAMES_DIR).is_dir() else FRAMES)

    @property
    def columns(self) -> list[str]:
        """The frames' column names, from the files' footers (nothing read)."""
        return list(self.schema.names)

    @cached_property
    def dataset(self):
        """The frames as a ``pyarrow.dataset.Dataset`` (files in row order): read only the
        columns and drives a view needs (:meth:`read_columns`), or scan it with DuckDB."""
        with readable(self.frames_path):
            return _frames_dataset(self.frame_files, self.schema)

    @cached_property
    def _dictionary_dataset(self):
        """The dataset with every string column read dictionary-encoded (no string per row)."""
        import pyarrow as pa

        strings = [f.name for f in self.schema if pa.types.is_string(f.type)
                   or pa.types.is_large_string(f.type)]
        schema = self.schema
        for name in strings:
            schema = schema.set(schema.get_field_index(name),
                                pa.field(name, pa.dictionary(pa.int32(), pa.string())))
        with readable(self.frames_path):
            return _frames_dataset(self.frame_files, schema, dictionary=strings)

    def read_columns(self, columns, drive_ids=None, *, dictionary: bool = False):
        """A ``pyarrow.Table`` of ``columns`` for the frames of ``drive_ids`` (None: all), in
        row order. Only those columns are read, and row groups whose drive_id statistics rule
        them out are skipped. ``dictionary``: string columns come dictionary-encoded, as the
        files store them (a categorical in pandas)."""
        import pyarrow.dataset as pads

        columns = list(columns)
        unknown = [c for c in columns if c not in self.schema.names]
        if unknown:
            raise BadDataError(f"{self.frames_path}: no column(s) {', '.join(unknown)}",
                               path=self.frames_path, column=unknown[0])
        flt = None if drive_ids is None else pads.field("drive_id").isin(
            [str(d) for d in drive_ids])
        ds = self._dictionary_dataset if dictionary else self.dataset
        with readable(self.frames_path):
            return ds.to_table(columns=columns, filter=flt)

    def read_arrays(self, columns, *, dictionary: bool = False) -> dict:
        """``{column: values}`` of every frame, in row order: what :meth:`read_columns` gives,
        as NumPy (a string column read ``dictionary``-encoded: a ``pd.Categorical``). Float
        columns are copied file by file into their arrays, never held whole as Arrow too: at
        10M frames that halves the time and the memory of a read (0.6 against 1.3 s and 0.9
        against 1.5 GB for the app's eight columns)."""
        import pyarrow as pa

        columns = list(columns)
        fast = [c for c in columns
                if c in self.schema.names and pa.types.is_floating(self.schema.field(c).type)]
        rest = [c for c in columns if c not in fast]
        out = self._kept_arrays(fast)  # kept as raw files (keep_arrays): mapped, not decoded
        fast = [c for c in fast if c not in out]
        if rest:  # strings, integers, booleans: the whole table, then NumPy
            t = self.read_columns(rest, dictionary=dictionary)
            out.update({name: _numpy_of(t.column(name)) for name in rest})
        arrays = {c: np.empty(self.n_frames, self.schema.field(c).type.to_pandas_dtype())
                  for c in fast}
        at = 0
        with readable(self.frames_path):
            for frag in self.dataset.get_fragments() if fast else ():
                t = frag.to_table(columns=fast, schema=self.schema)
                for name in fast:
                    pos = at
                    for chunk in t.column(name).chunks:  # a null is NaN, as in to_numpy
                        arrays[name][pos:pos + len(chunk)] = chunk.to_numpy(zero_copy_only=False)
                        pos += len(chunk)
                at += t.num_rows
        if fast and at != self.n_frames:
            raise BadDataError(f"{self.frames_path}: {at} rows read where the files' footers "
                               f"say {self.n_frames}", path=self.frames_path)
        out.update(arrays)
        return {c: out[c] for c in columns}

    def _float_dtypes(self, columns) -> dict:
        return {c: self.schema.field(c).type.to_pandas_dtype() for c in columns}

    def _kept_arrays(self, columns) -> dict:
        """Float ``columns`` kept by :meth:`keep_arrays`, memory-mapped read-only."""
        if not columns or not (self.path / column_cache.CACHE_DIR).is_dir():
            return {}
        return column_cache.mapped(self.path, self._frames_key, columns,
                                   self._float_dtypes(columns), self.n_frames)

    def keep_arrays(self, arrays: dict) -> list[str]:
        """Keep float columns read whole (``{column: values in row order}``, as
        :meth:`read_arrays` gives them) as raw files in the run folder (``cache/columns/``,
        :mod:`.column_cache`): a later :meth:`read_arrays`, in any process, maps them instead of
        decoding Parquet. Columns that are not float columns of the run, or not one value per
        frame, are skipped. Returns the columns written (none in a read-only folder)."""
        wanted = {c: v for c, v in arrays.items() if self._fits(c, v)}
        return column_cache.keep(self.path, self._frames_key, wanted)

    def _fits(self, column: str, values) -> bool:
        """Whether ``values`` can stand for float column ``column``: one value per frame, of
        its type."""
        import pyarrow as pa

        return (column in self.schema.names and pa.types.is_floating(self.schema.field(column).type)
                and np.shape(values) == (self.n_frames,)
                and np.asarray(values).dtype == np.dtype(self._float_dtypes([column])[column]))

    def keep_sorted(self, column: str, sorted_values) -> bool:
        """Keep float column ``column``'s values in ascending order (a sort done once: a later
        ranking of it, in any process, maps them instead of sorting; ``metrics.Ranking``'s
        ``sorted_scores``). Returns whether it was written."""
        if not self._fits(column, sorted_values):
            return False
        return bool(column_cache.keep(self.path, self._frames_key, {column: sorted_values},
                                      kind="sorted"))

    def kept_sorted(self, column: str) -> np.ndarray | None:
        """Column ``column``'s values in ascending order as :meth:`keep_sorted` kept them,
        memory-mapped read-only; None when not kept (or not in order: a damaged file)."""
        if column not in self.schema.names or not (self.path / column_cache.CACHE_DIR).is_dir():
            return None
        got = column_cache.mapped(self.path, self._frames_key, [column],
                                  self._float_dtypes([column]), self.n_frames, kind="sorted")
        s = got.get(column)
        if s is None or (len(s) > 1 and bool(np.any(s[1:] < s[:-1]))):  # NaN last: no pair <
            return None
        return s

    def keep_derived(self, name: str, arrays: dict) -> bool:
        """Keep a named set of arrays made of these frames (``{array name: values}``: what a
        reader would otherwise make again each session, e.g. the app's map grid) in
        ``cache/columns/<key>/derived/<name>/``; :meth:`kept_derived` gives them back. Returns
        whether they were written."""
        return column_cache.keep_derived(self.path, self._frames_key, name, arrays)

    def kept_derived(self, name: str) -> dict | None:
        """The arrays :meth:`keep_derived` kept as ``name`` for these frames (large ones
        memory-mapped, read-only), or None. The caller checks they are what it expects."""
        if not (self.path / column_cache.CACHE_DIR).is_dir():
            return None
        return column_cache.mapped_derived(self.path, self._frames_key, name)

    @cached_property
    def _frames_key(self) -> str:
        return column_cache.frames_key(self.frames_path, self.n_frames)

    @cached_property
    def frames(self) -> pd.DataFrame:
        """Every column of every frame, in memory: small runs and the metrics only; the app
        reads columns through :meth:`read_columns`."""
        with readable(self.frames_path):
            return self.dataset.to_table().to_pandas()

    @property
    def drive_ids(self) -> list[str]:
        return list(pd.unique(self.read_columns(["drive_id"])["drive_id"].to_numpy()))

    def read_frames(self, drive_id, video_frames, size: tuple[int, int] | None = None) -> np.ndarray:
        """RGB uint8 frames (n, H, W, 3) of drive ``drive_id`` at the given ``video_frame``s.

        ``size`` = (width, height) resizes. The video is the drive's ``video`` column (a path
        inside the run); NotFoundError when the drive has no video,
        BadDataError when it cannot be decoded.
        """
        from .frames import read_video_frames

        if "video" not in self.schema.names:
            raise NotFoundError(f"{self.frames_path}: no column video — this run has no frames")
        videos = self.read_columns(["video"], [drive_id]).to_pandas()["video"].dropna()
        videos = videos[videos.astype(str) != ""]
        if videos.empty:
            raise NotFoundError(f"{self.frames_path}: drive {drive_id!r} has no video")
        video = self.path / str(videos.iloc[0])
        if not video.resolve().is_relative_to(self.path.resolve()):  # a run reads only its own media
            raise BadDataError(f"{self.frames_path}: drive {drive_id!r} names video "
                               f"{str(videos.iloc[0])!r}, which is outside the run folder",
                               path=self.frames_path, column="video")
        return read_video_frames(video, video_frames, size=size)

    def __repr__(self) -> str:
        return f"Run({self.run_id!r}, {self.path})"


def default_data_root(given=None) -> Path:
    """Where runs live: ``given``, else ``$DRIVEFAIL_DATA_ROOT``, else ``data/`` (the CLI's,
    the app's and ``drivefail_app.prepare``'s default)."""
    return Path(given or os.environ.get("DRIVEFAIL_DATA_ROOT") or "data")


def open_run(run_id_or_path, data_root=None) -> Run:
    """A run by id (under ``<data_root>/runs/``, default ``data/``) or by folder path."""
    s = str(run_id_or_path)
    if isinstance(run_id_or_path, Path) or "/" in s or os.sep in s:
        return Run(run_id_or_path)
    runs_dir = Path(data_root if data_root is not None else "data") / "runs"
    atomic.recover(runs_dir, s)
    if (runs_dir / s).is_dir():
        return Run(runs_dir / s)
    if Path(s).is_dir():
        return Run(s)
    known = [r.run_id for r in list_runs(runs_dir.parent)]
    raise NotFoundError(f"run {s!r} not found under {runs_dir}"
                        + (f" (runs: {', '.join(known)})" if known else " (no runs yet)"))


@dataclass
class RunInfo:
    """A line of ``drivefail runs``: what a run is, or why it cannot be opened."""

    run_id: str
    path: Path
    created: str | None = None
    source: str | None = None
    n_frames: int | None = None
    n_drives: int | None = None
    mae: dict | None = None
    failure_rates: dict | None = None  # "[5°, 2 km/h]" -> rate, paper heads first
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    def summary_line(self) -> str:
        if self.error:
            return f"{self.run_id}  BROKEN: {self.error}"
        parts = [self.run_id, (self.created or "?")[:16].replace("T", " "), f"source={self.source}",
                 f"{self.n_drives} drive{'' if self.n_drives == 1 else 's'}",
                 f"{self.n_frames:,} frame{'' if self.n_frames == 1 else 's'}"]
        m = self.mae or {}
        if m.get("steer_deg") is not None and m.get("speed_ms") is not None:
            parts.append(f"MAE {m['steer_deg']:.2f}° {m['speed_ms']:.2f} m/s")
        if self.failure_rates:
            parts.append("failures " + " ".join(f"{k} {v:.1%}" for k, v in
                                                list(self.failure_rates.items())[:3]))
        return "  ".join(parts)


def list_runs(data_root) -> list[RunInfo]:
    """Every run under ``<data_root>/runs/``, newest first; broken ones carry their error."""
    runs_dir = Path(data_root) / "runs"
    atomic.recover(runs_dir)
    if not runs_dir.is_dir():
        return []
    infos = []
    for p in runs_dir.iterdir():
        if p.name.startswith(".") or not p.is_dir():
            continue
        try:
            run = Run(p)
        except DrivefailError as e:
            infos.append(RunInfo(run_id=p.name, path=p, error=str(e)))
            continue
        heads = sorted(run.metrics.get("thresholds", []), key=lambda h: h.get("kind") != "paper")
        rates = {Threshold.of(h["t_a"], h["t_s"]).label: h["failure_rate"] for h in heads
                 if h.get("failure_rate") is not None}
        infos.append(RunInfo(run_id=run.run_id, path=p, created=run.meta.get("created"),
                             source=run.meta.get("source"), n_frames=run.n_frames,
                             n_drives=run.metrics.get("n_drives"), mae=run.metrics.get("mae"),
                             failure_rates=rates))
    infos.sort(key=lambda i: (i.created or "", i.run_id), reverse=True)
    return infos
