"""The paper's RCNet and its ResNet encoders (torchvision-compatible state dicts)."""
from .rcnet import GRID_T_A, GRID_T_S, K, PAPER_THRESHOLDS, RCNet, hazard_probabilities, monotone_grid
from .resnet import ResNet, build_encoder, load_torchvision_weights, resnet18, resnet34, small_resnet

__all__ = ["RCNet", "K", "PAPER_THRESHOLDS", "GRID_T_A", "GRID_T_S", "hazard_probabilities",
           "monotone_grid", "ResNet", "build_encoder", "load_torchvision_weights", "resnet18",
           "resnet34", "small_resnet"]
