"""Training and inference speed of the `paper` preset (ResNet34 at 224 px, batch 32, Adam) on a GPU.

    python bench/gpu_paper_preset.py [--steps 50] [--tiny]

The paper trained at about 9 samples/s on a GeForce GTX TITAN X (10 epochs ≈ 15 h). This script
times driving-model training steps on random frames, each frame encoded once per batch
(shared-frame batches: runs of windows, ~B + 12 frames per batch) against naive batches (4
frames per window), in fp32 and in bf16 autocast with channels-last tensors, then inference
samples/s (``predict``: every frame encoded once, the heads over the cached features) in both.

Without CUDA it says so and runs the tiny test preset (``testing.tiny_preset``, 16 px) for a few
steps on the CPU — proof that the script works, not the GPU measurement it is for. ``--tiny``
forces that configuration anywhere (the test runs it).
"""
from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_train import fake_data  # noqa: E402

from drivefail_core.models import RCNet  # noqa: E402
from drivefail_core.training import driving_loss, get_preset, predict  # noqa: E402


def _sync(device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _autocast(device, bf16: bool):
    """bf16 autocast on a GPU; on a CPU (oneDNN has no bf16 LSTM here) the channels-last
    layout alone, so the CPU run still walks the same code."""
    if bf16 and device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()


def _layout(model, bf16: bool):
    """channels-last weights with bf16 (the tensor-core layout); contiguous otherwise."""
    return model.to(memory_format=torch.channels_last if bf16 else torch.contiguous_format)


def train_rate(model, data, preset, steps, device, *, naive: bool, bf16: bool) -> float:
    """Training samples/s (windows per second of optimizer steps)."""
    _layout(model, bf16).train()
    opt = torch.optim.Adam(model.parameters(), lr=preset.lr,
                           fused=device.type == "cuda")  # as training.fit on a GPU
    batches = data.epoch_batches(preset.batch_size, preset.run_length, 0, 0)
    n, seconds = 0, 0.0
    warm = 3 if device.type == "cuda" else 1
    for i in range(steps + warm):
        b = data.batch(batches[i % len(batches)], preset.crop, train=True, naive=naive)
        b = {k: v.to(device, non_blocking=True) for k, v in b.items()}
        if bf16:
            b["frames"] = b["frames"].contiguous(memory_format=torch.channels_last)
        _sync(device)
        t0 = time.perf_counter()
        with _autocast(device, bf16):
            out = model(b["frames"], b["idx"], b["steer_past"], b["speed_past"])
        loss, _ = driving_loss({k: v.float() for k, v in out.items()}, b)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        _sync(device)
        if i >= warm:
            seconds += time.perf_counter() - t0
            n += len(b["idx"])
    return n / seconds


def infer_rate(model, data, preset, n: int, device, *, bf16: bool) -> float:
    """Inference samples/s over one drive's first ``n`` frames (each encoded once)."""
    _layout(model, bf16).eval()
    fr, st, sp = data.frames[0][:n], data.steer[0][:n], data.speed[0][:n]
    with _autocast(device, bf16):
        predict(model, fr[:16], st[:16], sp[:16], preset.crop, device=device)  # warm-up
        _sync(device)
        t0 = time.perf_counter()
        predict(model, fr, st, sp, preset.crop, device=device)
        _sync(device)
    return (n - 4) / (time.perf_counter() - t0)  # windows t = 4 … n−1


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=50, help="timed training steps per setting")
    p.add_argument("--tiny", action="store_true",
                   help="the tiny test preset on whatever device (what runs without a GPU)")
    a = p.parse_args(argv)
    cuda = torch.cuda.is_available()
    device = torch.device("cuda" if cuda else "cpu")
    tiny = a.tiny or not cuda
    if cuda:
        torch.backends.cudnn.benchmark = True
        torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = False  # fp32 is fp32
        print(f"GPU: {torch.cuda.get_device_name(0)}")
    else:
        print("NOTE: no CUDA device: these are CPU figures of the tiny test preset, to show the "
              "script works — not the paper-preset GPU measurement this script is for.")
    if tiny:
        from drivefail_core.testing import tiny_preset

        preset, steps, frames_per_drive = tiny_preset(), min(a.steps, 3), 60
    else:
        preset, steps, frames_per_drive = get_preset("paper"), a.steps, 400
    data = fake_data(2, frames_per_drive, preset.resize)
    torch.manual_seed(0)
    model = RCNet(preset.encoder, "driving", dropout=preset.dropout).to(device)
    fast = ("bf16 + channels-last" if cuda and torch.cuda.is_bf16_supported()
            else "fp32 channels-last (no bf16 on CPU)" if not cuda else None)
    settings = [("fp32", False)] + ([(fast, True)] if fast else [])
    print(f"{'tiny' if tiny else 'paper'} preset: {preset.encoder} at {preset.crop} px, batch "
          f"{preset.batch_size} in runs of {preset.run_length}, {steps} steps on {device}")
    rows = {}
    for name, bf16 in settings:
        shared = train_rate(model, data, preset, steps, device, naive=False, bf16=bf16)
        naive = train_rate(model, data, preset, steps, device, naive=True, bf16=bf16)
        infer = infer_rate(model, data, preset, frames_per_drive, device, bf16=bf16)
        rows[name] = (shared, naive, infer)
        print(f"  {name:<36} training {shared:9.1f} samples/s (naive 4 frames/window "
              f"{naive:9.1f}, encoder-once speed-up {shared / naive:.2f}x); inference "
              f"{infer:9.1f} samples/s")
    if len(rows) == 2:
        (s32, _, i32), (s16, _, i16) = rows.values()
        print(f"  {fast} / fp32: training {s16 / s32:.2f}x, inference {i16 / i32:.2f}x")
    print("  paper (GTX TITAN X, fp32): ~9 samples/s training")
    return 0


if __name__ == "__main__":
    sys.exit(main())
