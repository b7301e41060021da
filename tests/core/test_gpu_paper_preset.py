"""bench/gpu_paper_preset.py runs anywhere: without CUDA it says so and times the tiny preset on
the CPU (training with frames encoded once and naive, inference), in both layouts."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[2]


def test_tiny_mode_runs_and_reports_samples_per_second():
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, str(REPO / "bench" / "gpu_paper_preset.py"), "--tiny",
                        "--steps", "2"], capture_output=True, text=True, timeout=300, env=env,
                       cwd=REPO)
    assert r.returncode == 0, r.stderr[-3000:]
    out = r.stdout
    assert "tiny preset" in out
    if not torch.cuda.is_available():
        assert "NOTE: no CUDA device" in out
    rates = re.findall(r"training\s+([\d.]+) samples/s .*inference\s+([\d.]+) samples/s", out)
    assert len(rates) == 2, out  # fp32, then the fast layout
    assert all(float(x) > 0 for pair in rates for x in pair)
