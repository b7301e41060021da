"""Training and inference speed of a preset, and the gain from encoding each frame once.

    python bench/bench_train.py [--preset cpu] [--steps 20] [--threads 2]

Prints training samples/s (median step, the two layouts interleaved) with shared-frame batches (each frame of a batch's contiguous runs of
windows encoded once, ~B+3 frames per run) against naive batches (4·B frames, every window's
frames encoded separately), measured in the same run on the same random frames, and inference
frames/s (driving model, one encoder pass per frame) with and without the MC-dropout passes.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd
import torch

from drivefail_core.drive import Drive
from drivefail_core.models import RCNet
from drivefail_core.training import (Norm, Windows, driving_loss, get_preset, predict,
                                     set_deterministic)


def fake_data(n_drives: int, n: int, size: int, seed: int = 0) -> Windows:
    rng = np.random.default_rng(seed)
    drives, frames = [], []
    for i in range(n_drives):
        t = np.arange(n) * 0.25
        sig = pd.DataFrame({"t": t, "steer_deg": 20 * np.sin(t / 3), "speed_kmh": 30 + 5 * np.cos(t / 5),
                            "lat": np.nan, "lon": np.nan})
        drives.append(Drive(f"d{i}", sig))
        frames.append(rng.integers(0, 256, (n, 3, size, size), dtype=np.uint8))
    return Windows(drives, frames, Norm.fit(drives))


def train_rates(model, data, preset, steps: int) -> tuple[float, float]:
    """(shared, naive) training samples/s. The two layouts alternate step by step on copies of
    one model, and each rate is the batch size over the median step time: on shared, noisy CPUs
    both see the same conditions and a burst of contention does not decide the ratio."""
    import copy

    models = {"shared": model, "naive": copy.deepcopy(model)}
    opts = {k: torch.optim.Adam(m.parameters(), lr=preset.lr) for k, m in models.items()}
    batches = data.epoch_batches(preset.batch_size, preset.run_length, 0, 0)
    times = {k: [] for k in models}
    for i in range(steps + 2):
        for mode, m in models.items():
            m.train()
            b = data.batch(batches[i % len(batches)], preset.crop, train=True, naive=mode == "naive")
            t0 = time.perf_counter()
            out = m(b["frames"], b["idx"], b["steer_past"], b["speed_past"])
            loss, _ = driving_loss(out, b)
            opts[mode].zero_grad()
            loss.backward()
            opts[mode].step()
            if i >= 2:  # the first steps warm up the allocator
                times[mode].append((time.perf_counter() - t0) / len(b["idx"]))
    return tuple(1.0 / float(np.median(times[k])) for k in ("shared", "naive"))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="cpu")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--mc-passes", type=int, default=20)
    a = p.parse_args()
    set_deterministic(a.threads)
    preset = get_preset(a.preset)
    data = fake_data(2, 400, preset.resize)
    torch.manual_seed(0)
    model = RCNet(preset.encoder, "driving", dropout=preset.dropout)
    print(f"preset {preset.name}: encoder {preset.encoder} at {preset.crop} px, batch "
          f"{preset.batch_size} (runs of {preset.run_length}), {torch.get_num_threads()} threads")
    shared, naive = train_rates(model, data, preset, a.steps)
    frames_per_batch = preset.batch_size + (preset.batch_size // preset.run_length) * 3
    print(f"training, shared frames  : {shared:8.1f} samples/s  (~{frames_per_batch} frames encoded per batch)")
    print(f"training, naive 4 per win: {naive:8.1f} samples/s  ({4 * preset.batch_size} frames per batch)")
    print(f"speed-up from encoding each frame once: {shared / naive:.2f}x")
    fr, st, sp = data.frames[0], data.steer[0], data.speed[0]
    for passes in (0, a.mc_passes):
        predict(model, fr[:64], st[:64], sp[:64], preset.crop, mc_passes=passes)  # warm-up
        dts = []
        for _ in range(3):  # best of 3: the CPUs are shared
            t0 = time.perf_counter()
            predict(model, fr, st, sp, preset.crop, mc_passes=passes)
            dts.append(time.perf_counter() - t0)
        dt = min(dts)
        what = "inference" if not passes else f"inference + {passes} MC-dropout passes"
        print(f"{what:38s}: {len(fr) / dt:8.1f} frames/s")


if __name__ == "__main__":
    main()
