"""Benchmark `drivefail generate` at demo size and print frames/s, total time and the data's stats.

    python bench/bench_generate.py                 # 6 drives × 10 min = 14,400 frames, all cores
    python bench/bench_generate.py --drives 3 --minutes 2 --workers 1

Also prints a baseline measured in the same run on one core — the mp4v encoder alone on frames
already rendered — so the render+simulate cost can be read as a ratio on a noisy machine, and
the percentiles of |steer_deg| and speed_kmh and the GPS distance to the road centrelines.
Target (issues 3 and 11): the demo size in ≤ 60 s on 2 cores (≥ 240 frames/s).
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def cpu_s() -> float:
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def encoder_baseline(frames: np.ndarray, folder: Path) -> float:
    """Frames/s of the mp4v encoder alone, one core."""
    import cv2

    cv2.setNumThreads(1)
    w = cv2.VideoWriter(str(folder / "baseline.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 4,
                        (frames.shape[2], frames.shape[1]))
    t = time.perf_counter()
    for _ in range(3):
        for f in frames:
            w.write(f)
    w.release()
    return 3 * len(frames) / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--drives", type=int, default=6)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", default=None, help="keep the dataset in this folder")
    args = ap.parse_args()

    from drivefail_core.world.generate import generate_dataset
    from drivefail_core.world.network import load_network

    tmp = Path(tempfile.mkdtemp(prefix="bench-generate-"))
    out = Path(args.keep) if args.keep else tmp / "ds"
    net = load_network()  # warm the cache: a user's first run parses once (~1.5 s)
    c0, t0 = cpu_s(), time.perf_counter()
    generate_dataset(out, drives=args.drives, minutes=args.minutes, seed=args.seed,
                     workers=args.workers, overwrite=True)
    wall = time.perf_counter() - t0
    cpu = cpu_s() - c0
    sig = pd.concat([pd.read_parquet(p) for p in sorted(out.glob("*/signals.parquet"))])
    frames = len(sig)
    video_mb = sum(p.stat().st_size for p in out.glob("*/video.mp4")) / 2**20

    import cv2

    cap = cv2.VideoCapture(str(next(out.glob("*/video.mp4"))))
    sample = []
    while len(sample) < 200 and cap.grab():
        sample.append(cap.retrieve()[1])
    enc_fps = encoder_baseline(np.stack(sample), tmp)

    cores = len(os.sched_getaffinity(0))
    print(f"dataset: {args.drives} drives × {args.minutes:g} min = {frames} frames at 4 Hz "
          f"({frames / 4 / 60:.1f} min), {video_mb:.1f} MiB of video")
    print(f"total wall time: {wall:.1f} s on {cores} cores  →  {frames / wall:.0f} frames/s "
          f"(target ≥ 240 frames/s, demo ≤ 60 s)")
    print(f"CPU time: {cpu:.1f} s  →  {1000 * cpu / frames:.2f} ms of CPU per frame "
          f"({frames / cpu:.0f} frames/s per fully available core)")
    print(f"baseline, mp4v encoder alone on one core: {enc_fps:.0f} frames/s; the whole "
          f"generator costs {enc_fps * cpu / frames:.1f}× the encoder per frame")
    a = np.abs(sig["steer_deg"].to_numpy())
    v = sig["speed_kmh"].to_numpy()
    q = [5, 50, 95, 99]
    print("|steer_deg| p5/p50/p95/p99: " + " / ".join(f"{x:.1f}" for x in np.percentile(a, q)))
    print("speed_kmh   p5/p50/p95/p99: " + " / ".join(f"{x:.1f}" for x in np.percentile(v, q)))
    print(f"stopped (< 1 km/h): {100 * (v < 1).mean():.1f} % of frames; following a lead "
          f"vehicle < 50 m: {100 * (sig['scene_lead_dist_m'] < 50).mean():.1f} %; "
          f"pedestrian in view: {100 * sig['scene_pedestrian'].mean():.1f} %")
    for col in ("scene_light", "scene_weather", "scene_turn", "scene_hazard"):
        share = sig[col].value_counts(normalize=True)
        print(f"{col}: " + ", ".join(f"{k} {100 * x:.0f} %" for k, x in share.items()))
    import json

    info = json.loads((out / "dataset.json").read_text())
    print(f"route choice: {100 * sig['scene_route_choice'].mean():.1f} % of frames; Dataset 3 "
          f"drives {info['overlap']['dataset3_road_km']} km of road, "
          f"{100 * info['overlap']['share']:.0f} % of it also in Datasets 1/2")
    seg = net.centreline_segments()
    p = net.to_local(sig["lat"].to_numpy()[::7], sig["lon"].to_numpy()[::7])
    a_, b_ = seg[:, 0], seg[:, 1]
    d = b_ - a_
    dist = []
    for chunk in np.array_split(p, max(1, len(p) // 500)):
        t = ((chunk[:, None] - a_[None]) * d[None]).sum(-1) / np.maximum((d * d).sum(-1), 1e-12)
        qq = a_[None] + np.clip(t, 0, 1)[..., None] * d[None]
        dist.append(np.sqrt(((chunk[:, None] - qq) ** 2).sum(-1)).min(axis=1))
    dist = np.concatenate(dist)
    print(f"GPS to nearest road centreline: median {np.median(dist):.2f} m, "
          f"p95 {np.percentile(dist, 95):.2f} m")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
