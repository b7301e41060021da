"""Two runs over the same drives (two driving models, presets or seeds): which failures the
second fixed, which are new, which it kept — and the change of every headline figure with a 95 %
bootstrap interval over drives.

The runs are aligned on (drive id, frame): only frames both evaluated count. At one threshold,
a frame is **fixed** when it fails in A and not in B, **new** when the reverse, **kept** when it
fails in both. An A episode is fixed when none of its frames fails in B; a B episode is new when
none of its frames fails in A. Definitions: ``docs/evaluation.md`` ("Comparing two runs").
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .bootstrap import N_BOOT, SEED, cluster_bootstrap
from .constants import ALARM_BUDGET, HORIZON, Threshold
from .errors import DisjointRunsError
from .events import onset_recall
from .failures import FailureFrames, head_column
from .metrics import failure_reduction

__all__ = ["align_runs", "RunComparison", "FIXED", "NEW", "KEPT", "NONE", "DELTA_COLUMNS"]

NONE, FIXED, NEW, KEPT = 0, 1, 2, 3
KEEP_COLUMNS = ("drive_id", "frame", "t", "lat", "lon", "steer_deg", "speed_kmh",
                "steer_pred_deg", "speed_pred_kmh")


def align_runs(a, b) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The frames of runs ``a`` and ``b`` (opened runs) that both evaluated, in the same
    (drive, frame) order. DisjointRunsError when they share no frame."""
    fa, fb = a.frames, b.frames
    ka = fa["drive_id"].astype(str) + "\x00" + fa["frame"].astype(str)
    kb = fb["drive_id"].astype(str) + "\x00" + fb["frame"].astype(str)
    common = pd.Index(ka).intersection(pd.Index(kb))
    if not len(common):
        raise DisjointRunsError(f"runs {a.run_id!r} and {b.run_id!r} share no (drive, frame): "
                           "a comparison needs two evaluations of the same drives")
    ia = pd.Index(ka).get_indexer(common)
    ib = pd.Index(kb).get_indexer(common)
    order = np.lexsort((fa["frame"].to_numpy()[ia], fa["drive_id"].astype(str).to_numpy()[ia]))
    return (fa.iloc[ia[order]].reset_index(drop=True), fb.iloc[ib[order]].reset_index(drop=True))


DELTA_COLUMNS = ("figure", "a", "b", "delta", "delta_lo", "delta_hi")


class RunComparison:
    """Runs ``a`` and ``b`` at one threshold and alarm budget, on their common frames."""

    def __init__(self, a, b, threshold, budget: float = ALARM_BUDGET):
        self.a, self.b = a, b
        self.threshold = Threshold._make(threshold)
        self.budget = float(budget)
        fa, fb = align_runs(a, b)
        self.frames = fa
        self.fa = FailureFrames(fa, self.threshold, head_column(a.hazard_heads, self.threshold), budget)
        self.fb = FailureFrames(fb, self.threshold, head_column(b.hazard_heads, self.threshold), budget)
        ga, gb = self.fa.g, self.fb.g
        self.category = np.select([ga & ~gb, ~ga & gb, ga & gb], [FIXED, NEW, KEPT], NONE)

    @property
    def n(self) -> int:
        return len(self.frames)

    def counts(self) -> dict:
        """Frames fixed / new / kept, and episodes fixed (of A's) and new (of B's)."""
        ga, gb = self.fa.g, self.fb.g
        cum_a = np.concatenate(([0], np.cumsum(ga)))
        cum_b = np.concatenate(([0], np.cumsum(gb)))
        fixed_ep = int(((cum_b[self.fa.stop] - cum_b[self.fa.start]) == 0).sum())
        new_ep = int(((cum_a[self.fb.stop] - cum_a[self.fb.start]) == 0).sum())
        return {"frames": self.n, "failing_a": int(ga.sum()), "failing_b": int(gb.sum()),
                "fixed": int((self.category == FIXED).sum()), "new": int((self.category == NEW).sum()),
                "kept": int((self.category == KEPT).sum()),
                "episodes_a": len(self.fa.start), "episodes_b": len(self.fb.start),
                "episodes_fixed": fixed_ep, "episodes_new": new_ep}

    def _figures(self, rows, segment) -> np.ndarray:
        """[failure rate, reduction, onset recall] of A and B on ``rows`` (a resample)."""
        out = []
        for ff in (self.fa, self.fb):
            g = ff.g[rows]
            rate = g.mean() if len(g) else np.nan
            red = (float(failure_reduction(ff.score[rows], g, self.budget))
                   if ff.score is not None and g.any() else np.nan)
            if ff.score is not None:
                from .events import fresh_onsets

                on = fresh_onsets(g, segment)
                rec = onset_recall(ff.alarms[rows], on, segment, HORIZON) if on.any() else np.nan
            else:
                rec = np.nan
            out.append((rate, red, rec))
        return np.array(out, dtype=np.float64)  # (2 runs, 3 figures)

    def delta_table(self, n_boot: int = N_BOOT, seed: int = SEED) -> pd.DataFrame:
        """Failure rate, reduction at the budget and onset recall 2 s ahead of A and B, and
        B − A with a 95 % bootstrap interval resampling drives (columns :data:`DELTA_COLUMNS`).
        Alarms keep each run's own threshold (its top-b cut on all common frames)."""
        codes = self.fa.seg.code
        est = self._figures(np.arange(self.n), codes)
        lo, hi = cluster_bootstrap(lambda rows, seg: (lambda f: f[1] - f[0])(self._figures(rows, seg)),
                                   codes, n_boot=n_boot, seed=seed)
        names = ["failure rate", f"failures removed at {self.budget:.0%} handover",
                 "fresh onsets warned 2 s ahead"]
        return pd.DataFrame({"figure": names, "a": est[0], "b": est[1], "delta": est[1] - est[0],
                             "delta_lo": lo, "delta_hi": hi}, columns=list(DELTA_COLUMNS))

    def curves(self, budgets) -> dict[str, np.ndarray]:
        """Failure reduction over ``budgets`` of each run's learned head and MC dropout on the
        common frames: ``{"a learned": …, "b learned": …, "a mc_dropout": …, …}``."""
        b = np.asarray(budgets, float)
        out = {}
        for name, ff in (("a", self.fa), ("b", self.fb)):
            if ff.score is not None and ff.g.any():
                out[f"{name} learned"] = failure_reduction(ff.score, ff.g, b)
            if "mc_score" in ff.frames.columns and ff.g.any():
                out[f"{name} mc_dropout"] = failure_reduction(ff.frames["mc_score"], ff.g, b)
        return out
