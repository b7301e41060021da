"""Training and inference speed of a preset, and the gain from encoding each frame once.

    python bench/bench_train.py [--preset cpu] [--steps 20] [--threads 2] [--run-length N]

Prints training samples/s (median step, the layouts interleaved on copies of one model) of the
driving model with shared-frame batches (each frame of a batch's contiguous runs of windows
encoded once, ~B+3 frames per run) against naive batches (4·B frames, every window's frames
encoded separately), and of the failure predictor with its frozen encoder's features cached
(the ``frozen_encoder`` option) against the same naive batches; the ratios are printed. Then
inference frames/s (driving model, one encoder pass per frame) with and without MC dropout.
The failure predictor is also timed with shared frames and its encoder trained (fine-tuning).
All measured in the same run on the same random frames. ``OMP_WAIT_POLICY=PASSIVE`` is set as
the ``drivefail`` command sets it (threads that wait yield their core on a shared machine).
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads OpenMP

import argparse  # noqa: E402
import copy  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import torch  # noqa: E402

from drivefail_core.drive import Drive  # noqa: E402
from drivefail_core.models import RCNet  # noqa: E402
from drivefail_core.training import (Norm, Windows, driving_loss, encoder_features,  # noqa: E402
                                     failure_labels, failure_loss, get_preset, predict,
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


def interleaved_rates(layouts: dict, preset, steps: int) -> dict[str, float]:
    """Training samples/s per layout {name: (model, data, loss_fn, naive)}. The layouts alternate
    step by step and each rate is the batch size over the median step time: on shared, noisy
    CPUs all see the same conditions and a burst of contention does not decide the ratio."""
    opts = {k: torch.optim.Adam([p for p in m.parameters() if p.requires_grad], lr=preset.lr,
                                fused=True) for k, (m, *_ ) in layouts.items()}
    batches = next(iter(layouts.values()))[1].epoch_batches(preset.batch_size, preset.run_length,
                                                            0, 0)
    times = {k: [] for k in layouts}
    for i in range(steps + 2):
        for name, (m, data, loss_fn, naive) in layouts.items():
            m.train()
            b = data.batch(batches[i % len(batches)], preset.crop, train=True, naive=naive)
            t0 = time.perf_counter()
            out = m(b.get("frames"), b.get("idx"), b["steer_past"], b["speed_past"],
                    features=b.get("features"))
            loss, _ = loss_fn(out, b)
            opts[name].zero_grad()
            loss.backward()
            opts[name].step()
            if i >= 2:  # the first steps warm up the allocator
                times[name].append((time.perf_counter() - t0) / len(b["steer_past"]))
    return {k: 1.0 / float(np.median(v)) for k, v in times.items()}


def failure_layouts(data: Windows, preset, driving: RCNet) -> dict:
    """The failure predictor trained on cached features of its frozen encoder vs naive frames."""
    labels = [failure_labels(d, d.signals["steer_deg"].to_numpy()[4:] + 3,
                             d.signals["speed_kmh"].to_numpy()[4:]) for d in data.drives]
    torch.manual_seed(1)
    model = RCNet(preset.encoder, "failure", dropout=preset.dropout)
    model.load_state_dict(driving.trunk_state_dict(), strict=False)
    frozen = copy.deepcopy(model)
    for p in frozen.encoder.parameters():
        p.requires_grad_(False)
    feats = encoder_features(frozen, data.frames, preset.crop, preset.feature_crops, 0)
    cached = Windows(data.drives, None, data.norm, labels, features=feats)
    frames = Windows(data.drives, data.frames, data.norm, labels)
    return {"cached": (frozen, cached, failure_loss, False),
            "shared": (copy.deepcopy(model), frames, failure_loss, False),
            "naive": (model, frames, failure_loss, True)}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="cpu")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--mc-passes", type=int, default=20)
    p.add_argument("--run-length", type=int, default=None, help="override the preset's")
    p.add_argument("--batch-size", type=int, default=None, help="override the preset's")
    a = p.parse_args()
    set_deterministic(a.threads)
    preset = get_preset(a.preset, run_length=a.run_length, batch_size=a.batch_size)
    data = fake_data(2, 400, preset.resize)
    torch.manual_seed(0)
    model = RCNet(preset.encoder, "driving", dropout=preset.dropout)
    print(f"preset {preset.name}: encoder {preset.encoder} at {preset.crop} px, batch "
          f"{preset.batch_size} (runs of {preset.run_length}), {torch.get_num_threads()} threads")
    rates = interleaved_rates({"shared": (model, data, driving_loss, False),
                               "naive": (copy.deepcopy(model), data, driving_loss, True)},
                              preset, a.steps)
    runs = max(1, preset.batch_size // preset.run_length)
    frames_per_batch = preset.batch_size + runs * 3
    print(f"driving, shared frames   : {rates['shared']:8.1f} samples/s  "
          f"(~{frames_per_batch} frames encoded per batch)")
    print(f"driving, naive 4 per win : {rates['naive']:8.1f} samples/s  "
          f"({4 * preset.batch_size} frames per batch)")
    print(f"speed-up from encoding each frame once: {rates['shared'] / rates['naive']:.2f}x "
          f"(at most {4 * preset.batch_size / frames_per_batch:.2f}x: the LSTMs, heads and the "
          "optimizer cost the same)")
    frates = interleaved_rates(failure_layouts(data, preset, model), preset, a.steps)
    print(f"failure, cached features : {frates['cached']:8.1f} samples/s  (frozen encoder, "
          f"{preset.feature_crops} random crops cached per frame)")
    print(f"failure, shared frames   : {frates['shared']:8.1f} samples/s  (encoder trained)")
    print(f"failure, naive 4 per win : {frates['naive']:8.1f} samples/s")
    print(f"speed-up from caching the frozen encoder's features: "
          f"{frates['cached'] / frates['naive']:.2f}x over naive, "
          f"{frates['cached'] / frates['shared']:.2f}x over shared frames")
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
