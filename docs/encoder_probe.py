"""What the demo's driving-model encoder sees: linear probes on its frozen features (the ones the
camera-based failure predictor reads), fitted on Dataset 2, scored (AUC) on Dataset 3.

For each piece of scene truth (``scene_*``: an obstruction 5–40 m ahead, a pedestrian, a braking
lead vehicle, a cut-in, a vehicle within 30 m, a route choice, the hazard kinds) a logistic
regression on the centre crop's encoder features, class-balanced, with a small L2 penalty. An
AUC near 0.5 means the features do not tell those frames apart: no failure predictor on top of
them can foresee what that scene truth marks. Night, rain and fog, which change the whole image,
are the controls. Markdown.

    python docs/encoder_probe.py DATA_ROOT      # after `drivefail demo --data-root DATA_ROOT`
    python docs/encoder_probe.py DATA_ROOT --checkpoint OTHER/driving.pt   # another one's
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivefail_core.frames import drive_frames  # noqa: E402
from drivefail_core.sources import load_dataset  # noqa: E402
from drivefail_core.training.data import crop_frames  # noqa: E402
from drivefail_core.training.inference import model_from_checkpoint  # noqa: E402
from drivefail_core.training.loop import load_checkpoint  # noqa: E402

STEPS, LR, L2 = 300, 0.01, 1e-3


def features(model, drives: list, resize: int, crop: int) -> tuple[np.ndarray, pd.DataFrame]:
    """Encoder features of every frame (centre crop) and the drives' signal tables, stacked."""
    xs, tables = [], []
    for d in drives:
        frames = torch.from_numpy(np.ascontiguousarray(drive_frames(d, resize, None)))
        with torch.no_grad():
            x = crop_frames(frames, crop, False)
            xs.append(torch.cat([model.encode(x[i:i + 512]) for i in range(0, len(x), 512)]).numpy())
        tables.append(d.signals.reset_index(drop=True))
    return np.concatenate(xs), pd.concat(tables, ignore_index=True)


def auc(score: np.ndarray, y: np.ndarray) -> float:
    r = pd.Series(score).rank().to_numpy()
    p = int(y.sum())
    return float((r[y].sum() - p * (p + 1) / 2) / (p * (len(y) - p)))


def probe(x_train, y_train, x_test, y_test) -> float:
    """Class-balanced logistic regression (Adam, L2), fitted on train; its AUC on test."""
    torch.manual_seed(0)
    x, y = torch.from_numpy(x_train).float(), torch.from_numpy(y_train.astype(np.float32))
    w = torch.zeros(x.shape[1], requires_grad=True)
    b = torch.zeros(1, requires_grad=True)
    opt = torch.optim.Adam([w, b], lr=LR)
    pos_weight = (1 - y.mean()) / y.mean()
    for _ in range(STEPS):
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(
            x @ w + b, y, pos_weight=pos_weight) + L2 * (w ** 2).sum()
        loss.backward()
        opt.step()
    return auc((torch.from_numpy(x_test).float() @ w + b).detach().numpy(), y_test)


def targets(t: pd.DataFrame) -> dict[str, np.ndarray]:
    out = {"obstruction 5–40 m ahead": (t["scene_obstacle_m"] > 5) & (t["scene_obstacle_m"] < 40),
           "pedestrian": t["scene_pedestrian"], "lead vehicle braking": t["scene_lead_brake"],
           "cut-in": t["scene_cut_in"], "vehicle within 30 m": t["scene_lead_dist_m"] < 30,
           "route choice": t["scene_route_choice"],
           # controls that fill the whole image: these the features must know
           "night (daylight < 0.3)": t["scene_daylight"] < 0.3, "rain or fog > 0.3": np.maximum(t["scene_rain"], t["scene_fog"]) > 0.3}
    out.update({f"scene_hazard {k}": t["scene_hazard"] == k
                for k in ("parked", "roadworks", "pedestrian", "lead_brake", "bend")})
    return {k: np.asarray(v, bool) for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_root")
    ap.add_argument("--checkpoint", help="a driving model (default: DATA_ROOT/demo-models/driving.pt)")
    a = ap.parse_args()
    root = Path(a.data_root)
    torch.set_num_threads(2)
    drives, splits = load_dataset(root / "demo-dataset")
    state = load_checkpoint(Path(a.checkpoint or root / "demo-models" / "driving.pt"),
                            complete=True)
    model = model_from_checkpoint(state).eval()
    resize, crop = state["config"]["resize"], state["config"]["crop"]
    x2, t2 = features(model, [drives[d] for d in splits["2"]], resize, crop)
    x3, t3 = features(model, [drives[d] for d in splits["3"]], resize, crop)
    mu, sd = x2.mean(0), x2.std(0) + 1e-6
    x2, x3 = (x2 - mu) / sd, (x3 - mu) / sd
    print(f"Encoder features ({x2.shape[1]}), fitted on Dataset 2 ({len(x2):,} frames), "
          f"AUC on Dataset 3 ({len(x3):,} frames)\n")
    print("| scene truth | share, Dataset 2 | share, Dataset 3 | AUC |\n|---|---|---|---|")
    y2, y3 = targets(t2), targets(t3)
    for k in y2:
        fit = 0 < y2[k].mean() < 1 and 0 < y3[k].mean() < 1
        print(f"| {k} | {100 * y2[k].mean():.1f} % | {100 * y3[k].mean():.1f} % | "
              + (f"{probe(x2, y2[k], x3, y3[k]):.2f} |" if fit else "— |"))


if __name__ == "__main__":
    main()
