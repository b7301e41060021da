"""The paper's equations (Hecker, Dai, Van Gool, IV 2018), MAE and the peers' warning metrics.

Numpy in, numpy out, vectorised: nothing here loops over frames. The exact definitions are in
docs/design.md ("Definitions"); the brute-force references are in ``tests/core/test_metrics.py``.

Ranking a score (one sort) is the only O(N log N) step. :class:`Ranking` keeps that sort so that
any number of flag arrays (one per failure threshold, one per horizon) can be scored against it
in O(N) each — what the app needs on a slider move.
"""
from __future__ import annotations

import threading
from collections.abc import Mapping
from functools import cached_property

import numpy as np

from . import buffers
from .constants import HORIZON
from .errors import DrivefailError

__all__ = [
    "failure_flags", "horizon_flags", "failure_reduction", "regular_interval_reduction",
    "safety_gain", "mae", "warning_metrics", "Ranking", "reduction_curves",
]


# --- input checks -------------------------------------------------------------------------------

def _vector(x, name: str, *, finite: bool = True) -> np.ndarray:
    a = np.asarray(x)
    if a.ndim == 0:
        a = a.reshape(1)
    if a.ndim != 1:
        raise DrivefailError(f"{name}: expected a 1-d array, got shape {a.shape}")
    if a.dtype.kind not in "biuf":
        try:
            a = a.astype(np.float64)
        except (TypeError, ValueError):
            raise DrivefailError(f"{name}: expected numbers, got dtype {a.dtype}") from None
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a) if finite else np.isnan(a)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            what = "finite numbers" if finite else "numbers (no NaN)"
            raise DrivefailError(f"{name}: expected {what}, got {a[i]} at index {i} "
                                 f"({int(bad.sum())} such values)")
    return a


def _same_length(**arrays: np.ndarray) -> int:
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise DrivefailError(f"arrays differ in length: {lengths}")
    return next(iter(lengths.values()))


def _flags(x, name: str = "flags") -> np.ndarray:
    a = _vector(x, name)
    if a.dtype != bool:
        if not np.isin(a, (0, 1)).all():
            raise DrivefailError(f"{name}: expected booleans (0/1)")
        a = a.astype(bool)
    return a


def _budgets(budgets) -> tuple[np.ndarray, bool]:
    scalar = np.ndim(budgets) == 0
    b = _vector(budgets, "budgets").astype(np.float64)
    if ((b < 0) | (b > 1)).any():
        raise DrivefailError(f"budgets: expected fractions in [0, 1], got {b[(b < 0) | (b > 1)][0]}")
    return b, scalar


def _out(values: np.ndarray, scalar: bool):
    return float(values[0]) if scalar else values


# --- Eq. 1 and Eq. 2 ----------------------------------------------------------------------------

def failure_flags(steer_true, steer_pred, speed_true, speed_pred, t_a: float, t_s: float) -> np.ndarray:
    """Per-frame failures g_t = (|A - Â| ≥ T_a) or (|S - Ŝ| ≥ T_s); degrees and km/h.

    ≥ as in the paper (sgn(0) = 1). NaN or inf anywhere is an error, never a silent Safe.
    """
    for name, v in (("t_a", t_a), ("t_s", t_s)):
        if not np.isfinite(v) or v < 0:
            raise DrivefailError(f"{name}: expected a finite threshold ≥ 0, got {v}")
    cols = {"steer_deg": steer_true, "steer_pred_deg": steer_pred,
            "speed_kmh": speed_true, "speed_pred_kmh": speed_pred}
    arrays = {k: np.asarray(v) for k, v in cols.items()}
    if any(a.ndim != 1 or a.dtype.kind not in "iuf" for a in arrays.values()):
        arrays = {k: _vector(v, k).astype(np.float64) for k, v in cols.items()}
    _same_length(**arrays)
    a, ap, s, sp = arrays.values()
    d_steer, d_speed = np.abs(a - ap), np.abs(s - sp)
    # A NaN or inf in any input makes its difference non-finite: one check per pair.
    if not (np.isfinite(d_steer).all() and np.isfinite(d_speed).all()):
        for k, v in cols.items():
            _vector(v, k)  # raises, naming the column and index
    return (d_steer >= t_a) | (d_speed >= t_s)


def _segment_ends(segment, n: int) -> np.ndarray:
    """For each frame, the index of the last frame of its segment (a run of equal ids)."""
    seg = np.asarray(segment)
    if seg.ndim != 1 or len(seg) != n:
        raise DrivefailError(f"segment: expected {n} ids (one per frame), got shape {seg.shape}")
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    ends = np.append(np.flatnonzero(seg[1:] != seg[:-1]), n - 1)
    return np.repeat(ends, np.diff(ends, prepend=-1))


def horizon_flags(flags, m: int = HORIZON, segment=None) -> np.ndarray:
    """g_[t,t+m] = g_t or … or g_{t+m}, the window cut at the end of its segment.

    ``segment``: one id per frame (drive or chapter); each run of equal ids is its own segment,
    so a window never reaches into the next drive. O(N): distance to the next failure.
    """
    g = _flags(flags)
    if int(m) != m or m < 0:
        raise DrivefailError(f"m: expected a whole number of samples ≥ 0, got {m}")
    n = len(g)
    idx = np.arange(n, dtype=np.int32 if n < 2**31 - 2 - m else np.int64)
    next_fail = np.where(g, idx, idx.dtype.type(n))
    next_fail = np.minimum.accumulate(next_fail[::-1])[::-1]
    limit = idx + idx.dtype.type(m)
    # "no failure ahead" is encoded as n: the window must stop at the last frame to miss it
    ends = _segment_ends(segment, n) if segment is not None else n - 1
    np.minimum(limit, ends, out=limit, casting="unsafe")
    return next_fail <= limit


# --- handover: failure reduction ----------------------------------------------------------------

FEW_BUDGETS = 2  # reductions at this many budgets or fewer count positives instead of sorting
# points read off a score not sorted yet by a partition each before it is sorted: a partition
# costs about a quarter of a sort (10M float32: 32 against 136 ms), so renting until the rent
# would reach the price (ski rental) — a threshold move onto a head waits on no sort, a slider
# that keeps asking sorts at its fourth point
PARTITIONS_BEFORE_SORT = 3
KEPT_POSITIVES = 2  # label arrays a Ranking keeps its positives' scores for (failures, onsets)
MAX_CUTS = 127  # distinct cut scores a uint8 cut code tells apart (2·127 + 1 = 255)
CUT_BLOCK = 1 << 16  # frames per block of Ranking.keep_cuts (its temporaries stay in the cache)


_ROWS: list = []  # [(labels, rows)], newest first: positive_rows' last few read-only arrays
_FINDING: dict = {}  # id(labels) → (labels, lock): the rows one thread is finding
_ROWS_LOCK = threading.Lock()
KEPT_ROWS = 8  # a threshold's failures and onsets, of two runs (the compare page), and more


def _ranks(b: np.ndarray, n: int) -> np.ndarray:
    """0-based rank from the top of the ⌈b·n⌉-th highest score, per budget b."""
    return np.clip(np.ceil(b * n).astype(np.int64) - 1, 0, max(n - 1, 0))


def positive_rows(labels: np.ndarray) -> np.ndarray:
    """``np.flatnonzero(labels)``, kept for the last :data:`KEPT_ROWS` read-only bool arrays
    (a writable one may change: its rows are found each time). Every method's Ranking scored
    against a threshold's failures takes its positives by these rows — at 10M frames a take of
    ~1M rows costs 3 ms where a boolean mask over all frames costs 30 (each ranking's) — and
    the failures' onsets, episodes and ``FailureFrames`` start from them: one pass over the
    frames for them all."""
    if labels.flags.writeable:
        return np.flatnonzero(labels)
    with _ROWS_LOCK:
        rows = _kept_rows(labels)
        if rows is not None:
            return rows
        finding = _FINDING.get(id(labels))
        if finding is None or finding[0] is not labels:
            finding = _FINDING[id(labels)] = (labels, threading.Lock())
    with finding[1]:  # one thread finds them; the others wait for them rather than redo it
        with _ROWS_LOCK:
            rows = _kept_rows(labels)
        if rows is None:
            rows = np.flatnonzero(labels)  # outside the lock: another array's rows meanwhile
            rows.flags.writeable = False
            with _ROWS_LOCK:
                _ROWS[:] = [(labels, rows)] + _ROWS[:KEPT_ROWS - 1]
        with _ROWS_LOCK:
            if _FINDING.get(id(labels), (None,))[0] is labels:
                del _FINDING[id(labels)]
        return rows


def _kept_rows(labels) -> np.ndarray | None:
    for kept, rows in _ROWS:
        if kept is labels:
            return rows
    return None


class Ranking:
    """One score, sorted once, for scoring any labels against it.

    Everything is read off two sorted arrays — all scores, and the scores of the positive
    frames — with binary searches, so a new set of labels (another threshold, another horizon)
    costs one gather and a sort of its positives only, never a sort of N with an index payload.
    """

    def __init__(self, scores, name: str = "scores", order: np.ndarray | None = None,
                 sorted_scores: np.ndarray | None = None):
        s = _vector(scores, name, finite=False)
        if s.dtype == bool:
            s = s.astype(np.uint8)
        self.name = name
        self.scores = s
        self.n = len(s)
        self._points = 0  # points read off it before it was sorted (PARTITIONS_BEFORE_SORT)
        # one thread at a time counts a labels' positives (the page's tables and the curves'
        # threads ask for the same ones): the others wait for them rather than redo them
        self._counting = threading.Lock()
        # … and one sorts the scores: two threads asking at once (a page's table and a curves'
        # thread, on a head not sorted yet) sorted them twice, a core each
        self._sorting = threading.Lock()
        if order is not None:
            self.__dict__["order"] = np.asarray(order, dtype=np.int64)
        if sorted_scores is not None:  # the same scores in ascending order (kept from a sort)
            if np.shape(sorted_scores) != (self.n,):
                raise DrivefailError(f"{name}: expected {self.n} sorted scores, got "
                                     f"{np.shape(sorted_scores)}")
            self.__dict__["sorted"] = sorted_scores

    @cached_property
    def order(self) -> np.ndarray:
        """The frames in ascending score order (an argsort, on first use)."""
        return np.argsort(self.scores)

    @cached_property
    def sorted(self) -> np.ndarray:
        """The scores in ascending order (sorted on first use)."""
        return self._sort()

    def _sort(self) -> np.ndarray:
        if "order" in self.__dict__:
            return self.scores[self.order]
        out = buffers.empty(self.n, self.scores.dtype)  # np.sort's work, in touched memory
        np.copyto(out, self.scores)
        out.sort()
        return out

    def prepare(self, labels=None, *, scores: bool = True) -> "Ranking":
        """Sort now what a curve will read: the scores (unless ``scores=False``: another thread
        may be sorting them), and the positives of ``labels`` when they are read-only (kept
        for the next curve). Not through ``cached_property``, whose lock (Python ≤ 3.11) is
        shared by every Ranking: several can sort in threads at once."""
        if scores and "sorted" not in self.__dict__:
            with self._sorting:
                if "sorted" not in self.__dict__:
                    self.__dict__["sorted"] = self._sort()
        if isinstance(labels, np.ndarray) and not labels.flags.writeable:
            kept = self.__dict__.get("_cuts")
            if kept is not None:  # the curves' counts come from the cut codes: no sort
                self._cut_tail(labels, *kept)
            else:
                self._positives(labels, "labels")
        return self

    def keep_cuts(self, budgets) -> "Ranking":
        """Code every frame by where its score falls among the cuts of ``budgets`` (the scores
        at their ranks): 2 · (cuts below it) + (1 if it equals one), a byte per frame. Any later
        labels' counts at those cuts are then one bincount of their rows' codes instead of a
        sort of their scores — what every method whose scores do not change with the threshold
        costs a new threshold's curves (at 10M frames and ~2M failing frames ~10 against
        ~20 ms each, and no sort on the sort threads). Once per ranking — a later call keeps
        the first cuts — a binary search per frame (~0.4 s at 10M), N bytes; more than
        :data:`MAX_CUTS` distinct cuts keep nothing."""
        b, _ = _budgets(budgets)
        if self.n == 0 or "_cuts" in self.__dict__:  # one set of cuts per ranking
            return self
        cuts = np.unique(self.sorted[self.n - 1 - _ranks(b, self.n)])
        if len(cuts) > MAX_CUTS:
            return self
        codes = np.empty(self.n, np.uint8)
        for lo in range(0, self.n, CUT_BLOCK):
            s = self.scores[lo:lo + CUT_BLOCK]
            below = np.searchsorted(cuts, s, side="left")
            on = cuts[np.minimum(below, len(cuts) - 1)] == s
            np.add(2 * below, on, out=codes[lo:lo + CUT_BLOCK], casting="unsafe")
        self._cuts = (cuts, codes)
        return self

    def _cut_counts(self, labels, rank: np.ndarray) -> tuple[int, np.ndarray, np.ndarray] | None:
        """(positives, positives scored ≥ v, > v) at the scores v of ``rank`` from the cut codes
        (:meth:`keep_cuts`), when every v is a kept cut; else None. The counts per cut are kept
        for the last read-only ``labels`` arrays, like the positives' scores."""
        kept = self.__dict__.get("_cuts")
        if kept is None:
            return None
        cuts, codes = kept
        v = self.sorted[self.n - 1 - rank]
        j = np.searchsorted(cuts, v)
        if (j >= len(cuts)).any() or (cuts[np.minimum(j, len(cuts) - 1)] != v).any():
            return None
        above = self._cut_tail(labels, cuts, codes)
        return int(above[0]), above[2 * j + 1], above[2 * j + 2]

    def _cut_tail(self, labels, cuts: np.ndarray, codes: np.ndarray) -> np.ndarray:
        """``above[c]`` = positives of ``labels`` whose code is ≥ c (c = 0 … 2·len(cuts) + 2)."""
        with self._counting:
            for kept_labels, above in self.__dict__.get("_last_tails", ()):
                if kept_labels is labels:
                    return above
            g = self._check_labels(labels, "flags")
            rows = positive_rows(g) if g is labels else np.flatnonzero(g)
            counts = np.bincount(codes[rows], minlength=2 * len(cuts) + 2)
            above = np.r_[np.cumsum(counts[::-1])[::-1], 0]
            if isinstance(labels, np.ndarray) and not labels.flags.writeable:
                kept = [k for k in self.__dict__.get("_last_tails", ()) if k[0] is not labels]
                self._last_tails = ([(labels, above)] + kept)[:KEPT_POSITIVES]
            return above

    def value_at(self, i: int) -> float:
        """``sorted[i]``, the i-th lowest score, without a sort when none was needed yet."""
        return self._at_rank(np.array([int(i)]))[0]

    def _at_rank(self, idx: np.ndarray) -> np.ndarray:
        """``sorted[idx]`` without sorting when it is not there yet: a partition per index for
        the first :data:`PARTITIONS_BEFORE_SORT` points; asked more (a slider moving), the
        scores are sorted for every later point."""
        self._points += 1
        if ("sorted" in self.__dict__ or len(idx) > FEW_BUDGETS
                or self._points > PARTITIONS_BEFORE_SORT):
            return self.prepare().sorted[idx]
        return np.array([np.partition(self.scores, int(i))[int(i)] for i in idx],
                        dtype=self.scores.dtype)

    def _check_labels(self, labels, name: str) -> np.ndarray:
        g = _flags(labels, name)
        if len(g) != self.n:
            raise DrivefailError(f"{name}: expected {self.n} values (one per {self.name}), got {len(g)}")
        return g

    def _positives(self, labels, name: str) -> np.ndarray:
        """Sorted scores of the positive frames (kept for the last read-only ``labels`` arrays,
        like :meth:`_positive_scores`)."""
        with self._counting:
            kept = self._kept_positives(labels)
            if kept is not None and kept[1]:
                return kept[0]
            pos = self._gather(labels, name)  # a copy already: sorted in place
            pos.sort()
            self._keep_positives(labels, pos, True)
            return pos

    def _positive_scores(self, flags) -> tuple[np.ndarray, bool]:
        """Scores of the positive frames and whether they are sorted, kept for the last
        read-only ``flags`` arrays (a cached threshold's flags, asked again at every budget
        move: no gather over N; sorted when a curve sorted them already)."""
        kept = self._kept_positives(flags)
        if kept is not None:
            return kept
        pos = self._gather(flags, "flags")
        self._keep_positives(flags, pos, False)
        return pos, False

    def _gather(self, labels, name: str) -> np.ndarray:
        """The scores of the positive frames, in frame order."""
        g = self._check_labels(labels, name)
        if g is labels and not g.flags.writeable:  # the rows every ranking shares
            return self.scores[positive_rows(g)]
        return self.scores[g]

    def _kept_positives(self, labels) -> tuple[np.ndarray, bool] | None:
        for kept_labels, pos, is_sorted in self.__dict__.get("_last_positives", ()):
            if kept_labels is labels:
                return pos, is_sorted
        return None

    def _keep_positives(self, flags, pos: np.ndarray, is_sorted: bool) -> None:
        if isinstance(flags, np.ndarray) and not flags.flags.writeable:  # cannot change later
            # a threshold's failures and its fresh onsets: the budget page reads both at every
            # budget move, and keeping one would sort the other's positives again each time
            kept = [k for k in self.__dict__.get("_last_positives", ()) if k[0] is not flags]
            self._last_positives = ([(flags, pos, is_sorted)] + kept)[:KEPT_POSITIVES]

    def _count_ge(self, v) -> np.ndarray:
        return self.n - np.searchsorted(self.sorted, v, side="left")

    def reduction(self, flags, budgets):
        """Fraction of failures in the top b·N frames, expectation over random tie order.

        docs/design.md's interpolation through the tie-group points (c_j, f_j), evaluated only in
        the tie group that holds rank b·N: the group of the ⌈b·N⌉-th highest score.
        """
        b, scalar = _budgets(budgets)
        k = b * self.n
        rank = _ranks(b, self.n)
        cut = self._cut_counts(flags, rank)
        if cut is not None:  # the positives' counts at kept cuts (keep_cuts): no sort, no gather
            total, f_hi, f_lo = cut
            if total == 0:
                return _out(np.full(len(b), np.nan), scalar)
            v = self.sorted[self.n - 1 - rank]
            c_hi = self._count_ge(v)
            c_lo = self.n - np.searchsorted(self.sorted, v, side="right")
            f = f_lo + (k - c_lo) / (c_hi - c_lo) * (f_hi - f_lo)
            return _out(f / total, scalar)
        if len(b) > FEW_BUDGETS:
            pos, pos_sorted = self._positives(flags, "flags"), True
        else:  # a point or two (a slider move): count the positives, no sort of them
            pos, pos_sorted = self._positive_scores(flags)
        total = len(pos)
        if total == 0:
            return _out(np.full(len(b), np.nan), scalar)
        if len(b) > FEW_BUDGETS:
            v = self.sorted[self.n - 1 - rank]
            c_hi = self._count_ge(v)  # frames scored ≥ v: the group's end c_j
            c_lo = self.n - np.searchsorted(self.sorted, v, side="right")  # > v: c_{j-1}
            f_hi = total - np.searchsorted(pos, v, side="left")
            f_lo = total - np.searchsorted(pos, v, side="right")
        else:  # a pass over the positives per budget; over all frames only when not sorted yet
            v = self._at_rank(self.n - 1 - rank)
            if "sorted" in self.__dict__:  # the counts by binary search (the same numbers)
                c_hi = self._count_ge(v)
                c_lo = self.n - np.searchsorted(self.sorted, v, side="right")
            else:
                c_hi = np.array([np.count_nonzero(self.scores >= x) for x in v])
                c_lo = np.array([np.count_nonzero(self.scores > x) for x in v])
            if pos_sorted:  # by a curve of the same flags
                f_hi = total - np.searchsorted(pos, v, side="left")
                f_lo = total - np.searchsorted(pos, v, side="right")
            else:
                f_hi = np.array([np.count_nonzero(pos >= x) for x in v])
                f_lo = np.array([np.count_nonzero(pos > x) for x in v])
        f = f_lo + (k - c_lo) / (c_hi - c_lo) * (f_hi - f_lo)
        return _out(f / total, scalar)

    def auroc(self, labels) -> float:
        """P(score of a positive > score of a negative) + ½ P(tie) — the rank (Mann–Whitney) AUC."""
        return self.rank_metrics(labels)[0]

    def average_precision(self, labels) -> float:
        """AP = Σ (R_j − R_{j−1}) P_j over distinct thresholds (scikit-learn's definition)."""
        return self.rank_metrics(labels)[1]

    def rank_metrics(self, labels) -> tuple[float, float]:
        """(AUROC, average precision) of the score against ``labels``, from one pass.

        Both only need, for each distinct score of a positive, how many frames and how many
        positives score below it and tie with it: two binary searches per distinct value.
        """
        pos = self._positives(labels, "labels")
        n_pos, n_neg = len(pos), self.n - len(pos)
        if n_pos == 0:
            return float("nan"), float("nan")
        starts = np.flatnonzero(np.concatenate(([True], pos[1:] != pos[:-1])))
        values = pos[starts]  # distinct scores of positives, ascending
        count = np.diff(np.append(starts, n_pos))  # positives at each value
        below = np.searchsorted(self.sorted, values, side="left")  # frames scored < value
        tied = np.searchsorted(self.sorted, values, side="right") - below
        if n_neg:
            # each positive beats the negatives below it and half-ties the ones level with it;
            # `starts` positives are below each value
            beaten = count * ((below - starts) + 0.5 * (tied - count))
            auroc = float(beaten.sum() / (n_pos * n_neg))
        else:
            auroc = float("nan")
        # thresholds at the positives' distinct scores (others add no recall): precision there
        # = positives ≥ value / frames ≥ value
        precision = (n_pos - starts) / (self.n - below)
        ap = float((count * precision).sum() / n_pos)
        return auroc, ap


def failure_reduction(scores, flags, budgets):
    """For each budget b in [0, 1]: the fraction of all failures (per-frame ``flags``) that fall
    in the b·N frames with the highest ``scores``, handed to the human.

    Ties and fractional b·N take the expectation over random tie order (interpolation through
    the tie-group points (0, 0), (c_1, f_1), …, (N, F)). With no failures the result is NaN.
    A scalar budget gives a float, an array of budgets an array. ``scores`` may be a
    :class:`Ranking` already.
    """
    return (scores if isinstance(scores, Ranking) else Ranking(scores)).reduction(flags, budgets)


def reduction_curves(scores: Mapping, flags, budgets) -> dict:
    """Reduction curves of several scores for the same ``flags``, each score sorted once.

    ``scores`` maps a name to an array or to a :class:`Ranking` (kept by the caller, e.g. the
    app's per-run cache, so that a new threshold costs no sort at all).
    """
    g = _flags(flags)
    out = {}
    for name, s in scores.items():
        ranking = s if isinstance(s, Ranking) else Ranking(s, name=str(name))
        out[name] = ranking.reduction(g, budgets)
    return out


HANDOVER_METHODS = ("learned", "mc_dropout", "regular_interval", "random", "oracle")


def handover_table(flags, budgets, scores: Mapping | None = None) -> dict[str, np.ndarray]:
    """Failures removed at each budget by every handover method, for the same ``flags``.

    ``scores`` maps a method name (``"learned"``, ``"mc_dropout"``, or any other score) to an
    array or a :class:`Ranking`; methods without a score are left out. Regular-interval and
    random handover remove the budget itself in expectation; the oracle hands over the failures
    first: min(b·N, F) / F. With no failures every entry is NaN. The one place the handover
    table is built: ``metrics.json`` and the app both read it from here.
    """
    g = _flags(flags)
    b, _ = _budgets(budgets)
    total, n = int(np.count_nonzero(g)), len(g)
    out = {name: (s if isinstance(s, Ranking) else Ranking(s, name=str(name))).reduction(g, b)
           for name, s in (scores or {}).items()}
    nan = np.full(len(b), np.nan)
    out["regular_interval"] = b.copy() if total else nan
    out["random"] = b.copy() if total else nan.copy()
    out["oracle"] = np.minimum(b * n, total) / total if total else nan.copy()
    order = [m for m in HANDOVER_METHODS if m in out] + [m for m in out if m not in HANDOVER_METHODS]
    return {m: out[m] for m in order}


def regular_interval_reduction(flags, budgets, period: int | None = None, phase: int = 0):
    """Handover at regular intervals, blind to the scene.

    ``period=None``: the expectation over all phases, which is the budget itself (NaN without
    failures). With ``period`` P (frames): the realised schedule in which the first ⌊b·P⌉ frames
    of every period are manual, periods starting at frame ``phase``.
    """
    g = _flags(flags)
    b, scalar = _budgets(budgets)
    fail_at = np.flatnonzero(g)
    if len(fail_at) == 0:
        return _out(np.full(len(b), np.nan), scalar)
    if period is None:
        return _out(b.copy(), scalar)
    if int(period) != period or period < 1:
        raise DrivefailError(f"period: expected a whole number of frames ≥ 1, got {period}")
    period = int(period)
    manual = np.floor(b * period + 0.5)  # ⌊b·P⌉, halves up
    pos_in_period = np.sort((fail_at - int(phase)) % period)
    removed = np.searchsorted(pos_in_period, manual, side="left")
    return _out(removed / len(fail_at), scalar)


def safety_gain(r_model, r_base):
    """Gain in safety over a baseline: (1 − r_base) / (1 − r_model) − 1 (the paper's Table 2).

    The ratio of failures left: 60 % left by the baseline vs 13.3 % by the model is +349 %.
    The model leaving no failures gives inf (NaN if neither leaves any).
    """
    scalar = np.ndim(r_model) == 0 and np.ndim(r_base) == 0
    rm = np.asarray(r_model, dtype=np.float64)
    rb = np.asarray(r_base, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = (1.0 - rb) / (1.0 - rm) - 1.0
    return float(gain) if scalar else gain


# --- driving accuracy and warning metrics ---------------------------------------------------------

def mae(true, pred) -> float:
    """Mean absolute error; NaN/inf inputs are an error (NaN for no values)."""
    t = _vector(true, "true").astype(np.float64, copy=False)
    p = _vector(pred, "pred").astype(np.float64, copy=False)
    _same_length(true=t, pred=p)
    return float(np.abs(t - p).mean()) if len(t) else float("nan")


def warning_metrics(scores, labels, threshold: float = 0.5, *, ranking: Ranking | None = None) -> dict:
    """A warning score against horizon labels, as the misbehaviour-prediction literature reads it.

    ``precision``, ``recall``, ``f1`` of the decision ``score ≥ threshold``; ``auroc`` (rank
    AUC, ties counted half) and ``auprc`` (average precision) over all thresholds. Undefined
    values (no positives, no predicted positives) are NaN. Pass ``ranking`` (a :class:`Ranking`
    of ``scores``) to skip the sort.
    """
    s = _vector(scores, "scores", finite=False)
    g = _flags(labels, "labels")
    _same_length(scores=s, labels=g)
    rank = ranking if ranking is not None else Ranking(s)
    warn = s >= threshold
    tp = int(np.count_nonzero(warn & g))
    n_warn = int(np.count_nonzero(warn))
    n_pos = int(np.count_nonzero(g))
    nan = float("nan")
    auroc, auprc = rank.rank_metrics(g)
    return {
        "precision": tp / n_warn if n_warn else nan,
        "recall": tp / n_pos if n_pos else nan,
        "f1": 2 * tp / (n_warn + n_pos) if (n_warn + n_pos) else nan,
        "auroc": auroc,
        "auprc": auprc,
    }
