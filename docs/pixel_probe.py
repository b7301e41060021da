"""Do the pixels the failure predictor sees carry the hazards at all? A small CNN trained from
scratch, directly supervised on the scene truth, at the ``cpu`` preset's input and larger.

The frozen driving-model encoder tells the hazards apart at an AUC of 0.51–0.63
(``docs/encoder_probe.py``). That is either the encoder (trained to drive, it never needed
them) or the pixels (the hazards too small or too late at 64 px). Here a CNN of five
convolutions is trained on Dataset 2's frames (the same centre square, resize and crop as the
``cpu`` preset: 72 → 64, random crops in training, the centre one in evaluation) with one
class-balanced BCE output per piece of scene truth of ``encoder_probe.targets`` at once, and
scored (AUC) on Dataset 3's frames. The same at a larger input (144 → 128, the same field of
view) says whether resolution is the limit. Scene truth exists only in the simulated world:
this is a probe of the pixels, not something the failure predictor may train on. Markdown.

    python docs/pixel_probe.py DATA_ROOT [--sizes 72:64,144:128] [--epochs 8] [--train 2]
        [--extra DATASET[:2,3]]   # also train on another generated dataset (those Datasets)

``--extra`` (e.g. ``drivefail generate DIR --seed 1``: another world seed, so other drives,
light and weather; name its Datasets whose areas keep off the demo's Dataset 3) says whether
more frames lift the AUC on Dataset 3: whether the limit is the pixels or what two drives can
teach.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from drivefail_core.frames import drive_frames  # noqa: E402
from drivefail_core.sources import load_dataset  # noqa: E402
from drivefail_core.training.data import crop_frames  # noqa: E402
from encoder_probe import auc, targets  # noqa: E402

BATCH, LR = 64, 2e-3


class PixelCNN(nn.Module):
    """Stride-2 convolutions down to a 4×4 map (5 at 128 px, 4 at 64), flattened: where in the
    image something is stays known."""

    def __init__(self, size: int, n_out: int, width: int = 24):
        super().__init__()
        layers, c, s = [], 3, size
        chans = [width, 2 * width, 4 * width, 4 * width, 4 * width]
        for k in chans:
            if s <= 4:
                break
            layers += [nn.Conv2d(c, k, 3, 2, 1), nn.BatchNorm2d(k), nn.ReLU(inplace=True)]
            c, s = k, (s + 1) // 2
        self.conv = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Flatten(), nn.Dropout(0.3), nn.Linear(c * s * s, 128),
                                  nn.ReLU(inplace=True), nn.Linear(128, n_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.conv(x.float() / 255.0 - 0.5))


def frames_and_labels(drives: list, resize: int) -> tuple[np.ndarray, pd.DataFrame]:
    xs = [np.ascontiguousarray(drive_frames(d, resize, None)) for d in drives]
    return np.concatenate(xs), pd.concat([d.signals.reset_index(drop=True) for d in drives],
                                         ignore_index=True)


def _aucs(s: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.array([auc(s[:, j], y[:, j]) if 0 < y[:, j].mean() < 1 else np.nan
                     for j in range(y.shape[1])])


def _scores(model, x: np.ndarray, crop: int) -> np.ndarray:
    xt = torch.from_numpy(x)
    with torch.no_grad():
        return torch.cat([model(crop_frames(xt[i:i + 512], crop, False))
                          for i in range(0, len(xt), 512)]).numpy()


def train_and_score(x2, y2, x3, y3, crop: int, epochs: int, clear3: np.ndarray,
                    seed: int = 0) -> tuple[dict, float]:
    """Train on (x2, y2) for ``epochs``; the per-label AUC on the training frames themselves
    ("fit"), on (x3, y3) ("test") and on its frames in clear daylight ("clear"); seconds."""
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    model = PixelCNN(crop, y2.shape[1])
    opt = torch.optim.Adam(model.parameters(), lr=LR, weight_decay=1e-4)
    pos = y2.mean(0).clip(1e-3, 1 - 1e-3)
    pos_weight = torch.from_numpy(((1 - pos) / pos).clip(max=50)).float()
    xt, yt = torch.from_numpy(x2), torch.from_numpy(y2.astype(np.float32))
    steps = epochs * (len(xt) // BATCH)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, LR, total_steps=steps)
    t0 = time.perf_counter()
    model.train()
    for _ in range(epochs):
        perm = torch.randperm(len(xt), generator=g)
        for i in range(0, len(perm) - BATCH + 1, BATCH):
            b = perm[i:i + BATCH]
            xb = crop_frames(xt[b], crop, True, generator=g)  # no flips: sides matter
            loss = nn.functional.binary_cross_entropy_with_logits(model(xb), yt[b],
                                                                  pos_weight=pos_weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
    secs = time.perf_counter() - t0
    model.eval()
    s3 = _scores(model, x3, crop)
    return {"fit": _aucs(_scores(model, x2, crop), y2), "test": _aucs(s3, y3),
            "clear": _aucs(s3[clear3], y3[clear3])}, secs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_root")
    ap.add_argument("--sizes", default="72:64,144:128", help="resize:crop pairs")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--train", default="2", help="the Datasets to train on, e.g. 2 or 1,2")
    ap.add_argument("--extra", help="a generated dataset folder: all its drives train too")
    a = ap.parse_args()
    root = Path(a.data_root)
    torch.set_num_threads(2)
    drives, splits = load_dataset(root / "demo-dataset")
    train = [drives[i] for k in a.train.split(",") for i in splits[k]]
    if a.extra:
        folder, _, keys = a.extra.partition(":")
        more, more_splits = load_dataset(Path(folder))
        train += [more[i] for i in sorted(more) if not keys
                  or any(i in more_splits[k] for k in keys.split(","))]
    cols, res = None, {}
    for pair in a.sizes.split(","):
        resize, crop = (int(v) for v in pair.split(":"))
        x2, t2 = frames_and_labels(train, resize)
        x3, t3 = frames_and_labels([drives[d] for d in splits["3"]], resize)
        d2, d3 = targets(t2), targets(t3)
        cols = [k for k in d2 if 0 < d2[k].mean() < 1]
        y2 = np.stack([d2[k] for k in cols], 1)
        y3 = np.stack([d3[k] for k in cols], 1)
        clear3 = ((t3["scene_daylight"] > 0.7) & (t3["scene_rain"] < 0.1)
                  & (t3["scene_fog"] < 0.1) & (t3["scene_glare"] < 0.1)).to_numpy()
        res[pair], secs = train_and_score(x2, y2, x3, y3, crop, a.epochs, clear3)
        print(f"<!-- {pair}: {len(x2):,} training frames, {a.epochs} epochs, {secs:.0f} s -->",
              flush=True)
    n_extra = len(train) - sum(len(splits[k]) for k in a.train.split(","))
    what = f"Dataset(s) {a.train}" + (f" and the {n_extra} drives of {a.extra}" if a.extra else "")
    print(f"A CNN from scratch, supervised on the scene truth of {what} "
          f"({len(x2):,} frames, {a.epochs} epochs), AUC on Dataset 3 ({len(x3):,} frames; "
          f"clear daylight: {clear3.sum():,} of them). Per input size: AUC on the training "
          "frames (fit) / on Dataset 3 / on its clear-daylight frames\n")
    print("| scene truth | share, train | share, Dataset 3 | "
          + " | ".join(f"{p.split(':')[1]} px: fit / test / clear" for p in res) + " |")
    print("|---|---|---|" + "---|" * len(res))
    for j, k in enumerate(cols):
        print(f"| {k} | {100 * d2[k].mean():.1f} % | {100 * d3[k].mean():.1f} % | "
              + " | ".join(f"{r['fit'][j]:.2f} / {r['test'][j]:.2f} / {r['clear'][j]:.2f}"
                           for r in res.values()) + " |")


if __name__ == "__main__":
    main()
