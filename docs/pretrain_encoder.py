"""Pretrain the ``cpu`` preset's CNN on a separate generated corpus without scene labels: a
driving model (with the future head, ``future_steps``: the human's steering and speed change
over the next 2 s) trained on every drive of CORPUS; its encoder is written in the torchvision
layout that ``drivefail train --pretrained`` (``train_driving(pretrained=…)``) reads.

The corpus stands in for unlabelled fleet video: only the logged signals are targets, never
``scene_*``. Another world seed drives other routes in the same city, so it may share streets
with the demo's Dataset 3 (`docs/models.md` says how much).

    python docs/pretrain_encoder.py CORPUS OUT [--epochs 3] [--future 8] [--datasets 2,3]

``--datasets``: only the corpus's drives of those Datasets (its areas; keep off the streets of
the Dataset 3 you will read).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivefail_core.sources import load_dataset  # noqa: E402
from drivefail_core.training import get_preset, load_checkpoint, train_driving  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("corpus")
    ap.add_argument("out")
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--future", type=int, default=8)
    ap.add_argument("--datasets", help="only these Datasets of the corpus, e.g. 2,3")
    a = ap.parse_args()
    drives, splits = load_dataset(Path(a.corpus))
    ids = sorted(i for i in drives if not a.datasets
                 or any(i in splits[k] for k in a.datasets.split(",")))
    out = Path(a.out)
    preset = get_preset("cpu", future_steps=a.future, epochs=a.epochs)
    ckpt = train_driving(drives, {"1": ids, "2": [], "3": []}, out, preset=preset, resume=True)
    state = load_checkpoint(ckpt, complete=True)["model"]
    enc = {k.removeprefix("encoder."): v for k, v in state.items() if k.startswith("encoder.")}
    torch.save(enc, out / "encoder.pt")
    print(f"{out / 'encoder.pt'}: {len(enc)} tensors, from {len(ids)} drives")


if __name__ == "__main__":
    main()
