"""drivefail: where and when a camera-based driving model fails.

The public API (stable): the paper's metrics, the drive loaders, the run store and the pipeline
entry points behind the CLI. Nothing here imports Streamlit; the pipeline names (which need
torch) are imported on first use, so ``import drivefail_core`` stays light for scripts and the app.
"""
from .errors import DrivefailError
from .drive import FPS, Drive, make_drive
from .metrics import (
    Ranking, failure_flags, failure_reduction, horizon_flags, mae, reduction_curves,
    regular_interval_reduction, safety_gain, warning_metrics,
)
from .events import (
    alarm_threshold_for_far, alarm_thresholds, budget_threshold, episodes, f_beta, false_alarm_curve,
    false_alarms, false_alarms_per_hour, fresh_onsets, onset_recall, onset_reduction,
)
from .baselines import baseline_scores, persistence, speed_change, steer_magnitude, steer_rate
from .bootstrap import cluster_bootstrap, onset_recall_interval, reduction_interval
from .sources import load_dataset, load_drive, load_drives
from .runs import Run, compute_metrics, hazard_column, list_runs, open_run, threshold_metrics, write_run

__version__ = "0.1.0"

_PIPELINE = {
    "generate_dataset": "drivefail_core.world.generate",
    "train_driving": "drivefail_core.training",
    "train_failure": "drivefail_core.training",
    "evaluate": "drivefail_core.evaluation",
    "evaluate_imported": "drivefail_core.imported",
    "load_predictions": "drivefail_core.predictions",
    "split_dataset": "drivefail_core.splitting",
    "build_demo": "drivefail_core.pipeline",
}


def __getattr__(name):
    if name in _PIPELINE:
        import importlib

        return getattr(importlib.import_module(_PIPELINE[name]), name)
    raise AttributeError(f"module 'drivefail_core' has no attribute {name!r}")


__all__ = [
    "DrivefailError", "FPS", "Drive", "make_drive",
    "failure_flags", "horizon_flags", "failure_reduction", "regular_interval_reduction",
    "safety_gain", "mae", "warning_metrics", "Ranking", "reduction_curves",
    "episodes", "fresh_onsets", "onset_recall", "onset_reduction", "false_alarms",
    "false_alarms_per_hour", "false_alarm_curve", "alarm_threshold_for_far", "alarm_thresholds",
    "budget_threshold", "f_beta",
    "steer_rate", "steer_magnitude", "speed_change", "persistence", "baseline_scores",
    "cluster_bootstrap", "reduction_interval", "onset_recall_interval",
    "load_drive", "load_drives", "load_dataset",
    "open_run", "list_runs", "write_run", "compute_metrics", "threshold_metrics", "hazard_column", "Run",
    *_PIPELINE, "__version__",
]
