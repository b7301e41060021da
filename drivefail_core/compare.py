"""Two runs over the same drives (two driving models, presets or seeds): which failures the
second fixed, which are new, which it kept — and the change of every headline figure with a 95 %
bootstrap interval over drives.

The runs are aligned on (drive id, frame): only frames both evaluated count. At one threshold,
a frame is **fixed** when it fails in A and not in B, **new** when the reverse, **kept** when it
fails in both. An A episode is fixed when none of its frames fails in B; a B episode is new when
none of its frames fails in A. Definitions: ``docs/evaluation.md`` ("Comparing two runs").

Fleet scale: the alignment reads two columns of each run and matches integer keys; the rest
reads only the columns a figure needs, at the common rows, once per pair of runs
(:class:`AlignedRuns`); the intervals are sums over drives, weighted per resample.
"""
from __future__ import annotations

import copy
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd

from .bootstrap import N_BOOT, SEED, ClusterResamples
from .constants import ALARM_BUDGET, HORIZON, Threshold
from .errors import BadDataError, DisjointRunsError
from .events import Segments
from .failures import FailureFrames, head_column
from .metrics import Ranking

__all__ = ["align_runs", "AlignedRuns", "RunComparison", "FIXED", "NEW", "KEPT", "NONE",
           "DELTA_COLUMNS"]

NONE, FIXED, NEW, KEPT = 0, 1, 2, 3
SIGNALS = ("steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh")
FRAME_BITS = 32  # a key is drive code << 32 | frame number


def _drives_and_frames(run) -> tuple[pd.Categorical, np.ndarray]:
    t = run.read_columns(["drive_id", "frame"], dictionary=True)
    drive = pd.Categorical(t.column("drive_id").to_pandas())
    frame = t.column("frame").to_numpy().astype(np.int64, copy=False)
    if len(frame) and (frame.min() < 0 or frame.max() >= 1 << FRAME_BITS):
        raise BadDataError(f"{run.frames_path}: column frame: expected numbers 0 … 2^32 − 1, got "
                           f"{int(frame.min())} … {int(frame.max())}", path=run.frames_path,
                           column="frame")
    return drive, frame


def _sorted_keys(run, key: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The keys in ascending order and the order that sorts them (None: already sorted, as a
    run written in drive and frame order is); BadDataError for a (drive, frame) seen twice."""
    order = None if np.all(key[1:] > key[:-1]) else np.argsort(key, kind="stable")
    s = key if order is None else key[order]
    twice = np.flatnonzero(s[1:] == s[:-1])
    if len(twice):
        row = int(twice[0] + 1 if order is None else order[twice[0] + 1])
        raise BadDataError(f"{run.frames_path}: row {row}: a (drive_id, frame) seen before; a "
                           "comparison needs each frame once", path=run.frames_path, row=row)
    return s, order


class AlignedRuns:
    """The (drive, frame) pairs runs ``a`` and ``b`` both evaluated, in (drive id, frame)
    order: ``rows_a`` / ``rows_b`` their rows in each run, ``drive_ids`` and ``code`` the drive
    of each, ``segments`` (an :class:`~.events.Segments`). Columns are read on first use
    (:meth:`column`), at those rows, and kept; so are the errors and rankings. One per pair of
    runs: every threshold and budget reuses it. DisjointRunsError when they share no frame."""

    def __init__(self, a, b):
        self.a, self.b = a, b
        (da, fa), (db, fb) = _drives_and_frames(a), _drives_and_frames(b)
        ids = sorted(set(map(str, da.categories)) | set(map(str, db.categories)))
        index = pd.Index(ids)

        def keys(drive: pd.Categorical, frame: np.ndarray) -> np.ndarray:
            code = index.get_indexer(drive.categories.astype(str))[drive.codes].astype(np.int64)
            return (code << FRAME_BITS) | frame
        sa, oa = _sorted_keys(a, keys(da, fa))
        sb, ob = _sorted_keys(b, keys(db, fb))
        at = np.minimum(np.searchsorted(sb, sa), max(len(sb) - 1, 0))
        hit = np.flatnonzero(sb[at] == sa) if len(sb) else np.zeros(0, dtype=np.int64)
        if not len(hit):
            raise DisjointRunsError(f"runs {a.run_id!r} and {b.run_id!r} share no (drive, frame): "
                                    "a comparison needs two evaluations of the same drives")
        self.rows_a = hit if oa is None else oa[hit]
        self.rows_b = at[hit] if ob is None else ob[at[hit]]
        key = sa[hit]
        used, self.code = np.unique(key >> FRAME_BITS, return_inverse=True)
        self.drive_ids = [ids[int(c)] for c in used]
        self.frame = key & ((1 << FRAME_BITS) - 1)
        self.n = len(key)
        self.segments = Segments(self.code, self.n)
        self.drive_frame = pd.DataFrame({"drive_id": pd.Categorical.from_codes(
            self.code, categories=self.drive_ids)})
        self._kept: dict = {}

    def _keep(self, key, make):
        if key not in self._kept:
            self._kept[key] = make()
        return self._kept[key]

    def run(self, which: str):
        return {"a": self.a, "b": self.b}[which]

    def whole(self, which: str) -> bool:
        """Whether the common frames are all of run ``which``'s rows, in its order (then
        arrays computed on that run's own rows serve as they are)."""
        def make():  # a pass over the rows: once per pair of runs, not per threshold
            rows = self.rows_a if which == "a" else self.rows_b
            return bool(len(rows) == self.run(which).n_frames
                        and (not len(rows) or (rows[0] == 0 and rows[-1] == len(rows) - 1
                                               and np.all(rows[1:] > rows[:-1]))))
        return self._keep(("whole", which), make)

    def same_frames(self, which: str, codes: np.ndarray) -> bool:
        """Whether arrays over run ``which``'s own rows, whose drive codes (in its order) are
        ``codes``, are the common frames as they are: :meth:`whole` and the same drives. Kept
        for the last ``codes`` array (held, so it is that array, not one at its address)."""
        key = ("same frames", which)
        kept = self._kept.get(key)
        if kept is None or kept[0] is not codes:
            same = (self.whole(which) and len(codes) == self.n
                    and np.array_equal(codes, self.code))
            kept = self._kept[key] = (codes, same)
        return kept[1]

    def has(self, which: str, column: str | None) -> bool:
        return column is not None and column in self.run(which).schema.names

    def column(self, which: str, name: str) -> np.ndarray:
        """Run ``which``'s (``"a"`` / ``"b"``) column ``name`` at the common frames."""
        def make():
            run = self.run(which)
            rows = self.rows_a if which == "a" else self.rows_b
            v = run.read_columns([name]).column(0).to_numpy()
            identity = len(rows) == len(v) and np.array_equal(rows, np.arange(len(v)))
            return v if identity else v[rows]
        return self._keep(("column", which, name), make)

    def errors(self, which: str) -> tuple[np.ndarray, np.ndarray]:
        """|A − Â| and |S − Ŝ| of run ``which`` (its four signal columns read, then let go)."""
        def make():
            run = self.run(which)
            rows = self.rows_a if which == "a" else self.rows_b
            t = run.read_columns(list(SIGNALS))
            v = {c: t.column(c).to_numpy().astype(np.float64, copy=False) for c in SIGNALS}
            steer, speed = (np.abs(v["steer_deg"] - v["steer_pred_deg"]),
                            np.abs(v["speed_kmh"] - v["speed_pred_kmh"]))
            return steer[rows], speed[rows]
        return self._keep(("errors", which), make)

    def lend_ranking(self, which: str, column: str, ranking: Ranking) -> None:
        """Use ``ranking`` — of run ``which``'s ``column`` over its own rows, in their order —
        as that column's, when those rows are the common frames as they are (the app's, kept
        sorted and cut-coded for its other pages: a new threshold's curves then count instead
        of sorting). Else, or once the column has its own, nothing changes."""
        if self.whole(which) and ranking.n == self.n:
            self._kept.setdefault(("ranking", which, column), ranking)

    def ranking(self, which: str, column: str) -> Ranking:
        """Run ``which``'s score ``column`` at the common frames, sorted once for every budget."""
        return self._keep(("ranking", which, column), lambda: Ranking(
            self.column(which, column), name=f"{self.run(which).run_id}: {column}"))

    def drive_bounds(self) -> np.ndarray:
        """The first common row of each drive, then ``n`` (the rows are in drive order)."""
        return self._keep("drive bounds", lambda: np.searchsorted(
            self.code, np.arange(len(self.drive_ids) + 1)))

    def frames_per_drive(self) -> np.ndarray:
        return self._keep("frames per drive", lambda: np.bincount(
            self.code, minlength=len(self.drive_ids)).astype(np.float64))

    def resamples(self, n_boot: int = N_BOOT, seed: int = SEED) -> ClusterResamples:
        return self._keep(("resamples", n_boot, seed),
                          lambda: ClusterResamples(self.code, n_boot=n_boot, seed=seed))

    def gps_everywhere(self) -> bool:
        """Whether every common frame has a position (then no frame needs its GPS checked)."""
        def make():
            gps = self.positions()
            return gps is not None and bool(np.isfinite(gps[0]).all() and np.isfinite(gps[1]).all())
        return self._keep("gps everywhere", make)

    def positions(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(lat, lon) of the common frames from run A (None without GPS)."""
        if not (self.has("a", "lat") and self.has("a", "lon")):
            return None
        return self.column("a", "lat"), self.column("a", "lon")


def align_runs(a, b) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The frames of runs ``a`` and ``b`` (opened runs) that both evaluated, in the same
    (drive, frame) order, every column (small runs: :class:`AlignedRuns` reads only what it
    needs). DisjointRunsError when they share no frame."""
    al = AlignedRuns(a, b)
    return (a.frames.iloc[al.rows_a].reset_index(drop=True),
            b.frames.iloc[al.rows_b].reset_index(drop=True))


DELTA_COLUMNS = ("figure", "a", "b", "delta", "delta_lo", "delta_hi")


class RunComparison:
    """Runs ``a`` and ``b`` at one threshold and alarm budget, on their common frames
    (``aligned``: their :class:`AlignedRuns`, made when not given). ``failures``: the two
    runs' :class:`~.failures.FailureFrames` at this threshold and budget on those frames where
    the caller has them (the app's per-run caches; each must have the common frames' length
    and drive segments), else made here."""

    def __init__(self, a, b, threshold, budget: float = ALARM_BUDGET, *,
                 aligned: AlignedRuns | None = None,
                 failures: tuple[FailureFrames | None, FailureFrames | None] = (None, None)):
        self.a, self.b = a, b
        self.aligned = al = aligned if aligned is not None else AlignedRuns(a, b)
        self.threshold = Threshold._make(threshold)
        self.budget = float(budget)

        def made(which: str) -> FailureFrames:
            col = head_column(self.aligned.run(which).hazard_heads, self.threshold)
            col = col if al.has(which, col) else None
            return FailureFrames(al.drive_frame, self.threshold, col, budget,
                                 segments=al.segments, errors=al.errors(which),
                                 ranking=None if col is None else al.ranking(which, col))
        given = dict(zip("ab", failures))
        for which, ff in given.items():
            if ff is not None and (len(ff.g) != al.n or ff.threshold != self.threshold
                                   or abs(ff.budget - float(budget)) > 1e-9):
                raise BadDataError(f"failures of run {which.upper()}: expected {al.n} common frames "
                                   f"at {self.threshold} and budget {float(budget):g}, got "
                                   f"{len(ff.g)} at {ff.threshold} and {ff.budget:g}")
        self.fa, self.fb = (given[w] if given[w] is not None else made(w) for w in "ab")
        ga, gb = self.fa.g, self.fb.g
        # 1 where A fails, 2 where B does: 0 none, 1 fixed, 2 new, 3 kept — no select; a bool
        # array is bytes of 0 and 1, so read as int8 as it is (two passes, not five)
        self.category = np.left_shift(np.asarray(gb, dtype=bool).view(np.int8), 1)
        self.category |= np.asarray(ga, dtype=bool).view(np.int8)
        self._kept: dict = {}  # what depends on the threshold only (at_budget shares it)

    @property
    def n(self) -> int:
        return self.aligned.n

    def at_budget(self, budget: float, failures=(None, None)) -> "RunComparison":
        """The same failures with both runs' alarms at another budget (only those redone;
        ``failures``: either run's already at that budget, as in the constructor)."""
        out = copy.copy(self)
        out.budget = float(budget)
        out.fa, out.fb = (given if given is not None else ff.at_budget(budget)
                          for given, ff in zip(failures, (self.fa, self.fb)))
        return out

    def mapped_changes(self) -> np.ndarray:
        """Rows of the frames fixed, new or kept that have GPS in run A, in row order (kept: a
        budget move changes none of them)."""
        if "mapped" not in self._kept:
            rows = np.flatnonzero(self.category != 0)  # a bool mask: 10M ~6 ms, int8 ~25
            gps = self.aligned.positions()
            if gps is None:
                rows = rows[:0]
            elif not self.aligned.gps_everywhere():
                rows = rows[np.isfinite(gps[0][rows]) & np.isfinite(gps[1][rows])]
            self._kept["mapped"] = rows
        return self._kept["mapped"]

    def counts(self) -> dict:
        """Frames fixed / new / kept, and episodes fixed (of A's) and new (of B's)."""
        if "counts" in self._kept:  # the threshold's (a budget move keeps them)
            return dict(self._kept["counts"])

        def untouched(ff: FailureFrames, other: FailureFrames) -> tuple[int, int]:
            """Failing frames of ``ff`` that ``other`` fails too, and episodes of ``ff`` with
            none: read at ``ff``'s failing rows only (an episode is a stretch of them), no pass
            over all frames."""
            both = other.g[ff.failing_rows]
            if not len(both):
                return 0, 0
            first = np.cumsum(ff.stop - ff.start) - (ff.stop - ff.start)  # each episode's first
            return int(both.sum()), int((np.add.reduceat(both, first) == 0).sum())
        kept, fixed_ep = untouched(self.fa, self.fb)
        _, new_ep = untouched(self.fb, self.fa)
        na, nb = len(self.fa.failing_rows), len(self.fb.failing_rows)
        out = self._kept["counts"] = {
            "frames": self.n, "failing_a": na, "failing_b": nb, "fixed": na - kept,
            "new": nb - kept, "kept": kept, "episodes_a": len(self.fa.start),
            "episodes_b": len(self.fb.start), "episodes_fixed": fixed_ep, "episodes_new": new_ep}
        return dict(out)

    def _per_drive(self, ff: FailureFrames) -> dict:
        """Per drive: frames, failing frames, failing frames among the alarms, fresh onsets and
        onsets warned 2 s ahead (the sums every resample weighs)."""
        bounds = self.aligned.drive_bounds()

        def count(rows):  # rows ascending, drives contiguous: two binary searches per drive
            return np.diff(np.searchsorted(rows, bounds)).astype(np.float64)
        key = ("per drive", "a" if ff.g is self.fa.g else "b")
        if key not in self._kept:  # the threshold's part (a budget move keeps it)
            self._kept[key] = {"frames": self.aligned.frames_per_drive(),
                               "failing": count(ff.failing_rows), "onsets": count(ff.onset_rows)}
        out = dict(self._kept[key])
        if ff.score is not None:
            out["caught"] = count(ff.failing_rows[ff.alarms[ff.failing_rows]])
            out["warned"] = count(ff.onset_rows[ff.warned(HORIZON)])
        return out

    def _estimates(self, ff: FailureFrames) -> tuple[float, float, float]:
        """[failure rate, reduction at the budget, onset recall 2 s ahead] on all common frames."""
        g = ff.g
        failing = len(ff.failing_rows)  # counted once per threshold: no pass over the frames
        rate = failing / len(g) if len(g) else np.nan
        if ff.score is None or not failing:
            return rate, np.nan, np.nan
        red = float(ff.ranking.reduction(g, self.budget))
        rec = float(ff.warned(HORIZON).mean()) if len(ff.onset_rows) else np.nan
        return rate, red, rec

    def delta_table(self, n_boot: int = N_BOOT, seed: int = SEED) -> pd.DataFrame:
        """Failure rate, reduction at the budget and onset recall 2 s ahead of A and B, and
        B − A with a 95 % bootstrap interval resampling drives (columns :data:`DELTA_COLUMNS`).
        Each run's alarms are held fixed — its top-b cut on all common frames — so every
        figure of a resample is a ratio of sums over its drives: one product with the drives'
        resample weights, however many frames (docs/evaluation.md)."""
        boot = self.aligned.resamples(n_boot, seed)
        self._sorted()  # the reductions below read the sorted scores the curves read
        est = np.array([self._estimates(self.fa), self._estimates(self.fb)])
        samples = []
        for ff in (self.fa, self.fb):
            d = self._per_drive(ff)
            nan = np.full(boot.n_boot, np.nan)
            samples.append(np.stack([
                boot.sum_ratio_samples(d["failing"], d["frames"]),
                boot.sum_ratio_samples(d["caught"], d["failing"]) if "caught" in d else nan,
                boot.sum_ratio_samples(d["warned"], d["onsets"]) if "warned" in d else nan],
                axis=1))
        lo, hi = boot.interval(samples[1] - samples[0], est[1] - est[0])
        names = ["failure rate", f"failures removed at {self.budget:.0%} handover",
                 "fresh onsets warned 2 s ahead"]
        return pd.DataFrame({"figure": names, "a": est[0], "b": est[1], "delta": est[1] - est[0],
                             "delta_lo": lo, "delta_hi": hi}, columns=list(DELTA_COLUMNS))

    def curves(self, budgets) -> dict[str, np.ndarray]:
        """Failure reduction over ``budgets`` of each run's learned head and MC dropout on the
        common frames: ``{"a learned": …, "b learned": …, "a mc_dropout": …, …}``."""
        b = np.asarray(budgets, float)
        key = ("curves", tuple(b))
        if key not in self._kept:  # a budget move keeps them
            self._kept[key] = {k: r.reduction(g, b) for k, (r, g) in self._sorted().items()}
        return self._kept[key]

    def _sorted(self) -> dict[str, tuple[Ranking, np.ndarray]]:
        """The curves' scores with their failures, each sorted with its failing frames' scores
        (once per threshold: the delta table's reductions read them too)."""
        if "sorted" in self._kept:
            return self._kept["sorted"]
        scores = {}
        for name, ff in (("a", self.fa), ("b", self.fb)):
            if ff.score is not None and ff.g.any():
                scores[f"{name} learned"] = (ff.ranking, ff.g)
            if self.aligned.has(name, "mc_score") and ff.g.any():
                scores[f"{name} mc_dropout"] = (self.aligned.ranking(name, "mc_score"), ff.g)
        # a curve reads each score sorted: the sorts (NumPy's let go of Python's lock) two at
        # a time — at 10M frames a new head of each run is 2 × 100 ms
        with ThreadPoolExecutor(2) as pool:
            list(pool.map(lambda r: r[0].prepare(r[1]), scores.values()))
        self._kept["sorted"] = scores
        return scores
