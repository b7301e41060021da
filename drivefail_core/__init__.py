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
from .sources import load_dataset, load_drive, load_drives
from .runs import Run, compute_metrics, hazard_column, list_runs, open_run, write_run

__version__ = "0.1.0"

_PIPELINE = {
    "generate_dataset": "drivefail_core.world.generate",
    "train_driving": "drivefail_core.training",
    "train_failure": "drivefail_core.training",
    "evaluate": "drivefail_core.evaluation",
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
    "load_drive", "load_drives", "load_dataset",
    "open_run", "list_runs", "write_run", "compute_metrics", "hazard_column", "Run",
    *_PIPELINE, "__version__",
]
