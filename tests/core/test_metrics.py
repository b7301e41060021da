"""The paper's metrics against brute-force Python versions (loops, enumerated tie orders)."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from drivefail_core import (
    DrivefailError, failure_flags, failure_reduction, horizon_flags, mae,
    regular_interval_reduction, safety_gain, warning_metrics,
)
from drivefail_core.metrics import Ranking, reduction_curves

settings.register_profile("drivefail", max_examples=150, deadline=None)
settings.load_profile("drivefail")


# --- brute-force references -----------------------------------------------------------------------

def brute_flags(a, ap, s, sp, t_a, t_s):
    return [abs(x - y) >= t_a or abs(u - v) >= t_s for x, y, u, v in zip(a, ap, s, sp)]


def brute_horizon(flags, m, segment=None):
    n = len(flags)
    seg = list(segment) if segment is not None else [0] * n
    out = []
    for t in range(n):
        hit = False
        for u in range(t, min(t + m, n - 1) + 1):
            if seg[u] != seg[t] or any(seg[w] != seg[t] for w in range(t, u)):
                break
            hit = hit or bool(flags[u])
        out.append(hit)
    return out


def brute_reduction_enumerated(scores, flags, b):
    """Expectation over every tie order: average over all orderings sorted by score descending."""
    n = len(scores)
    total = sum(flags)
    if total == 0:
        return math.nan
    k = b * n
    whole, frac = int(math.floor(k)), k - math.floor(k)
    values = []
    for perm in itertools.permutations(range(n)):
        if any(scores[perm[i]] < scores[perm[i + 1]] for i in range(n - 1)):
            continue  # not a descending order
        removed = sum(flags[i] for i in perm[:whole])
        if whole < n:
            removed += frac * flags[perm[whole]]
        values.append(removed / total)
    return sum(values) / len(values)


def brute_reduction_groups(scores, flags, b):
    """The same expectation by walking tie groups from the top, in plain Python."""
    n, total = len(scores), sum(flags)
    if total == 0:
        return math.nan
    k = b * n
    removed, taken = 0.0, 0
    for value in sorted(set(scores), reverse=True):
        members = [i for i in range(n) if scores[i] == value]
        fails = sum(flags[i] for i in members)
        if taken + len(members) <= k:
            removed += fails
            taken += len(members)
        else:
            removed += (k - taken) * fails / len(members)
            break
    return removed / total


def brute_regular(flags, b, period, phase):
    fails = [i for i, f in enumerate(flags) if f]
    if not fails:
        return math.nan
    manual = math.floor(b * period + 0.5)
    return sum(1 for i in fails if (i - phase) % period < manual) / len(fails)


def brute_auroc(scores, labels):
    pos = [s for s, y in zip(scores, labels) if y]
    neg = [s for s, y in zip(scores, labels) if not y]
    if not pos or not neg:
        return math.nan
    wins = sum(1.0 if p > q else 0.5 if p == q else 0.0 for p in pos for q in neg)
    return wins / (len(pos) * len(neg))


def brute_average_precision(scores, labels):
    """scikit-learn's average_precision_score: Σ (R_n − R_{n−1}) P_n over distinct thresholds."""
    n_pos = sum(labels)
    if n_pos == 0:
        return math.nan
    ap, prev_recall = 0.0, 0.0
    for thr in sorted(set(scores), reverse=True):
        sel = [y for s, y in zip(scores, labels) if s >= thr]
        recall = sum(sel) / n_pos
        ap += (recall - prev_recall) * (sum(sel) / len(sel))
        prev_recall = recall
    return ap


def close(x, y, tol=1e-9):
    return (math.isnan(x) and math.isnan(y)) or abs(x - y) <= tol


# --- strategies -------------------------------------------------------------------------------------

tied_scores = st.lists(st.sampled_from([0.0, 0.25, 0.5, 0.75, 1.0]), min_size=1, max_size=40)
budget = st.floats(0.0, 1.0)


@st.composite
def scores_and_flags(draw, max_size=40, tied=True):
    n = draw(st.integers(1, max_size))
    if tied:
        scores = draw(st.lists(st.sampled_from([0.0, 0.3, 0.6, 1.0]), min_size=n, max_size=n))
    else:
        scores = draw(st.lists(st.floats(-1e6, 1e6), min_size=n, max_size=n))
    flags = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    return scores, flags


# --- failure_flags --------------------------------------------------------------------------------

@given(st.lists(st.tuples(*[st.floats(-720, 720)] * 2, *[st.floats(0, 400)] * 2), min_size=1, max_size=50),
       st.floats(0, 30), st.floats(0, 30))
def test_failure_flags_matches_loop(rows, t_a, t_s):
    a, ap, s, sp = map(list, zip(*rows))
    assert failure_flags(a, ap, s, sp, t_a, t_s).tolist() == brute_flags(a, ap, s, sp, t_a, t_s)


def test_failure_flags_uses_greater_or_equal():
    # exactly at the threshold is a failure (the paper's sgn(0) = 1)
    g = failure_flags([0.0, 0.0, 0.0], [5.0, 4.999, 0.0], [10.0, 10.0, 10.0], [10.0, 10.0, 12.0], 5.0, 2.0)
    assert g.tolist() == [True, False, True]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("column", range(4))
def test_failure_flags_rejects_non_finite(bad, column):
    cols = [np.zeros(5) for _ in range(4)]
    cols[column][3] = bad
    names = ["steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh"]
    with pytest.raises(DrivefailError, match=rf"{names[column]}.*index 3"):
        failure_flags(*cols, 5.0, 2.0)


def test_failure_flags_rejects_bad_shapes_and_thresholds():
    with pytest.raises(DrivefailError, match="length"):
        failure_flags([1, 2], [1], [1, 2], [1, 2], 5, 2)
    with pytest.raises(DrivefailError, match="t_a"):
        failure_flags([1], [1], [1], [1], np.nan, 2)
    with pytest.raises(DrivefailError, match="numbers"):
        failure_flags(["a"], [1], [1], [1], 5, 2)


# --- horizon_flags -----------------------------------------------------------------------------------

@given(st.lists(st.tuples(st.booleans(), st.integers(0, 2)), min_size=0, max_size=60), st.integers(0, 10))
def test_horizon_matches_loop(rows, m):
    flags = [f for f, _ in rows]
    segment = [s for _, s in rows]
    assert horizon_flags(flags, m=m, segment=segment).tolist() == brute_horizon(flags, m, segment)
    assert horizon_flags(flags, m=m).tolist() == brute_horizon(flags, m)


def test_horizon_hand_example():
    g = [0, 0, 0, 1, 0, 0, 0, 0, 1]
    assert horizon_flags(g, m=2).astype(int).tolist() == [0, 1, 1, 1, 0, 0, 1, 1, 1]
    # the window never reaches into the next drive
    seg = ["a", "a", "a", "b", "b", "b", "b", "b", "b"]
    assert horizon_flags(g, m=2, segment=seg).astype(int).tolist() == [0, 0, 0, 1, 0, 0, 1, 1, 1]
    assert horizon_flags(g, m=0).tolist() == [bool(x) for x in g]


def test_horizon_rejects_bad_input():
    with pytest.raises(DrivefailError, match="m"):
        horizon_flags([0, 1], m=-1)
    with pytest.raises(DrivefailError, match="segment"):
        horizon_flags([0, 1], m=2, segment=[0])
    with pytest.raises(DrivefailError, match="booleans"):
        horizon_flags([0, 2])


# --- failure_reduction -------------------------------------------------------------------------------

@given(st.integers(1, 6).flatmap(lambda n: st.tuples(
    st.lists(st.sampled_from([0.0, 0.5, 1.0]), min_size=n, max_size=n),
    st.lists(st.booleans(), min_size=n, max_size=n))), budget)
@settings(max_examples=80)
def test_reduction_is_expectation_over_tie_orders(sf, b):
    scores, flags = sf
    assert close(failure_reduction(scores, flags, b), brute_reduction_enumerated(scores, flags, b))


@given(scores_and_flags(tied=True), st.lists(budget, min_size=1, max_size=5))
def test_reduction_matches_group_walk_tied(sf, budgets):
    scores, flags = sf
    got = failure_reduction(scores, flags, budgets)
    assert isinstance(got, np.ndarray) and got.shape == (len(budgets),)
    for b, r in zip(budgets, got):
        assert close(r, brute_reduction_groups(scores, flags, b))


@given(scores_and_flags(tied=False), budget)
def test_reduction_matches_group_walk_distinct(sf, b):
    scores, flags = sf
    assert close(failure_reduction(scores, flags, b), brute_reduction_groups(scores, flags, b))


@given(scores_and_flags(), st.lists(budget, min_size=2, max_size=8))
def test_reduction_is_monotone_bounded_and_below_oracle(sf, budgets):
    scores, flags = sf
    b = np.sort(budgets)
    r = failure_reduction(scores, flags, b)
    if not any(flags):
        assert np.isnan(r).all()
        return
    assert (np.diff(r) >= -1e-12).all()
    assert failure_reduction(scores, flags, 0.0) == 0.0
    assert failure_reduction(scores, flags, 1.0) == pytest.approx(1.0)
    assert (failure_reduction(flags, flags, b) >= r - 1e-12).all()


def test_reduction_hand_examples():
    scores = [0.9, 0.5, 0.5, 0.1]
    flags = [1, 0, 1, 0]
    # top 1 = the 0.9 failure; top 2 takes half of the {0.5, 0.5} tie group (one failure in it)
    assert failure_reduction(scores, flags, [0, 0.25, 0.5, 0.75, 1]).tolist() == [0, 0.5, 0.75, 1, 1]
    assert failure_reduction(scores, flags, 0.375) == pytest.approx(0.625)  # 1.5 frames
    assert np.isnan(failure_reduction(scores, [0, 0, 0, 0], 0.5))
    # a constant score is random handover: reduction = budget
    assert failure_reduction(np.zeros(10), [1] * 3 + [0] * 7, 0.3) == pytest.approx(0.3)
    # the oracle: min(b·N, F) / F
    g = np.array([1, 1, 0, 0, 0, 0, 0, 0, 0, 0], bool)
    assert failure_reduction(g, g, [0.1, 0.2, 0.5]).tolist() == [0.5, 1.0, 1.0]


def test_reduction_rejects_bad_input():
    with pytest.raises(DrivefailError, match="budgets"):
        failure_reduction([1, 2], [1, 0], 1.5)
    with pytest.raises(DrivefailError, match="scores.*NaN"):
        failure_reduction([np.nan, 1.0], [1, 0], 0.5)
    with pytest.raises(DrivefailError, match="flags"):
        failure_reduction([0.1, 0.2], [1, 0, 1], 0.5)


@given(scores_and_flags(), scores_and_flags())
def test_ranking_reused_across_flags_and_curves(sf1, sf2):
    scores, flags = sf1
    other_flags = (sf2[1] * len(scores))[: len(scores)]
    budgets = np.linspace(0, 1, 11)
    ranking = Ranking(scores)
    for g in (flags, other_flags):
        expect = failure_reduction(scores, g, budgets)
        np.testing.assert_array_equal(ranking.reduction(g, budgets), expect)
        curves = reduction_curves({"a": scores, "b": ranking, "c": np.asarray(scores)[::-1].copy()}, g, budgets)
        np.testing.assert_array_equal(curves["a"], expect)
        np.testing.assert_array_equal(curves["b"], expect)
        np.testing.assert_array_equal(curves["c"], failure_reduction(np.asarray(scores)[::-1], g, budgets))


@given(scores_and_flags(), st.sampled_from([np.float32, np.float64]), st.booleans())
def test_ranking_prepared_and_kept_positives_give_the_same_numbers(sf, dtype, prepare):
    """A curve after ``prepare`` (the app's threads), then a slider's point or two read off the
    kept sorted positives of the same read-only flags, equal a fresh ranking's numbers."""
    scores, flags = sf
    s = np.asarray(scores, dtype=dtype)
    g = np.asarray(flags, bool).copy()
    g.flags.writeable = False
    ranking = Ranking(s)
    if prepare:
        assert ranking.prepare(g) is ranking
        np.testing.assert_array_equal(ranking.sorted, np.sort(s))
    curve = np.linspace(0, 1, 11)
    np.testing.assert_array_equal(ranking.reduction(g, curve), Ranking(s).reduction(g, curve))
    for point in ([0.25], [0.1, 0.9], 0.5):
        np.testing.assert_array_equal(ranking.reduction(g, point), Ranking(s).reduction(g, point))
    other = np.asarray(flags, bool)[::-1].copy()  # other flags: nothing kept is reused for them
    np.testing.assert_array_equal(ranking.reduction(other, [0.3]), Ranking(s).reduction(other, [0.3]))


@given(scores_and_flags(max_size=300), st.booleans(), st.sampled_from([np.float32, np.float64]),
       st.booleans())
def test_ranking_cut_codes_give_the_same_numbers(sf, tied, dtype, infinite):
    """Counts at kept cuts (``keep_cuts``: a code per frame, a bincount per labels) equal the
    sort of the positives, to the bit: the curve the cuts were kept for, a coarser grid, the
    paper's budgets, a slider's point on the grid and one off it (the sort path then), for
    read-only labels (kept) and writable ones."""
    scores, flags = sf
    s = np.asarray(scores, dtype=dtype)
    if not tied:
        s = s + np.arange(len(s), dtype=dtype) % 7
    if infinite:
        s[::5] = np.inf
    fixed = np.asarray(flags, bool).copy()
    fixed.flags.writeable = False
    curve = np.linspace(0, 1, 101)
    ranking = Ranking(s).prepare().keep_cuts(curve)
    assert ranking.__dict__.get("_cuts") is not None
    for g in (fixed, np.asarray(flags, bool)[::-1].copy(), fixed):
        ranking.prepare(g)
        for b in (curve, np.linspace(0, 1, 51), [0.1, 0.25, 0.4], [0.25], 0.37, [0.123]):
            np.testing.assert_array_equal(ranking.reduction(g, b), Ranking(s).reduction(g, b))
    assert ranking._kept_positives(fixed) is None  # nothing sorted or gathered for the grid


def test_ranking_cut_codes_need_few_distinct_cuts():
    s = np.arange(1000, dtype=np.float32)
    many = Ranking(s).keep_cuts(np.linspace(0, 1, 201))  # 201 distinct cuts: more than a byte
    assert many.__dict__.get("_cuts") is None
    g = s % 3 == 0
    np.testing.assert_array_equal(many.reduction(g, np.linspace(0, 1, 201)),
                                  Ranking(s).reduction(g, np.linspace(0, 1, 201)))
    assert Ranking(np.zeros(0)).keep_cuts([0.5]).__dict__.get("_cuts") is None


def test_ranking_keeps_the_positives_of_a_thresholds_failures_and_onsets():
    """The budget page reads a threshold's failures and its fresh onsets at every budget move:
    both label arrays keep their sorted positives (no sort or gather over N again), and a
    third array pushes out the oldest."""
    from drivefail_core.metrics import KEPT_POSITIVES

    rng = np.random.default_rng(3)
    s = rng.random(5000).astype(np.float32)
    labels = []
    for p in (0.3, 0.05, 0.1):
        g = rng.random(5000) < p
        g.flags.writeable = False
        labels.append(g)
    failures, onsets, third = labels
    ranking = Ranking(s)
    curve = np.linspace(0, 1, 101)
    want = {id(g): Ranking(s).reduction(g, curve) for g in labels}
    for g in (failures, onsets):
        np.testing.assert_array_equal(ranking.reduction(g, curve), want[id(g)])
    kept = {id(g): ranking._kept_positives(g)[0] for g in (failures, onsets)}
    for _ in range(3):  # alternating, as the page does: the very arrays kept are read again
        for g in (failures, onsets):
            np.testing.assert_array_equal(ranking.reduction(g, curve), want[id(g)])
            np.testing.assert_array_equal(ranking.reduction(g, [0.2]), Ranking(s).reduction(g, [0.2]))
            assert ranking._kept_positives(g)[0] is kept[id(g)]
    assert KEPT_POSITIVES == 2
    np.testing.assert_array_equal(ranking.reduction(third, curve), want[id(third)])
    assert ranking._kept_positives(third) is not None and ranking._kept_positives(onsets) is not None
    assert ranking._kept_positives(failures) is None  # the oldest went


@given(st.lists(st.integers(0, 5), min_size=1, max_size=40))
def test_cluster_codes_sorted_fast_path_matches_the_general_one(ids):
    from drivefail_core.bootstrap import cluster_codes

    ids = np.sort(np.asarray(ids))
    codes, n = cluster_codes(ids)
    general, m = cluster_codes(ids.astype(str))   # text ids: the general path
    assert n == m and codes.tolist() == general.tolist()


# --- regular_interval_reduction --------------------------------------------------------------------

@given(st.lists(st.booleans(), min_size=1, max_size=60), budget, st.integers(1, 12), st.integers(-20, 20))
def test_regular_interval_realised_matches_loop(flags, b, period, phase):
    got = regular_interval_reduction(flags, b, period=period, phase=phase)
    assert close(got, brute_regular(flags, b, period, phase))


@given(st.lists(st.booleans(), min_size=1, max_size=40), st.integers(1, 10), st.integers(0, 10))
def test_regular_interval_expectation_over_phases_is_the_budget(flags, period, manual):
    manual = min(manual, period)
    b = manual / period
    flags = flags * period  # a whole number of periods, so every phase is equally represented
    if not any(flags):
        assert np.isnan(regular_interval_reduction(flags, b))
        return
    by_phase = [regular_interval_reduction(flags, b, period=period, phase=p) for p in range(period)]
    assert np.mean(by_phase) == pytest.approx(b)
    assert regular_interval_reduction(flags, b) == pytest.approx(b)


def test_regular_interval_array_budgets_and_errors():
    r = regular_interval_reduction(np.ones(10, bool), [0, 0.3, 0.5], period=4, phase=1)
    assert r.tolist() == [0.0, 0.3, 0.5]  # manual frames 1,5,9 then 1,2,5,6,9
    with pytest.raises(DrivefailError, match="period"):
        regular_interval_reduction([1, 0], 0.5, period=0)


# --- safety_gain, MAE --------------------------------------------------------------------------------

def test_safety_gain_reads_table_2():
    # 40 % budget, loosest threshold: regular interval leaves 60 % of the failures, the learned
    # predictor 13.3 % — the paper's +349.9 %, impossible as a ratio of reductions.
    gain = safety_gain(1 - 0.1334, 0.40)
    assert gain == pytest.approx(3.499, abs=0.005)
    assert f"{gain:+.0%}" == "+350%"
    assert safety_gain(0.4, 0.4) == 0.0
    assert safety_gain(0.0, 0.5) == pytest.approx(-0.5)  # worse than the baseline
    np.testing.assert_allclose(safety_gain(np.array([0.5, 0.8]), np.array([0.2, 0.2])), [0.6, 3.0])
    assert safety_gain(1.0, 0.5) == math.inf and math.isnan(safety_gain(1.0, 1.0))


@given(st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=1, max_size=30))
def test_mae_matches_loop(rows):
    t, p = zip(*rows)
    assert mae(t, p) == pytest.approx(sum(abs(x - y) for x, y in rows) / len(rows), rel=1e-12, abs=1e-12)


def test_mae_rejects_non_finite():
    with pytest.raises(DrivefailError, match="pred"):
        mae([1, 2], [1, np.inf])


# --- warning metrics ------------------------------------------------------------------------------------

@given(scores_and_flags(), st.sampled_from([0.0, 0.3, 0.5, 0.9]))
def test_warning_metrics_match_loops(sf, threshold):
    scores, labels = sf
    w = warning_metrics(scores, labels, threshold)
    tp = sum(1 for s, y in zip(scores, labels) if s >= threshold and y)
    n_warn = sum(1 for s in scores if s >= threshold)
    n_pos = sum(labels)
    assert close(w["precision"], tp / n_warn if n_warn else math.nan)
    assert close(w["recall"], tp / n_pos if n_pos else math.nan)
    assert close(w["f1"], 2 * tp / (n_warn + n_pos) if n_warn + n_pos else math.nan)
    assert close(w["auroc"], brute_auroc(scores, labels))
    assert close(w["auprc"], brute_average_precision(scores, labels))


@given(scores_and_flags(tied=False))
def test_warning_metrics_distinct_scores(sf):
    scores, labels = sf
    w = warning_metrics(scores, labels)
    assert close(w["auroc"], brute_auroc(scores, labels))
    assert close(w["auprc"], brute_average_precision(scores, labels))


def test_warning_metrics_hand_example():
    # scikit-learn gives roc_auc 0.875 and average_precision 0.8333 for this
    w = warning_metrics([0.9, 0.5, 0.5, 0.1], [1, 0, 1, 0])
    assert w == pytest.approx({"precision": 2 / 3, "recall": 1.0, "f1": 0.8,
                               "auroc": 0.875, "auprc": 5 / 6})
    perfect = warning_metrics([0.1, 0.2, 0.8, 0.9], [0, 0, 1, 1])
    assert perfect["auroc"] == 1.0 and perfect["auprc"] == 1.0
    assert math.isnan(warning_metrics([0.1, 0.2], [0, 0])["auroc"])


def test_reduction_at_one_budget_counts_as_the_sorted_curve_does():
    """A slider's single budget (counted, no sort of the failures) equals the same budget on a
    whole curve (sorted failures, binary searches), ties included; the first few points read
    off a fresh ranking (budget cuts too) are partitions, and it sorts after them."""
    from drivefail_core.events import budget_threshold
    from drivefail_core.metrics import FEW_BUDGETS, PARTITIONS_BEFORE_SORT, Ranking

    rng = np.random.default_rng(4)
    scores = np.round(rng.random(5000), 2)  # heavy ties
    g = rng.random(5000) < 0.2
    r = Ranking(scores)
    curve = np.linspace(0, 1, 41)
    assert len(curve) > FEW_BUDGETS
    full = r.reduction(g, curve)
    for i in (0, 3, 10, 17, 40):  # a fresh ranking (partition, no sort) and a sorted one
        np.testing.assert_allclose(Ranking(scores).reduction(g, [curve[i]]), [full[i]], rtol=0,
                                   atol=1e-15)
        np.testing.assert_allclose(r.reduction(g, [curve[i]]), [full[i]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(Ranking(scores).reduction(g, curve[[5, 30]]), full[[5, 30]],
                               rtol=0, atol=1e-15)
    fresh = Ranking(scores)
    assert PARTITIONS_BEFORE_SORT >= 2
    for k, i in enumerate([17, 0, 4999, 2500][:PARTITIONS_BEFORE_SORT - 1]):
        assert fresh.value_at(i) == np.sort(scores)[i]  # the first few points: a partition each
        assert "sorted" not in fresh.__dict__, f"sorted at point {k + 1}"
    assert budget_threshold(fresh, 0.25) == np.sort(scores)[::-1][1249]  # a cut is a point too
    assert "sorted" not in fresh.__dict__
    assert fresh.value_at(4999) == np.sort(scores)[4999]
    assert "sorted" in fresh.__dict__  # asked on (a slider): sorted once for every later point


def _resampled_by_bins(boot, bins_of_frames, n_bins, g, budgets):
    """Each resample's reduction read off rank bins the plain way: weighed counts per bin,
    the cut interpolated inside its bin (the reference for RankBins)."""
    cnt = np.zeros((boot.n_clusters, n_bins))
    pos = np.zeros((boot.n_clusters, n_bins))
    np.add.at(cnt, (boot.codes, bins_of_frames), 1)
    np.add.at(pos, (boot.codes[g], bins_of_frames[g]), 1)
    cw = np.concatenate((np.zeros((boot.n_boot, 1)), np.cumsum(boot.weights @ cnt, axis=1)), axis=1)
    cp = np.concatenate((np.zeros((boot.n_boot, 1)), np.cumsum(boot.weights @ pos, axis=1)), axis=1)
    out = np.full((boot.n_boot, len(budgets)), np.nan)
    for r in range(boot.n_boot):
        for i, b in enumerate(budgets):
            k = b * cw[r, -1]
            j = min(int((cw[r, 1:] < k).sum()), n_bins - 1)
            frac = (k - cw[r, j]) / (cw[r, j + 1] - cw[r, j]) if cw[r, j + 1] > cw[r, j] else 0.0
            if cp[r, -1] > 0:
                out[r, i] = (cp[r, j] + frac * (cp[r, j + 1] - cp[r, j])) / cp[r, -1]
    return out


@given(st.integers(1, 3000), st.integers(1, 5000), st.integers(0, 2**16))
@example(3000, 5000, 1)  # binned: more distinct scores than EXACT_BINS
def test_rank_bins_follow_the_scores_as_an_argsort_would(n, distinct, seed):
    """A frame's bin from a binary search among the bins' top scores equals its bin by rank
    (the argsort it replaced), for few distinct scores (a bin per tie group) and many (coarse
    cells, those holding a resample's cut split); each resample's reduction is the one its
    bins give, and within one bin's positives of the reduction over its own frames."""
    from drivefail_core.bootstrap import ClusterResamples, RankBins, score_cells

    rng = np.random.default_rng(seed)
    s = rng.integers(0, distinct, n).astype(np.float64) / distinct
    boot = ClusterResamples(np.arange(n) // 7, n_boot=5)
    ranking = Ranking(s)
    g = rng.random(n) < 0.3
    positives = np.flatnonzero(g)
    flags = g.copy()
    flags.flags.writeable = False  # a cached threshold's: its positives by cell are kept
    desc = np.sort(s)[::-1]
    for budgets in ([0.1, 0.25], [0.4], [0.0, 0.97]):
        bins = RankBins(boot, ranking, budgets)
        binned = np.repeat(np.arange(bins.n_bins), np.diff(bins.edges))
        by_rank = np.empty(n, dtype=np.int64)
        by_rank[np.argsort(s, kind="stable")] = binned[::-1]
        np.testing.assert_array_equal(bins.bin_of(np.arange(n)), by_rank)
        inner = bins.edges[(bins.edges > 0) & (bins.edges < n)]
        assert np.all(desc[inner - 1] > desc[inner])  # no tie group split
        got = bins.reduction_samples(positives)
        np.testing.assert_allclose(got, _resampled_by_bins(boot, by_rank, bins.n_bins, g, budgets),
                                   rtol=1e-12, atol=1e-12)
        for r in range(boot.n_boot):  # against the resample's own frames, ranked again
            rows = np.concatenate([np.flatnonzero(boot.codes == c).repeat(int(w))
                                   for c, w in enumerate(boot.weights[r]) if w])
            if not g[rows].any():
                continue
            exact = Ranking(s[rows]).reduction(g[rows], budgets)
            one_bin = np.bincount(by_rank[rows][g[rows]], minlength=bins.n_bins).max() / g[rows].sum()
            assert np.all(np.abs(got[r] - exact) <= one_bin + 1e-12)
        # the same bins from the score's cells kept across budgets (only split cells re-binned)
        kept = RankBins(boot, ranking, budgets, score_cells(boot, ranking))
        np.testing.assert_array_equal(kept.bin_of(np.arange(n)), by_rank)
        np.testing.assert_array_equal(kept.j, bins.j)
        np.testing.assert_array_equal(kept.frac, bins.frac)
        np.testing.assert_array_equal(kept.reduction_samples(positives), got)
        np.testing.assert_array_equal(kept.reduction_samples(positives, flags), got)  # kept, reused


@settings(max_examples=200, deadline=None)
@given(st.sampled_from([np.float32, np.float64]), st.integers(0, 400), st.integers(1, 3000),
       st.sampled_from(["uniform", "ties", "wide", "narrow", "signed"]),
       st.sampled_from(["left", "right"]), st.integers(0, 2**16))
@example(np.float64, 128, 3000, "narrow", "left", 0)   # keys beyond int64: a bucket per key
@example(np.float32, 1, 3000, "uniform", "right", 0)   # a table sized by the sorted values
@example(np.float64, 1, 3000, "signed", "left", 1)
@example(np.float32, 0, 50, "uniform", "right", 1)     # nothing to search in
def test_searchsorted_many_answers_as_numpy(dtype, n_sorted, n_keys, dist, side, seed):
    """The table lookup of ``_searchsorted_many`` gives NumPy's answer for every key: ties with
    the sorted values, −0.0 and +0.0, infinities, ranges wider than the table (buckets of many
    keys) and narrower (a bucket per key); NaN falls back to NumPy's search."""
    from drivefail_core import bootstrap

    rng = np.random.default_rng(seed)
    if dist == "uniform":
        v = rng.random(n_keys)
    elif dist == "ties":
        v = rng.integers(0, 7, n_keys) / 7.0
    elif dist == "wide":
        v = np.exp(rng.normal(0, 30, n_keys))
    elif dist == "narrow":
        v = 0.5 + rng.integers(0, 50, n_keys) * np.finfo(np.float64).eps
    else:
        v = rng.choice([-np.inf, -1.5, -0.0, 0.0, 1e-30, 2.0, np.inf], n_keys) * rng.choice([1, -1], n_keys)
    with np.errstate(over="ignore"):  # wide float32: infinities too
        v = v.astype(dtype)
    pool = np.concatenate((v, rng.random(8).astype(dtype), np.array([-0.0, 0.0], dtype)))
    a = np.sort(rng.choice(pool, n_sorted)) if n_sorted else np.zeros(0, dtype)
    v_nan = v.copy()
    v_nan[0] = np.nan
    few, bootstrap._FEW_KEYS = bootstrap._FEW_KEYS, 1  # the table path at any size
    try:
        got = bootstrap._searchsorted_many(a, v, side)
        with_nan = bootstrap._searchsorted_many(a, v_nan, side)
    finally:
        bootstrap._FEW_KEYS = few
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, np.searchsorted(a, v, side=side))
    np.testing.assert_array_equal(with_nan, np.searchsorted(a, v_nan, side=side))


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 60), st.integers(2, 30), st.sampled_from(["uniform", "ties"]),
       st.floats(0, 1), st.floats(0.5, 49.5), st.integers(0, 2**16))
@example(5, 3, "uniform", 1.0, 2.5, 0)       # every value NaN: NaN, as NumPy
@example(1, 4, "ties", 0.5, 2.5, 1)          # one resample
def test_percentile_interval_with_nans_answers_as_numpy(n, k, dist, nan_share, tail, seed):
    """The interval of 2-d samples with NaNs (a cause table's values, each missing from the
    resamples that drew none of its drives) is ``np.nanpercentile``'s, bit for bit."""
    import warnings

    from drivefail_core.bootstrap import percentile_interval

    rng = np.random.default_rng(seed)
    x = rng.random((n, k)) if dist == "uniform" else rng.integers(0, 4, (n, k)) / 3.0
    x[rng.random((n, k)) < nan_share] = np.nan
    x[0, 0] = np.nan  # the NaN path
    level = 1 - 2 * tail / 100
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        want = np.nanpercentile(x, [50 * (1 - level), 50 * (1 + level)], axis=0)
    lo, hi = percentile_interval(x, level=level)
    np.testing.assert_array_equal(lo, want[0])
    np.testing.assert_array_equal(hi, want[1])


def test_positive_rows_are_found_once_per_read_only_label_array():
    from drivefail_core.metrics import KEPT_ROWS, positive_rows

    rng = np.random.default_rng(4)
    arrays = []
    for _ in range(KEPT_ROWS + 1):
        g = rng.random(1000) < 0.2
        g.flags.writeable = False
        arrays.append(g)
    first = positive_rows(arrays[0])
    np.testing.assert_array_equal(first, np.flatnonzero(arrays[0]))
    assert positive_rows(arrays[0]) is first and not first.flags.writeable
    for g in arrays[1:]:
        positive_rows(g)
    assert positive_rows(arrays[0]) is not first  # pushed out by newer arrays: found again
    np.testing.assert_array_equal(positive_rows(arrays[0]), first)
    s = rng.random(1000)
    writeable = rng.random(1000) < 0.3  # may change later: gathered by its mask, not kept
    np.testing.assert_array_equal(Ranking(s).reduction(writeable, np.linspace(0, 1, 11)),
                                  failure_reduction(s, writeable, np.linspace(0, 1, 11)))
