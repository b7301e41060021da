"""The demo, built for real (about 3–5 minutes on 2 cores), must show the paper's finding.

This is the issue's acceptance check, run in CI: the learned failure predictor removes more
failures than regular-interval handover and MC dropout at every budget from 10 % to 40 %, for
all three of the paper's thresholds, on Dataset 3 of the embedded demo — and `metrics.json`
reproduces exactly from `frames.parquet` through the public API.
"""
import json
import math
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as `drivefail demo` does, if torch is not loaded yet

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import drivefail_core as dfc  # noqa: E402
from drivefail_core.pipeline import build_demo  # noqa: E402

pytestmark = pytest.mark.slow

PAPER = [(5.0, 2.0), (7.0, 3.0), (10.0, 5.0)]


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("demo-root")
    build_demo(data_root=root, verbose=False)
    return dfc.open_run("demo", data_root=root)


def test_learned_beats_baselines_at_every_paper_budget(demo_run):
    frames = demo_run.frames
    budgets = np.round(np.arange(0.10, 0.401, 0.05), 2)
    segment = frames["drive_id"].to_numpy()
    for t_a, t_s in PAPER:
        g = dfc.failure_flags(frames["steer_deg"].to_numpy(), frames["steer_pred_deg"].to_numpy(),
                              frames["speed_kmh"].to_numpy(), frames["speed_pred_kmh"].to_numpy(),
                              t_a, t_s)
        assert 0 < g.mean() < 0.5, (t_a, t_s, g.mean())
        head = next(h for h in demo_run.hazard_heads
                    if h["t_a"] == t_a and h["t_s"] == t_s and h.get("kind", "paper") == "paper")
        learned = dfc.failure_reduction(frames[head["column"]].to_numpy(), g, budgets)
        mc = dfc.failure_reduction(frames["mc_score"].to_numpy(), g, budgets)
        regular = dfc.regular_interval_reduction(g, budgets)
        assert np.all(learned > regular), (t_a, t_s, learned, regular)
        assert np.all(learned > mc), (t_a, t_s, learned, mc)
        assert segment.size == g.size


def test_metrics_json_reproduces_from_frames(demo_run):
    stored = json.loads((demo_run.path / "metrics.json").read_text())
    recomputed = json.loads(json.dumps(dfc.compute_metrics(demo_run.frames, demo_run.meta)))
    assert recomputed == stored
    # and the headline numbers from the bare equations, not only through compute_metrics
    frames = demo_run.frames
    for entry in stored["thresholds"]:
        g = dfc.failure_flags(frames["steer_deg"].to_numpy(), frames["steer_pred_deg"].to_numpy(),
                              frames["speed_kmh"].to_numpy(), frames["speed_pred_kmh"].to_numpy(),
                              entry["t_a"], entry["t_s"])
        r = dfc.failure_reduction(frames[entry["column"]].to_numpy(), g, stored["budgets"])
        assert np.allclose(r, [math.nan if v is None else v for v in entry["reduction"]["learned"]],
                           equal_nan=True)


def test_demo_is_idempotent(demo_run):
    before = (demo_run.path / "run.json").read_text()
    build_demo(data_root=demo_run.path.parent.parent, verbose=False)
    assert (demo_run.path / "run.json").read_text() == before
