"""Similar failures (issue 12, part 4): encoder embeddings stored with the run, and the nearest
frames by cosine similarity, against brute force."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drivefail_core.errors import BadDataError
from drivefail_core.similar import (EMBED_DIM, compute_embeddings, nearest, read_embeddings,
                                    write_embeddings)
from drivefail_core.testing import write_synthetic_run


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return write_synthetic_run(tmp_path_factory.mktemp("emb"), "e", n_frames=300, n_drives=2,
                               seed=3, with_video=True)


def small_checkpoint() -> dict:
    import torch

    from drivefail_core.models.rcnet import RCNet

    torch.manual_seed(0)
    model = RCNet("small", "driving")
    return {"model": model.state_dict(), "model_config": dataclasses.asdict(model.config),
            "config": {"resize": 72, "crop": 64}}


def test_embeddings_round_trip_and_nearest(run):
    emb = compute_embeddings(run, small_checkpoint())
    assert emb.shape == (len(run.frames), EMBED_DIM) and emb.dtype == np.float16
    assert np.allclose(np.linalg.norm(emb.astype(np.float32), axis=1), 1, atol=1e-2)
    write_embeddings(run, emb, "test")
    again = read_embeddings(run)
    assert np.array_equal(again, emb)
    codes = run.frames["drive_id"].factorize()[0]
    t = run.frames["t"].to_numpy()
    row = 120
    rows, sims = nearest(again, row, codes, t, k=5)
    e = again.astype(np.float32)
    brute = e @ e[row]
    allowed = ~((codes == codes[row]) & (np.abs(t - t[row]) <= 10.0))
    best = np.sort(brute[allowed])[::-1][:5]
    assert np.allclose(sims, best) and allowed[rows].all()
    assert list(sims) == sorted(sims, reverse=True)
    only = np.zeros(len(t), dtype=bool)
    only[::7] = True
    rows, _ = nearest(again, row, codes, t, k=5, candidates=only)
    assert only[rows].all()


def test_embeddings_that_do_not_match_are_refused(run, tmp_path):
    with pytest.raises(BadDataError):
        write_embeddings(run, np.zeros((3, 4)), "bad")
    (run.path / "embeddings.npy").write_bytes(b"not numpy")
    with pytest.raises(BadDataError, match="embeddings"):
        read_embeddings(run)
