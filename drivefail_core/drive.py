"""The Drive: one continuous recording, resampled to 4 Hz, with a way to its frames.

Every source loader ends in :func:`make_drive`, so validation and resampling live in one place.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

FPS = 4  # the paper's f: every drive is resampled to this rate
CANONICAL = ("t", "steer_deg", "speed_kmh", "lat", "lon")


@dataclass
class Drive:
    """One drive at 4 Hz.

    ``signals``: DataFrame with ``t`` (s, from 0, step 0.25), ``steer_deg``, ``speed_kmh``,
    ``lat``, ``lon`` (NaN without GPS), ``scene_*`` where known, and — when the source has
    frames — ``frame`` (int index into ``video_path``) or ``image`` (path of one image per row).
    """

    drive_id: str
    signals: pd.DataFrame
    source: str = "native"
    path: Path | None = None
    video_path: Path | None = None
    meta: dict = field(default_factory=dict)

    @property
    def has_gps(self) -> bool:
        return bool(self.signals["lat"].notna().any())

    @property
    def has_frames(self) -> bool:
        return self.video_path is not None or "image" in self.signals.columns

    def __len__(self) -> int:
        return len(self.signals)

    def read_frames(self, rows=None, size: tuple[int, int] | None = None) -> np.ndarray:
        """RGB uint8 frames (n, H, W, 3) for the given signal rows (all rows by default).

        ``size`` = (width, height) resizes each frame (cv2.INTER_AREA).
        """
        from .frames import read_frames_for_drive

        return read_frames_for_drive(self, rows, size)
