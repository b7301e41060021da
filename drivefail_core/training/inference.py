"""Running trained models: rebuilding one from its checkpoint, and its outputs per drive
(Dataset 2 labels, Dataset 3 evaluation)."""
from __future__ import annotations

import numpy as np
import torch
from tqdm.auto import tqdm

from ..constants import FIRST_T, K
from ..drive import Drive
from ..models import RCNet, RCNetConfig
from .data import Norm, Windows, crop_frames


def model_config(state: dict) -> RCNetConfig:
    """The checkpoint's RCNetConfig; checkpoints from before ``model_config`` was saved were all
    built with today's defaults for what their training config does not say."""
    if "model_config" in state:
        return RCNetConfig.from_dict(state["model_config"])
    cfg = state["config"]
    return RCNetConfig(encoder=cfg["encoder"], task=state["task"], dropout=cfg["dropout"],
                       residual=cfg.get("residual", False))


def model_from_checkpoint(state: dict) -> RCNet:
    model = RCNet(model_config(state))
    model.load_state_dict(state["model"])
    return model


def sigmoid64(x: np.ndarray) -> np.ndarray:
    """1 / (1 + e^−x) in float64, computed stably: distinct up to |x| ≈ 36, where float32 stops
    at 17 (so a ranking by probability keeps the order of the logits)."""
    x = np.asarray(x, np.float64)
    return np.exp(-np.logaddexp(0.0, -x))


@torch.no_grad()
def predict(model: RCNet, frames: np.ndarray | None, steer_n: np.ndarray, speed_n: np.ndarray,
            crop: int, *, mc_passes: int = 0, chunk: int = 512,
            device: torch.device | str = "cpu") -> dict[str, np.ndarray]:
    """Outputs for windows t = 4 … n−1 of one drive (rows FIRST_T: of its signals).

    Every frame is encoded once (a signals-only model takes ``frames`` None); with ``mc_passes``
    T > 0 the driving model also runs T passes with dropout on (the FC layers and heads only)
    over the same encoder features and returns ``mc_steer_std``/``mc_speed_std`` in normalised
    units (= divided by the training-set std). Failure outputs: logits, and P(Hazardous) in
    float64 from them (``paper_prob`` (n, P), ``grid_prob`` (n, n_a, n_s), ``now_prob`` (n, P)
    with ``now_heads``, ``onset_prob`` (n, P) with ``onset_heads``).
    """
    model.eval().to(device)
    n = len(steer_n)
    hidden = None
    if model.config.camera:
        hidden = []
        for a in range(0, n, chunk):
            x = crop_frames(torch.from_numpy(np.array(frames[a:a + chunk])), crop, train=False)
            hidden.append(model.visual_hidden(model.encode(x.to(device))))
        hidden = torch.cat(hidden)
    steer_t = torch.from_numpy(np.ascontiguousarray(steer_n, np.float32)).to(device)
    speed_t = torch.from_numpy(np.ascontiguousarray(speed_n, np.float32)).to(device)

    def run_all() -> dict[str, list]:
        res: dict[str, list] = {}
        for a in range(FIRST_T, n, chunk):
            t = torch.arange(a, min(a + chunk, n), device=device)
            lo = a - K + 1
            idx = t[:, None] + torch.arange(-K + 1, 1, device=device) - lo
            past = t[:, None] + torch.arange(-K, 0, device=device)
            h = None if hidden is None else hidden[lo:int(t[-1]) + 1]
            out = model.head_pass(h, idx, steer_t[past], speed_t[past])
            for k, v in out.items():
                res.setdefault(k, []).append(v.float().cpu())
        return res

    res = {k: torch.cat(v).numpy() for k, v in run_all().items()}
    if model.task == "failure":
        for key in ("paper", "now", "onset"):
            if f"{key}_logits" in res:
                logits = res[f"{key}_logits"].astype(np.float64)
                res[f"{key}_prob"] = sigmoid64(logits[..., 1] - logits[..., 0])  # softmax[..., 1]
        res["grid_prob"] = sigmoid64(res["grid_logits"])
    if mc_passes and model.task == "driving":
        for m in model.dropout_modules():
            m.train()
        draws = [run_all() for _ in range(mc_passes)]
        model.eval()
        for key in ("steer", "speed"):
            stack = np.stack([torch.cat(d[key]).numpy() for d in draws])
            res[f"mc_{key}_std"] = stack.std(axis=0)
    return res


def predict_drive(model: RCNet, drive: Drive, frames: np.ndarray, norm: Norm, crop: int,
                  **kw) -> dict[str, np.ndarray]:
    """:func:`predict` on one drive, its signals normalised with ``norm``."""
    w = Windows([drive], [frames], norm)
    return predict(model, frames, w.steer[0], w.speed[0], crop, **kw)


def driving_predictions(state: dict, drives: list[Drive], frames: list[np.ndarray], *,
                        mc_passes: int = 0, device="cpu", desc="predict") -> list[dict]:
    """Denormalised driving predictions (deg, km/h) for rows FIRST_T: of each drive; with
    ``mc_passes``, ``mc_score`` (σ_A / std_A + σ_S / std_S) and each σ in deg and km/h
    (``mc_sigma_steer_deg``, ``mc_sigma_speed_kmh``)."""
    model = model_from_checkpoint(state)
    norm = Norm(**state["norm"])
    crop = state["config"]["crop"]
    out = []
    for d, fr in tqdm(list(zip(drives, frames)), desc=desc, unit="drive", leave=False):
        r = predict_drive(model, d, fr, norm, crop, mc_passes=mc_passes, device=device)
        p = {"steer_pred_deg": r["steer"] * norm.steer_std + norm.steer_mean,
             "speed_pred_kmh": r["speed"] * norm.speed_std + norm.speed_mean}
        if mc_passes:
            p["mc_score"] = r["mc_steer_std"] + r["mc_speed_std"]
            p["mc_sigma_steer_deg"] = r["mc_steer_std"] * norm.steer_std
            p["mc_sigma_speed_kmh"] = r["mc_speed_std"] * norm.speed_std
        out.append(p)
    return out
