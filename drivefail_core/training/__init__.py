"""Training as in the paper (§IV-A), one job per module:

- ``config``: the presets (``paper``, ``cpu``);
- ``data``: windows over drives, batches that share frames, failure labels, Datasets 1/2/3;
- ``loop``: losses, DDP, checkpoints, reproducible randomness and ``fit``, the loop itself;
- ``inference``: a model back from its checkpoint, its outputs per drive;
- ``stages``: ``train_driving`` and ``train_failure``, the two trainings.

Frames are decoded and cached by ``drivefail_core.frames``; the CLI is in ``drivefail_core.cli``.
"""
from ..constants import FIRST_T, HORIZON, K
from ..frames import drive_frames, load_frames
from .config import PRESETS, Preset, get_preset
from .data import Norm, Windows, crop_frames, failure_labels, split_drives
from .inference import (driving_predictions, model_config, model_from_checkpoint, predict,
                        predict_drive)
from .loop import (CHECKPOINT_VERSION, Dist, driving_loss, failure_loss, fit, load_checkpoint,
                   read_history, save_checkpoint, set_deterministic, setup_distributed,
                   update_history)
from .stages import train_driving, train_failure

__all__ = [
    "FIRST_T", "HORIZON", "K", "drive_frames", "load_frames",
    "PRESETS", "Preset", "get_preset",
    "Norm", "Windows", "crop_frames", "failure_labels", "split_drives",
    "driving_predictions", "model_config", "model_from_checkpoint", "predict", "predict_drive",
    "CHECKPOINT_VERSION", "Dist", "driving_loss", "failure_loss", "fit", "load_checkpoint",
    "read_history", "save_checkpoint", "set_deterministic", "setup_distributed", "update_history",
    "train_driving", "train_failure",
]
