"""An episode as an MP4 clip (issue 12, part 6): H.264, yuv420p, one frame per row, decodable."""
from __future__ import annotations

import io

import av
import numpy as np
import pytest

from drivefail_app import why
from drivefail_app.analysis import RunAnalysis
from drivefail_app.clips import clip_rows, episode_clip
from drivefail_core.testing import write_synthetic_run


@pytest.mark.parametrize("with_video", [True, False])
def test_episode_clip_decodes(tmp_path, with_video):
    run = write_synthetic_run(tmp_path, "c", n_frames=600, n_drives=2, seed=1, with_video=with_video)
    ana = RunAnalysis(run.frames, run.hazard_heads)
    ep = why.of(ana).episodes((5.0, 2.0), 0.25).iloc[0]
    rows = clip_rows(ana, int(ep["row"]), int(ep["frames"]))
    drive = ana.drive_rows(ep["drive_id"])
    assert rows[0] == max(ep["row"] - 8, drive[0]) and rows[-1] <= drive[-1]
    assert len(rows) <= ep["frames"] + 16
    data = episode_clip(run, ana, rows, ana.hazard_score(5.0, 2.0), width=320)
    assert data[4:8] == b"ftyp"
    with av.open(io.BytesIO(data)) as c:
        s = c.streams.video[0]
        assert s.codec_context.name == "h264" and s.width == 320
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
        assert s.codec_context.pix_fmt == "yuv420p"
    assert len(frames) == len(rows)
    assert np.std(frames[0]) > 5  # a picture, not a blank
