"""drivefail: where and when a camera-based driving model fails.

The public API (stable): the paper's metrics, the drive loaders, the run store and the pipeline.
Nothing here imports Streamlit.
"""
from .errors import DrivefailError
from .drive import Drive, FPS

__version__ = "0.1.0"

__all__ = ["DrivefailError", "Drive", "FPS", "__version__"]

# Each area re-exports its public names here once it exists (see docs/architecture.md).
try:  # metrics
    from .metrics import (  # noqa: F401
        failure_flags, horizon_flags, failure_reduction, regular_interval_reduction,
        safety_gain, mae, warning_metrics,
    )
    __all__ += ["failure_flags", "horizon_flags", "failure_reduction",
                "regular_interval_reduction", "safety_gain", "mae", "warning_metrics"]
except ImportError:  # pragma: no cover - during bring-up only
    pass
try:  # loaders
    from .sources import load_drive, load_dataset  # noqa: F401
    __all__ += ["load_drive", "load_dataset"]
except ImportError:  # pragma: no cover
    pass
try:  # run store
    from .runs import open_run, list_runs, write_run, compute_metrics, Run  # noqa: F401
    __all__ += ["open_run", "list_runs", "write_run", "compute_metrics", "Run"]
except ImportError:  # pragma: no cover
    pass
