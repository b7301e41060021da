"""Models: torchvision-compatible ResNet state dicts, RCNet shapes, the monotone grid head."""
from __future__ import annotations

import pytest
import torch

from drivefail_core.errors import DrivefailError
from drivefail_core.models import (GRID_T_A, GRID_T_S, PAPER_THRESHOLDS, RCNet, hazard_probabilities,
                                   load_torchvision_weights, monotone_grid, resnet18, resnet34,
                                   small_resnet)

# torchvision.models.resnet34().state_dict().keys(), in order (torchvision is not installable
# here, so the list is written out: it is what a downloaded resnet34-b627a593.pth contains).
TORCHVISION_RESNET34_KEYS = """
    conv1.weight bn1.weight bn1.bias bn1.running_mean bn1.running_var bn1.num_batches_tracked
    layer1.0.conv1.weight layer1.0.bn1.weight layer1.0.bn1.bias layer1.0.bn1.running_mean
    layer1.0.bn1.running_var layer1.0.bn1.num_batches_tracked layer1.0.conv2.weight
    layer1.0.bn2.weight layer1.0.bn2.bias layer1.0.bn2.running_mean layer1.0.bn2.running_var
    layer1.0.bn2.num_batches_tracked layer1.1.conv1.weight layer1.1.bn1.weight layer1.1.bn1.bias
    layer1.1.bn1.running_mean layer1.1.bn1.running_var layer1.1.bn1.num_batches_tracked
    layer1.1.conv2.weight layer1.1.bn2.weight layer1.1.bn2.bias layer1.1.bn2.running_mean
    layer1.1.bn2.running_var layer1.1.bn2.num_batches_tracked layer1.2.conv1.weight
    layer1.2.bn1.weight layer1.2.bn1.bias layer1.2.bn1.running_mean layer1.2.bn1.running_var
    layer1.2.bn1.num_batches_tracked layer1.2.conv2.weight layer1.2.bn2.weight layer1.2.bn2.bias
    layer1.2.bn2.running_mean layer1.2.bn2.running_var layer1.2.bn2.num_batches_tracked
    layer2.0.conv1.weight layer2.0.bn1.weight layer2.0.bn1.bias layer2.0.bn1.running_mean
    layer2.0.bn1.running_var layer2.0.bn1.num_batches_tracked layer2.0.conv2.weight
    layer2.0.bn2.weight layer2.0.bn2.bias layer2.0.bn2.running_mean layer2.0.bn2.running_var
    layer2.0.bn2.num_batches_tracked layer2.0.downsample.0.weight layer2.0.downsample.1.weight
    layer2.0.downsample.1.bias layer2.0.downsample.1.running_mean
    layer2.0.downsample.1.running_var layer2.0.downsample.1.num_batches_tracked
    layer2.1.conv1.weight layer2.1.bn1.weight layer2.1.bn1.bias layer2.1.bn1.running_mean
    layer2.1.bn1.running_var layer2.1.bn1.num_batches_tracked layer2.1.conv2.weight
    layer2.1.bn2.weight layer2.1.bn2.bias layer2.1.bn2.running_mean layer2.1.bn2.running_var
    layer2.1.bn2.num_batches_tracked layer2.2.conv1.weight layer2.2.bn1.weight layer2.2.bn1.bias
    layer2.2.bn1.running_mean layer2.2.bn1.running_var layer2.2.bn1.num_batches_tracked
    layer2.2.conv2.weight layer2.2.bn2.weight layer2.2.bn2.bias layer2.2.bn2.running_mean
    layer2.2.bn2.running_var layer2.2.bn2.num_batches_tracked layer2.3.conv1.weight
    layer2.3.bn1.weight layer2.3.bn1.bias layer2.3.bn1.running_mean layer2.3.bn1.running_var
    layer2.3.bn1.num_batches_tracked layer2.3.conv2.weight layer2.3.bn2.weight layer2.3.bn2.bias
    layer2.3.bn2.running_mean layer2.3.bn2.running_var layer2.3.bn2.num_batches_tracked
    layer3.0.conv1.weight layer3.0.bn1.weight layer3.0.bn1.bias layer3.0.bn1.running_mean
    layer3.0.bn1.running_var layer3.0.bn1.num_batches_tracked layer3.0.conv2.weight
    layer3.0.bn2.weight layer3.0.bn2.bias layer3.0.bn2.running_mean layer3.0.bn2.running_var
    layer3.0.bn2.num_batches_tracked layer3.0.downsample.0.weight layer3.0.downsample.1.weight
    layer3.0.downsample.1.bias layer3.0.downsample.1.running_mean
    layer3.0.downsample.1.running_var layer3.0.downsample.1.num_batches_tracked
    layer3.1.conv1.weight layer3.1.bn1.weight layer3.1.bn1.bias layer3.1.bn1.running_mean
    layer3.1.bn1.running_var layer3.1.bn1.num_batches_tracked layer3.1.conv2.weight
    layer3.1.bn2.weight layer3.1.bn2.bias layer3.1.bn2.running_mean layer3.1.bn2.running_var
    layer3.1.bn2.num_batches_tracked layer3.2.conv1.weight layer3.2.bn1.weight layer3.2.bn1.bias
    layer3.2.bn1.running_mean layer3.2.bn1.running_var layer3.2.bn1.num_batches_tracked
    layer3.2.conv2.weight layer3.2.bn2.weight layer3.2.bn2.bias layer3.2.bn2.running_mean
    layer3.2.bn2.running_var layer3.2.bn2.num_batches_tracked layer3.3.conv1.weight
    layer3.3.bn1.weight layer3.3.bn1.bias layer3.3.bn1.running_mean layer3.3.bn1.running_var
    layer3.3.bn1.num_batches_tracked layer3.3.conv2.weight layer3.3.bn2.weight layer3.3.bn2.bias
    layer3.3.bn2.running_mean layer3.3.bn2.running_var layer3.3.bn2.num_batches_tracked
    layer3.4.conv1.weight layer3.4.bn1.weight layer3.4.bn1.bias layer3.4.bn1.running_mean
    layer3.4.bn1.running_var layer3.4.bn1.num_batches_tracked layer3.4.conv2.weight
    layer3.4.bn2.weight layer3.4.bn2.bias layer3.4.bn2.running_mean layer3.4.bn2.running_var
    layer3.4.bn2.num_batches_tracked layer3.5.conv1.weight layer3.5.bn1.weight layer3.5.bn1.bias
    layer3.5.bn1.running_mean layer3.5.bn1.running_var layer3.5.bn1.num_batches_tracked
    layer3.5.conv2.weight layer3.5.bn2.weight layer3.5.bn2.bias layer3.5.bn2.running_mean
    layer3.5.bn2.running_var layer3.5.bn2.num_batches_tracked layer4.0.conv1.weight
    layer4.0.bn1.weight layer4.0.bn1.bias layer4.0.bn1.running_mean layer4.0.bn1.running_var
    layer4.0.bn1.num_batches_tracked layer4.0.conv2.weight layer4.0.bn2.weight layer4.0.bn2.bias
    layer4.0.bn2.running_mean layer4.0.bn2.running_var layer4.0.bn2.num_batches_tracked
    layer4.0.downsample.0.weight layer4.0.downsample.1.weight layer4.0.downsample.1.bias
    layer4.0.downsample.1.running_mean layer4.0.downsample.1.running_var
    layer4.0.downsample.1.num_batches_tracked layer4.1.conv1.weight layer4.1.bn1.weight
    layer4.1.bn1.bias layer4.1.bn1.running_mean layer4.1.bn1.running_var
    layer4.1.bn1.num_batches_tracked layer4.1.conv2.weight layer4.1.bn2.weight layer4.1.bn2.bias
    layer4.1.bn2.running_mean layer4.1.bn2.running_var layer4.1.bn2.num_batches_tracked
    layer4.2.conv1.weight layer4.2.bn1.weight layer4.2.bn1.bias layer4.2.bn1.running_mean
    layer4.2.bn1.running_var layer4.2.bn1.num_batches_tracked layer4.2.conv2.weight
    layer4.2.bn2.weight layer4.2.bn2.bias layer4.2.bn2.running_mean layer4.2.bn2.running_var
    layer4.2.bn2.num_batches_tracked fc.weight fc.bias
""".split()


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
