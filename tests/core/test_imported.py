"""Bring your own driving model, end to end (drivefail_core/imported.py): a lagged, low-passed
copy of the human as the "model", on tiny world drives with video and on the real comma2k19
segment cut by time (no video); failure labels from its predictions, a failure predictor
trained on them, a run on Dataset 3 (docs/models.md, "Bring your own driving model")."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drivefail_core.cli import main
from drivefail_core.constants import FIRST_T
from drivefail_core.metrics import mae
from drivefail_core.training import load_checkpoint
from drivefail_core.runs import compute_metrics, open_run
from drivefail_core.sources import load_dataset
from drivefail_core.testing import imported_example, write_lagged_predictions

@pytest.fixture(scope="module")
def example(tmp_path_factory):
    root = tmp_path_factory.mktemp("byom")
    return root, imported_example(root)


def _table_on_grid(path: Path, drive) -> dict:
    """The prediction table interpolated onto the drive's evaluated rows, independently."""
    t = pd.read_csv(path)
    grid = drive.signals["t"].to_numpy()[FIRST_T:]
    return {c: np.interp(grid, t["t"], t[c]) for c in ("steer_pred_deg", "speed_pred_kmh")}


def test_world_run_scores_the_imported_model_with_a_camera_predictor(example):
    root, runs = example
    run = open_run(runs["byom-world"])
    drives, splits = load_dataset(root / "world")
    cfg = run.meta["config"]
    assert cfg["driving_model"] == "imported" and cfg["failure_inputs"] == "camera"
    assert cfg["predictions"] == str((root / "byom-world-predictions").resolve())
    assert run.meta["mc_passes"] == 0 and "mc_score" not in run.frames.columns
    # the run's predictions are the table's, on Dataset 3's rows
    d3 = drives[splits["3"][0]]
    want = _table_on_grid(root / "byom-world-predictions" / f"{d3.drive_id}.csv", d3)
    f = run.frames[run.frames["drive_id"] == d3.drive_id]
    for c, v in want.items():
        np.testing.assert_allclose(f[c], v)
    # the labels were the imported model's failures on Dataset 2
    state = load_checkpoint(run.path / "models" / "failure.pt")
    d2 = drives[splits["2"][0]]
    p2 = _table_on_grid(root / "byom-world-predictions" / f"{d2.drive_id}.csv", d2)
    assert state["labels"]["dataset2_mae"]["steer_deg"] == pytest.approx(
        mae(d2.signals["steer_deg"].to_numpy()[FIRST_T:], p2["steer_pred_deg"]))
    assert not state["config"]["frozen_encoder"]  # no driving model's CNN to keep
    # the camera ablation beside it, and the video for the explorer
    assert run.meta["baseline_heads"] and {"video", "video_frame"} <= set(run.frames.columns)
    assert (run.path / f["video"].iloc[0]).is_file()
    metrics = json.loads((run.path / "metrics.json").read_text())
    assert metrics == json.loads(json.dumps(compute_metrics(run.frames, run.meta)))
    paper = [t for t in metrics["thresholds"] if t["kind"] == "paper"]
    assert "mc_dropout" not in paper[0]["reduction"] and "learned" in paper[0]["reduction"]


def test_comma2k19_blocks_give_a_signals_only_run(example):
    root, runs = example
    if "byom-comma" not in runs:
        pytest.skip("the comma2k19 fixture segment is not on this machine")
    run = open_run(runs["byom-comma"])
    assert run.meta["config"]["failure_inputs"] == "signals"
    assert not {"video", "video_frame"} & set(run.frames.columns)
    assert not run.meta["baseline_heads"]  # the failure predictor is the signals-only one
    drives, splits = load_dataset(root / "comma")
    (block,) = splits["3"]
    parent, (a, b) = drives[block].meta["block_of"], drives[block].meta["block_rows"]
    table = pd.read_csv(root / "byom-comma-predictions" / f"{parent}.csv")
    grid = drives[parent].signals["t"].to_numpy()[a + FIRST_T:b]  # the recording's clock
    np.testing.assert_allclose(run.frames["steer_pred_deg"],
                               np.interp(grid, table["t"], table["steer_pred_deg"]))
    np.testing.assert_allclose(run.frames["steer_deg"],
                               drives[parent].signals["steer_deg"].to_numpy()[a + FIRST_T:b])


def test_cli_example_from_the_readme(tmp_path, capsys):
    """The README's commands on a tiny dataset: split, the model's tables, evaluate, report."""
    from drivefail_core.testing import make_tiny_dataset

    ds = make_tiny_dataset(tmp_path / "ds")
    assert main(["split", str(ds), "--by", "drive", "--force"]) == 0
    preds = write_lagged_predictions(ds, tmp_path / "preds")
    root = tmp_path / "root"
    assert main(["--data-root", str(root), "evaluate", str(ds), "--predictions", str(preds),
                 "--run-id", "mine", "--epochs", "1"]) == 0
    out = capsys.readouterr().out
    assert "run mine" in out and "failure predictor: camera-based" in out and "MC" not in out
    assert main(["--data-root", str(root), "report", "mine"]) == 0
    assert "n/a" in capsys.readouterr().out  # no MC dropout for an imported model


def test_cli_comma2k19_flow_from_the_readme(comma, tmp_path, capsys):
    """The README's signals-only commands: the real segment, split by time, evaluated."""
    assert main(["split", str(comma), "--by", "time", "--block-s", "20"]) == 0
    assert "no row shared" in capsys.readouterr().out
    preds = write_lagged_predictions(comma, tmp_path / "preds")
    assert main(["--data-root", str(tmp_path / "root"), "evaluate", str(comma),
                 "--predictions", str(preds), "--run-id", "comma"]) == 0
    assert "failure predictor: signals-only" in capsys.readouterr().out
    assert open_run("comma", data_root=tmp_path / "root").meta["config"]["failure_inputs"] == "signals"


def test_alarm_thresholds_of_a_run_without_mc_dropout(example):
    from drivefail_core import alarm_thresholds

    _, runs = example
    run = open_run(runs["byom-world"])
    paper = [h for h in run.hazard_heads if h["kind"] == "paper"]
    out = alarm_thresholds(run.frames, paper, 5.0)
    methods = set(out["heads"][paper[0]["column"]])
    assert "learned" in methods and "steer_rate" in methods and "mc_dropout" not in methods
