"""What the models learn from: windows over drives (eq. 1), their batches, failure labels and
the paper's Datasets 1/2/3.

A window at row t is the frames t-3 … t and the signals t-4 … t-1 (k = 4); rows t < FIRST_T have
none. Batches are built from *contiguous runs* of windows, so B windows share about B + 3 frames
per run, each encoded once (``RCNet`` takes unique frames + an index).

No choice is made on Dataset 3: :func:`validation_split` holds out the last part of every drive
of Datasets 1 and 2 (epochs, early stopping, alarm thresholds are chosen there).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..constants import FIRST_T, GRID_T_A_DEG, GRID_T_S_KMH, HORIZON, K, PAPER_THRESHOLDS
from ..drive import Drive
from ..errors import BadDataError
from ..metrics import failure_flags, horizon_flags

VAL_FRACTION = 0.15  # the last 15 % of each drive's windows validate
# between the last training window and the first validation window: a training label looks 8
# frames ahead and a validation window 4 frames back, so no row is shared
VAL_GAP = HORIZON + K


def validation_split(lengths: list[int], fraction: float = VAL_FRACTION,
                     gap: int = VAL_GAP) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """(training spans, validation spans): per drive of ``lengths`` rows, the windows
    [t_lo, t_hi) of each part. The last ``fraction`` of the windows (at least one) validate; the
    training windows stop ``gap`` rows before them. ``fraction`` 0: no validation part."""
    train, val = [], []
    for n in lengths:
        if fraction <= 0:
            train.append((FIRST_T, n))
            val.append((n, n))
            continue
        v0 = n - max(1, int(np.ceil(fraction * (n - FIRST_T))))
        train.append((FIRST_T, max(FIRST_T, v0 - gap)))
        val.append((v0, n))
    return train, val


@dataclass
class Norm:
    """Signal normalisation from Dataset 1 (the paper normalises the CAN signals, λ = 1)."""
    steer_mean: float
    steer_std: float
    speed_mean: float
    speed_std: float

    @classmethod
    def fit(cls, drives: list[Drive]) -> "Norm":
        a = np.concatenate([d.signals["steer_deg"].to_numpy(np.float64) for d in drives])
        s = np.concatenate([d.signals["speed_kmh"].to_numpy(np.float64) for d in drives])
        return cls(float(a.mean()), float(max(a.std(), 1e-3)), float(s.mean()),
                   float(max(s.std(), 1e-3)))


class Windows:
    """The windows of some drives (t = 4 … n−1, or the ``spans`` [t_lo, t_hi) per drive), their
    frames and (for the failure predictor) labels. ``batch(runs)`` builds one batch from runs
    (drive index, first t, length).

    ``frames`` per drive: uint8 (n, 3, H, W); or None for a signals-only model; or ``features``
    instead: a frozen encoder's outputs (C, n, D) for C crops of every frame (crop 0 centred,
    the others random, one drawn per frame in training).

    ``future`` F > 0: batches also hold ``future`` (B, F, 2), the driving model's future-head
    targets: asinh((A(t+j) − A(t−1)) / 10°) and asinh((S(t+j) − S(t−1)) / 2 km/h) for
    j = 1 … F (``RCNetConfig.future_steps``; rows past the drive's end hold its last row). They
    reach F rows past t: a validation part must start more than F rows after the last training
    window (``VAL_GAP`` is 12)."""

    def __init__(self, drives: list[Drive], frames: list[np.ndarray] | None, norm: Norm,
                 labels: list[dict[str, np.ndarray]] | None = None,
                 spans: list[tuple[int, int]] | None = None,
                 features: list[np.ndarray] | None = None, future: int = 0):
        short = [d.drive_id for d in drives if len(d) <= FIRST_T]
        if short:
            raise BadDataError(f"drives {short}: need more than {FIRST_T} samples (1 s) each")
        self.drives, self.frames, self.norm, self.labels = drives, frames, norm, labels
        self.features = features
        self.steer = [((d.signals["steer_deg"].to_numpy(np.float32) - norm.steer_mean)
                       / norm.steer_std).astype(np.float32) for d in drives]
        self.speed = [((d.signals["speed_kmh"].to_numpy(np.float32) - norm.speed_mean)
                       / norm.speed_std).astype(np.float32) for d in drives]
        self.lengths = [len(d) for d in drives]
        self.spans = spans or [(FIRST_T, n) for n in self.lengths]
        self.future = future
        if future:
            self.raw = [(d.signals["steer_deg"].to_numpy(np.float64),
                         d.signals["speed_kmh"].to_numpy(np.float64)) for d in drives]

    def part(self, spans: list[tuple[int, int]]) -> "Windows":
        """The same drives, frames and labels, with only the windows of ``spans``."""
        w = Windows.__new__(Windows)
        w.__dict__.update(self.__dict__, spans=list(spans))
        return w

    @property
    def n_windows(self) -> int:
        return sum(max(0, b - a) for a, b in self.spans)

    def epoch_batches(self, batch_size: int, run_length: int, seed: int, epoch: int):
        """Runs of ``run_length`` consecutive windows at a random phase, shuffled, grouped into
        batches of about ``batch_size`` windows. A pure function of (seed, epoch)."""
        rng = np.random.default_rng([seed, epoch])
        runs = []
        for di, (lo, hi) in enumerate(self.spans):
            cut = lo + int(rng.integers(run_length))
            edges = np.unique(np.r_[lo, np.arange(cut, hi, run_length), hi]) if hi > lo else []
            runs += [(di, int(a), int(b - a)) for a, b in zip(edges[:-1], edges[1:])]
        runs = [runs[i] for i in rng.permutation(len(runs))]
        per = max(1, batch_size // run_length)
        return [runs[i:i + per] for i in range(0, len(runs), per)]

    def eval_batches(self, batch_size: int):
        """Every window once, in order: one run per batch of up to ``batch_size`` windows."""
        return [[(di, a, min(batch_size, hi - a))] for di, (lo, hi) in enumerate(self.spans)
                for a in range(lo, hi, batch_size)]

    def batch(self, runs, crop: int, train: bool, naive: bool = False) -> dict[str, torch.Tensor]:
        """Unique frames of the runs + index (B, 4); ``naive`` repeats frames 4× (for bench).
        With cached ``features``, their rows instead of frames; neither without frames."""
        imgs, idx, steer, speed, ts, dis = [], [], [], [], [], []
        offset = 0
        source = self.frames if self.features is None else self.features
        for di, t0, length in runs:
            t = np.arange(t0, t0 + length)
            win = t[:, None] + np.arange(-K + 1, 1)  # frames t-3 … t
            past = t[:, None] + np.arange(-K, 0)  # signals t-4 … t-1
            if source is not None:  # the run's frames t0-3 … t0+length-1 (4 per window if naive)
                rows = win.ravel() if naive else np.arange(t0 - K + 1, t0 + length)
                imgs.append(self._rows(source[di], rows, train))
                idx.append(offset + (np.arange(length * K).reshape(length, K) if naive
                                     else win - (t0 - K + 1)))
                offset += len(rows)
            steer.append(self.steer[di][past])
            speed.append(self.speed[di][past])
            ts.append(t)
            dis.append(np.full(length, di))
        out = {"steer_past": torch.from_numpy(np.concatenate(steer)),
               "speed_past": torch.from_numpy(np.concatenate(speed))}
        if source is not None:
            rows = torch.from_numpy(np.concatenate(imgs))
            if self.features is None:
                out["frames"] = crop_frames(rows, crop, train)
            else:
                out["features"] = rows
            out["idx"] = torch.from_numpy(np.concatenate(idx))
        t, di = np.concatenate(ts), np.concatenate(dis)
        out["steer"] = torch.from_numpy(np.concatenate([self.steer[d][tt] for d, tt in
                                                        _groups(di, t)]))
        out["speed"] = torch.from_numpy(np.concatenate([self.speed[d][tt] for d, tt in
                                                        _groups(di, t)]))
        if self.future:
            out["future"] = torch.from_numpy(np.concatenate(
                [self._future(d, tt) for d, tt in _groups(di, t)]))
        if self.labels is not None:
            for key in self.labels[0]:
                out[key] = torch.from_numpy(np.concatenate(
                    [self.labels[d][key][tt] for d, tt in _groups(di, t)]).astype(np.float32))
        return out

    def _future(self, di: int, t: np.ndarray) -> np.ndarray:
        """The future head's targets at rows ``t`` of drive ``di``: (len(t), F, 2) float32."""
        from ..models.rcnet import FUTURE_UNITS

        a, s = self.raw[di]
        ahead = np.minimum(t[:, None] + np.arange(1, self.future + 1), len(a) - 1)
        return np.stack([np.arcsinh((a[ahead] - a[t - 1, None]) / FUTURE_UNITS[0]),
                         np.arcsinh((s[ahead] - s[t - 1, None]) / FUTURE_UNITS[1])],
                        axis=-1).astype(np.float32)

    def _rows(self, source: np.ndarray, rows: np.ndarray, train: bool) -> np.ndarray:
        """Frames ``rows`` of one drive; from cached features, a random crop's (torch RNG) in
        training and the centred crop's otherwise."""
        if self.features is None:
            return source[rows]
        if not train or len(source) == 1:
            return source[0, rows]
        pick = torch.randint(1, len(source), (len(rows),)).numpy()
        return source[pick, rows]


def _groups(di: np.ndarray, t: np.ndarray):
    """(drive, rows) per contiguous stretch of equal drive index, in order."""
    cuts = np.flatnonzero(np.diff(di)) + 1
    return [(int(d[0]), tt) for d, tt in zip(np.split(di, cuts), np.split(t, cuts))]


def crop_frames(frames: torch.Tensor, crop: int, train: bool,
                generator: torch.Generator | None = None) -> torch.Tensor:
    """Random crop per frame in training (torch RNG, or ``generator``), centre crop otherwise."""
    size = frames.shape[-1]
    if crop >= size:
        return frames
    if not train:
        o = (size - crop) // 2
        return frames[..., o:o + crop, o:o + crop].contiguous()
    oy, ox = torch.randint(0, size - crop + 1, (2, frames.shape[0]), generator=generator).tolist()
    return torch.stack([f[:, y:y + crop, x:x + crop] for f, y, x in zip(frames, oy, ox)])


def failure_labels(drive: Drive, steer_pred_deg: np.ndarray, speed_pred_kmh: np.ndarray,
                   paper_thresholds=PAPER_THRESHOLDS, grid_t_a=GRID_T_A_DEG,
                   grid_t_s=GRID_T_S_KMH, m: int = HORIZON) -> dict[str, np.ndarray]:
    """Labels per signal row (rows < FIRST_T are padding): g_[t,t+m] for each paper threshold
    ``paper`` (n, P) and each grid cell ``grid`` (n, n_a, n_s), cut at the end of the drive;
    g_t itself per paper threshold, ``now`` (n, P), for the "now" heads; and the fresh onsets
    (``events.fresh_onsets`` over the rows a run holds, FIRST_T on), ``onset`` (n, P), for the
    "onset" heads."""
    from ..events import fresh_onsets

    sig = drive.signals.iloc[FIRST_T:]
    a, s = sig["steer_deg"].to_numpy(), sig["speed_kmh"].to_numpy()

    def h(ta, ts, horizon=m):
        g = failure_flags(a, steer_pred_deg, s, speed_pred_kmh, ta, ts)
        return np.r_[np.zeros(FIRST_T, bool), horizon_flags(g, horizon)]

    paper = np.stack([h(ta, ts) for ta, ts in paper_thresholds], axis=1)
    grid = np.stack([np.stack([h(ta, ts) for ts in grid_t_s], axis=1) for ta in grid_t_a], axis=1)
    now = np.stack([h(ta, ts, 0) for ta, ts in paper_thresholds], axis=1)
    onset = np.stack([np.r_[np.zeros(FIRST_T, bool), fresh_onsets(g[FIRST_T:])]
                      for g in now.T], axis=1)
    return {"paper": paper, "grid": grid, "now": now, "onset": onset}


def split_drives(drives: dict[str, Drive], splits: dict, key: str) -> list[Drive]:
    """The drives of Dataset ``key`` ("1", "2" or "3") of ``splits.json``, in its order."""
    ids = splits.get(key) or []
    if not ids:
        raise BadDataError(f"splits.json: Dataset {key} is empty; the paper's protocol needs "
                           "drives in Datasets 1 (driving), 2 (failure) and 3 (evaluation)")
    missing = [i for i in ids if i not in drives]
    if missing:
        raise BadDataError(f"splits.json: Dataset {key} names unknown drives {missing[:5]}")
    return [drives[i] for i in ids]
