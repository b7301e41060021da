"""Models: torchvision-compatible ResNet state dicts, RCNet shapes, the monotone grid head, the
options beyond the paper (signal features, the signals-only ablation) and causality."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from drivefail_core.errors import DrivefailError
from drivefail_core.models import (GRID_T_A, GRID_T_S, PAPER_THRESHOLDS, RCNet, RCNetConfig,
                                   hazard_probabilities, load_torchvision_weights, monotone_grid,
                                   resnet18, resnet34, small_resnet)
from drivefail_core.training import predict, sigmoid64

def torchvision_resnet_keys(layers=(3, 4, 6, 3)) -> list[str]:
    """``torchvision.models.resnet34().state_dict().keys()`` in order (what a downloaded
    resnet34-b627a593.pth contains), written from torchvision's naming since torchvision is not
    installable here: the stem, then per BasicBlock conv1, bn1, conv2, bn2 and, in the first
    block of layers 2-4, a downsample (1×1 conv + BN), then fc."""
    def bn(p):
        return [f"{p}.{k}" for k in ("weight", "bias", "running_mean", "running_var",
                                     "num_batches_tracked")]
    keys = ["conv1.weight", *bn("bn1")]
    for i, blocks in enumerate(layers, start=1):
        for j in range(blocks):
            p = f"layer{i}.{j}"
            keys += [f"{p}.conv1.weight", *bn(f"{p}.bn1"), f"{p}.conv2.weight", *bn(f"{p}.bn2")]
            if j == 0 and i > 1:
                keys += [f"{p}.downsample.0.weight", *bn(f"{p}.downsample.1")]
    return keys + ["fc.weight", "fc.bias"]


TORCHVISION_RESNET34_KEYS = torchvision_resnet_keys()
# spot checks of the list against torchvision's printed state dict
assert TORCHVISION_RESNET34_KEYS[:8] == [
    "conv1.weight", "bn1.weight", "bn1.bias", "bn1.running_mean", "bn1.running_var",
    "bn1.num_batches_tracked", "layer1.0.conv1.weight", "layer1.0.bn1.weight"]
assert TORCHVISION_RESNET34_KEYS[TORCHVISION_RESNET34_KEYS.index("layer2.0.bn2.num_batches_tracked")
                                 + 1] == "layer2.0.downsample.0.weight"
assert TORCHVISION_RESNET34_KEYS[-4:] == ["layer4.2.bn2.running_var",
                                          "layer4.2.bn2.num_batches_tracked", "fc.weight", "fc.bias"]


def test_resnet34_keys_match_torchvision_exactly():
    sd = resnet34().state_dict()
    assert list(sd) == TORCHVISION_RESNET34_KEYS
    assert len(sd) == 218


def test_resnet_shapes_and_parameter_counts_match_torchvision():
    sd = resnet34().state_dict()
    assert sd["conv1.weight"].shape == (64, 3, 7, 7)
    assert sd["layer3.0.downsample.0.weight"].shape == (256, 128, 1, 1)
    assert sd["layer4.2.bn2.running_var"].shape == (512,)
    assert sd["fc.weight"].shape == (1000, 512)
    # torchvision's published parameter counts
    assert sum(p.numel() for p in resnet34().parameters()) == 21_797_672
    assert sum(p.numel() for p in resnet18().parameters()) == 11_689_512
    assert len(resnet18().state_dict()) == 122


def test_pretrained_weights_load_into_rcnet_encoder(tmp_path):
    src = small_resnet()
    for p in src.parameters():
        torch.nn.init.normal_(p)
    path = tmp_path / "w.pth"
    torch.save(src.state_dict(), path)
    model = RCNet("small", "driving")
    load_torchvision_weights(model.encoder, path)
    got = model.encoder.state_dict()
    assert torch.equal(got["layer4.0.conv2.weight"], src.state_dict()["layer4.0.conv2.weight"])
    assert torch.equal(got["bn1.running_mean"], src.state_dict()["bn1.running_mean"])


def test_pretrained_weights_of_another_architecture_are_refused(tmp_path):
    path = tmp_path / "r18.pth"
    torch.save(resnet18().state_dict(), path)
    with pytest.raises(DrivefailError, match="r18.pth.*wrong shapes|r18.pth.*missing"):
        load_torchvision_weights(resnet34(), path)
    (tmp_path / "junk.pth").write_bytes(b"not a state dict")
    with pytest.raises(DrivefailError, match="junk.pth"):
        load_torchvision_weights(resnet34(), tmp_path / "junk.pth")


def _inputs(b=5, size=32):
    frames = torch.randint(0, 256, (b + 3, 3, size, size), dtype=torch.uint8)
    idx = torch.arange(b)[:, None] + torch.arange(4)
    return frames, idx, torch.randn(b, 4), torch.randn(b, 4)


def test_rcnet_driving_and_failure_output_shapes():
    torch.manual_seed(0)
    out = RCNet("small", "driving").eval()(*_inputs())
    assert out["steer"].shape == (5,) and out["speed"].shape == (5,)
    fail = RCNet("small", "failure").eval()
    out = fail(*_inputs())
    assert out["paper_logits"].shape == (5, len(PAPER_THRESHOLDS), 2)
    assert out["grid_logits"].shape == (5, len(GRID_T_A), len(GRID_T_S))
    paper, grid = hazard_probabilities(out)
    assert ((paper >= 0) & (paper <= 1)).all() and ((grid >= 0) & (grid <= 1)).all()
    # the architecture of the paper: 128/16/16 hidden LSTMs with 4/2/2 layers, fc(1024) visual
    assert (fail.lstm_visual.hidden_size, fail.lstm_visual.num_layers) == (128, 4)
    assert (fail.lstm_steer.hidden_size, fail.lstm_steer.num_layers) == (16, 2)
    assert (fail.lstm_speed.hidden_size, fail.lstm_speed.num_layers) == (16, 2)
    assert fail.visual_fc2.out_features == 1024 and fail.paper_heads[0][0].out_features == 512


def test_shared_frames_give_the_same_outputs_as_separate_frames():
    torch.manual_seed(0)
    model = RCNet("small", "driving").eval()
    frames, idx, a, s = _inputs()
    shared = model(frames, idx, a, s)
    naive = model(frames[idx.reshape(-1)], torch.arange(20).reshape(5, 4), a, s)
    torch.testing.assert_close(shared["steer"], naive["steer"])
    torch.testing.assert_close(shared["speed"], naive["speed"])


def test_grid_paper_thresholds_are_on_the_grid():
    for ta, ts in PAPER_THRESHOLDS:
        assert ta in GRID_T_A and ts in GRID_T_S


def test_monotone_grid_is_non_increasing_along_both_axes_for_any_input():
    raw = torch.randn(64, 6, 5) * 5
    g = monotone_grid(raw)
    assert (g.diff(dim=1) <= 0).all() and (g.diff(dim=2) <= 0).all()
    assert torch.equal(g[:, 0, 0], raw[:, 0, 0])


def test_monotone_grid_can_represent_any_decreasing_grid():
    target = -torch.arange(12.0).reshape(3, 4) - torch.arange(3.0)[:, None] * 2
    raw = torch.zeros(1, 3, 4, requires_grad=True)
    opt = torch.optim.Adam([raw], lr=0.1)
    for _ in range(600):
        loss = (monotone_grid(raw)[0] - target).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 1e-3


def test_dropout_only_after_the_encoder():
    model = RCNet("small", "driving")
    assert not any(isinstance(m, torch.nn.Dropout) for m in model.encoder.modules())
    assert len(model.dropout_modules()) >= 3


# --- options beyond the paper: signal features, the signals-only ablation; causality -------------


def test_rates_features_show_small_steps_beside_large_turns():
    from drivefail_core.models.rcnet import SignalFeatures

    f = SignalFeatures("rates", mean=0.0, std=200.0, value_unit=10.0, step_unit=1.0)
    deg = torch.tensor([[300.0, 302.0, 302.0, 0.0]])
    x = f(deg / 200.0)
    assert x.shape == (1, 4, 3)
    torch.testing.assert_close(x[0, :, 0], deg[0] / 200.0)  # the paper's input is kept
    step = x[0, :, 2]
    assert step[0] == 0 and step[2] == 0  # no step before the first sample, none when constant
    assert step[1] == pytest.approx(float(torch.asinh(torch.tensor(2.0))))  # 2° is ≈ 1.44, not 0.01
    assert SignalFeatures("plain", 0.0, 1.0, 1.0, 1.0)(deg).shape == (1, 4, 1)


def test_signals_only_model_has_no_camera_branch_and_needs_no_frames():
    torch.manual_seed(0)
    model = RCNet(RCNetConfig(task="failure", camera=False, signal_features="rates",
                              signal_norm=(0.0, 50.0, 30.0, 10.0))).eval()
    names = list(model.state_dict())
    assert not any(n.startswith(("encoder", "visual_fc", "lstm_visual")) for n in names)
    assert model.lstm_steer.input_size == 3
    out = model(None, None, torch.randn(5, 4), torch.randn(5, 4))
    assert out["paper_logits"].shape == (5, len(PAPER_THRESHOLDS), 2)
    with pytest.raises(ValueError, match="signal_features"):
        RCNetConfig(signal_features="log")
    now = RCNet(RCNetConfig(task="failure", camera=False, now_heads=True)).eval()
    out = now(None, None, torch.randn(5, 4), torch.randn(5, 4))
    assert out["now_logits"].shape == out["paper_logits"].shape
    assert "now_heads.0.0.weight" not in now.trunk_state_dict()
    onset = RCNet(RCNetConfig(task="failure", camera=False, onset_heads=True)).eval()
    out = onset(None, None, torch.randn(5, 4), torch.randn(5, 4))
    assert out["onset_logits"].shape == out["paper_logits"].shape and "now_logits" not in out
    assert "onset_heads.0.0.weight" not in onset.trunk_state_dict()


def test_future_head_is_a_driving_target_outside_the_trunk():
    model = RCNet(RCNetConfig(task="driving", future_steps=8)).eval()
    out = model(torch.zeros(4, 3, 32, 32, dtype=torch.uint8), torch.arange(4).view(1, 4),
                torch.zeros(1, 4), torch.zeros(1, 4))
    assert out["future"].shape == (1, 8, 2) and out["steer"].shape == (1,)
    assert not any(k.startswith("future_head") for k in model.trunk_state_dict())
    assert "future" not in RCNet(RCNetConfig(task="driving")).eval()(
        torch.zeros(4, 3, 32, 32, dtype=torch.uint8), torch.arange(4).view(1, 4),
        torch.zeros(1, 4), torch.zeros(1, 4))
    with pytest.raises(ValueError, match="future_steps"):
        RCNetConfig(task="failure", future_steps=8)


def test_probabilities_keep_the_order_of_large_logits():
    p = sigmoid64(np.array([17.0, 20.0, 30.0, -30.0]))
    assert p.dtype == np.float64 and len(np.unique(p)) == 4 and (np.diff(p[:3]) > 0).all()
    assert torch.sigmoid(torch.tensor([17.0, 20.0])).unique().numel() == 1  # float32 ties them


CAUSAL_MODELS = {
    "driving (camera)": RCNetConfig(task="driving", residual=True),
    "driving (camera, future head)": RCNetConfig(task="driving", residual=True, future_steps=8),
    "failure (camera, rates, now heads)": RCNetConfig(task="failure", signal_features="rates",
                                                      signal_norm=(0.0, 30.0, 30.0, 10.0),
                                                      now_heads=True),
    "failure (signals only, rates)": RCNetConfig(task="failure", camera=False,
                                                 signal_features="rates",
                                                 signal_norm=(0.0, 30.0, 30.0, 10.0)),
    "failure (signals only, plain)": RCNetConfig(task="failure", camera=False),
}


@pytest.mark.parametrize("name", list(CAUSAL_MODELS))
def test_outputs_at_t_do_not_depend_on_anything_after_t(name):
    """Frames after t and signals from t on (the target) may change: every output at t stays."""
    torch.manual_seed(0)
    model = RCNet(CAUSAL_MODELS[name]).eval()
    rng = np.random.default_rng(0)
    n, t = 40, 21  # row t is window index t − 4; chunks of 8 windows cross it
    frames = rng.integers(0, 256, (n, 3, 32, 32), dtype=np.uint8)
    steer, speed = rng.normal(size=n).astype(np.float32), rng.normal(size=n).astype(np.float32)
    before = predict(model, frames, steer, speed, 32, chunk=8)
    frames2, steer2, speed2 = frames.copy(), steer.copy(), speed.copy()
    frames2[t + 1:] = 255 - frames2[t + 1:]
    steer2[t:] += 3.0
    speed2[t:] -= 2.0
    after = predict(model, frames2, steer2, speed2, 32, chunk=8)
    for key, v in before.items():
        np.testing.assert_array_equal(v[:t - 4 + 1], after[key][:t - 4 + 1], err_msg=key)
        assert not np.array_equal(v[t - 4 + 1:], after[key][t - 4 + 1:]), key  # it does see t + 1
