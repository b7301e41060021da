"""Training presets: the paper's settings and the CPU demo's."""
from __future__ import annotations

from dataclasses import dataclass, replace

from ..errors import DrivefailError
from ..constants import HORIZON
from .data import VAL_FRACTION


@dataclass(frozen=True)
class Preset:
    name: str
    encoder: str  # "small" | "resnet18" | "resnet34"
    resize: int  # side of the square the centre crop is resized to (paper: 240)
    crop: int  # random crop in training, centre crop in evaluation (paper: 224)
    batch_size: int  # windows per step
    run_length: int  # contiguous windows per run inside a batch (frames shared between them)
    lr: float
    epochs: int  # driving model
    failure_epochs: int
    dropout: float
    residual: bool = False  # driving heads predict the change from A_{t-1}, S_{t-1}
    weight_decay: float = 0.0
    checkpoint_steps: int = 200
    threads: int | None = None  # CPU threads (fixed, for reproducibility); None = all cores
    # validation (never Dataset 3): the last part of every drive of Datasets 1 and 2; the epoch
    # with the lowest validation loss is kept, and training stops after ``patience`` epochs
    # without a better one (0: runs all epochs)
    val_fraction: float = VAL_FRACTION
    patience: int = 0
    # the failure predictors (camera and signals-only)
    failure_signals: str = "plain"  # their RCNetConfig.signal_features ("plain" | "rates")
    failure_horizon: int = HORIZON  # their labels: a failure within this many frames (paper: 8)
    now_heads: bool = False  # RCNetConfig.now_heads: also heads for a failure at t itself
    onset_heads: bool = False  # RCNetConfig.onset_heads: also heads for a fresh onset at t
    # what picks their best epoch: "val_loss" (all heads), "val_now" (the now heads' CE: the
    # 2 s heads stop improving after a few epochs, the now heads after tens) or a sum of parts
    # ("val_now+val_onset")
    failure_val_key: str = "val_loss"
    pos_weight: bool = False  # class-balanced losses: a positive weighs negatives / positives
    failure_batch_size: int | None = None  # their batches (None: batch_size, run_length)
    failure_run_length: int | None = None
    failure_lr: float | None = None  # their Adam step (None: lr)
    frozen_encoder: bool = False  # keep the driving model's CNN and cache its features
    feature_crops: int = 4  # random crops cached per frame (+ the centred one) when frozen
    signals_epochs: int | None = None  # the signals-only predictor (None: failure_epochs)
    ensemble: int = 1  # driving models (seeds seed, seed + 1, …): ensemble_score when ≥ 2
    # the driving model also predicts the human's steering and speed change to t+1 … t+F
    # (RCNetConfig.future_steps; a training target, never an input), weighted future_weight in
    # its loss; its epoch is then picked on the steering and speed parts alone. 0: off (paper)
    future_steps: int = 0
    future_weight: float = 1.0


PRESETS = {
    # the paper's settings (§III-C): ResNet34 at 224 px, Adam 1e-5, batch 32, 10 epochs. For a GPU.
    "paper": Preset("paper", "resnet34", 240, 224, 32, 8, 1e-5, 10, 10, 0.5,
                    checkpoint_steps=1000),
    # the demo on a laptop CPU: ResNet at width/4, 64 px, a larger step size to learn in minutes;
    # the failure predictors read steering and speed as rates, also predict a failure and a
    # fresh onset at t itself (the epoch picked on those heads' validation loss), keep the
    # driving model's CNN (its features cached) and train longer on larger batches with
    # class-balanced losses (onsets are 2 % of the frames). Chosen on
    # the validation parts of Datasets 1 and 2 (docs/models.md, bench/select_on_validation.py)
    "cpu": Preset("cpu", "small", 72, 64, 32, 16, 1e-3, 3, 20, 0.3, residual=True,
                  checkpoint_steps=100, patience=5, failure_signals="rates", now_heads=True,
                  onset_heads=True, failure_val_key="val_now+val_onset", failure_batch_size=64,
                  failure_run_length=32, failure_lr=3e-3, frozen_encoder=True, signals_epochs=20,
                  pos_weight=True),
}


def get_preset(name: str | Preset, **overrides) -> Preset:
    """A preset by name (or a Preset as is), with the overrides that are not None."""
    base = name if isinstance(name, Preset) else PRESETS.get(name)
    if base is None:
        raise DrivefailError(f"preset {name!r}: expected one of {sorted(PRESETS)}")
    return replace(base, **{k: v for k, v in overrides.items() if v is not None})
