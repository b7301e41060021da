"""Evaluation on Dataset 3 (paper §IV-B): the driving model's predictions, its MC-dropout
uncertainty and the failure predictor's hazard probabilities, per frame, written as a run —
with the baselines a fair comparison needs: the signals-only failure predictor (camera
ablation), MC dropout per channel, and a deep ensemble's disagreement when one was trained.

Each frame is encoded once per model; the T MC-dropout passes reuse the driving model's encoder
features (dropout sits only in the FC layers and heads). Frames t < 4 of each drive have no
window (eq. 1 needs 4 past samples) and are not in the run. Alarm thresholds are chosen on the
validation part of Dataset 2 (the part the failure predictors did not train on), never on 3.

Under ``torchrun`` each process evaluates a contiguous block of Dataset 3's drives
(:class:`~.sharding.Shards`) and writes its frames partitions; rank 0 then commits the run
(``runs.write_run_sharded``). MC dropout draws from a seed per drive, so a drive's numbers do
not depend on which process evaluated it: the sharded run equals the single-process one.
"""
from __future__ import annotations

import math
import os
import tempfile
import zlib
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import pandas as pd
import torch

from .baselines import learned_scores
from .constants import FIRST_T, FPS, HORIZON, K, NOW_PREFIX, ONSET_PREFIX, SIGNALS_PREFIX, Threshold
from .drive import Drive
from .errors import DrivefailError
from .frames import load_frames
from .models import RCNetConfig
from .sharding import Shards
from .training import (Norm, Windows, load_checkpoint, model_from_checkpoint, predict,
                       read_history, save_checkpoint, split_drives)
from .training.stages import FAILURE_NAMES, ensemble_members

DEFAULT_MC_PASSES = 20
ALARM_FAR_PER_HOUR = (1.0, 5.0, 10.0)  # false alarms per hour the alarm thresholds are set at
PRIMARY_FAR_PER_HOUR = 5.0  # the one metrics.json applies (alarm_thresholds["heads"])


def _heads(config: RCNetConfig) -> tuple[list[dict], list[tuple[str, str, tuple]]]:
    """hazard_heads for run.json and where each column comes from: ("paper", i) / ("grid", (i, j)).

    Grid cells that coincide with a paper threshold are left out: the paper head has that column.
    """
    heads, sources = [], []
    for i, th in enumerate(map(Threshold._make, config.paper_thresholds)):
        heads.append({"column": th.column, "t_a": th.t_a_deg, "t_s": th.t_s_kmh, "kind": "paper"})
        sources.append((th.column, "paper", (i,)))
    taken = {h["column"] for h in heads}
    for i, ta in enumerate(config.grid_t_a):
        for j, ts in enumerate(config.grid_t_s):
            th = Threshold(ta, ts)
            if th.column in taken:
                continue
            heads.append({"column": th.column, "t_a": ta, "t_s": ts, "kind": "grid"})
            sources.append((th.column, "grid", (i, j)))
    return heads, sources


def _video_for(drive: Drive, tmp: Path) -> tuple[Path, np.ndarray]:
    """(video file for the run's media, video frame per signal row). Image-folder drives get an
    mp4 of their rows (4 fps) written into ``tmp``."""
    if drive.video_path is not None and "frame" in drive.signals.columns:
        return Path(drive.video_path), drive.signals["frame"].to_numpy(np.int64)
    out = tmp / f"{drive.drive_id}.mp4"
    writer = None
    try:
        for a in range(0, len(drive), 256):
            for img in drive.read_frames(np.arange(a, min(a + 256, len(drive)))):
                if writer is None:
                    h, w = img.shape[:2]
                    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (w, h))
                writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    finally:
        if writer is not None:
            writer.release()
    return out, np.arange(len(drive))


def drive_seed(drive_id: str) -> int:
    """The MC-dropout seed of a drive: the same in whichever process evaluates it."""
    return zlib.crc32(str(drive_id).encode("utf-8"))


def _slim(state: dict) -> dict:
    """A checkpoint without optimizer state: what the run keeps in models/."""
    return {k: v for k, v in state.items() if k not in ("optimizer", "acc", "rng")}


class _Models:
    """The trained models of a folder, and every per-frame score column they give for the rows
    ``start`` … n−1 of a drive (``start`` ≥ FIRST_T; each window looks only at rows before it)."""

    def __init__(self, folder: Path, mc_passes: int, device, predictions: dict | None = None):
        self.mc_passes, self.device = mc_passes, device
        # another driving model's predictions per drive (predictions.py) instead of driving.pt
        self.predictions = predictions
        self.failure = load_checkpoint(folder / "failure.pt", complete=True)
        signals = folder / f"{FAILURE_NAMES[False]}.pt"
        self.signals = load_checkpoint(signals, complete=True) if signals.is_file() else None
        if predictions is None:
            self.driving = load_checkpoint(folder / "driving.pt", complete=True)
            self.members = [load_checkpoint(p, complete=True) for p in ensemble_members(folder)]
        else:
            self.driving, self.members = None, []
        self.norm = Norm(**(self.driving or self.failure)["norm"])
        self.config = (self.driving or self.failure)["config"]
        self.crop = self.config["crop"]
        self.driving_model = None if self.driving is None else model_from_checkpoint(self.driving)
        self.member_models = [model_from_checkpoint(m) for m in self.members]
        self.fmodel = model_from_checkpoint(self.failure)
        self.smodel = model_from_checkpoint(self.signals) if self.signals else None
        self.heads, self.sources = _heads(self.fmodel.config)
        self.paper = [h for h in self.heads if h["kind"] == "paper"]

    @property
    def baseline_heads(self) -> list[dict]:
        """run.json ``baseline_heads``: the signals-only predictor's columns."""
        if self.smodel is None:
            return []
        return [{**h, "column": SIGNALS_PREFIX + h["column"], "kind": "signals_only"}
                for h in self.paper]

    @property
    def now_heads(self) -> list[dict]:
        """run.json ``now_heads``: the columns of the heads for a failure at t itself (horizon
        0), of the failure predictor (kind ``now``) and of the signals-only one."""
        out = []
        for model, prefix, signals in ((self.fmodel, "", ""),
                                       (self.smodel, SIGNALS_PREFIX, "signals_only_")):
            for on, head, kind in ((model is not None and model.config.now_heads, NOW_PREFIX,
                                    "now"),
                                   (model is not None and model.config.onset_heads,
                                    ONSET_PREFIX, "onset")):
                if on:
                    out += [{**h, "column": prefix + head + h["column"], "kind": signals + kind,
                             "horizon": 0} for h in self.paper]
        return out

    def _run(self, model, drive: Drive, frames, start: int, **kw) -> dict[str, np.ndarray]:
        w = Windows([drive], None, self.norm)
        lo = start - FIRST_T  # the window of row ``start`` begins FIRST_T rows earlier
        fr = None if frames is None or not model.config.camera else frames[lo:]
        return predict(model, fr, w.steer[0][lo:], w.speed[0][lo:], self.crop,
                       device=self.device, **kw)

    @property
    def needs_frames(self) -> bool:
        """Whether any model here reads the camera (an imported driving model's do not)."""
        return self.driving_model is not None or self.fmodel.config.camera

    def frames(self, drives: list[Drive], cache: Path, desc: str) -> list:
        """The drives' frame caches, or None per drive where no model reads them."""
        if not self.needs_frames:
            return [None] * len(drives)
        return load_frames(drives, self.config["resize"], cache, desc=desc)

    def _driving_columns(self, drive: Drive, frames, start: int) -> tuple[dict, dict | None]:
        """The driving model's columns, and its raw outputs (None for imported predictions)."""
        if self.predictions is not None:  # imported: no dropout, so no MC score
            return {c: v[start - FIRST_T:] for c, v in
                    self.predictions[drive.drive_id].items()}, None
        n = self.norm
        torch.manual_seed(drive_seed(drive.drive_id))  # MC dropout: whichever process runs it
        r = self._run(self.driving_model, drive, frames, start, mc_passes=self.mc_passes)
        steer, speed = r["steer"] * n.steer_std + n.steer_mean, r["speed"] * n.speed_std + n.speed_mean
        return {"steer_pred_deg": steer, "speed_pred_kmh": speed,
                "mc_score": r["mc_steer_std"] + r["mc_speed_std"],
                "mc_sigma_steer_deg": r["mc_steer_std"] * n.steer_std,
                "mc_sigma_speed_kmh": r["mc_speed_std"] * n.speed_std}, r

    def columns(self, drive: Drive, frames, start: int = FIRST_T) -> dict[str, np.ndarray]:
        cols, r = self._driving_columns(drive, frames, start)
        if self.member_models:  # deep ensemble: spread of the members' predictions
            outs = [r] + [self._run(m, drive, frames, start) for m in self.member_models]
            cols["ensemble_score"] = (np.std([o["steer"] for o in outs], axis=0)
                                      + np.std([o["speed"] for o in outs], axis=0))
        f = self._run(self.fmodel, drive, frames, start)
        for col, kind, ij in self.sources:
            cols[col] = f["paper_prob"][:, ij[0]] if kind == "paper" else \
                f["grid_prob"][:, ij[0], ij[1]]
        outputs = [("", f)]
        if self.smodel is not None:
            outputs.append((SIGNALS_PREFIX, self._run(self.smodel, drive, None, start)))
        for prefix, out in outputs:
            for i, h in enumerate(self.paper):
                if prefix:
                    cols[prefix + h["column"]] = out["paper_prob"][:, i]
                for key, head in (("now_prob", NOW_PREFIX), ("onset_prob", ONSET_PREFIX)):
                    if key in out:
                        cols[prefix + head + h["column"]] = out[key][:, i]
        return {k: np.asarray(v, np.float64) for k, v in cols.items()}


def _signal_columns(drive: Drive, start: int) -> dict:
    sig = drive.signals.iloc[start:]
    cols = {"drive_id": drive.drive_id, "frame": np.arange(start, len(drive)),
            "t": sig["t"].to_numpy(np.float64), "lat": sig["lat"].to_numpy(np.float64),
            "lon": sig["lon"].to_numpy(np.float64),
            "steer_deg": sig["steer_deg"].to_numpy(np.float64),
            "speed_kmh": sig["speed_kmh"].to_numpy(np.float64)}
    cols.update({c: sig[c].to_numpy() for c in sig.columns if c.startswith("scene_")})
    return cols


def _score_columns(models: _Models, val: pd.DataFrame) -> dict[str, np.ndarray]:
    """Every threshold-free score an alarm can be raised on, for the table ``val``."""
    from .baselines import shared_scores

    return shared_scores(val, fps=FPS)


def alarm_thresholds(models: _Models, val: pd.DataFrame,
                     fars=ALARM_FAR_PER_HOUR, primary: float = PRIMARY_FAR_PER_HOUR) -> dict:
    """run.json ``alarm_thresholds``, chosen on ``val`` (the validation part of Dataset 2):
    for every paper head and method, the lowest threshold with at most ``far`` false alarms per
    hour there (``events.alarm_threshold_for_far``); None = never alarm (even the top score
    alone gives too many). ``heads`` holds them at ``primary``, ``by_far`` at every rate."""
    from .baselines import mc_sigma_score
    from .events import alarm_threshold_for_far, failure_free_hours
    from .metrics import failure_flags

    segment = pd.factorize(val["drive_id"])[0]
    shared = _score_columns(models, val)
    by_far = {f"{far:g}": {} for far in fars}
    hours = {}
    for h in models.paper:
        col, t_a, t_s = h["column"], h["t_a"], h["t_s"]
        g = failure_flags(val["steer_deg"], val["steer_pred_deg"], val["speed_kmh"],
                          val["speed_pred_kmh"], t_a, t_s)
        scores = {**learned_scores(val, col), **shared}
        if "mc_sigma_steer_deg" in val.columns:
            scores["mc_sigma"] = mc_sigma_score(val["mc_sigma_steer_deg"],
                                                val["mc_sigma_speed_kmh"], t_a, t_s)
        hours[col] = failure_free_hours(g, FPS)
        for far in fars:
            chosen = {}
            for name, s in scores.items():
                # no failure-free driving there: no false-alarm rate, so no alarm is set
                v = alarm_threshold_for_far(s, g, segment, far, HORIZON, FPS) \
                    if not g.all() else math.nan
                chosen[name] = v if math.isfinite(v) else None
            by_far[f"{far:g}"][col] = chosen
    return {"far_per_hour": float(primary), "dataset": "2", "part": "validation",
            "failure_free_hours": hours, "heads": by_far[f"{primary:g}"], "by_far": by_far}


def _validation_table(models: _Models, drives: dict[str, Drive], splits: dict, folder: Path,
                      dataset: str = "2") -> pd.DataFrame | None:
    """The frames table of the validation part of Dataset ``dataset`` ("2": the rows the failure
    predictor held out; "1": the rows the driving model held out, which the failure predictor
    never saw either); None for models trained before there was one."""
    state = models.failure if dataset == "2" else (models.driving or {})
    rows = (state.get("validation") or {}).get("rows") or {}
    part = [d for d in split_drives(drives, splits, dataset) if d.drive_id in rows
            and rows[d.drive_id][1] > rows[d.drive_id][0]]
    if not part:
        return None
    frames = models.frames(part, folder / "cache", desc=f"frames (Dataset {dataset}, validation)")
    tables = []
    for d, fr in zip(part, frames):
        start = max(FIRST_T, rows[d.drive_id][0])
        tables.append(pd.DataFrame({**_signal_columns(d, start), **models.columns(d, fr, start)}))
    return pd.concat(tables, ignore_index=True)


def validation_table(drives: dict[str, Drive], splits: dict, models_dir, *,
                     mc_passes: int = DEFAULT_MC_PASSES, device: str | None = None) -> pd.DataFrame:
    """Every score column of a run, on the validation parts of Datasets 1 and 2 (what the models
    of ``models_dir`` never trained on): where choices are made, never on Dataset 3."""
    models_dir = Path(models_dir)
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    models = _Models(models_dir, mc_passes, device)
    parts = [_validation_table(models, drives, splits, models_dir, k) for k in ("1", "2")]
    return pd.concat([p for p in parts if p is not None], ignore_index=True)


def evaluate(drives: dict[str, Drive], splits: dict, models_dir, data_root, *, run_id: str,
             source: str, mc_passes: int = DEFAULT_MC_PASSES, device: str | None = None,
             config_extra: dict | None = None, progress: Callable[[str, float], None] | None = None,
             predictions: dict[str, dict] | None = None, shards: Shards | None = None) -> Path:
    """Evaluate the models of ``<models_dir>`` (``driving.pt``, ``failure.pt``, and
    ``failure-signals.pt`` and ``driving-e<k>.pt`` where trained) on Dataset 3; write run
    ``run_id`` under ``<data_root>/runs/`` and return its folder. ``predictions``: another
    driving model's per drive of Datasets 2 and 3 (``predictions.py``) in place of
    ``driving.pt``; the run then has no ``mc_score``. Drives without frames get no ``video``.

    ``shards``: this process's place in a torchrun launch (every rank calls ``evaluate`` with
    the same arguments; each evaluates and writes its block of drives, rank 0 commits)."""
    from .runs import write_run, write_run_sharded

    if mc_passes < 2:
        raise DrivefailError(f"--mc-passes {mc_passes}: MC dropout needs at least 2 passes")
    shards = shards or Shards()
    models_dir = Path(models_dir)
    if device is None:
        device = (f"cuda:{os.environ.get('LOCAL_RANK', '0')}" if shards.world > 1 else "cuda") \
            if torch.cuda.is_available() else "cpu"
    tell = progress or (lambda stage, f: None)
    models = _Models(models_dir, mc_passes, device, predictions)
    cfg = models.config
    set3 = split_drives(drives, splits, "3")
    set3 = set3[shards.block([len(d) for d in set3])]
    tell("frames of Dataset 3", 0.0)
    frames = models.frames(set3, models_dir / "cache", desc="frames (Dataset 3)")
    tables, media = [], {}
    with tempfile.TemporaryDirectory(prefix="drivefail-eval-") as tmp:
        tmp = Path(tmp)
        for i, (d, fr) in enumerate(zip(set3, frames)):
            tell(f"models on Dataset 3 ({mc_passes} MC passes)", 0.1 + 0.6 * i / len(set3))
            cols = {**_signal_columns(d, FIRST_T), **models.columns(d, fr)}
            if d.has_frames:  # without, the app shows the signals alone
                video, vframe = _video_for(d, tmp)
                rel = f"media/{d.drive_id}.mp4"
                media[rel] = video
                cols["video"] = rel
                cols["video_frame"] = vframe[FIRST_T:]
            tables.append(pd.DataFrame(cols))
        mine = pd.concat(tables, ignore_index=True) if tables else pd.DataFrame()
        if shards.rank != 0:  # rank 0 writes run.json and metrics.json
            tell("writing the run", 0.9)
            path = write_run_sharded(data_root, run_id, mine, None, media, shards)
            tell("done", 1.0)
            return path
        tell("alarm thresholds on Dataset 2 (validation part)", 0.7)
        val = _validation_table(models, drives, splits, models_dir)
        tell("writing the run", 0.9)
        history = read_history(models_dir)
        states = {"failure.pt": models.failure}
        if models.driving is not None:
            states["driving.pt"] = models.driving
        if models.signals is not None:
            states[f"{FAILURE_NAMES[False]}.pt"] = models.signals
        for name, st in states.items():
            save_checkpoint(tmp / name, _slim(st))
            media[f"models/{name}"] = tmp / name
        fcfg = models.fmodel.config
        meta = {"source": source, "splits": {k: list(v) for k, v in splits.items()},
                "config": {"preset": cfg["name"],
                           "driving": cfg if models.driving is not None else None,
                           "driving_model": "own" if predictions is None else "imported",
                           "failure": models.failure["config"],
                           # what the failure predictor reads: the camera or the signals alone
                           "failure_inputs": "camera" if fcfg.camera else "signals",
                           "k": K, "evaluated_from_row": FIRST_T, "device": str(device),
                           "dataset2_labels": models.failure.get("labels", {}),
                           "validation": {"driving": (models.driving or {}).get("validation"),
                                          "failure": models.failure.get("validation")},
                           "ensemble_members": 1 + len(models.members),
                           **(config_extra or {})},
                "fps": FPS, "horizon": HORIZON,
                "mc_passes": int(mc_passes) if predictions is None else 0,
                "hazard_heads": models.heads, "baseline_heads": models.baseline_heads,
                "now_heads": models.now_heads,
                "history": history,
                "grid": {"t_a": list(fcfg.grid_t_a), "t_s": list(fcfg.grid_t_s)}}
        if val is not None:
            meta["alarm_thresholds"] = alarm_thresholds(models, val)
        if shards.world > 1:
            meta["config"]["device"] = str(torch.device(device).type)  # the same on every rank
            path = write_run_sharded(data_root, run_id, mine, meta, media, shards)
        else:
            path = write_run(data_root, run_id, mine, meta, media)
    tell("done", 1.0)
    return path


# --- the figures of a run, and their spread over seeds ---------------------------------------------

SUMMARY_BUDGETS = (0.10, 0.25, 0.40)


def run_summary(run, budgets=SUMMARY_BUDGETS) -> dict:
    """A run's headline figures from its ``frames.parquet`` with the public API: MAE, and per
    paper threshold the failure rate and the share of failures (``reduction``) and of fresh
    onsets (``onset_reduction``) removed at ``budgets`` by the learned predictor, the
    signals-only one, MC dropout, the ensemble (where the run has them) and the steering rate."""
    from .baselines import consecutive_segments, steer_rate
    from .events import onset_reduction
    from .metrics import failure_flags, failure_reduction, mae

    f = run.frames
    a, ap = f["steer_deg"].to_numpy(), f["steer_pred_deg"].to_numpy()
    s, sp = f["speed_kmh"].to_numpy(), f["speed_pred_kmh"].to_numpy()
    segment = pd.factorize(f["drive_id"])[0]
    shared = {"mc_dropout": f["mc_score"].to_numpy(),
              "steer_rate": steer_rate(a, consecutive_segments(f))}
    if "ensemble_score" in f.columns:
        shared["ensemble"] = f["ensemble_score"].to_numpy()
    keys = [f"{b:g}" for b in budgets]
    out = {"run_id": run.run_id, "mae": {"steer_deg": mae(a, ap), "speed_kmh": mae(s, sp)},
           "thresholds": []}
    for h in (h for h in run.hazard_heads if h["kind"] == "paper"):
        g = failure_flags(a, ap, s, sp, h["t_a"], h["t_s"])
        scores = {**learned_scores(f, h["column"]), **shared}
        out["thresholds"].append({
            "t_a": h["t_a"], "t_s": h["t_s"], "column": h["column"], "failure_rate": g.mean(),
            "reduction": {m: dict(zip(keys, map(float, failure_reduction(v, g, list(budgets)))))
                          for m, v in scores.items()},
            "onset_reduction": {m: dict(zip(keys, map(float, onset_reduction(
                v, g, list(budgets), segment)))) for m, v in scores.items()}})
    return out


def seed_summary(runs) -> dict:
    """Mean, std (n − 1), min and max over runs (one per seed) of :func:`run_summary`'s figures,
    and each run's own; ``runs``: run folders or ``Run`` objects."""
    from .runs import open_run

    each = [run_summary(r if hasattr(r, "frames") else open_run(r)) for r in runs]

    def spread(values):  # over the seeds where it is defined (a threshold may have no failure)
        v = np.asarray(values, np.float64)
        v = v[np.isfinite(v)]
        if not len(v):
            return {"mean": None, "std": None, "min": None, "max": None}
        return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                "min": float(v.min()), "max": float(v.max())}

    first = each[0]
    thresholds = []
    for i, th in enumerate(first["thresholds"]):
        entry = {k: th[k] for k in ("t_a", "t_s", "column")}
        entry["failure_rate"] = spread([e["thresholds"][i]["failure_rate"] for e in each])
        for key in ("reduction", "onset_reduction"):
            entry[key] = {m: {b: spread([e["thresholds"][i][key][m][b] for e in each])
                              for b in by_budget} for m, by_budget in th[key].items()
                          if all(m in e["thresholds"][i][key] for e in each)}
        thresholds.append(entry)
    return _json_safe({"n_seeds": len(each), "runs": [e["run_id"] for e in each],
                       "mae": {k: spread([e["mae"][k] for e in each]) for k in first["mae"]},
                       "thresholds": thresholds, "per_run": each})


def _json_safe(obj):
    """NaN and infinities → None, numpy scalars → floats (strict JSON)."""
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj
