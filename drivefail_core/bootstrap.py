"""95 % percentile bootstrap intervals that resample clusters — drives, or episodes — never frames.

Frames of a drive are not independent (failures come in bursts, scenes last minutes), so an
interval from resampling frames is far too narrow. A resample draws as many clusters as there are,
with replacement; a cluster drawn twice counts twice. Seeded: the same ``seed`` gives the same
resamples, so every statistic of a run is scored on the same drives.

:func:`cluster_bootstrap` takes any statistic (one call per resample). The fast paths score all
resamples at once from per-cluster sums: :class:`ClusterResamples` (ratios such as onset recall,
the regular-interval / random / oracle reductions) and :class:`RankBins` (the failure reduction
at a budget, which re-ranks every resample: its budget is b of *its* frames). Definitions in
``docs/evaluation.md``.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from .errors import DrivefailError
from .metrics import Ranking, _budgets

__all__ = [
    "N_BOOT", "SEED", "LEVEL", "cluster_codes", "resample_draws", "percentile_interval",
    "cluster_bootstrap", "ClusterResamples", "RankBins", "reduction_interval",
    "onset_recall_interval", "rank_metric_samples",
]

N_BOOT = 200      # resamples: enough for 2.5 / 97.5 % percentiles at the precision we print
SEED = 0
LEVEL = 0.95
# RankBins: up to EXACT_BINS tie groups every tie group is a bin and resampled reductions are
# exact; beyond, COARSE_BINS equal-count bins, each that holds a resample's cut split in
# FINE_BINS (a tie group is never split), and each budget's own cut group a bin.
EXACT_BINS = 2048
COARSE_BINS = 128
FINE_BINS = 16


def cluster_codes(clusters) -> tuple[np.ndarray, int]:
    """Cluster ids → codes 0 … C − 1 in order of first appearance, and C."""
    c = np.asarray(clusters)
    if c.ndim != 1:
        raise DrivefailError(f"clusters: expected one id per item, got shape {c.shape}")
    if len(c) == 0:
        return np.zeros(0, dtype=np.int64), 0
    if c.dtype.kind in "iu" and np.all(c[1:] >= c[:-1]):  # sorted codes (drives in row order)
        code = np.concatenate(([0], np.cumsum(c[1:] != c[:-1])))
        return code.astype(np.int64), int(code[-1]) + 1
    _, first, inverse = np.unique(c, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inverse.reshape(-1)], len(first)


def resample_draws(n_clusters: int, n_boot: int = N_BOOT, seed: int = SEED) -> np.ndarray:
    """(n_boot, n_clusters): the clusters each resample draws, with replacement."""
    if int(n_boot) != n_boot or n_boot < 1:
        raise DrivefailError(f"n_boot: expected a whole number ≥ 1, got {n_boot}")
    rng = np.random.default_rng(seed)
    return rng.integers(0, max(int(n_clusters), 1), size=(int(n_boot), int(n_clusters)))


def percentile_interval(samples, estimate=None, level: float = LEVEL):
    """(lo, hi): the (1 − level)/2 and (1 + level)/2 percentiles of the resampled values (NaN ones
    — a resample where the statistic is undefined — left out; NaN if all are).

    With ``estimate`` (the statistic on the whole sample), an interval that misses it is widened
    to reach it: when the bootstrap distribution lies to one side of the estimate, that side's
    bound is the estimate itself. A 2-d ``samples`` (resamples × statistics) gives arrays.
    """
    if not 0 < level < 1:
        raise DrivefailError(f"level: expected a coverage in (0, 1), got {level}")
    x = np.asarray(samples, dtype=np.float64)
    q = [50 * (1 - level), 50 * (1 + level)]
    if x.ndim == 2 and x.shape[1] > 1 and np.isnan(x).any():
        lo, hi = _nan_percentiles(x, q)
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: NaN, said above
            lo, hi = np.nanpercentile(x, q, axis=0)
    if estimate is not None:
        est = np.asarray(estimate, dtype=np.float64)
        ok = np.isfinite(est) & np.isfinite(lo)
        lo = np.where(ok, np.minimum(lo, est), lo)
        hi = np.where(ok, np.maximum(hi, est), hi)
    if np.ndim(lo) == 0:
        return float(lo), float(hi)
    return np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)


def _nan_percentiles(x: np.ndarray, q) -> list[np.ndarray]:
    """``np.nanpercentile(x, q, axis=0)`` of a 2-d ``x`` with NaNs, the same numbers: one sort
    of all columns (NaN last) instead of NumPy's column-by-column path (a cause table's 2,000
    drives: 0.4 s → a few ms)."""
    s = np.sort(x, axis=0)
    n = np.count_nonzero(~np.isnan(x), axis=0)
    out = []
    for p in q:
        pos = p / 100 * np.maximum(n - 1, 0)
        below = np.floor(pos).astype(np.int64)
        above = np.minimum(below + 1, np.maximum(n - 1, 0))
        a = np.take_along_axis(s, below[None], 0)[0]
        b = np.take_along_axis(s, above[None], 0)[0]
        t, d = pos - below, b - a
        v = np.where(t >= 0.5, b - d * (1 - t), a + d * t)  # NumPy's own linear interpolation
        out.append(np.where(n > 0, v, np.nan))
    return out


def cluster_bootstrap(stat_fn, clusters, n_boot: int = N_BOOT, seed: int = SEED,
                      level: float = LEVEL):
    """Percentile interval of any statistic, resampling clusters.

    ``clusters``: one cluster id per item (frame, onset …). Each resample draws C clusters with
    replacement and calls ``stat_fn(rows, segment)``: ``rows`` the items of the drawn clusters,
    cluster after cluster (each in its original order), ``segment`` the draw each row belongs
    to (so a drive drawn twice is two drives: horizons and episodes stop between the copies).
    ``stat_fn`` returns a number or an array; NaN results are left out. The estimate
    ``stat_fn(all rows, cluster codes)`` bounds the interval (:func:`percentile_interval`).
    Returns ``(lo, hi)``.
    """
    codes, n_clusters = cluster_codes(clusters)
    if n_clusters == 0:
        raise DrivefailError("cluster_bootstrap: no clusters to resample")
    order = np.argsort(codes, kind="stable")
    bounds = np.concatenate(([0], np.cumsum(np.bincount(codes, minlength=n_clusters))))
    members = [order[bounds[c]:bounds[c + 1]] for c in range(n_clusters)]
    estimate = stat_fn(np.arange(len(codes)), codes)
    samples = []
    for draw in resample_draws(n_clusters, n_boot, seed):
        rows = np.concatenate([members[c] for c in draw])
        segment = np.repeat(np.arange(len(draw)), [len(members[c]) for c in draw])
        samples.append(np.asarray(stat_fn(rows, segment), dtype=np.float64))
    return percentile_interval(np.array(samples), estimate, level)


class ClusterResamples:
    """One set of cluster resamples, as weights: ``weights[r, c]`` = times resample r drew c.

    Statistics that are sums over clusters (or ratios of sums) follow for every resample from
    one matrix product; :class:`RankBins` re-ranks by score in every resample the same way.
    """

    def __init__(self, clusters, n_boot: int = N_BOOT, seed: int = SEED, level: float = LEVEL):
        self.codes, self.n_clusters = cluster_codes(clusters)
        if self.n_clusters == 0:
            raise DrivefailError("ClusterResamples: no clusters to resample")
        self.n_boot, self.seed, self.level = int(n_boot), seed, level
        self.draws = resample_draws(self.n_clusters, n_boot, seed)
        flat = self.draws + np.arange(self.n_boot)[:, None] * self.n_clusters
        self.weights = np.bincount(flat.ravel(), minlength=self.n_boot * self.n_clusters
                                   ).reshape(self.n_boot, self.n_clusters).astype(np.float64)
        self.sizes = np.bincount(self.codes, minlength=self.n_clusters).astype(np.float64)

    def interval(self, samples, estimate=None):
        return percentile_interval(samples, estimate, self.level)

    def _per_cluster(self, rows) -> np.ndarray:
        rows = np.asarray(rows, dtype=np.int64)
        return np.bincount(self.codes[rows], minlength=self.n_clusters).astype(np.float64)

    def ratio_samples(self, values, item_codes) -> np.ndarray:
        """(resamples, k): Σ values / number of items, over the items of each resample.

        ``values``: (items,) or (items, k), e.g. one row of hit flags per onset; ``item_codes``:
        each item's cluster code (``self.codes`` of its frame). NaN where a resample has none.
        """
        v = np.asarray(values, dtype=np.float64)
        v2 = v.reshape(len(v), v.shape[1] if v.ndim == 2 else 1)
        code = np.asarray(item_codes, dtype=np.int64)
        num = np.zeros((self.n_clusters, v2.shape[1]))
        for j in range(v2.shape[1]):  # a handful of columns (leads), never the items
            num[:, j] = np.bincount(code, weights=v2[:, j], minlength=self.n_clusters)
        out = self.sum_ratio_samples(num, np.bincount(code, minlength=self.n_clusters))
        return out if v.ndim == 2 else out[:, 0]

    def sum_ratio_samples(self, num, den) -> np.ndarray:
        """(resamples,) or (resamples, k): Σ num / Σ den over the clusters of each resample,
        from per-cluster sums ``num`` (clusters,) or (clusters, k) and ``den`` (clusters,) or
        the same shape as ``num``; NaN where a resample's ``den`` is 0."""
        num = np.asarray(num, dtype=np.float64)
        den = np.asarray(den, dtype=np.float64)
        n_r = self.weights @ num.reshape(self.n_clusters, -1)
        d_r = self.weights @ den.reshape(self.n_clusters, -1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(d_r > 0, n_r / d_r, np.nan)
        return out if num.ndim == 2 else out[:, 0]

    def baseline_samples(self, rows, budgets, method: str) -> np.ndarray:
        """(resamples, budgets) reductions of the score-blind handovers, positives at ``rows``:
        ``regular_interval`` and ``random`` (the budget), ``oracle`` (min(b·N, F) / F)."""
        b, _ = _budgets(budgets)
        f_r = self.weights @ self._per_cluster(rows)
        with np.errstate(invalid="ignore", divide="ignore"):
            if method == "oracle":
                n_r = self.weights @ self.sizes
                out = np.minimum(b[None, :] * n_r[:, None], f_r[:, None]) / f_r[:, None]
            elif method in ("regular_interval", "random"):
                out = np.broadcast_to(b[None, :], (self.n_boot, len(b))).copy()
            else:
                raise DrivefailError(f"baseline_samples: unknown method {method!r}")
        out[f_r <= 0] = np.nan
        return out


def _exact_edges(asc: np.ndarray) -> np.ndarray | None:
    """A bin per tie group (ranks from the top where each starts, and n) when there are at most
    ``EXACT_BINS`` of them; None otherwise."""
    n = len(asc)
    new = asc[1:] != asc[:-1]
    if n and np.count_nonzero(new) + 1 > EXACT_BINS:
        return None
    distinct = asc[np.concatenate(([True], new))] if n else asc
    return np.append(n - np.searchsorted(asc, distinct[::-1], side="right"), n)


def _coarse_edges(asc: np.ndarray) -> np.ndarray:
    """``COARSE_BINS`` quantile edges (ranks from the top, at tie-group starts), with 0 and n."""
    n = len(asc)
    value = asc[n - 1 - np.linspace(0, n - 1, COARSE_BINS + 1).astype(np.int64)]
    return np.unique(np.concatenate(([0, n], n - np.searchsorted(asc, value, side="right"))))


def _bins_of(asc: np.ndarray, edges: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The bin (from the top) of scores ``s``. Every edge starts a tie group, so a frame's bin
    follows from its score alone: bin k holds the scores ≤ top[k], the highest score in it, and
    > top[k + 1] — a search among the bins' tops per frame, no argsort of the scores."""
    n = len(asc)
    top = asc[n - 1 - edges[1:-1]] if n else asc      # bins 1 … g−1, descending
    return len(top) - _searchsorted_many(top[::-1], s)


# _searchsorted_many: a key's high bits pick a bucket whose answer one lookup gives, unless a
# value of the sorted array falls inside it; the buckets are as fine as the keys' range allows
# (at most _MAX_BUCKETS, a table of a few MB, a quarter as many as keys, and _BUCKETS_PER_VALUE
# per sorted value: a table that stays in cache when there are few, as a score's 128 cells —
# a 2.65M-frame value's cells 24 → 16.5 ms — and fine enough that few keys share a bucket
# with one)
_MAX_BUCKETS = 1 << 20
_BUCKETS_PER_VALUE = 512
_FEW_KEYS = 1 << 16  # fewer keys: NumPy's own binary searches cost less than a table


def _orderable(x: np.ndarray) -> np.ndarray:
    """Unsigned keys in the floats' order (−0.0 as +0.0; no NaN)."""
    u = (x + x.dtype.type(0)).view(np.uint32 if x.dtype.itemsize == 4 else np.uint64)
    sign = u.dtype.type(1) << u.dtype.type(8 * x.dtype.itemsize - 1)
    return np.where(u & sign, ~u, u | sign)


def _searchsorted_many(a: np.ndarray, v: np.ndarray, side: str = "left") -> np.ndarray:
    """``np.searchsorted(a, v, side)`` (int64) for a sorted ``a`` and many unsorted ``v`` of
    the same float dtype: the same answer, several times faster. NumPy searches each key in all
    of ``a``, a cache miss per step; here a table indexed by the key's high bits answers it, and
    only the keys whose bucket holds a value of ``a`` are searched. NaN, other dtypes and few
    keys: NumPy's search."""
    a, v = np.asarray(a), np.asarray(v)
    if len(v) < max(_FEW_KEYS, 1) or v.dtype != a.dtype or v.dtype not in (np.float32, np.float64):
        return np.searchsorted(a, v, side=side).astype(np.int64, copy=False)
    signed = np.int32 if v.dtype.itemsize == 4 else np.int64
    iv, ia = v.view(signed), a.view(signed)
    lo, hi = int(iv.min()), int(iv.max())
    if lo >= 0 and (not len(a) or int(ia.min()) >= 0):
        # no sign bit set (scores ≥ +0.0, the usual case): the bits are in the floats' order
        # as they are, no keys to make; a NaN's bits lie above +inf's
        inf = int(np.array(np.inf, dtype=v.dtype).view(signed))
        if hi > inf or (len(a) and int(ia.max()) > inf):
            return np.searchsorted(a, v, side=side).astype(np.int64, copy=False)
        unsigned = np.uint32 if v.dtype.itemsize == 4 else np.uint64
        key, ka = v.view(unsigned), a.view(unsigned)
    else:
        if np.isnan(a).any() or np.isnan(v).any():
            return np.searchsorted(a, v, side=side).astype(np.int64, copy=False)
        key, ka = _orderable(v), _orderable(a)
        lo, hi = int(key.min()), int(key.max())
    buckets = max(2, min(_MAX_BUCKETS, len(v) // 4, _BUCKETS_PER_VALUE * len(a)))
    shift = min(max(0, (hi - lo).bit_length() - buckets.bit_length() + 1), 8 * v.dtype.itemsize - 1)
    t = key.dtype.type
    first = (t(lo >> shift) + np.arange((hi >> shift) - (lo >> shift) + 1, dtype=key.dtype)) << t(shift)
    # the answer is monotone in the key: equal at a bucket's two ends, it holds inside
    at_first = np.searchsorted(ka, first, side=side)
    inside = at_first != np.searchsorted(ka, first | t((1 << shift) - 1), side=side)
    b = ((key >> t(shift)) - t(lo >> shift)).astype(np.intp)
    out = at_first[b]
    again = np.flatnonzero(inside[b])
    out[again] = np.searchsorted(ka, key[again], side=side)
    return out


class ScoreCells:
    """A score's frames in coarse cells per cluster, made once, for the :class:`RankBins` of
    any budget: the bins a budget adds split a few cells, and only those cells' frames are
    binned again (a cause's interval at every budget move: a tenth of its frames, not all).
    With few distinct scores the cells are the exact bins themselves."""

    def __init__(self, resamples: ClusterResamples, ranking: Ranking):
        asc, s = ranking.sorted, ranking.scores
        exact = _exact_edges(asc)
        self.exact = exact is not None
        self.edges = exact if self.exact else _coarse_edges(asc)
        n_cells = len(self.edges) - 1
        cell = _bins_of(asc, self.edges, s)
        self.counts = np.bincount(resamples.codes * n_cells + cell,
                                  minlength=resamples.n_clusters * n_cells
                                  ).reshape(resamples.n_clusters, n_cells)
        # kept per score and threshold: small integers (1–2 bytes a frame, not 8)
        self.resamples = resamples
        self.cell = cell.astype(np.uint8 if n_cells <= 2**8 else np.uint16)  # ≤ EXACT_BINS cells
        self._by_cell = _ByCell(None, self.cell, self.counts)
        # every resample's frames above each cell (integer counts and weights: exact in float64)
        self.above = resamples.weights @ _cumulative(self.counts)
        self._positives = None

    def rows_in(self, cells: np.ndarray) -> np.ndarray:
        """The frames of ``cells``."""
        return self._by_cell.rows_in(cells)

    def positives(self, rows, flags=None) -> "_CellPositives":
        """The positive frames ``rows`` by cell, kept for the last read-only ``flags`` they
        came from (a cached threshold's failures, asked again at every budget move)."""
        kept = self._positives
        if kept is not None and flags is not None and kept[0] is flags:
            return kept[1]
        out = _CellPositives(self, np.asarray(rows, dtype=np.int64))
        if isinstance(flags, np.ndarray) and not flags.flags.writeable:
            self._positives = (flags, out)
        return out


class _CellPositives:
    """Positive frames by cell: every resample's positives above each cell, and each cell's
    positives (to bin again those of the cells a budget splits)."""

    def __init__(self, cells: ScoreCells, rows: np.ndarray):
        r = cells.resamples
        n_cells = len(cells.edges) - 1
        cell = cells.cell[rows]
        counts = np.bincount(r.codes[rows] * n_cells + cell, minlength=r.n_clusters * n_cells
                             ).reshape(r.n_clusters, n_cells)
        self.above = r.weights @ _cumulative(counts)
        self._by_cell = _ByCell(rows, cell, counts)

    def rows_in(self, cells: np.ndarray) -> np.ndarray:
        return self._by_cell.rows_in(cells)


class _ByCell:
    """Frames with their ``cell``, to hand out those of a few cells (in no set order: their
    bins are counted), grouped by cell (a radix sort) and read as slices. ``rows`` None: all of
    a score's frames, asked at every threshold and budget, grouped at the first ask. Else a
    threshold's positives: the first ask (its first budget) is a pass over their cells, and
    they are grouped only when a second budget asks (a slider moving)."""

    def __init__(self, rows: np.ndarray | None, cell: np.ndarray, counts: np.ndarray):
        self._rows, self._cell, self._n_cells = rows, cell, counts.shape[1]
        self._start = np.concatenate(([0], np.cumsum(counts.sum(axis=0))))  # each cell's start
        self._order = None
        self._asked = rows is None

    def rows_in(self, cells: np.ndarray) -> np.ndarray:
        if self._order is None and not self._asked:
            self._asked = True
            want = np.zeros(self._n_cells, dtype=bool)
            want[cells] = True
            return self._rows[want[self._cell]]
        if self._order is None:
            order = np.argsort(self._cell, kind="stable")
            if self._rows is not None:
                order = self._rows[order]
            elif len(order) < 2**31:
                order = order.astype(np.int32)
            self._order = order
        if not len(cells):
            return np.zeros(0, dtype=np.int64)
        start = self._start
        return np.concatenate([self._order[start[c]:start[c + 1]] for c in cells])


def _cumulative(counts: np.ndarray) -> np.ndarray:
    """(rows, k + 1): counts (rows, k) summed over the columns before each edge (0 first)."""
    out = np.zeros((counts.shape[0], counts.shape[1] + 1))
    np.cumsum(counts, axis=1, out=out[:, 1:])
    return out


def score_cells(resamples: ClusterResamples, ranking: Ranking) -> ScoreCells:
    """The :class:`ScoreCells` of ``ranking`` for ``resamples``, kept on the ranking."""
    kept = ranking.__dict__.get("_cells")
    if kept is None or kept[0] is not resamples:
        kept = ranking.__dict__["_cells"] = (resamples, ScoreCells(resamples, ranking))
    return kept[1]


class RankBins:
    """A score's frames in rank bins per cluster, and where every resample's budget cut falls.

    The bins follow the ranking from the highest score: the score's :class:`ScoreCells` (kept
    across budgets, made here when not given), and inside each cell that holds some resample's
    cut at a budget, ``FINE_BINS`` finer ones. A resample's b·N_r cut is interpolated inside its
    bin as a tie group, docs/design.md's expectation over random tie order — exact when every
    tie group is its own bin (at most ``EXACT_BINS`` distinct scores) and at each budget's own
    cut (its tie group is a bin), otherwise off by at most the positives of the one bin that
    holds the cut. A budget costs a pass over the frames of the cells it splits only;
    :meth:`reduction_samples` then one over the positives in them, for any labels.
    """

    def __init__(self, resamples: ClusterResamples, scores, budgets, cells: "ScoreCells | None" = None):
        ranking = scores if isinstance(scores, Ranking) else Ranking(scores)
        s = ranking.scores
        n = len(s)
        if n != len(resamples.codes):
            raise DrivefailError(f"scores: expected {len(resamples.codes)} values (one per item), got {n}")
        self.resamples = resamples
        self.budgets, _ = _budgets(budgets)
        cells = ScoreCells(resamples, ranking) if cells is None else cells
        asc = ranking.sorted
        self._asc, self._scores, self._cells = asc, s, cells
        ce = cells.edges
        edges = ce if cells.exact else np.unique(np.concatenate((ce, self._fine_edges(cells))))
        self.edges = edges  # ranks from the top where the bins start (and n)
        self.n_bins = g_bins = len(edges) - 1
        # what lies above an edge: what lies above its cell (weighed once per score) plus, in a
        # cell the bins split, the frames of the cell's bins before it
        first = np.searchsorted(edges, ce[:-1])
        self._lut, self._split = first, np.searchsorted(edges, ce[1:]) - first > 1
        self._cell_of = np.searchsorted(ce, edges, side="right") - 1  # each edge's cell
        self._fine = np.flatnonzero(self._split[self._cell_of[:-1]])  # the bins of split cells
        wn = cells.above[:, self._cell_of] + self._within(
            cells.rows_in(np.flatnonzero(self._split)))  # (resamples, bins + 1)
        k = self.budgets[None, :] * wn[:, -1:]  # (resamples, budgets)
        j = (wn[:, None, 1:] < k[:, :, None]).sum(axis=-1)
        self.j = np.minimum(j, g_bins - 1)
        c_lo = np.take_along_axis(wn, self.j, axis=1)
        c_hi = np.take_along_axis(wn, self.j + 1, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            self.frac = np.where(c_hi > c_lo, (k - c_lo) / (c_hi - c_lo), 0.0)

    def _fine_edges(self, cells: ScoreCells) -> np.ndarray:
        """Edges (at tie-group starts) splitting each cell that holds a resample's cut in
        ``FINE_BINS``, and each budget's own cut group's."""
        asc, ce, above = self._asc, cells.edges, cells.above
        n = len(asc)
        k = self.budgets[None, :] * above[:, -1:]
        cut = np.minimum((above[:, None, 1:] < k[:, :, None]).sum(axis=-1), len(ce) - 2)
        held = np.unique(cut)
        lo, width = ce[held], ce[held + 1] - ce[held]
        pos = lo[:, None] + (width[:, None] * np.arange(1, FINE_BINS)) // FINE_BINS
        cuts = np.clip(np.ceil(self.budgets * n).astype(np.int64) - 1, 0, n - 1)
        value = asc[n - 1 - np.minimum(pos.ravel(), n - 1)]
        cut_value = asc[n - 1 - cuts]
        return np.concatenate((n - np.searchsorted(asc, value, side="right"),
                               n - np.searchsorted(asc, cut_value, side="right"),
                               n - np.searchsorted(asc, cut_value, side="left")))

    def _within(self, rows: np.ndarray) -> np.ndarray:
        """(resamples, bins + 1): per resample, the frames ``rows`` (all in split cells) of
        each edge's cell that come before the edge (0 at every cell's start)."""
        r, fine = self.resamples, self._fine
        out = np.zeros((r.n_boot, self.n_bins + 1))
        if not len(fine):
            return out
        m = len(fine)
        at = np.full(self.n_bins, -1, dtype=np.int64)
        at[fine] = np.arange(m)
        c = np.bincount(r.codes[rows] * m + at[_bins_of(self._asc, self.edges, self._scores[rows])],
                        minlength=r.n_clusters * m).reshape(r.n_clusters, m).astype(np.float64)
        before = np.cumsum(c, axis=1) - c  # the fine bins' frames before each, then per cell
        cell = self._cell_of[fine]
        starts = np.flatnonzero(np.concatenate(([True], cell[1:] != cell[:-1])))
        before -= np.repeat(before[:, starts], np.diff(np.append(starts, m)), axis=1)
        out[:, fine] = r.weights @ before
        return out

    def bin_of(self, rows) -> np.ndarray:
        """The bin (from the top) of the frames ``rows``."""
        rows = np.asarray(rows, dtype=np.int64)
        cell = self._cells.cell[rows]
        out = self._lut[cell]
        again = self._split[cell]
        out[again] = _bins_of(self._asc, self.edges, self._scores[rows[again]])
        return out

    def reduction_samples(self, rows, flags=None) -> np.ndarray:
        """(resamples, budgets): fraction of the positives at frames ``rows`` in each resample's
        top b·N_r frames (NaN where a resample has no positive). ``flags``: the read-only array
        ``rows`` came from, if any (their cells are then kept for the next budget)."""
        pos = self._cells.positives(rows, flags)
        f = pos.above[:, self._cell_of] + self._within(pos.rows_in(np.flatnonzero(self._split)))
        f_r = f[:, -1]
        lo = np.take_along_axis(f, self.j, axis=1)
        hi = np.take_along_axis(f, self.j + 1, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = (lo + self.frac * (hi - lo)) / f_r[:, None]
        out[f_r <= 0] = np.nan
        return out


def rank_metric_samples(resamples: ClusterResamples, scores, labels, chunk: int = 25) -> np.ndarray:
    """(resamples, 2): AUROC and average precision of ``scores`` against ``labels`` in every
    resample, exactly as :meth:`Ranking.rank_metrics` computes them on the frames drawn (a drive
    drawn twice counts twice). NaN where a resample has no positive (AUROC also without a
    negative).

    The frames are grouped by score value; consecutive values without any positive merge into
    one group (neither metric looks inside such a run), so the work is resamples × (groups of
    positives) per score, by matrix products over drives. Beyond ``EXACT_BINS`` groups,
    consecutive groups merge into ``EXACT_BINS`` bins of about equal frame counts (a tie group
    is never split) and the frames of one bin count as tied: a resampled AUROC is then off by at
    most half the share of (positive, negative) pairs inside one bin, about 1 / EXACT_BINS.
    """
    from .metrics import _flags

    ranking = scores if isinstance(scores, Ranking) else Ranking(scores)
    g = _flags(labels, "labels")
    if len(g) != ranking.n or ranking.n != len(resamples.codes):
        raise DrivefailError(f"labels: expected {len(resamples.codes)} values, got {len(g)}")
    r_n = resamples.n_boot
    out = np.full((r_n, 2), np.nan)
    if not g.any():
        return out
    distinct = np.unique(ranking.sorted)
    value = np.searchsorted(distinct, ranking.scores)  # value group of every frame, ascending
    has_pos = np.zeros(len(distinct), dtype=bool)
    has_pos[value[g]] = True
    # a new group at every positive-bearing value and after it: negative-only runs merge
    new = has_pos.copy()
    new[1:] |= has_pos[:-1]
    new[0] = True
    of_value = np.cumsum(new) - 1
    n_groups = int(of_value[-1]) + 1
    if n_groups > EXACT_BINS:  # merge groups into bins of about n / EXACT_BINS frames
        per_group = np.bincount(of_value[value], minlength=n_groups)
        before = np.cumsum(per_group) - per_group
        merged = (before * EXACT_BINS) // max(ranking.n, 1)
        of_value = merged[of_value]
        n_groups = int(of_value[-1]) + 1
    group = of_value[value]
    c = resamples.n_clusters
    key = resamples.codes * n_groups + group
    pos = np.bincount(key[g], minlength=c * n_groups).reshape(c, n_groups).astype(np.float64)
    tot = np.bincount(key, minlength=c * n_groups).reshape(c, n_groups).astype(np.float64)
    for lo in range(0, r_n, chunk):
        w = resamples.weights[lo:lo + chunk]
        p, a = w @ pos, w @ tot
        neg = a - p
        n_pos, n_neg = p.sum(axis=1), neg.sum(axis=1)
        below = np.cumsum(neg, axis=1) - neg
        with np.errstate(invalid="ignore", divide="ignore"):
            auroc = (p * (below + 0.5 * neg)).sum(axis=1) / (n_pos * n_neg)
            pos_ge = np.cumsum(p[:, ::-1], axis=1)[:, ::-1]
            all_ge = np.cumsum(a[:, ::-1], axis=1)[:, ::-1]
            prec = np.where(all_ge > 0, pos_ge / np.where(all_ge > 0, all_ge, 1), 0.0)
            ap = (p * prec).sum(axis=1) / n_pos
        auroc[(n_pos <= 0) | (n_neg <= 0)] = np.nan
        ap[n_pos <= 0] = np.nan
        out[lo:lo + chunk, 0], out[lo:lo + chunk, 1] = auroc, ap
    return out


def reduction_interval(scores, flags, clusters, budgets, n_boot: int = N_BOOT, seed: int = SEED,
                       level: float = LEVEL):
    """(lo, hi) per budget of :func:`~drivefail_core.metrics.failure_reduction`, resampling the
    clusters (drives) of the frames: the fast path of :func:`cluster_bootstrap` for it.
    ``clusters`` may be their :class:`ClusterResamples` already (then its own ``n_boot``, seed
    and level hold)."""
    from .metrics import _flags

    ranking = scores if isinstance(scores, Ranking) else Ranking(scores)
    g = _flags(flags)
    boot = clusters if isinstance(clusters, ClusterResamples) else ClusterResamples(
        clusters, n_boot, seed, level)
    # kept resamples (a caller asking again at other budgets): keep the score's cells too
    cells = score_cells(boot, ranking) if clusters is boot else None
    bins = RankBins(boot, ranking, budgets, cells)
    return boot.interval(bins.reduction_samples(np.flatnonzero(g), g), ranking.reduction(g, budgets))


def onset_recall_interval(alarms, onsets, segment=None, lead_frames=8, clusters=None,
                          n_boot: int = N_BOOT, seed: int = SEED, level: float = LEVEL):
    """(lo, hi) of :func:`~drivefail_core.events.onset_recall`, resampling ``clusters`` (one id
    per frame; default the drives of ``segment``): the fast path of :func:`cluster_bootstrap`."""
    from .events import Segments, _leads, onset_lead

    leads, scalar = _leads(lead_frames)
    n = len(np.asarray(alarms))
    seg = Segments.of(segment, n)
    boot = ClusterResamples(seg.code if clusters is None else clusters, n_boot, seed, level)
    dist = onset_lead(alarms, onsets, seg)
    hits = dist[:, None] <= leads[None, :]
    rows = np.flatnonzero(np.asarray(onsets, dtype=bool))
    est = hits.mean(axis=0) if len(rows) else np.full(len(leads), np.nan)
    lo, hi = boot.interval(boot.ratio_samples(hits, boot.codes[rows]), est)
    return (float(lo[0]), float(hi[0])) if scalar else (lo, hi)
