"""Bring your own driving model: its predictions (``predictions.py``) label failures on
Dataset 2, a failure predictor learns them there, and both are evaluated on Dataset 3 as a run.

The failure predictor reads the camera when every drive of Datasets 2 and 3 has frames and the
signals alone otherwise; with frames, the signals-only predictor is trained beside it as the
camera ablation, as ``drivefail train`` does. Every prediction table is read and checked before
anything is trained or written.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Callable

from .drive import Drive
from .predictions import load_predictions
from .training import split_drives


INPUT_NAMES = {"camera": "camera-based", "signals": "signals-only"}  # run.json failure_inputs


def failure_inputs(drives: list[Drive]) -> str:
    """``camera`` when every drive has frames, else ``signals``."""
    return "camera" if all(d.has_frames for d in drives) else "signals"


def evaluate_imported(drives: dict[str, Drive], splits: dict, predictions_dir, data_root, *,
                      run_id: str, source: str, preset="cpu", epochs: int | None = None,
                      seed: int = 0, pretrained=None, device: str | None = None,
                      progress: Callable[[str, float], None] | None = None) -> Path:
    """Train a failure predictor on the predictions in ``predictions_dir`` (Dataset 2) and write
    run ``run_id`` of them on Dataset 3 under ``<data_root>/runs/``; returns its folder."""
    from .evaluation import evaluate
    from .training import train_failure

    tell = progress or (lambda stage, f: None)
    ids = [d.drive_id for k in ("2", "3") for d in split_drives(drives, splits, k)]
    split_drives(drives, splits, "1")  # Dataset 1 normalises the signals: it must be there
    predictions = load_predictions(predictions_dir, drives, ids)
    inputs = failure_inputs([drives[i] for i in ids])
    with tempfile.TemporaryDirectory(prefix="drivefail-imported-") as tmp:
        cameras = (True, False) if inputs == "camera" else (False,)
        for i, camera in enumerate(cameras):
            tell("failure predictor on Dataset 2" + ("" if camera else " (signals only)"),
                 0.6 * i / len(cameras))
            train_failure(drives, splits, tmp, preset=preset, epochs=epochs, seed=seed,
                          camera=camera, predictions=predictions, pretrained=pretrained)
        if inputs == "signals":  # the signals-only predictor is the failure predictor here
            Path(tmp, "failure-signals.pt").rename(Path(tmp, "failure.pt"))
        return evaluate(drives, splits, tmp, data_root, run_id=run_id, source=source,
                        device=device, predictions=predictions,
                        config_extra={"predictions": str(Path(predictions_dir).resolve())},
                        progress=lambda stage, f: tell(stage, 0.6 + 0.4 * f))
