"""End to end on tiny drives: train → evaluate → run; the demo's idempotence; the CLI."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from drivefail_core import cli, pipeline, training
from drivefail_core.evaluation import evaluate
from drivefail_core.runs import compute_metrics, hazard_column, list_runs, open_run
from drivefail_core.sources import load_dataset

from drivefail_core.testing import make_tiny_dataset, tiny_preset


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("e2e")
    ds = make_tiny_dataset(root / "ds", n_drives=3, n=48)
    drives, splits = load_dataset(ds)
    for member in (0, 1):  # an ensemble of two driving models
        training.train_driving(drives, splits, root / "models", preset=tiny_preset(), member=member)
    preset = training.get_preset(tiny_preset(), now_heads=True, onset_heads=True,
                                 failure_signals="rates")
    for camera in (True, False):
        training.train_failure(drives, splits, root / "models", preset=preset, camera=camera)
    return root, ds, drives, splits


def test_evaluation_writes_a_complete_run(trained):
    root, ds, drives, splits = trained
    path = evaluate(drives, splits, root / "models", root / "data", run_id="tiny", source=str(ds),
                    mc_passes=3)
    run = open_run("tiny", data_root=root / "data")
    f = run.frames
    d3 = drives[splits["3"][0]]
    assert len(f) == len(d3) - 4 and (f["frame"].to_numpy() == np.arange(4, len(d3))).all()
    for c in ("drive_id", "frame", "t", "lat", "lon", "steer_deg", "steer_pred_deg", "speed_kmh",
              "speed_pred_kmh", "mc_score", "video", "video_frame", "scene_road"):
        assert c in f.columns, c
    np.testing.assert_allclose(f["steer_deg"], d3.signals["steer_deg"].iloc[4:])
    assert (f["mc_score"] > 0).all()
    meta = run.meta
    assert meta["mc_passes"] == 3 and meta["config"]["preset"] == "cpu"
    assert "driving" in meta["history"] and "failure" in meta["history"]
    kinds = {h["kind"] for h in meta["hazard_heads"]}
    assert kinds == {"paper", "grid"}
    paper = [h["column"] for h in meta["hazard_heads"] if h["kind"] == "paper"]
    assert paper == [hazard_column(5, 2), hazard_column(7, 3), hazard_column(10, 5)]
    # one column per grid cell (cells on a paper threshold use the paper head's column)
    grid = meta["grid"]
    assert len(meta["hazard_heads"]) == len(grid["t_a"]) * len(grid["t_s"])
    # the grid is monotone: a looser threshold never has a higher hazard probability
    ta, ts = grid["t_a"], grid["t_s"]
    grid_heads = {(h["t_a"], h["t_s"]): h["column"] for h in meta["hazard_heads"] if h["kind"] == "grid"}
    for i in range(1, len(ta)):
        for j in range(len(ts)):
            a, b = grid_heads.get((ta[i - 1], ts[j])), grid_heads.get((ta[i], ts[j]))
            if a and b:
                assert (f[b] <= f[a] + 1e-9).all()
    # metrics.json reproduces exactly from frames.parquet with the public API
    stored = json.loads((path / "metrics.json").read_text())
    assert json.loads(json.dumps(compute_metrics(f, meta))) == stored
    # the frame images are reachable through the run
    img = run.read_frames(d3.drive_id, f["video_frame"].to_numpy()[:3])
    assert img.shape[0] == 3 and img.dtype == np.uint8
    assert (path / "models" / "driving.pt").is_file()
    assert (path / "models" / "failure-signals.pt").is_file()


def test_evaluation_writes_the_baselines_and_alarm_thresholds(trained):
    from drivefail_core.events import alarm_threshold_for_far
    from drivefail_core.metrics import failure_flags

    root, ds, drives, splits = trained
    evaluate(drives, splits, root / "models", root / "data", run_id="base", source=str(ds),
             mc_passes=3)
    run = open_run("base", data_root=root / "data")
    f, meta = run.frames, run.meta
    paper = [h for h in meta["hazard_heads"] if h["kind"] == "paper"]
    # the signals-only predictor: one column per paper head, listed in baseline_heads
    assert meta["baseline_heads"] == [{**h, "column": "signals_" + h["column"],
                                       "kind": "signals_only"} for h in paper]
    for h in meta["baseline_heads"]:
        assert ((f[h["column"]] >= 0) & (f[h["column"]] <= 1)).all()
        assert not np.allclose(f[h["column"]], f[h["column"].removeprefix("signals_")])
    # the heads for a failure and a fresh onset at t itself, of both predictors
    assert [h["column"] for h in meta["now_heads"]] == [
        prefix + h["column"] for prefix in ("now_", "onset_", "signals_now_", "signals_onset_")
        for h in paper]
    assert {h["kind"] for h in meta["now_heads"]} == {"now", "onset", "signals_only_now",
                                                      "signals_only_onset"}
    for h in meta["now_heads"]:
        assert h["horizon"] == 0 and ((f[h["column"]] >= 0) & (f[h["column"]] <= 1)).all()
    # MC dropout per channel (deg, km/h), and the ensemble's spread
    for c in ("mc_sigma_steer_deg", "mc_sigma_speed_kmh", "ensemble_score"):
        assert (f[c] > 0).all(), c
    norm = training.load_checkpoint(root / "models" / "driving.pt")["norm"]
    np.testing.assert_allclose(f["mc_score"], f["mc_sigma_steer_deg"] / norm["steer_std"]
                               + f["mc_sigma_speed_kmh"] / norm["speed_std"], rtol=1e-5)
    assert meta["config"]["ensemble_members"] == 2
    # alarm thresholds: chosen on the validation part of Dataset 2, at 1, 5 and 10 per hour
    alarms = meta["alarm_thresholds"]
    assert alarms["dataset"] == "2" and alarms["part"] == "validation"
    assert set(alarms["by_far"]) == {"1", "5", "10"} and alarms["heads"] == alarms["by_far"]["5"]
    for h in paper:
        chosen = alarms["by_far"]["10"][h["column"]]
        assert {"learned", "signals_only", "learned_now", "signals_only_now", "mc_dropout",
                "ensemble", "steer_rate"} <= set(chosen)
    # … and reproduce from the validation rows the failure predictor recorded
    fail = training.load_checkpoint(root / "models" / "failure.pt")
    d2 = drives[splits["2"][0]]
    v0, v1 = fail["validation"]["rows"][d2.drive_id]
    assert v1 == len(d2) and v0 > len(d2) * 0.7
    from drivefail_core.evaluation import _Models, _validation_table

    models = _Models(root / "models", 3, "cpu")
    val = _validation_table(models, drives, splits, root / "models")
    assert len(val) == v1 - v0 and (val["frame"].to_numpy() == np.arange(v0, v1)).all()
    col = paper[0]["column"]
    g = failure_flags(val["steer_deg"], val["steer_pred_deg"], val["speed_kmh"],
                      val["speed_pred_kmh"], paper[0]["t_a"], paper[0]["t_s"])
    want = alarm_threshold_for_far(val[col].to_numpy(), g, val["drive_id"].to_numpy(), 1.0)
    got = alarms["by_far"]["1"][col]["learned"]
    assert (got is None and not np.isfinite(want)) or got == pytest.approx(want)
    # where the preset's choices are made: the held-out rows of Datasets 1 and 2, nothing else
    from drivefail_core.evaluation import validation_table

    both = validation_table(drives, splits, root / "models", mc_passes=3)
    drv = training.load_checkpoint(root / "models" / "driving.pt")["validation"]["rows"]
    held = {**drv, **fail["validation"]["rows"]}
    assert set(both["drive_id"]) == set(held) and not set(both["drive_id"]) & set(splits["3"])
    for d, rows in both.groupby("drive_id"):
        assert (rows["frame"].to_numpy() == np.arange(max(4, held[d][0]), held[d][1])).all()
    assert "onset_" + col in both.columns


def test_build_demo_is_idempotent_and_force_rebuilds(tmp_path, monkeypatch):
    calls = []

    def fake_generate(folder):
        calls.append(folder)
        make_tiny_dataset(Path(folder), n_drives=3, n=40)

    monkeypatch.setattr(pipeline, "_generate", fake_generate)
    monkeypatch.setattr(pipeline, "DEMO_PRESET", tiny_preset())
    monkeypatch.setattr(pipeline, "DEMO_MC_PASSES", 2)
    seen = []
    path = pipeline.build_demo(tmp_path, progress=lambda stage, f: seen.append((stage, f)),
                               verbose=False)
    assert path == tmp_path / "runs" / "demo" and len(calls) == 1
    assert not (tmp_path / "demo-models" / "cache").exists()  # frame cache freed
    fractions = [f for _, f in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    created = open_run("demo", data_root=tmp_path).meta["created"]
    mtime = (path / "run.json").stat().st_mtime_ns
    pipeline.build_demo(tmp_path, verbose=False)  # everything current: nothing redone
    assert len(calls) == 1 and (path / "run.json").stat().st_mtime_ns == mtime
    # a lost run is re-evaluated without retraining
    import shutil
    shutil.rmtree(path)
    ckpt_mtime = (tmp_path / "demo-models" / "failure.pt").stat().st_mtime_ns
    pipeline.build_demo(tmp_path, verbose=False)
    assert open_run("demo", data_root=tmp_path).meta["source"] == "demo"
    assert (tmp_path / "demo-models" / "failure.pt").stat().st_mtime_ns == ckpt_mtime
    pipeline.build_demo(tmp_path, force=True, verbose=False)
    assert len(calls) == 2
    assert open_run("demo", data_root=tmp_path).meta["created"] >= created


def test_build_demo_does_not_retrain_over_a_damaged_checkpoint(tmp_path):
    from drivefail_core.errors import BadDataError

    folder = tmp_path / "demo-models"
    folder.mkdir()
    want = pipeline._models_want("abc", 0)
    pipeline._write_stamp(folder, {**want, "complete": True})
    (folder / "driving.pt").write_bytes(b"damaged")
    ds = {"stamp": "abc", "drives": {}, "splits": {}}
    with pytest.raises(BadDataError, match=r"driving\.pt: .*; `drivefail demo --force`"):
        pipeline._models(folder, ds, False, 0, pipeline._Stages(None, verbose=False))
    assert (folder / "driving.pt").read_bytes() == b"damaged"  # left for the user to decide


def test_cli_train_and_evaluate(tmp_path, capsys):
    ds = make_tiny_dataset(tmp_path / "ds", n_drives=3, n=40)
    assert cli.main(["train", str(ds), "--out", str(tmp_path / "m"), "--epochs", "1"]) == 0
    assert "driving: 1 epochs" in capsys.readouterr().out
    assert cli.main(["--data-root", str(tmp_path / "data"), "evaluate", str(ds), "--models",
                     str(tmp_path / "m"), "--run-id", "cli", "--mc-passes", "2"]) == 0
    out = capsys.readouterr().out
    assert "MAE steering" in out and "[5°, 2 km/h]" in out
    assert open_run("cli", data_root=tmp_path / "data").meta["mc_passes"] == 2
    # a user error is one line, exit 1
    assert cli.main(["evaluate", str(ds), "--models", str(tmp_path / "nothing")]) == 1
    assert "checkpoint not found" in capsys.readouterr().err


def test_cli_seeds_train_and_evaluate_each_seed_and_summarise(tmp_path, capsys):
    ds = make_tiny_dataset(tmp_path / "ds", n_drives=3, n=40)
    assert cli.main(["train", str(ds), "--out", str(tmp_path / "m"), "--epochs", "1",
                     "--seeds", "2", "--seed", "5"]) == 0
    seeds = [training.load_checkpoint(tmp_path / f"m-s{k}" / "driving.pt")["config"]["seed"]
             for k in (0, 1)]
    assert seeds == [5, 6] and (tmp_path / "m-s1" / "failure-signals.pt").is_file()
    data = tmp_path / "data"
    assert cli.main(["--data-root", str(data), "evaluate", str(ds), "--models",
                     str(tmp_path / "m"), "--run-id", "x", "--mc-passes", "2",
                     "--seeds", "2"]) == 0
    assert "2 seeds" in capsys.readouterr().out
    summary = json.loads((data / "runs" / "x-seeds.json").read_text())
    assert summary["runs"] == ["x-s0", "x-s1"] and summary["n_seeds"] == 2
    th = summary["thresholds"][0]
    each = [r["thresholds"][0]["reduction"]["learned"]["0.25"] for r in summary["per_run"]]
    s = th["reduction"]["learned"]["0.25"]
    assert s["mean"] == pytest.approx(np.mean(each)) and s["min"] == min(each)
    assert {"learned", "signals_only", "mc_dropout", "steer_rate"} <= set(th["onset_reduction"])
    assert [r.run_id for r in list_runs(data)] and {r.run_id for r in list_runs(data)} == {"x-s0", "x-s1"}
