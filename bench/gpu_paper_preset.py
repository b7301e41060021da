"""Training speed of the `paper` preset (ResNet34 at 224 px, batch 32, Adam) on a GPU.

    python bench/gpu_paper_preset.py [--steps 50] [--amp]

The paper trained at about 9 samples/s on a GeForce GTX TITAN X (10 epochs ≈ 15 h). This script
times driving-model training steps on random frames with shared-frame batches (runs of 8 windows,
~B + 12 frames per batch) and, for comparison, naive batches (4·B frames), then inference
frames/s. Without CUDA it runs 2 steps on the CPU to show that it works and says so.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_train import fake_data  # noqa: E402

from drivefail_core.models import RCNet  # noqa: E402
from drivefail_core.training import driving_loss, get_preset, predict  # noqa: E402


def rate(model, data, preset, steps, device, naive, amp) -> float:
    opt = torch.optim.Adam(model.parameters(), lr=preset.lr, fused=True)  # as training.fit
    batches = data.epoch_batches(preset.batch_size, preset.run_length, 0, 0)
    scaler = torch.amp.GradScaler(enabled=amp and device.type == "cuda")
    n, seconds = 0, 0.0
    warm = 3 if device.type == "cuda" else 1
    for i in range(steps + warm):
        b = data.batch(batches[i % len(batches)], preset.crop, train=True, naive=naive)
        b = {k: v.to(device, non_blocking=True) for k, v in b.items()}
        if device.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        with torch.autocast(device.type, enabled=amp and device.type == "cuda"):
            out = model(b["frames"], b["idx"], b["steer_past"], b["speed_past"])
            loss, _ = driving_loss({k: v.float() for k, v in out.items()}, b)
        opt.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()
        if device.type == "cuda":
            torch.cuda.synchronize()
        if i >= warm:
            seconds += time.perf_counter() - t0
            n += len(b["idx"])
    return n / seconds


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--amp", action="store_true", help="bfloat16/float16 autocast")
    a = p.parse_args()
    cuda = torch.cuda.is_available()
    device = torch.device("cuda" if cuda else "cpu")
    steps = a.steps if cuda else 2
    if cuda:
        torch.backends.cudnn.benchmark = True
        print(f"GPU: {torch.cuda.get_device_name(0)}")
    else:
        print("NOTE: no CUDA device: running 2 CPU steps only to show the script works; the "
              "figures below are CPU figures, not the GPU measurement this script is for.")
    preset = get_preset("paper")
    data = fake_data(2, 200, preset.resize)
    torch.manual_seed(0)
    model = RCNet(preset.encoder, "driving", dropout=preset.dropout).to(device)
    model.train()
    shared = rate(model, data, preset, steps, device, naive=False, amp=a.amp)
    naive = rate(model, data, preset, steps, device, naive=True, amp=a.amp)
    print(f"paper preset: {preset.encoder} at {preset.crop} px, batch {preset.batch_size}, "
          f"{'AMP' if a.amp else 'fp32'}, {steps} steps on {device}")
    print(f"training, shared frames : {shared:8.1f} samples/s")
    print(f"training, naive 4/window: {naive:8.1f} samples/s   (speed-up {shared / naive:.2f}x)")
    print("paper (GTX TITAN X)     :      ~9 samples/s")
    fr, st, sp = data.frames[0], data.steer[0], data.speed[0]
    n = len(fr) if cuda else 16
    predict(model, fr[:16], st[:16], sp[:16], preset.crop, device=device)
    if cuda:
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    predict(model, fr[:n], st[:n], sp[:n], preset.crop, device=device)
    if cuda:
        torch.cuda.synchronize()
    print(f"inference               : {n / (time.perf_counter() - t0):8.1f} frames/s")


if __name__ == "__main__":
    main()
