"""The paper's RCNet and its ResNet encoders (torchvision-compatible state dicts)."""
from .files import load_torch_file
from .rcnet import (GRID_T_A, GRID_T_S, K, PAPER_THRESHOLDS, RCNet, RCNetConfig,
                    hazard_probabilities, monotone_grid)
from .resnet import (ResNet, build_encoder, load_torchvision_weights, resnet18, resnet34,
                     small_resnet)

__all__ = ["RCNet", "RCNetConfig", "K", "PAPER_THRESHOLDS", "GRID_T_A", "GRID_T_S",
           "hazard_probabilities", "monotone_grid", "ResNet", "build_encoder",
           "load_torchvision_weights", "load_torch_file", "resnet18", "resnet34", "small_resnet"]
