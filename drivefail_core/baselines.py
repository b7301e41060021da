"""Input heuristics: one-line failure scores from the failure predictor's own inputs, as baselines.

Each signal heuristic at frame t reads only rows t − 1 and t − 2 of the same drive (causal:
nothing of the signals at t or after it), so it is what a predictor could compute from the signal
history it is given:

- ``steer_rate``   |A(t−1) − A(t−2)|, the human's recent steering rate (degrees per frame);
- ``steer_mag``    |A(t−1)|, how hard the human was steering (curves, turns);
- ``speed_change`` |S(t−1) − S(t−2)| (km/h per frame);
- ``persistence``  g(t−1) + e/(1 + e) at t − 1, with e = max(|A−Â|/T_a, |S−Ŝ|/T_s) the normalised
  error: "the last frame failed", ties broken by how badly. It needs the human's signals beside
  the model's, so it exists only in **shadow mode** (the human drives, the model is compared);
  as a handover rule it is a reference, not a deployable predictor.
- ``mc_sigma``     σ_A/T_a + σ_S/T_s at t, a threshold-aware MC-dropout score, only when the
  frames table has ``mc_sigma_steer_deg`` and ``mc_sigma_speed_kmh`` (the model's own output at t).

Rows whose past is missing — the first row(s) of a drive, or the row after a gap in ``t`` —
get :data:`MISSING_SCORE` (−1), below every real value (all scores are ≥ 0): they rank last.
Exact definitions in ``docs/evaluation.md``; the causality test is in ``tests/core/test_events.py``.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from . import buffers
from .constants import ENSEMBLE_COLUMN, FPS, LEARNED_COLUMNS
from .errors import DrivefailError
from .events import Segments, _shift
from .metrics import _same_length, _vector

__all__ = [
    "MISSING_SCORE", "INPUT_BASELINES", "SHADOW_BASELINES", "MC_SIGMA", "MC_SIGMA_COLUMNS",
    "consecutive_segments", "lagged", "steer_rate", "steer_magnitude", "speed_change",
    "normalised_error", "persistence", "PreviousErrors", "previous_errors", "mc_sigma_score",
    "input_baselines", "threshold_baselines", "baseline_scores", "learned_scores",
    "shared_scores", "method_scores", "SHADOW_ONLY", "METHOD_LABELS",
]

MISSING_SCORE = -1.0  # the past is missing: below every heuristic (all are ≥ 0)
INPUT_BASELINES = ("steer_rate", "steer_mag", "speed_change")
SHADOW_BASELINES = ("persistence",)  # needs the human's signals: shadow mode only
MC_SIGMA = "mc_sigma"
MC_SIGMA_COLUMNS = ("mc_sigma_steer_deg", "mc_sigma_speed_kmh")
THRESHOLD_BASELINES = ("persistence", MC_SIGMA)  # the scores that depend on [T_a, T_s]
SHADOW_ONLY = frozenset(SHADOW_BASELINES)
# How people read each method's name (the app's legends and tables, the report's legend).
METHOD_LABELS = {
    "learned": "learned (2 s head)", "signals_only": "signals-only learned (no camera)",
    "learned_now": "learned, now head", "signals_only_now": "signals-only, now head",
    "learned_onset": "learned, onset head", "signals_only_onset": "signals-only, onset head",
    "mc_dropout": "MC dropout (σ sum)", "mc_sigma": "MC dropout σ_A/T_a + σ_S/T_s",
    "ensemble": "deep-ensemble disagreement",
    "steer_rate": "steering rate |A(t−1)−A(t−2)|", "steer_mag": "steering magnitude |A(t−1)|",
    "speed_change": "speed change |S(t−1)−S(t−2)|",
    "persistence": "persistence g(t−1) — shadow mode only",
    "regular_interval": "regular interval", "random": "random", "oracle": "oracle",
}


def _segments(segment, n: int, t=None, fps: float = FPS) -> Segments:
    """Stretches of consecutive frames: a new one at each drive and after any gap in ``t``."""
    seg = Segments.of(segment, n)
    if t is None:
        return seg
    tt = _vector(t, "t").astype(np.float64)
    if len(tt) != n:
        raise DrivefailError(f"t: expected {n} times (one per frame), got {len(tt)}")
    step = np.zeros(n, dtype=bool)
    step[1:] = np.abs(np.diff(tt) - 1.0 / fps) > 1e-6
    return Segments(np.cumsum(seg.first | step), n)


def lagged(x, k: int, segment=None, *, t=None, fps: float = FPS) -> np.ndarray:
    """x(t − k) within the same stretch of consecutive frames (drive, no gap in ``t``); NaN where
    the past is missing. k ≥ 1."""
    v = _vector(x, "x").astype(np.float64)
    if int(k) != k or k < 1:
        raise DrivefailError(f"k: expected a lag of at least one frame, got {k}")
    seg = segment if isinstance(segment, Segments) and t is None else _segments(segment, len(v), t, fps)
    return _shift(v, seg, int(k), np.nan)


def _finish(score: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(score), MISSING_SCORE, score)


def steer_rate(steer_deg, segment=None, *, t=None, fps: float = FPS) -> np.ndarray:
    """|A(t−1) − A(t−2)|: the human's recent steering rate (degrees per frame)."""
    seg = _segments(segment, len(np.asarray(steer_deg)), t, fps)
    return _finish(np.abs(lagged(steer_deg, 1, seg) - lagged(steer_deg, 2, seg)))


def steer_magnitude(steer_deg, segment=None, *, t=None, fps: float = FPS) -> np.ndarray:
    """|A(t−1)|: the human's steering-wheel angle a frame ago (degrees)."""
    seg = _segments(segment, len(np.asarray(steer_deg)), t, fps)
    return _finish(np.abs(lagged(steer_deg, 1, seg)))


def speed_change(speed_kmh, segment=None, *, t=None, fps: float = FPS) -> np.ndarray:
    """|S(t−1) − S(t−2)|: the human's recent change of speed (km/h per frame)."""
    seg = _segments(segment, len(np.asarray(speed_kmh)), t, fps)
    return _finish(np.abs(lagged(speed_kmh, 1, seg) - lagged(speed_kmh, 2, seg)))


def normalised_error(steer_true, steer_pred, speed_true, speed_pred, t_a: float, t_s: float) -> np.ndarray:
    """e = max(|A − Â| / T_a, |S − Ŝ| / T_s) per frame; g = (e ≥ 1) exactly (a zero threshold
    gives e = +inf: every frame fails)."""
    cols = {"steer_true": steer_true, "steer_pred": steer_pred,
            "speed_true": speed_true, "speed_pred": speed_pred}
    a, ap, s, sp = (_vector(v, k).astype(np.float64) for k, v in cols.items())
    _same_length(steer_true=a, steer_pred=ap, speed_true=s, speed_pred=sp)
    return np.maximum(_ratio(np.abs(a - ap), t_a), _ratio(np.abs(s - sp), t_s))


def persistence(steer_true, steer_pred, speed_true, speed_pred, t_a: float, t_s: float,
                segment=None, *, t=None, fps: float = FPS) -> np.ndarray:
    """g(t−1) + e(t−1) / (1 + e(t−1)): the previous frame's failure, ties broken by its normalised
    error e (:func:`normalised_error`). In [0, 0.5] after a safe frame, [1.5, 2] after a failing
    one; float32 (computed in float64, rounded once). Needs the human's signals (shadow mode
    only)."""
    n = len(np.asarray(steer_true))
    return PreviousErrors(steer_true, steer_pred, speed_true, speed_pred,
                          _segments(segment, n, t, fps)).persistence(t_a, t_s)


class PreviousErrors:
    """|A − Â| and |S − Ŝ| of the previous frame (NaN where the past is missing), computed once
    for every threshold's :func:`persistence`."""

    def __init__(self, steer_true, steer_pred, speed_true, speed_pred, segment: Segments):
        cols = {"steer_true": steer_true, "steer_pred": steer_pred,
                "speed_true": speed_true, "speed_pred": speed_pred}
        a, ap, s, sp = (_vector(v, k).astype(np.float64, copy=False) for k, v in cols.items())
        _same_length(steer_true=a, steer_pred=ap, speed_true=s, speed_pred=sp)
        self.steer = _shift(np.abs(a - ap), segment, 1, np.nan)
        self.speed = _shift(np.abs(s - sp), segment, 1, np.nan)

    def persistence(self, t_a: float, t_s: float) -> np.ndarray:
        t_a, t_s = _threshold(t_a), _threshold(t_s)
        n = len(self.steer)
        # float32: every threshold's new score is sorted for its curves, and a sort of 10M
        # float32 takes half the time and memory of float64 (with the other methods' sorts
        # beside it: ~170 against ~330 ms). Computed in float64 and rounded at the end, so g
        # is exact and the order is e's to within float32's 7 digits of s.
        score = buffers.empty(n, np.float32)
        block = np.empty(min(n, PERSISTENCE_BLOCK))
        # block by block, so that each block's temporaries stay in the CPU's cache: at 10M
        # frames ~50 ms, against 60–250 ms over whole arrays (fresh memory for every temporary)
        for lo in range(0, n, PERSISTENCE_BLOCK):
            hi = min(lo + PERSISTENCE_BLOCK, n)
            _persistence(self.steer[lo:hi], self.speed[lo:hi], t_a, t_s, block[:hi - lo])
            score[lo:hi] = block[:hi - lo]
        return score


PERSISTENCE_BLOCK = 1 << 15  # frames per block of PreviousErrors.persistence


def _persistence(steer_err, speed_err, t_a, t_s, out: np.ndarray) -> None:
    e = _ratio(steer_err, t_a)
    np.maximum(e, _ratio(speed_err, t_s), out=e)
    # (e ≥ 1) + (1 − 1/(1+e)), in place (the same operations in the same order: the same
    # numbers, a few passes fewer); 1 − 1/(1+e): e = inf gives 1
    with np.errstate(invalid="ignore"):
        np.add(e, 1.0, out=out)
        np.divide(1.0, out, out=out)
        np.subtract(1.0, out, out=out)
        out += e >= 1.0
    out[np.isnan(e)] = MISSING_SCORE


def _threshold(th) -> float:
    th = float(th)
    if not np.isfinite(th) or th < 0:
        raise DrivefailError(f"threshold: expected a finite threshold ≥ 0, got {th}")
    return th


def _ratio(d: np.ndarray, th) -> np.ndarray:
    th = _threshold(th)
    if th > 0:
        return d / th
    return np.where(np.isnan(d), np.nan, np.inf)


def mc_sigma_score(sigma_steer_deg, sigma_speed_kmh, t_a: float, t_s: float) -> np.ndarray:
    """σ_A / T_a + σ_S / T_s: MC-dropout spread in units of the failure threshold (at t)."""
    sa = _vector(sigma_steer_deg, "mc_sigma_steer_deg").astype(np.float64)
    ss = _vector(sigma_speed_kmh, "mc_sigma_speed_kmh").astype(np.float64)
    _same_length(mc_sigma_steer_deg=sa, mc_sigma_speed_kmh=ss)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = sa / float(t_a) + ss / float(t_s)
    return np.where(np.isnan(out), np.inf, out)  # 0/0 at a zero threshold: as close as can be


def consecutive_segments(frames: pd.DataFrame, fps: float = FPS) -> Segments:
    """The stretches of consecutive frames of a frames table: drives (``drive_id``), cut again
    wherever ``t`` does not advance by one frame (1 / fps)."""
    segment = pd.factorize(frames["drive_id"])[0]
    t = frames["t"].to_numpy() if "t" in frames.columns else None
    return _segments(segment, len(frames), t, fps)


def input_baselines(frames: pd.DataFrame, *, fps: float = FPS, segment=None) -> dict[str, np.ndarray]:
    """The threshold-free heuristics of a frames table (``drive_id``, ``t``, ``steer_deg``,
    ``speed_kmh``): ``{"steer_rate", "steer_mag", "speed_change"}``."""
    seg = segment if segment is not None else consecutive_segments(frames, fps)
    a, s = frames["steer_deg"].to_numpy(), frames["speed_kmh"].to_numpy()
    return {"steer_rate": steer_rate(a, seg), "steer_mag": steer_magnitude(a, seg),
            "speed_change": speed_change(s, seg)}


def threshold_baselines(frames: pd.DataFrame, t_a: float, t_s: float, *, fps: float = FPS,
                        segment=None, errors: PreviousErrors | None = None) -> dict[str, np.ndarray]:
    """The heuristics that depend on the threshold: ``persistence``, and ``mc_sigma`` when the
    table has both :data:`MC_SIGMA_COLUMNS`. ``errors``: the table's :class:`PreviousErrors`,
    to share between thresholds."""
    if errors is None:
        seg = segment if segment is not None else consecutive_segments(frames, fps)
        errors = previous_errors(frames, seg)
    out = {"persistence": errors.persistence(t_a, t_s)}
    if all(c in frames.columns for c in MC_SIGMA_COLUMNS):
        out[MC_SIGMA] = mc_sigma_score(frames[MC_SIGMA_COLUMNS[0]].to_numpy(),
                                       frames[MC_SIGMA_COLUMNS[1]].to_numpy(), t_a, t_s)
    return out


def previous_errors(frames: pd.DataFrame, segment: Segments) -> PreviousErrors:
    """:class:`PreviousErrors` of a frames table (``segment``: :func:`consecutive_segments`)."""
    return PreviousErrors(frames["steer_deg"].to_numpy(), frames["steer_pred_deg"].to_numpy(),
                          frames["speed_kmh"].to_numpy(), frames["speed_pred_kmh"].to_numpy(), segment)


def baseline_scores(frames: pd.DataFrame, t_a: float, t_s: float, *, fps: float = FPS) -> dict[str, np.ndarray]:
    """Every baseline of a frames table for threshold [t_a, t_s], in ``metrics.json``'s order."""
    seg = consecutive_segments(frames, fps)
    return {**input_baselines(frames, fps=fps, segment=seg),
            **threshold_baselines(frames, t_a, t_s, fps=fps, segment=seg)}


def learned_scores(frames: pd.DataFrame, column: str) -> dict[str, np.ndarray]:
    """The learned scores for paper head ``column`` that a frames table has, by method name:
    ``learned`` (the head), ``signals_only``, ``learned_now``, ``signals_only_now``,
    ``learned_onset``, ``signals_only_onset``
    (``constants.LEARNED_COLUMNS``)."""
    return {name: frames[prefix + column].to_numpy() for name, prefix in LEARNED_COLUMNS
            if prefix + column in frames.columns}


def shared_scores(frames: pd.DataFrame, *, fps: float = FPS, segment=None) -> dict[str, np.ndarray]:
    """The threshold-free scores of a frames table: ``mc_dropout`` (``mc_score``), ``ensemble``
    (``ensemble_score``, when the run trained one) and the input heuristics."""
    # imported driving models have no dropout, so no mc_score
    out = {"mc_dropout": frames["mc_score"].to_numpy()} if "mc_score" in frames.columns else {}
    if ENSEMBLE_COLUMN in frames.columns:
        out["ensemble"] = frames[ENSEMBLE_COLUMN].to_numpy()
    out.update(input_baselines(frames, fps=fps, segment=segment))
    return out


def method_scores(frames: pd.DataFrame, column: str, t_a: float, t_s: float, *, fps: float = FPS,
                  segment=None, errors: PreviousErrors | None = None,
                  shared: dict | None = None, per_threshold: dict | None = None) -> dict:
    """Every handover score of a frames table for the head ``column`` at [t_a, t_s], in
    ``metrics.json``'s order: the learned ones (:func:`learned_scores`), MC dropout and its
    threshold-aware ``mc_sigma``, the ensemble, the input heuristics, ``persistence``.
    ``shared``: :func:`shared_scores` (or Rankings of them), to share between thresholds;
    ``per_threshold``: :func:`threshold_baselines` at [t_a, t_s] (or Rankings of them), to
    share between heads."""
    seg = segment if segment is not None else consecutive_segments(frames, fps)
    shared = shared if shared is not None else shared_scores(frames, fps=fps, segment=seg)
    per = per_threshold if per_threshold is not None else threshold_baselines(
        frames, t_a, t_s, fps=fps, segment=seg, errors=errors)
    out = learned_scores(frames, column)
    if "mc_dropout" in shared:
        out["mc_dropout"] = shared["mc_dropout"]
    if MC_SIGMA in per:
        out[MC_SIGMA] = per[MC_SIGMA]
    out.update({k: v for k, v in shared.items() if k != "mc_dropout"})
    out["persistence"] = per["persistence"]
    return out
