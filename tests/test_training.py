"""Training: windows share frames, checkpoints, kill + resume, reproducibility, DDP (gloo)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch

from drivefail_core import training
from drivefail_core.errors import DrivefailError
from drivefail_core.sources import load_dataset
from drivefail_core.sources.native import write_native_drive
from drivefail_core.training import K, Windows, get_preset

REPO = Path(__file__).resolve().parents[1]
TINY = dict(resize=20, crop=16, batch_size=8, run_length=4, epochs=2, failure_epochs=1,
            checkpoint_steps=3, lr=1e-3, threads=1)


def make_tiny_dataset(root: Path, n_drives: int = 3, n: int = 48, seed: int = 0) -> Path:
    """Native drives whose 48×27 video shows a bar where the steering points, so there is
    something to learn; splits 1/2/3 one drive each (more drives go round robin)."""
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    ids = []
    for i in range(n_drives):
        did = f"tiny{i}"
        t = np.arange(n) * 0.25
        steer = 30 * np.sin(t / 2 + i) + rng.normal(0, 2, n)
        speed = 30 + 10 * np.cos(t / 3 + i)
        tmp = root / f"_{did}.mp4"
        vw = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), 4.0, (48, 27))
        for a, s in zip(steer, speed):
            img = np.full((27, 48, 3), 40, np.uint8)
            x = int(np.clip(24 + a / 3, 12, 36))
            img[:, x - 2:x + 2] = (255, int(s * 4) % 255, 80)
            vw.write(img)
        vw.release()
        df = pd.DataFrame({"t": t, "steer_deg": steer, "speed_kmh": speed,
                           "lat": 60.17 + t * 1e-5, "lon": 24.94 + t * 1e-5,
                           "frame": np.arange(n), "scene_road": ["urban"] * n})
        write_native_drive(root / did, df, {"drive_id": did, "fps": 4.0, "source": "native"},
                           video_src=tmp, move_video=True)
        ids.append(did)
    splits = {str(k + 1): ids[k::3] for k in range(3)}
    (root / "splits.json").write_text(json.dumps(splits))
    return root


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    return make_tiny_dataset(tmp_path_factory.mktemp("tiny"))


def tiny_preset():
    return get_preset("cpu", **TINY)
