"""Frame reading and make_drive figures. Prints ratios against baselines measured in the same run.

    nice python bench/bench_frames.py

1. read_video_frames (auto: sequential when dense, seeking when sparse) vs always-seek and
   always-sequential, for several densities of wanted frames, on an mp4v video like the ones
   drivefail writes (OpenCV's mp4v: a key frame every 12 frames).
2. make_drive on one hour at 100 Hz (360,000 rows) vs the bare np.interp passes it needs.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from drivefail_core import frames
from drivefail_core.drive import make_drive


def write_video(path: Path, n: int, w=640, h=360, fps=20) -> Path:
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    for i in range(n):
        vw.write(np.roll(base, 4 * i, axis=1))
    vw.release()
    return path


def timed(fn, repeat=5) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def bench_video(path: Path, n: int) -> None:
    print(f"video: {path.name}, {n} frames 640x360 mp4v")

    def forced(kind):
        def run(idx):
            cap = cv2.VideoCapture(str(path))
            try:
                read = frames._sequential if kind == "seq" else frames._seeking
                wanted = np.unique(idx)
                return frames._stack(read(cap, path, wanted), len(wanted),
                                     lambda img: frames._prepare(img, None))
            finally:
                cap.release()
        return run

    print(f"{'every k-th frame':>17} {'frames':>7} {'auto s':>8} {'seek s':>8} {'seq s':>8} "
          f"{'auto/best':>9}")
    for k in (1, 4, 12, 24, 48, 150):
        idx = np.arange(0, n, k)
        t_auto = timed(lambda: frames.read_video_frames(path, idx))
        t_seek = timed(lambda: forced("seek")(idx))
        t_seq = timed(lambda: forced("seq")(idx))
        print(f"{k:>17} {len(idx):>7} {t_auto:8.3f} {t_seek:8.3f} {t_seq:8.3f} "
              f"{t_auto / min(t_seek, t_seq):9.2f}")


def bench_make_drive() -> None:
    n = 360_000
    t = np.arange(n) / 100.0
    df = pd.DataFrame({"t": t, "steer_deg": 30 * np.sin(t / 7), "speed_kmh": 50 + 10 * np.cos(t / 9),
                       "lat": 47.3 + t * 1e-6, "lon": 8.5 + t * 1e-6})
    df.loc[np.arange(5, n, 1000), "speed_kmh"] = np.nan  # a missing sample every 10 s
    grid = np.arange(0, t[-1], 0.25)

    def bare():
        for c in ("steer_deg", "speed_kmh", "lat", "lon"):
            x = df[c].to_numpy()
            ok = ~np.isnan(x)
            np.interp(grid, t[ok], x[ok])

    t_make = timed(lambda: make_drive(df, drive_id="b", source="bench", file="bench"))
    t_bare = timed(bare)
    print(f"make_drive, {n:,} rows at 100 Hz -> {len(grid):,} at 4 Hz: {t_make * 1e3:.1f} ms; "
          f"bare interpolation {t_bare * 1e3:.1f} ms; ratio {t_make / t_bare:.2f}")


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as d:
        n = 600
        bench_video(write_video(Path(d) / "bench.mp4", n), n)
    bench_make_drive()
