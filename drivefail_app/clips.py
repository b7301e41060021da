"""An episode as an MP4 clip with the explorer's overlays (gauges, hazard bar, verdict badge):
H.264 in yuv420p through PyAV, so it plays in any browser. From 2 s before the episode to 2 s
after it, at the run's 4 Hz; frames without video get the explorer's placeholder."""
from __future__ import annotations

import io

import numpy as np

from drivefail_core.constants import FPS, HORIZON
from drivefail_core.errors import DrivefailError, NotFoundError

from .overlays import frame_with_gauges

MAX_CLIP_FRAMES = 4 * 60 * FPS   # 4 minutes at most


def clip_rows(ana, start_row: int, n_frames: int, pad: int = HORIZON) -> np.ndarray:
    """Rows of the clip: the episode's ``n_frames`` rows from ``start_row`` and ``pad`` rows
    either side, inside its drive (at most :data:`MAX_CLIP_FRAMES`)."""
    rows = ana.drive_rows(ana.drive_ids[ana.drive_codes[int(start_row)]])
    lo = max(int(start_row) - pad, int(rows[0]))
    hi = min(int(start_row) + int(n_frames) + pad, int(rows[-1]) + 1)
    return np.arange(lo, min(hi, lo + MAX_CLIP_FRAMES))


def episode_clip(run, ana, rows, score=None, *, width: int = 480) -> bytes:
    """The MP4 (H.264) bytes of ``rows`` (one drive) with overlays; ``score`` per row of
    ``ana.frames`` (P(hazardous)) or None."""
    import av
    import cv2

    rows = np.asarray(rows, dtype=np.int64)
    if not len(rows):
        raise DrivefailError("episode clip: no frames")
    drive_id = ana.drive_ids[ana.drive_codes[rows[0]]]
    images = None
    video_rows = ana.video_frames_of(rows)
    if video_rows is not None:
        try:
            images = run.read_frames(drive_id, list(video_rows))
        except NotFoundError:
            images = None
    buf = io.BytesIO()
    with av.open(buf, mode="w", format="mp4") as out:
        stream = None
        for k, r in enumerate(rows):
            img = frame_with_gauges(None if images is None else images[k], ana.signals_at(int(r)),
                                    p_hazard=None if score is None else float(score[r]))
            h, w = img.shape[:2]
            ow = int(width) // 2 * 2
            oh = max(2, int(round(h * ow / w)) // 2 * 2)
            img = cv2.resize(img, (ow, oh), interpolation=cv2.INTER_AREA)
            if stream is None:
                stream = out.add_stream("libx264", rate=FPS)
                stream.width, stream.height, stream.pix_fmt = ow, oh, "yuv420p"
                stream.options = {"crf": "23", "preset": "veryfast", "movflags": "+faststart"}
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return buf.getvalue()
