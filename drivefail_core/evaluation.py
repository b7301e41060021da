"""Evaluation on Dataset 3 (paper §IV-B): the driving model's predictions, its MC-dropout
uncertainty and the failure predictor's hazard probabilities, per frame, written as a run.

Each frame is encoded once per model; the T MC-dropout passes reuse the driving model's encoder
features (dropout sits only in the FC layers and heads). Frames t < 4 of each drive have no
window (eq. 1 needs 4 past samples) and are not in the run.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import pandas as pd
import torch

from .constants import FIRST_T, FPS, HORIZON, K, Threshold
from .drive import Drive
from .errors import DrivefailError
from .frames import load_frames
from .models import RCNetConfig
from .training import (Norm, driving_predictions, load_checkpoint, model_from_checkpoint,
                       predict_drive, read_history, save_checkpoint, split_drives)

DEFAULT_MC_PASSES = 20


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


def _slim(state: dict) -> dict:
    """A checkpoint without optimizer state: what the run keeps in models/."""
    return {k: v for k, v in state.items() if k not in ("optimizer", "acc", "rng")}


def evaluate(drives: dict[str, Drive], splits: dict, models_dir, data_root, *, run_id: str,
             source: str, mc_passes: int = DEFAULT_MC_PASSES, device: str | None = None,
             config_extra: dict | None = None, progress: Callable[[str, float], None] | None = None) -> Path:
    """Evaluate ``<models_dir>/driving.pt`` and ``failure.pt`` on Dataset 3; write run ``run_id``
    under ``<data_root>/runs/`` and return its folder."""
    from .runs import write_run

    if mc_passes < 2:
        raise DrivefailError(f"--mc-passes {mc_passes}: MC dropout needs at least 2 passes")
    models_dir = Path(models_dir)
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    tell = progress or (lambda stage, f: None)
    driving = load_checkpoint(models_dir / "driving.pt", complete=True)
    failure = load_checkpoint(models_dir / "failure.pt", complete=True)
    set3 = split_drives(drives, splits, "3")
    cfg = driving["config"]
    tell("frames of Dataset 3", 0.0)
    frames = load_frames(set3, cfg["resize"], models_dir / "cache", desc="frames (Dataset 3)")
    tell("driving model + MC dropout", 0.2)
    preds = driving_predictions(driving, set3, frames, mc_passes=mc_passes, device=device,
                                desc=f"driving model + {mc_passes} MC passes")
    tell("failure predictor", 0.6)
    fmodel = model_from_checkpoint(failure)
    norm = Norm(**failure["norm"])
    fcfg = fmodel.config
    heads, sources = _heads(fcfg)
    tables, media = [], {}
    with tempfile.TemporaryDirectory(prefix="drivefail-eval-") as tmp:
        tmp = Path(tmp)
        for d, fr, p in zip(set3, frames, preds):
            r = predict_drive(fmodel, d, fr, norm, failure["config"]["crop"], device=device)
            sig = d.signals.iloc[FIRST_T:]
            video, vframe = _video_for(d, tmp)
            rel = f"media/{d.drive_id}.mp4"
            media[rel] = video
            cols = {"drive_id": d.drive_id, "frame": np.arange(FIRST_T, len(d)),
                    "t": sig["t"].to_numpy(np.float64), "lat": sig["lat"].to_numpy(np.float64),
                    "lon": sig["lon"].to_numpy(np.float64),
                    "steer_deg": sig["steer_deg"].to_numpy(np.float64),
                    "steer_pred_deg": p["steer_pred_deg"].astype(np.float64),
                    "speed_kmh": sig["speed_kmh"].to_numpy(np.float64),
                    "speed_pred_kmh": p["speed_pred_kmh"].astype(np.float64),
                    "mc_score": p["mc_score"].astype(np.float64)}
            for col, kind, ij in sources:
                prob = r["paper_prob"][:, ij[0]] if kind == "paper" else r["grid_prob"][:, ij[0], ij[1]]
                cols[col] = prob.astype(np.float64)
            for c in sig.columns:
                if c.startswith("scene_"):
                    cols[c] = sig[c].to_numpy()
            cols["video"] = rel
            cols["video_frame"] = vframe[FIRST_T:]
            tables.append(pd.DataFrame(cols))
        tell("writing the run", 0.9)
        history = read_history(models_dir)
        for name, st in (("driving.pt", driving), ("failure.pt", failure)):
            save_checkpoint(tmp / name, _slim(st))
            media[f"models/{name}"] = tmp / name
        meta = {"source": source, "splits": {k: list(v) for k, v in splits.items()},
                "config": {"preset": cfg["name"], "driving": cfg, "failure": failure["config"],
                           "k": K, "evaluated_from_row": FIRST_T, "device": str(device),
                           "dataset2_labels": failure.get("labels", {}), **(config_extra or {})},
                "fps": FPS, "horizon": HORIZON, "mc_passes": int(mc_passes),
                "hazard_heads": heads, "history": history,
                "grid": {"t_a": list(fcfg.grid_t_a), "t_s": list(fcfg.grid_t_s)}}
        path = write_run(data_root, run_id, pd.concat(tables, ignore_index=True), meta, media)
    tell("done", 1.0)
    return path
