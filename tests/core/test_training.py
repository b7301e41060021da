"""Training: windows share frames, checkpoints, kill + resume, reproducibility, DDP (gloo)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch

from drivefail_core import frames as frames_mod
from drivefail_core import training
from drivefail_core.errors import BadDataError, DrivefailError, NotFoundError
from drivefail_core.models import RCNet, RCNetConfig
from drivefail_core.sources import load_dataset
from drivefail_core.sources.native import write_native_drive
from drivefail_core.testing import make_tiny_dataset, tiny_preset
from drivefail_core.training import K, Windows, get_preset

REPO = Path(__file__).resolve().parents[2]


def _train(tiny: Path, out: Path, **kw) -> dict:
    drives, splits = load_dataset(tiny)
    training.train_driving(drives, splits, out, preset=tiny_preset(), seed=0, **kw)
    return training.load_checkpoint(out / "driving.pt")


def _first_drive(tiny: Path, dataset: str):
    """The first drive of Dataset ``dataset`` and its frames at 20 px."""
    drives, splits = load_dataset(tiny)
    d = drives[splits[dataset][0]]
    return d, training.drive_frames(d, 20, None)


def test_batches_share_frames_and_match_the_naive_layout(tiny):
    d, frames = _first_drive(tiny, "1")
    data = Windows([d], [frames], training.Norm.fit([d]))
    runs = [(0, 4, 8), (0, 30, 5)]
    shared = data.batch(runs, 16, train=False)
    naive = data.batch(runs, 16, train=False, naive=True)
    assert len(shared["frames"]) == (8 + 3) + (5 + 3)  # B + 3 per run, not 4·B
    assert len(naive["frames"]) == 4 * 13
    # window j of run (0, 30, 5) sees frames 30+j-3 … 30+j: same pixels both ways
    torch.testing.assert_close(shared["frames"][shared["idx"]], naive["frames"][naive["idx"]])
    sig = d.signals
    want = (sig["steer_deg"].to_numpy()[30:35] - data.norm.steer_mean) / data.norm.steer_std
    np.testing.assert_allclose(shared["steer"][8:].numpy(), want, rtol=1e-5)
    past = (sig["speed_kmh"].to_numpy()[26:30] - data.norm.speed_mean) / data.norm.speed_std
    np.testing.assert_allclose(shared["speed_past"][8].numpy(), past, rtol=1e-5)


def test_epoch_batches_cover_every_window_once(tiny):
    drives, _ = load_dataset(tiny)
    ds = list(drives.values())
    data = Windows(ds, [np.zeros((len(d), 3, 4, 4), np.uint8) for d in ds], training.Norm.fit(ds))
    batches = data.epoch_batches(8, 4, seed=1, epoch=3)
    seen = sorted((di, t) for b in batches for di, t0, n in b for t in range(t0, t0 + n))
    assert seen == sorted((di, t) for di, d in enumerate(ds) for t in range(K, len(d)))
    assert batches == data.epoch_batches(8, 4, seed=1, epoch=3)
    assert batches != data.epoch_batches(8, 4, seed=1, epoch=4)


def test_killed_and_resumed_training_ends_with_the_same_weights(tiny, tmp_path):
    whole = _train(tiny, tmp_path / "whole")

    class Killed(Exception):
        pass

    def kill(step):
        if step == 7:  # in epoch 2 (4 steps each), after the step-6 checkpoint
            raise Killed

    with pytest.raises(Killed):
        _train(tiny, tmp_path / "killed", on_step=kill)
    partial = training.load_checkpoint(tmp_path / "killed" / "driving.pt")
    assert not partial["complete"] and partial["global_step"] == 6
    assert partial["step_in_epoch"] == 2 and partial["best"]["epoch"] == 1  # mid-epoch
    resumed = _train(tiny, tmp_path / "killed", resume=True)
    assert resumed["complete"] and resumed["global_step"] == whole["global_step"]
    for k, v in whole["model"].items():
        assert torch.equal(v, resumed["model"][k]), k
    assert resumed["history"] == whole["history"] or all(
        a["loss"] == b["loss"] for a, b in zip(resumed["history"], whole["history"]))
    # and a fresh run with the same seed is the same run
    again = _train(tiny, tmp_path / "again")
    assert all(torch.equal(v, again["model"][k]) for k, v in whole["model"].items())
    hist = json.loads((tmp_path / "whole" / "history.json").read_text())["driving"]["epochs"]
    assert [h["epoch"] for h in hist] == [1, 2] and all(h["samples_per_s"] > 0 for h in hist)


def test_checkpoints_are_loaded_safely_and_checked(tmp_path):
    p = tmp_path / "x.pt"
    torch.save({"version": 99}, p)
    with pytest.raises(DrivefailError, match="x.pt"):
        training.load_checkpoint(p)
    with pytest.raises(DrivefailError, match="not found"):
        training.load_checkpoint(tmp_path / "missing.pt")


def test_checkpoint_errors_say_their_kind(tmp_path):
    with pytest.raises(NotFoundError):
        training.load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "cut.pt").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(BadDataError, match="cut.pt") as e:
        training.load_checkpoint(tmp_path / "cut.pt")
    assert e.value.path == str(tmp_path / "cut.pt")


def test_checkpoint_rebuilds_the_model_from_its_config(tiny, tmp_path):
    drives, splits = load_dataset(tiny)
    d = drives[splits["2"][0]]
    cfg = RCNetConfig(task="failure", dropout=0.1, grid_t_a=(3.0, 6.0), grid_t_s=(2.0, 4.0, 8.0))
    a, s = d.signals["steer_deg"].to_numpy()[K:], d.signals["speed_kmh"].to_numpy()[K:]
    labels = [training.failure_labels(d, a + 4.0, s, cfg.paper_thresholds, cfg.grid_t_a,
                                      cfg.grid_t_s)]
    data = Windows([d], [np.zeros((len(d), 3, 16, 16), np.uint8)], training.Norm.fit([d]), labels)
    torch.manual_seed(0)
    training.fit(RCNet(cfg), data, task="failure", preset=tiny_preset(), epochs=1, seed=0,
                 ckpt=tmp_path / "f.pt", config={}, resume=False, extra_state={})
    model = training.model_from_checkpoint(training.load_checkpoint(tmp_path / "f.pt"))
    assert model.config == cfg and (model.grid_t_a, model.grid_t_s) == (cfg.grid_t_a, cfg.grid_t_s)
    out = model.eval()(torch.zeros(4, 3, 16, 16, dtype=torch.uint8), torch.arange(4)[None],
                       torch.zeros(1, 4), torch.zeros(1, 4))
    assert out["grid_logits"].shape == (1, 2, 3)
    # a checkpoint from before model_config was saved: today's defaults + its training config
    old = RCNet("small", "driving", dropout=0.3, residual=True)
    training.save_checkpoint(tmp_path / "old.pt", {
        "version": training.CHECKPOINT_VERSION, "task": "driving", "model": old.state_dict(),
        "config": {"encoder": "small", "dropout": 0.3, "residual": True}})
    back = training.model_from_checkpoint(training.load_checkpoint(tmp_path / "old.pt"))
    assert back.config == old.config == RCNetConfig(dropout=0.3, residual=True)
    assert all(torch.equal(v, back.state_dict()[k]) for k, v in old.state_dict().items())


def test_frame_cache_errors_name_the_video(tiny, tmp_path):
    import shutil

    shutil.copytree(tiny, tmp_path / "ds")
    drives, splits = load_dataset(tmp_path / "ds")
    d = drives[splits["1"][0]]
    Path(d.video_path).write_bytes(b"not a video")  # damaged after the drive was loaded
    with pytest.raises(BadDataError, match=Path(d.video_path).name) as e:
        training.drive_frames(d, 20, None)
    assert e.value.path == str(d.video_path)
    Path(d.video_path).unlink()
    with pytest.raises(NotFoundError, match=Path(d.video_path).name):
        frames_mod.read_video_frames(d.video_path, [0, 1])


def test_empty_split_is_a_clear_error(tiny, tmp_path):
    drives, splits = load_dataset(tiny)
    with pytest.raises(DrivefailError, match="Dataset 1 is empty"):
        training.train_driving(drives, {**splits, "1": []}, tmp_path, preset=tiny_preset())


DDP_SCRIPT = """
import json, sys, torch, torch.distributed as dist
from drivefail_core import training
import drivefail_core.training.stages as stages
from drivefail_core.sources import load_dataset
drives, splits = load_dataset(sys.argv[1])
preset = training.get_preset("cpu", resize=20, crop=16, batch_size=4, run_length=2, epochs=1,
                             checkpoint_steps=0, threads=1)
loaded = []
real = stages.load_frames
def load_frames(ds, *a, **kw):  # which drives' frames this rank decodes and keeps
    loaded.extend(d.drive_id for d in ds)
    return real(ds, *a, **kw)
stages.load_frames = load_frames
training.train_driving(drives, splits, sys.argv[2], preset=preset, seed=0)
if len(sys.argv) > 3:  # then the failure predictor: labels from every rank's predictions
    training.train_failure(drives, splits, sys.argv[2], preset=preset, seed=0)
model = training.load_checkpoint(sys.argv[2] + "/driving.pt")
rank = dist.get_rank()
torch.save(training.model_from_checkpoint(model).state_dict(), f"{sys.argv[2]}/rank{rank}.pt")
open(f"{sys.argv[2]}/rank{rank}.json", "w").write(json.dumps(loaded))
"""


def _torchrun(script: Path, *args, nproc: int = 2) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone",
                           "--nproc_per_node", str(nproc), str(script), *map(str, args)],
                          capture_output=True, text=True, timeout=180, env=env, cwd=REPO)


def test_ddp_two_cpu_processes_over_gloo(tmp_path):
    """Two ranks train one model: the same weights on both, each rank holding only its own
    drives' frames (its shard of the frame cache), the history counting both ranks' samples."""
    tiny = make_tiny_dataset(tmp_path / "tiny6", n_drives=6)  # 2 drives per Dataset
    script = tmp_path / "ddp.py"
    script.write_text(DDP_SCRIPT)
    out = tmp_path / "ddp"
    r = _torchrun(script, tiny, out, "failure")
    assert r.returncode == 0, r.stderr[-3000:]
    state = training.load_checkpoint(out / "driving.pt")
    assert state["complete"]
    r0, r1 = torch.load(out / "rank0.pt", weights_only=True), torch.load(out / "rank1.pt", weights_only=True)
    assert all(torch.equal(v, r1[k]) for k, v in r0.items())
    drives, splits = load_dataset(tiny)
    set1 = [drives[i].drive_id for i in splits["1"]]
    mine0, mine1 = (json.loads((out / f"rank{r}.json").read_text()) for r in (0, 1))
    # disjoint blocks: Dataset 1's for the driving model, then Dataset 2's
    assert sorted(mine0 + mine1) == sorted(set1 + [drives[i].drive_id for i in splits["2"]])
    assert mine0 and mine1 and not set(mine0) & set(mine1)
    spans, _ = training.validation_split([len(drives[i]) for i in splits["1"]])
    n_windows = sum(b - a for a, b in spans)
    assert 0.5 * n_windows <= state["history"][0]["samples"] <= n_windows
    assert "val_loss" in state["history"][0]   # summed over both ranks' validation windows
    # the failure predictor's labels cover Dataset 2 whole (each rank predicted its drives):
    # the same as one process labelling from the same driving model
    import shutil
    one = tmp_path / "one"
    one.mkdir()
    shutil.copy(out / "driving.pt", one / "driving.pt")
    preset = training.get_preset("cpu", resize=20, crop=16, batch_size=4, run_length=2,
                                 epochs=1, checkpoint_steps=0, threads=1)
    training.train_failure(drives, splits, one, preset=preset, seed=0)
    two_labels = training.load_checkpoint(out / "failure.pt")["labels"]
    one_labels = training.load_checkpoint(one / "failure.pt")["labels"]
    for part in ("dataset2_mae", "dataset2_hazard_rate"):
        assert two_labels[part] == pytest.approx(one_labels[part])


def test_ddp_with_fewer_drives_than_ranks_is_a_clear_error(tiny, tmp_path):
    script = tmp_path / "ddp.py"
    script.write_text(DDP_SCRIPT)
    r = _torchrun(script, tiny, tmp_path / "out")   # Dataset 1 has one drive
    assert r.returncode != 0 and "2 ranks need at least 2 drives" in r.stderr


def test_failure_labels_are_the_paper_horizon_of_the_failures(tiny):
    from drivefail_core.metrics import failure_flags, horizon_flags

    drives, splits = load_dataset(tiny)
    d = drives[splits["2"][0]]
    a = d.signals["steer_deg"].to_numpy()[K:]
    s = d.signals["speed_kmh"].to_numpy()[K:]
    pred_a = a.copy()
    pred_a[10] += 6.0  # one steering failure at [5°, 2 km/h], not at [7°, 3 km/h]
    pred_s = s.copy()
    pred_s[30] += 4.0  # one speed failure at [5, 2] and [7, 3], not at [10, 5]
    lab = training.failure_labels(d, pred_a, pred_s)
    assert lab["paper"].shape == (len(d), 3) and not lab["paper"][:K].any()
    h52 = lab["paper"][K:, 0]
    np.testing.assert_array_equal(h52, horizon_flags(failure_flags(a, pred_a, s, pred_s, 5, 2), 8))
    assert h52[2:11].all() and not h52[11:22].any() and h52[22:31].all()  # g_[t, t+8]
    assert lab["paper"][K:, 1].sum() == 9 and not lab["paper"][:, 2].any()
    # the grid cell (5, 2) carries the same labels as the paper head
    from drivefail_core.models import GRID_T_A, GRID_T_S
    np.testing.assert_array_equal(lab["grid"][:, GRID_T_A.index(5.0), GRID_T_S.index(2.0)],
                                  lab["paper"][:, 0])
    # the "now" labels: the failure at t itself
    np.testing.assert_array_equal(lab["now"][K:, 0], failure_flags(a, pred_a, s, pred_s, 5, 2))
    assert lab["now"][K:, 0].sum() == 2 and not lab["now"][:K].any()
    # the "onset" labels: the fresh onsets of those failures (both ≥ 8 frames after the start of
    # the rows and after each other), computed as the run's onsets are
    from drivefail_core.events import fresh_onsets
    np.testing.assert_array_equal(lab["onset"][K:, 0], fresh_onsets(lab["now"][K:, 0]))
    assert np.flatnonzero(lab["onset"][K:, 0]).tolist() == [10, 30]
    pred_a[11] += 6.0  # a failure under way is not a fresh onset
    assert np.flatnonzero(training.failure_labels(d, pred_a, pred_s)["onset"][K:, 0]).tolist() \
        == [10, 30]


def test_cli_pretrained_weights_reach_the_encoder(tiny, tmp_path):
    from drivefail_core import cli
    from drivefail_core.models import small_resnet

    src = small_resnet()
    torch.nn.init.constant_(src.conv1.weight, 0.01)
    torch.save(src.state_dict(), tmp_path / "w.pth")
    out = tmp_path / "m"
    assert cli.main(["train", str(tiny), "--out", str(out), "--stage", "driving", "--epochs", "1",
                     "--pretrained", str(tmp_path / "w.pth")]) == 0
    state = training.load_checkpoint(out / "driving.pt")
    assert state["config"]["pretrained"] == str(tmp_path / "w.pth")
    w = state["model"]["encoder.conv1.weight"]
    assert (w - 0.01).abs().max() < 0.05  # started from the given weights (1 epoch moved it little)
    assert cli.main(["train", str(tiny), "--out", str(out), "--pretrained",
                     str(tmp_path / "nope.pth")]) == 1


# --- validation, early stopping, the failure predictors' options ----------------------------------

def test_validation_part_shares_no_row_with_training():
    from drivefail_core.constants import HORIZON

    lengths = [48, 200, 2401]
    train, val = training.validation_split(lengths)
    for n, (a, b), (v0, v1) in zip(lengths, train, val):
        assert v1 == n and a == K and v1 - v0 == int(np.ceil(0.15 * (n - K)))
        # a training window t reads rows t-4 … t-1 and its label rows t … t+8; a validation
        # window v reads rows v-4 … v
        assert (b - 1) + HORIZON < v0 - K
        assert b == v0 - training.VAL_GAP
    assert training.validation_split([48], 0.0) == ([(K, 48)], [(48, 48)])


def test_early_stopping_keeps_the_best_epoch(tiny, tmp_path):
    drives, splits = load_dataset(tiny)
    preset = get_preset(tiny_preset(), epochs=6, patience=1, lr=3e-2)  # a large step overfits
    training.train_driving(drives, splits, tmp_path, preset=preset)
    state = training.load_checkpoint(tmp_path / "driving.pt", complete=True)
    hist = state["history"]
    assert all("val_loss" in h for h in hist)
    best = min(range(len(hist)), key=lambda i: hist[i]["val_loss"])
    assert state["best"]["epoch"] == best + 1 and "model" not in state["best"]
    assert len(hist) == min(6, best + 2)  # stopped one epoch after the best (patience 1)
    # the checkpoint holds the best epoch's weights: its validation loss is the best one
    model = training.model_from_checkpoint(state)
    train = [drives[i] for i in splits["1"]]
    _, val_spans = training.validation_split([len(d) for d in train])
    data = Windows(train, [training.drive_frames(d, 20, None) for d in train],
                   training.Norm(**state["norm"]), spans=val_spans)
    got = training.validation_loss(model, data, training.driving_loss, 16, "cpu")["val_loss"]
    assert got == pytest.approx(hist[best]["val_loss"], rel=1e-5)
    saved = json.loads((tmp_path / "history.json").read_text())["driving"]
    assert saved["best_epoch"] == best + 1


def test_failure_predictors_camera_frozen_and_signals_only(tiny, tmp_path):
    drives, splits = load_dataset(tiny)
    preset = get_preset(tiny_preset(), failure_signals="rates", pos_weight=True,
                        frozen_encoder=True, feature_crops=2, failure_epochs=2)
    training.train_driving(drives, splits, tmp_path, preset=preset)
    training.train_failure(drives, splits, tmp_path, preset=preset)
    training.train_failure(drives, splits, tmp_path, preset=preset, camera=False)
    driving = training.load_checkpoint(tmp_path / "driving.pt")
    fail = training.load_checkpoint(tmp_path / "failure.pt", complete=True)
    sig = training.load_checkpoint(tmp_path / "failure-signals.pt", complete=True)
    cfg = training.model_from_checkpoint(fail).config
    assert cfg.signal_features == "rates" and cfg.camera
    norm = driving["norm"]
    assert cfg.signal_norm == (norm["steer_mean"], norm["steer_std"], norm["speed_mean"],
                               norm["speed_std"])
    # the frozen encoder is the driving model's, unchanged
    enc = {k: v for k, v in fail["model"].items() if k.startswith("encoder.")}
    assert enc and all(torch.equal(v, driving["model"][k]) for k, v in enc.items())
    assert not any(k.startswith("encoder.") for k in sig["model"])
    assert not training.model_from_checkpoint(sig).config.camera
    assert sig["config"]["camera"] is False and fail["validation"]["rows"]
    hist = json.loads((tmp_path / "history.json").read_text())
    assert {"driving", "failure", "failure-signals"} <= set(hist)


def test_cached_features_are_the_encoder_outputs_of_the_crops(tiny):
    d, frames = _first_drive(tiny, "2")
    torch.manual_seed(0)
    model = RCNet("small", "failure").eval()
    feats = training.encoder_features(model, [frames], 16, 2, seed=0)[0]
    assert feats.shape == (3, len(d), model.encoder.feature_dim)
    centre = model.encode(training.crop_frames(torch.from_numpy(np.array(frames[:5])), 16, False))
    torch.testing.assert_close(torch.from_numpy(feats[0, :5]), centre)
    assert not np.allclose(feats[1], feats[0])  # random crops differ from the centre
    data = Windows([d], None, training.Norm.fit([d]), features=[feats])
    b = data.batch([(0, 4, 6)], 16, train=False)
    assert "frames" not in b and b["features"].shape == (9, model.encoder.feature_dim)
    torch.testing.assert_close(b["features"], torch.from_numpy(feats[0, 1:10]))


def test_positive_weights_balance_the_classes():
    y = {"paper": torch.tensor([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 1.0]]),
         "grid": torch.zeros(4, 1, 1)}
    w = training.positive_weights(y)
    torch.testing.assert_close(w["paper"], torch.tensor([3.0, 3.0]))
    assert w["grid"].item() == 50.0  # no positive: capped


def test_ensemble_members_have_their_own_seed(tiny, tmp_path):
    drives, splits = load_dataset(tiny)
    preset = get_preset(tiny_preset(), epochs=1)
    training.train_driving(drives, splits, tmp_path, preset=preset, seed=3)
    training.train_driving(drives, splits, tmp_path, preset=preset, seed=3, member=1)
    a = training.load_checkpoint(tmp_path / "driving.pt")
    b = training.load_checkpoint(tmp_path / "driving-e1.pt")
    assert (a["config"]["seed"], b["config"]["seed"]) == (3, 4)
    assert training.ensemble_members(tmp_path) == [tmp_path / "driving-e1.pt"]
    assert not torch.equal(a["model"]["visual_fc1.weight"], b["model"]["visual_fc1.weight"])


def test_future_head_targets_and_training(tiny, tmp_path):
    """``future_steps``: the driving model also predicts the human's change to t+1 … t+F (a
    target only); the failure predictors built on it have no such head."""
    d, frames = _first_drive(tiny, "1")
    data = Windows([d], [frames], training.Norm.fit([d]), future=3)
    b = data.batch([(0, 10, 4)], 16, train=False)
    assert b["future"].shape == (4, 3, 2)
    a, s = d.signals["steer_deg"].to_numpy(), d.signals["speed_kmh"].to_numpy()
    # window t = 11, j = 2: the change from A(10) to A(13), asinh-scaled
    assert b["future"][1, 1, 0].item() == pytest.approx(float(np.arcsinh((a[13] - a[10]) / 10)),
                                                        rel=1e-5)
    assert b["future"][1, 1, 1].item() == pytest.approx(float(np.arcsinh((s[13] - s[10]) / 2)),
                                                        rel=1e-5)
    end = data.batch([(0, len(d) - 2, 2)], 16, train=False)["future"]  # past the end: last row
    assert torch.equal(end[1, 0], end[1, 2])
    drives, splits = load_dataset(tiny)
    preset = get_preset(tiny_preset(), future_steps=8, frozen_encoder=True, feature_crops=1,
                        failure_epochs=1)
    training.train_driving(drives, splits, tmp_path, preset=preset)
    driving = training.load_checkpoint(tmp_path / "driving.pt", complete=True)
    assert training.model_from_checkpoint(driving).config.future_steps == 8
    assert "future" in driving["history"][0] and driving["best"]["key"] == "val_speed+val_steer"
    training.train_failure(drives, splits, tmp_path, preset=preset)
    fail = training.load_checkpoint(tmp_path / "failure.pt", complete=True)
    assert training.model_from_checkpoint(fail).config.future_steps == 0
    assert not any(k.startswith("future_head") for k in fail["model"])
