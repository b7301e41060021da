"""Rates with their intervals: the Wilson score interval for k successes in n trials, and the
lift of a rate over a base rate. One home for both (hotspots, causes, episodes, comparison).

Wilson's interval stays inside [0, 1] and is sensible for k = 0 or k = n, unlike the normal
approximation. It treats the n trials as independent; frames of a drive are not (failures come
in bursts), so where a statistic resamples drives instead the bootstrap of
:mod:`drivefail_core.bootstrap` is used (reductions, onset recall).
"""
from __future__ import annotations

import numpy as np

from .constants import WILSON_Z

__all__ = ["wilson_interval", "lift"]


def wilson_interval(k, n, z: float = WILSON_Z):
    """(lo, hi) of the Wilson score interval of the rate k / n (95 % by default).

    ``k`` and ``n`` may be numbers or arrays (then arrays come back); n = 0 gives NaN.
    """
    k = np.asarray(k, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = k / n
        z2 = z * z
        denom = 1.0 + z2 / n
        centre = (p + z2 / (2 * n)) / denom
        half = z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
        lo = np.where(n > 0, np.clip(centre - half, 0.0, 1.0), np.nan)
        hi = np.where(n > 0, np.clip(centre + half, 0.0, 1.0), np.nan)
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


def lift(rate, base_rate):
    """rate / base_rate (NaN where the base rate is 0 or undefined)."""
    rate = np.asarray(rate, dtype=np.float64)
    base = np.asarray(base_rate, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(base > 0, rate / base, np.nan)
    return float(out) if out.ndim == 0 else out
