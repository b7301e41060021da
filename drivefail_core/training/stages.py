"""The paper's two trainings (§IV-A): the driving model on Dataset 1; then its errors on
Dataset 2 give the failure labels, and the failure predictor (same RCNet, trunk initialised from
the driving model) trains on Dataset 2.

Each writes ``<out>/<task>.pt`` and its part of ``<out>/history.json``; every frame is decoded
once into ``<out>/cache/`` (``frames.load_frames``).
"""
from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch

from ..constants import FIRST_T, HORIZON, K
from ..drive import Drive
from ..frames import load_frames
from ..metrics import mae
from ..models import RCNet, RCNetConfig, load_torchvision_weights
from .config import Preset, get_preset
from .data import Norm, Windows, failure_labels, split_drives
from .inference import driving_predictions, model_from_checkpoint
from .loop import (Dist, fit, load_checkpoint, set_deterministic, setup_distributed,
                   update_history)


def _start(preset: str | Preset, out) -> tuple[Preset, Path, Dist]:
    """The preset, the output folder and this process's place in a DDP run; torch made
    deterministic (with the preset's thread count)."""
    preset = get_preset(preset)
    dist = setup_distributed()
    set_deterministic(preset.threads)
    return preset, Path(out), dist


def _config(preset: Preset, seed: int, epochs: int, pretrained) -> dict:
    """The training settings a checkpoint and history.json record."""
    return {**asdict(preset), "seed": seed, "epochs_run": epochs,
            "pretrained": str(pretrained) if pretrained else None, "k": K, "horizon": HORIZON}


def train_driving(drives: dict[str, Drive], splits: dict, out, *, preset: str | Preset = "cpu",
                  epochs: int | None = None, seed: int = 0, pretrained=None, resume: bool = False,
                  on_step=None, progress=None) -> Path:
    """Train the driving model on Dataset 1; writes ``<out>/driving.pt`` and history.json."""
    preset, out, dist = _start(preset, out)
    epochs = epochs or preset.epochs
    train = split_drives(drives, splits, "1")
    frames = load_frames(train, preset.resize, out / "cache", desc="frames (Dataset 1)")
    norm = Norm.fit(train)
    data = Windows(train, frames, norm)

    torch.manual_seed(seed)
    model = RCNet(RCNetConfig(encoder=preset.encoder, task="driving", dropout=preset.dropout,
                              residual=preset.residual))
    if pretrained:
        load_torchvision_weights(model.encoder, pretrained)

    ckpt = out / "driving.pt"
    config = _config(preset, seed, epochs, pretrained)
    history = fit(model, data, task="driving", preset=preset, epochs=epochs, seed=seed, ckpt=ckpt,
                  config=config, resume=resume, on_step=on_step, progress=progress, dist=dist,
                  extra_state={"norm": asdict(norm), "train_drives": [d.drive_id for d in train]})
    if dist.main:
        update_history(out, "driving", history, {"config": config})
    return ckpt


def train_failure(drives: dict[str, Drive], splits: dict, out, *, preset: str | Preset = "cpu",
                  epochs: int | None = None, seed: int = 0, resume: bool = False, on_step=None,
                  progress=None) -> Path:
    """Label Dataset 2 with the driving model's failures, train the failure predictor on it
    (trunk from the driving model); writes ``<out>/failure.pt``."""
    preset, out, dist = _start(preset, out)
    epochs = epochs or preset.failure_epochs
    driving = load_checkpoint(out / "driving.pt", complete=True)
    driving_model = model_from_checkpoint(driving)
    dcfg = driving["config"]

    # the labels: where the driving model fails on Dataset 2, over the next HORIZON frames
    set2 = split_drives(drives, splits, "2")
    frames = load_frames(set2, preset.resize, out / "cache", desc="frames (Dataset 2)")
    preds = driving_predictions(driving, set2, frames, device=dist.device,
                                desc="driving model on Dataset 2")
    torch.manual_seed(seed + 1)
    # the same network with failure heads; its trunk starts from the driving model's
    model = RCNet(replace(driving_model.config, task="failure", dropout=preset.dropout,
                          residual=False))
    model.load_state_dict(driving_model.trunk_state_dict(), strict=False)
    mc = model.config
    labels = [failure_labels(d, p["steer_pred_deg"], p["speed_pred_kmh"], mc.paper_thresholds,
                             mc.grid_t_a, mc.grid_t_s) for d, p in zip(set2, preds)]
    data = Windows(set2, frames, Norm(**driving["norm"]), labels)

    ckpt = out / "failure.pt"
    label_info = _label_info(set2, preds, labels, mc.paper_thresholds)
    config = {**_config(preset, seed, epochs, dcfg.get("pretrained")),
              "encoder": dcfg["encoder"], "resize": dcfg["resize"], "crop": dcfg["crop"]}
    history = fit(model, data, task="failure", preset=replace(preset, crop=config["crop"]),
                  epochs=epochs, seed=seed + 1, ckpt=ckpt, config=config, resume=resume,
                  on_step=on_step, progress=progress, dist=dist,
                  extra_state={"norm": driving["norm"], "labels": label_info,
                               # also in model_config; kept for readers of the older layout
                               "paper_thresholds": [list(t) for t in mc.paper_thresholds],
                               "grid_t_a": list(mc.grid_t_a), "grid_t_s": list(mc.grid_t_s),
                               "train_drives": [d.drive_id for d in set2]})
    if dist.main:
        update_history(out, "failure", history, {"config": config, **label_info})
    return ckpt


def _label_info(set2: list[Drive], preds: list[dict], labels: list[dict], thresholds) -> dict:
    """The driving model's MAE on Dataset 2 and the rate of each paper threshold's labels."""
    a = np.concatenate([d.signals["steer_deg"].to_numpy()[FIRST_T:] for d in set2])
    s = np.concatenate([d.signals["speed_kmh"].to_numpy()[FIRST_T:] for d in set2])
    ap = np.concatenate([p["steer_pred_deg"] for p in preds])
    sp = np.concatenate([p["speed_pred_kmh"] for p in preds])
    pos = np.concatenate([lab["paper"][FIRST_T:] for lab in labels]).mean(axis=0)
    return {"dataset2_mae": {"steer_deg": mae(a, ap), "speed_kmh": mae(s, sp)},
            "dataset2_hazard_rate": {f"{ta:g}/{ts:g}": float(r) for (ta, ts), r in
                                     zip(thresholds, pos)}}
