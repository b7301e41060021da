"""Evaluation on Dataset 3 (paper §IV-B): the driving model's predictions, its MC-dropout
uncertainty and the failure predictor's hazard probabilities, per frame, written as a run.

Each frame is encoded once per model; the T MC-dropout passes reuse the driving model's encoder
features (dropout sits only in the FC layers and heads). Frames t < 4 of each drive have no
window (eq. 1 needs 4 past samples) and are not in the run.
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import pandas as pd
import torch

from .drive import FPS, Drive
from .errors import DrivefailError
from .training import (FIRST_T, HORIZON, Norm, Windows, _split, driving_predictions, load_checkpoint,
                       load_frames, model_from_checkpoint, predict)

DEFAULT_MC_PASSES = 20


def _heads(failure_state: dict) -> tuple[list[dict], list[tuple[str, int, tuple]]]:
    """hazard_heads for run.json and where each column comes from: ("paper", i) / ("grid", (i, j)).

    Grid cells that coincide with a paper threshold are left out: the paper head has that column.
    """
    from .runs import hazard_column

    heads, sources = [], []
    for i, (ta, ts) in enumerate(failure_state["paper_thresholds"]):
        col = hazard_column(ta, ts)
        heads.append({"column": col, "t_a": float(ta), "t_s": float(ts), "kind": "paper"})
        sources.append((col, "paper", (i,)))
    taken = {h["column"] for h in heads}
    for i, ta in enumerate(failure_state["grid_t_a"]):
        for j, ts in enumerate(failure_state["grid_t_s"]):
            col = hazard_column(ta, ts)
            if col in taken:
                continue
            heads.append({"column": col, "t_a": float(ta), "t_s": float(ts), "kind": "grid"})
            sources.append((col, "grid", (i, j)))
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
    driving = load_checkpoint(models_dir / "driving.pt")
    failure = load_checkpoint(models_dir / "failure.pt")
    for name, st in (("driving.pt", driving), ("failure.pt", failure)):
        if not st.get("complete"):
            raise DrivefailError(f"{models_dir / name}: training not finished "
                                 "(continue it with `drivefail train --resume`)")
    set3 = _split(drives, splits, "3")
    cfg = driving["config"]
    tell("frames of Dataset 3", 0.0)
    frames = load_frames(set3, cfg["resize"], models_dir / "cache", desc="frames (Dataset 3)")
    tell("driving model + MC dropout", 0.2)
    preds = driving_predictions(driving, set3, frames, mc_passes=mc_passes, device=device,
                                desc=f"driving model + {mc_passes} MC passes")
    tell("failure predictor", 0.6)
    fmodel = model_from_checkpoint(failure)
    norm = Norm(**failure["norm"])
    heads, sources = _heads(failure)
    tables, media = [], {}
    with tempfile.TemporaryDirectory(prefix="drivefail-eval-") as tmp:
        tmp = Path(tmp)
        for d, fr, p in zip(set3, frames, preds):
            w = Windows([d], [fr], norm)
            r = predict(fmodel, fr, w.steer[0], w.speed[0], failure["config"]["crop"],
                        device=device)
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
        hist_path = models_dir / "history.json"
        history = json.loads(hist_path.read_text()) if hist_path.is_file() else {}
        for name, st in (("driving.pt", driving), ("failure.pt", failure)):
            torch.save(_slim(st), tmp / name)
            media[f"models/{name}"] = tmp / name
        meta = {"source": source, "splits": {k: list(v) for k, v in splits.items()},
                "config": {"preset": cfg["name"], "driving": cfg, "failure": failure["config"],
                           "k": FIRST_T, "evaluated_from_row": FIRST_T, "device": str(device),
                           "dataset2_labels": failure.get("labels", {}), **(config_extra or {})},
                "fps": FPS, "horizon": HORIZON, "mc_passes": int(mc_passes),
                "hazard_heads": heads, "history": history,
                "grid": {"t_a": list(failure["grid_t_a"]), "t_s": list(failure["grid_t_s"])}}
        path = write_run(data_root, run_id, pd.concat(tables, ignore_index=True), meta, media)
    tell("done", 1.0)
    return path


def _pct(v, digits: int = 0) -> str:
    return "n/a" if v is None else f"{v:.{digits}%}"  # None: undefined (no failures at all)


def evaluate_cli(args, data_root) -> int:
    from .sources import load_dataset

    drives, splits = load_dataset(args.dataset)
    run_id = args.run_id or Path(args.dataset).resolve().name
    path = evaluate(drives, splits, args.models, data_root, run_id=run_id,
                    source=str(Path(args.dataset).resolve()), mc_passes=args.mc_passes)
    metrics = json.loads((path / "metrics.json").read_text())
    m = metrics["mae"]
    print(f"run {run_id} → {path}\n  MAE steering {m['steer_deg']:.2f} deg, speed "
          f"{m['speed_kmh']:.2f} km/h ({m['speed_ms']:.3f} m/s) on {metrics['n_frames']} frames")
    budgets = metrics["budgets"]
    at = [budgets.index(b) for b in (0.1, 0.25, 0.4) if b in budgets]
    for th in metrics["thresholds"]:
        if th["kind"] != "paper":
            continue
        red = th["reduction"]
        row = ", ".join(f"{budgets[i]:.0%}: learned {_pct(red['learned'][i])} / MC "
                        f"{_pct(red['mc_dropout'][i])}" for i in at)
        print(f"  [{th['t_a']:g}°, {th['t_s']:g} km/h] failures {_pct(th['failure_rate'], 1)}; "
              f"removed at {row}")
    return 0
