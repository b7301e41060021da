"""The demo, built for real (about 4–8 minutes on 2 cores), must show what docs/models.md says
it shows ("The demo's claims"), read from `frames.parquet` with the public API:

- Dataset 3 is large enough (≥ 150 fresh onsets per paper threshold) and drives streets that
  Datasets 1 and 2 never drive (overlap 0);
- the paper's finding: the learned failure predictor removes more failures than regular-interval
  handover and MC dropout at every budget from 10 % to 40 %, for the three paper thresholds;
- the fair comparison of issue 10, as far as it holds (the claims below; what does not hold is
  listed in docs/models.md, not asserted): the onset head puts more fresh onsets in the
  handed-over frames than every input heuristic, and the now head more failing frames;
- `metrics.json` reproduces exactly from `frames.parquet`, and the demo is idempotent.
"""
import json
import math
import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as `drivefail demo` does, if torch is not loaded yet

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

import drivefail_core as dfc  # noqa: E402
from drivefail_core.baselines import input_baselines, threshold_baselines  # noqa: E402
from drivefail_core.constants import PAPER_THRESHOLDS  # noqa: E402
from drivefail_core.baselines import learned_scores  # noqa: E402
from drivefail_core.events import fresh_onsets  # noqa: E402
from drivefail_core.pipeline import build_demo  # noqa: E402

pytestmark = pytest.mark.slow

BUDGETS = [0.10, 0.25, 0.40]
HEURISTICS = ("steer_rate", "steer_mag", "speed_change", "persistence")
MIN_ONSETS = 150


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("demo-root")
    build_demo(data_root=root, verbose=False)
    return dfc.open_run("demo", data_root=root)


def _curves(run, th):
    """(scores by name, failure flags g, fresh onsets) of threshold ``th`` on Dataset 3."""
    f = run.frames
    g = dfc.failure_flags(f["steer_deg"].to_numpy(), f["steer_pred_deg"].to_numpy(),
                          f["speed_kmh"].to_numpy(), f["speed_pred_kmh"].to_numpy(),
                          th.t_a_deg, th.t_s_kmh)
    scores = {**learned_scores(f, th.column), **input_baselines(f),
              **threshold_baselines(f, th.t_a_deg, th.t_s_kmh)}
    return scores, g, fresh_onsets(g, pd.factorize(f["drive_id"])[0])


def test_dataset3_is_large_enough_and_new(demo_run):
    for th in PAPER_THRESHOLDS:
        _, g, onsets = _curves(demo_run, th)
        assert onsets.sum() >= MIN_ONSETS, (th.label, int(onsets.sum()))
        assert 0 < g.mean() < 0.5, (th.label, g.mean())
    dataset = json.loads((demo_run.path.parent.parent / "demo-dataset" / "dataset.json")
                         .read_text())
    assert dataset["overlap"]["share"] == 0.0 and dataset["overlap"]["dataset3_road_km"] > 0


def test_learned_beats_baselines_at_every_paper_budget(demo_run):
    frames = demo_run.frames
    budgets = np.round(np.arange(0.10, 0.401, 0.05), 2)
    for th in PAPER_THRESHOLDS:
        scores, g, _ = _curves(demo_run, th)
        learned = dfc.failure_reduction(scores["learned"], g, budgets)
        mc = dfc.failure_reduction(frames["mc_score"].to_numpy(), g, budgets)
        regular = dfc.regular_interval_reduction(g, budgets)
        assert np.all(learned > regular), (th.label, learned, regular)
        assert np.all(learned > mc), (th.label, learned, mc)


def test_onset_head_foresees_more_fresh_onsets_than_every_heuristic(demo_run):
    """Fresh onsets among the handed-over frames, at 10 / 25 / 40 %: the head trained for a
    fresh onset at t against each input heuristic and against the failure predictor's own
    heads for a failure at t and within 2 s, which spend the budget inside episodes."""
    for th in PAPER_THRESHOLDS:
        scores, _, onsets = _curves(demo_run, th)
        ours = dfc.failure_reduction(scores["learned_onset"], onsets, BUDGETS)
        for rival in HEURISTICS + ("learned", "learned_now"):
            theirs = dfc.failure_reduction(scores[rival], onsets, BUDGETS)
            assert np.all(ours > theirs), (th.label, rival, ours, theirs)


def test_now_head_removes_more_failing_frames_than_every_heuristic(demo_run):
    """Failing frames among the handed-over frames at 25 / 40 %. (At 10 % the failing frames
    outnumber the budget and every good ranking sits at the oracle's ceiling: not claimed.)"""
    for th in PAPER_THRESHOLDS:
        scores, g, _ = _curves(demo_run, th)
        ours = dfc.failure_reduction(scores["learned_now"], g, BUDGETS[1:])
        for rival in HEURISTICS:
            theirs = dfc.failure_reduction(scores[rival], g, BUDGETS[1:])
            assert np.all(ours > theirs), (th.label, rival, ours, theirs)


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
