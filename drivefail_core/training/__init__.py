"""Training as in the paper (§IV-A), one job per module:

- ``config``: the presets (``paper``, ``cpu``);
- ``data``: windows over drives, batches that share frames, failure labels, Datasets 1/2/3;
- ``loop``: losses, DDP, checkpoints, reproducible randomness and ``fit``, the loop itself;
- ``inference``: a model back from its checkpoint, its outputs per drive;
- ``stages``: ``train_driving`` and ``train_failure``, the two trainings (and the signals-only
  predictor, ensemble members).

Frames are decoded and cached by ``drivefail_core.frames``; the CLI is in ``drivefail_core.cli``.
"""
from ..constants import FIRST_T, HORIZON, K
from ..frames import drive_frames, load_frames
from .config import PRESETS, Preset, get_preset
from .data import (VAL_FRACTION, VAL_GAP, Norm, Windows, crop_frames, failure_labels,
                   split_drives, validation_split)
from .inference import (driving_predictions, model_config, model_from_checkpoint, predict,
                        predict_drive, sigmoid64)
from .loop import (CHECKPOINT_VERSION, Dist, driving_loss, failure_loss, fit, load_checkpoint,
                   positive_weights, read_history, save_checkpoint, set_deterministic,
                   setup_distributed, update_history, validation_loss)
from .stages import (FAILURE_NAMES, encoder_features, ensemble_members, ensemble_names,
                     train_driving, train_failure)

__all__ = [
    "FIRST_T", "HORIZON", "K", "drive_frames", "load_frames",
    "PRESETS", "Preset", "get_preset",
    "VAL_FRACTION", "VAL_GAP", "Norm", "Windows", "crop_frames", "failure_labels", "split_drives",
    "validation_split",
    "driving_predictions", "model_config", "model_from_checkpoint", "predict", "predict_drive",
    "sigmoid64",
    "CHECKPOINT_VERSION", "Dist", "driving_loss", "failure_loss", "fit", "load_checkpoint",
    "positive_weights", "read_history", "save_checkpoint", "set_deterministic",
    "setup_distributed", "update_history", "validation_loss",
    "FAILURE_NAMES", "encoder_features", "ensemble_members", "ensemble_names",
    "train_driving", "train_failure",
]
