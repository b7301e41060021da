"""An upper bound, not a method: if the camera branch's frozen features *did* know the hazards,
would the camera's failure predictor beat the signals-only one on the validation part?

The CNN of ``docs/pixel_probe.py`` is trained on the scene truth (which only the simulation
has: this can never be a failure predictor's input) of Dataset 1 and of a separate generated
corpus's Datasets (``--extra DIR:2,3``; neither Dataset 2 nor 3), and its 128-d penultimate
layer replaces the driving model's encoder features everywhere the camera failure predictor
reads them (training on Dataset 2 and scoring the validation parts). The signals-only predictor
and the labels are the demo's. Prints ``bench/select_on_validation.py``'s table and the means
of the onset cells. Minutes of CPU.

    python docs/oracle_encoder.py DATA_ROOT --extra DIR:2,3 [--epochs 4]
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import pixel_probe as pp  # noqa: E402
from demo_claims import claims, markdown  # noqa: E402
from drivefail_core.constants import PAPER_THRESHOLDS  # noqa: E402
from drivefail_core.evaluation import validation_table  # noqa: E402
from drivefail_core.models import RCNet  # noqa: E402
from drivefail_core.sources import load_dataset  # noqa: E402
from drivefail_core.training import get_preset, train_failure  # noqa: E402
from drivefail_core.training.data import crop_frames  # noqa: E402
from encoder_probe import targets  # noqa: E402


def train_oracle(train, crop: int, resize: int, epochs: int) -> torch.nn.Module:
    x, t = pp.frames_and_labels(train, resize)
    d = targets(t)
    cols = [k for k in d if 0 < d[k].mean() < 1]
    y = np.stack([d[k] for k in cols], 1)
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    model = pp.PixelCNN(crop, y.shape[1])
    opt = torch.optim.Adam(model.parameters(), lr=pp.LR, weight_decay=1e-4)
    pos = y.mean(0).clip(1e-3, 1 - 1e-3)
    pw = torch.from_numpy(((1 - pos) / pos).clip(max=50)).float()
    xt, yt = torch.from_numpy(x), torch.from_numpy(y.astype(np.float32))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, pp.LR,
                                                total_steps=epochs * (len(xt) // pp.BATCH))
    model.train()
    for _ in range(epochs):
        perm = torch.randperm(len(xt), generator=g)
        for i in range(0, len(perm) - pp.BATCH + 1, pp.BATCH):
            b = perm[i:i + pp.BATCH]
            loss = torch.nn.functional.binary_cross_entropy_with_logits(
                model(crop_frames(xt[b], crop, True, generator=g)), yt[b], pos_weight=pw)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
    return model.eval()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_root")
    ap.add_argument("--extra", required=True)
    ap.add_argument("--epochs", type=int, default=4)
    a = ap.parse_args()
    root = Path(a.data_root)
    torch.set_num_threads(2)
    drives, splits = load_dataset(root / "demo-dataset")
    folder, _, keys = a.extra.partition(":")
    more, more_splits = load_dataset(Path(folder))
    train = [drives[i] for i in splits["1"]] + [
        more[i] for i in sorted(more)
        if not keys or any(i in more_splits[k] for k in keys.split(","))]
    preset = get_preset("cpu")
    oracle = train_oracle(train, preset.crop, preset.resize, a.epochs)
    trunk = torch.nn.Sequential(oracle.conv, *oracle.head[:-1]).eval()  # → 128-d, ReLU

    original = RCNet.encode

    def encode(self, frames):  # the failure predictor's camera reads the oracle's features
        if self.task == "failure":
            with torch.no_grad():
                return trunk(frames.float() / 255.0 - 0.5)
        return original(self, frames)

    RCNet.encode = encode
    out = root / "select" / "oracle_encoder"
    out.mkdir(parents=True, exist_ok=True)
    for f in ("driving.pt", "history.json", "failure-signals.pt"):
        if not (out / f).exists():
            shutil.copy(root / "demo-models" / f, out / f)
    if not (out / "cache").exists():
        (out / "cache").symlink_to((root / "demo-models" / "cache").resolve())
    train_failure(drives, splits, out, preset=preset, camera=True, resume=True)
    heads = [{"column": th.column, "t_a": th.t_a_deg, "t_s": th.t_s_kmh, "kind": "paper"}
             for th in PAPER_THRESHOLDS]
    c = claims(validation_table(drives, splits, out), heads)
    print(markdown(c, "validation (Datasets 1 and 2), the camera predictor on the oracle's "
                      "features"))
    cells = {k: [100 * x[0] for th in c["thresholds"] for x in th["methods"][k]["onsets"]]
             for k in ("learned_onset", "signals_only_onset")}
    cam, sig = cells["learned_onset"], cells["signals_only_onset"]
    print(f"onset cells, camera: {' '.join(f'{v:.0f}' for v in cam)} (mean {np.mean(cam):.1f}); "
          f"signals only: {' '.join(f'{v:.0f}' for v in sig)} (mean {np.mean(sig):.1f})")


if __name__ == "__main__":
    main()
