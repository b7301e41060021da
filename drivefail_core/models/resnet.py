"""ResNet encoders with torchvision's exact state-dict layout.

``resnet34()`` / ``resnet18()`` have the same module names as ``torchvision.models.resnet34`` /
``resnet18`` (``conv1``, ``bn1``, ``layer1.0.conv1`` … ``layer4.2.bn2``, ``layer2.0.downsample.0``,
``fc``), so ImageNet weights a user downloaded load with :func:`load_torchvision_weights`.
``small_resnet()`` is the same design at a quarter of the width (16–128 channels, one block per
stage) for the CPU preset and the tests.
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from ..errors import BadDataError, DrivefailError
from .files import load_torch_file


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = None
        if stride != 1 or inplanes != planes:
            self.downsample = nn.Sequential(nn.Conv2d(inplanes, planes, 1, stride, bias=False),
                                            nn.BatchNorm2d(planes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet(nn.Module):
    """torchvision's ResNet (BasicBlock variant). ``features(x)`` gives the pooled vector that
    RCNet uses; ``forward`` keeps the ImageNet classifier ``fc`` so the state dict matches."""

    def __init__(self, layers: list[int], width: int = 64, num_classes: int = 1000):
        super().__init__()
        self.inplanes = width
        self.conv1 = nn.Conv2d(3, width, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        self.layer1 = self._make_layer(width, layers[0], 1)
        self.layer2 = self._make_layer(width * 2, layers[1], 2)
        self.layer3 = self._make_layer(width * 4, layers[2], 2)
        self.layer4 = self._make_layer(width * 8, layers[3], 2)
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.feature_dim = width * 8
        self.fc = nn.Linear(self.feature_dim, num_classes)
        for m in self.modules():  # torchvision's initialisation
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def _make_layer(self, planes: int, blocks: int, stride: int) -> nn.Sequential:
        layers = [BasicBlock(self.inplanes, planes, stride)]
        self.inplanes = planes
        layers += [BasicBlock(planes, planes) for _ in range(1, blocks)]
        return nn.Sequential(*layers)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.features(x))


def resnet18(num_classes: int = 1000) -> ResNet:
    return ResNet([2, 2, 2, 2], 64, num_classes)


def resnet34(num_classes: int = 1000) -> ResNet:
    return ResNet([3, 4, 6, 3], 64, num_classes)


def small_resnet(num_classes: int = 1000) -> ResNet:
    """ResNet at width/4 (16, 32, 64, 128 channels), one block per stage: the CPU encoder."""
    return ResNet([1, 1, 1, 1], 16, num_classes)


ENCODERS = {"resnet18": resnet18, "resnet34": resnet34, "small": small_resnet}


def build_encoder(name: str) -> ResNet:
    if name not in ENCODERS:
        raise DrivefailError(f"encoder {name!r}: expected one of {sorted(ENCODERS)}")
    return ENCODERS[name]()


def load_torchvision_weights(encoder: ResNet, path: str | Path) -> None:
    """Load a torchvision ResNet state dict (e.g. ``resnet34-b627a593.pth``) into ``encoder``.

    The classifier ``fc`` may differ in size (it is unused by RCNet) and is skipped then; every
    other key must be present with the same shape.
    """
    path = Path(path)
    state = load_torch_file(path, "pretrained weights file")
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise BadDataError(f"{path}: expected a state dict (mapping of tensor names)", path=path)
    own = encoder.state_dict()
    missing = [k for k in own if k not in state and not k.startswith("fc.")]
    wrong = [f"{k} {tuple(state[k].shape)} (expected {tuple(v.shape)})" for k, v in own.items()
             if k in state and not k.startswith("fc.") and state[k].shape != v.shape]
    if missing or wrong:
        what = (f"missing keys {missing[:5]}" if missing else "") + \
               (f" wrong shapes {wrong[:5]}" if wrong else "")
        raise BadDataError(f"{path}: does not match the encoder's torchvision layout: {what}",
                           path=path)
    keep = {k: v for k, v in state.items()
            if k in own and (not k.startswith("fc.") or v.shape == own[k].shape)}
    encoder.load_state_dict(keep, strict=False)
