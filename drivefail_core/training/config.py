"""Training presets: the paper's settings and the CPU demo's."""
from __future__ import annotations

from dataclasses import dataclass, replace

from ..errors import DrivefailError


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


PRESETS = {
    # the paper's settings (§III-C): ResNet34 at 224 px, Adam 1e-5, batch 32, 10 epochs. For a GPU.
    "paper": Preset("paper", "resnet34", 240, 224, 32, 8, 1e-5, 10, 10, 0.5,
                    checkpoint_steps=1000),
    # the demo on a laptop CPU: ResNet at width/4, 64 px, a larger step size to learn in minutes
    "cpu": Preset("cpu", "small", 72, 64, 32, 16, 1e-3, 3, 3, 0.3, residual=True,
                  checkpoint_steps=100),
}


def get_preset(name: str | Preset, **overrides) -> Preset:
    """A preset by name (or a Preset as is), with the overrides that are not None."""
    base = name if isinstance(name, Preset) else PRESETS.get(name)
    if base is None:
        raise DrivefailError(f"preset {name!r}: expected one of {sorted(PRESETS)}")
    return replace(base, **{k: v for k, v in overrides.items() if v is not None})
