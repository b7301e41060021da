"""Similar failures: per-frame embeddings of the driving model's encoder, stored with the run,
and "more like this" — the frames nearest to one frame across the run, with their similarity.

:func:`compute_embeddings` runs the checkpoint's CNN encoder (``RCNet.encode``) over every
evaluated frame, preprocessed as in evaluation (centre square, resized, centre crop), and
projects the features onto their first :data:`EMBED_DIM` principal components (whitened, then
L2-normalised, float16): ``embeddings.npy`` in the run folder, one row per ``frames.parquet`` row, with
``embeddings.json`` (schema in ``docs/run-store.md``). Similarity is the cosine of two rows.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .atomic import write_json, write_with
from .errors import BadDataError, NotFoundError

__all__ = ["EMBED_DIM", "compute_embeddings", "write_embeddings", "read_embeddings", "nearest",
           "embed_run"]

EMBED_DIM = 64
EMBED_FILE, EMBED_META = "embeddings.npy", "embeddings.json"
EMBED_SCHEMA = 1
EXCLUDE_S = 10.0   # "more like this" leaves out the query's own drive within ±10 s


def compute_embeddings(run, state: dict, dim: int = EMBED_DIM, chunk: int = 256) -> np.ndarray:
    """(n_frames, dim) float16 embeddings of ``run.frames`` from a driving checkpoint
    ``state`` (``load_checkpoint``); NotFoundError when the run has no video."""
    import torch

    from .frames import _square
    from .training.data import crop_frames
    from .training.inference import model_from_checkpoint

    f = run.frames
    if "video_frame" not in f.columns:
        raise NotFoundError(f"{run.path}: no video frames to embed")
    model = model_from_checkpoint(state).eval()
    size, crop = int(state["config"]["resize"]), int(state["config"]["crop"])
    feats = []
    drive = f["drive_id"].astype(str).to_numpy()
    starts = np.flatnonzero(np.r_[True, drive[1:] != drive[:-1]])
    ends = np.r_[starts[1:], len(f)]
    with torch.no_grad():
        for a, b in zip(starts, ends):
            vf = f["video_frame"].to_numpy()[a:b].astype(np.int64)
            for c in range(0, len(vf), chunk):
                imgs = run.read_frames(drive[a], list(vf[c:c + chunk]))
                x = torch.from_numpy(np.stack([_square(i, size) for i in imgs]))
                feats.append(model.encode(crop_frames(x, crop, train=False)).float().numpy())
    x = np.concatenate(feats).astype(np.float64)
    x -= x.mean(axis=0)
    sample = x[:: max(1, len(x) // 20000)]
    _, sv, vt = np.linalg.svd(sample, full_matrices=False)
    # whitened: each component weighs the same (else the first, e.g. the light, decides alone)
    z = (x @ vt[:dim].T) / np.maximum(sv[:dim] / np.sqrt(max(len(sample) - 1, 1)), 1e-12)
    z /= np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-12)
    return z.astype(np.float16)


def write_embeddings(run, emb: np.ndarray, source: str) -> Path:
    """Store ``emb`` (one row per frame) in the run folder, atomically."""
    emb = np.asarray(emb, dtype=np.float16)
    if emb.ndim != 2 or len(emb) != len(run.frames):
        raise BadDataError(f"embeddings: expected ({len(run.frames)}, d), got {emb.shape}")
    path = Path(run.path) / EMBED_FILE
    write_with(path, lambda p: np.save(open(p, "wb"), emb, allow_pickle=False))
    write_json(Path(run.path) / EMBED_META, {"schema": EMBED_SCHEMA, "n_frames": len(emb),
                                              "dim": int(emb.shape[1]), "source": source,
                                              "similarity": "cosine"})
    return path


def read_embeddings(run) -> np.ndarray | None:
    """The run's embeddings (float16, one row per frame), None when it has none; BadDataError
    when the file does not match the frames."""
    path = Path(run.path) / EMBED_FILE
    if not path.exists():
        return None
    try:
        emb = np.load(path, allow_pickle=False)
        meta = json.loads((Path(run.path) / EMBED_META).read_text())
    except (OSError, ValueError) as e:
        raise BadDataError(f"{path}: unreadable embeddings ({e})", path=path) from None
    if emb.ndim != 2 or len(emb) != len(run.frames) or meta.get("schema") != EMBED_SCHEMA:
        raise BadDataError(f"{path}: {emb.shape} does not match {len(run.frames)} frames "
                           f"(schema {meta.get('schema')}); run `drivefail embed` again", path=path)
    return emb


def nearest(emb: np.ndarray, row: int, drive_codes, time_s, k: int = 12,
            exclude_s: float = EXCLUDE_S, candidates=None) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` rows most similar to ``row`` (cosine, highest first) and their similarities,
    leaving out frames of the same drive within ±``exclude_s`` of it (itself included) and,
    with ``candidates`` (a boolean per row), every row it does not mark."""
    e = np.asarray(emb, dtype=np.float32)
    sim = e @ e[int(row)]
    codes = np.asarray(drive_codes)
    t = np.asarray(time_s, dtype=np.float64)
    near = (codes == codes[int(row)]) & (np.abs(t - t[int(row)]) <= exclude_s)
    if candidates is not None:
        near |= ~np.asarray(candidates, dtype=bool)
    sim = np.where(near, -np.inf, sim)
    k = min(int(k), int(np.isfinite(sim).sum()))
    top = np.argpartition(-sim, k - 1)[:k] if k else np.zeros(0, dtype=np.int64)
    top = top[np.argsort(-sim[top], kind="stable")]
    return top, sim[top].astype(np.float64)


def embed_run(run, checkpoint: str = "models/driving.pt") -> Path:
    """``drivefail embed RUN``: embeddings from the run's own driving checkpoint."""
    from .training import load_checkpoint

    path = Path(run.path) / checkpoint
    if not path.exists():
        raise NotFoundError(f"{path}: no driving checkpoint in the run (pass --checkpoint)")
    state = load_checkpoint(path)
    return write_embeddings(run, compute_embeddings(run, state),
                            f"{checkpoint}: encoder features, first {EMBED_DIM} principal components, "
                            "whitened")
