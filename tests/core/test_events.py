"""Event metrics, input heuristics and cluster bootstrap against brute-force Python versions.

Every vectorised function of events.py / baselines.py / bootstrap.py is checked against a loop
that follows docs/evaluation.md word by word; then the new metrics.json keys are reproduced from
frames.parquet with the public API, and the heuristics are shown to be causal.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import drivefail_core
from drivefail_core import (
    Ranking, alarm_threshold_for_far, budget_threshold, cluster_bootstrap, compute_metrics,
    episodes, f_beta, failure_flags, failure_reduction, false_alarm_curve, false_alarms,
    false_alarms_per_hour, fresh_onsets, horizon_flags, onset_recall, onset_reduction, open_run,
    persistence, safety_gain, speed_change, steer_magnitude, steer_rate,
)
from drivefail_core import bootstrap
from drivefail_core.baselines import (
    MISSING_SCORE, THRESHOLD_BASELINES, baseline_scores, input_baselines, mc_sigma_score,
    method_scores, normalised_error, threshold_baselines,
)
from drivefail_core.bootstrap import (
    ClusterResamples, RankBins, onset_recall_interval, percentile_interval, rank_metric_samples,
    reduction_interval,
)
from drivefail_core.events import alarm_thresholds, onset_lead
from drivefail_core.metrics import handover_table
from drivefail_core.testing import synthetic_frames, synthetic_heads, write_synthetic_run

EXAMPLES = settings(max_examples=150, deadline=None)


# --- brute-force references -----------------------------------------------------------------------

def drive_bounds(seg):
    """(start, end) row of every frame's drive: runs of equal ids."""
    n = len(seg)
    start, end = [0] * n, [0] * n
    for t in range(n):
        s = t
        while s > 0 and seg[s - 1] == seg[t]:
            s -= 1
        e = t
        while e < n - 1 and seg[e + 1] == seg[t]:
            e += 1
        start[t], end[t] = s, e
    return start, end


def brute_runs(flags, seg):
    out, t, n = [], 0, len(flags)
    while t < n:
        if flags[t]:
            u = t
            while u + 1 < n and flags[u + 1] and seg[u + 1] == seg[t]:
                u += 1
            out.append((t, u + 1))
            t = u + 1
        else:
            t += 1
    return out


def brute_onsets(flags, seg, gap):
    start, _ = drive_bounds(seg)
    return [bool(flags[t]) and t - gap >= start[t] and not any(flags[t - gap:t])
            for t in range(len(flags))]


def brute_recall(alarms, onsets, seg, lead):
    start, _ = drive_bounds(seg)
    rows = [t for t in range(len(onsets)) if onsets[t]]
    if not rows:
        return math.nan
    hit = [any(alarms[u] for u in range(max(t - lead, start[t]), t)) for t in rows]
    return sum(hit) / len(rows)


def brute_false(alarms, flags, seg, horizon):
    _, end = drive_bounds(seg)
    runs = brute_runs(alarms, seg)
    false = [not any(flags[u] for u in range(a, min(b - 1 + horizon, end[a]) + 1)) for a, b in runs]
    return len(runs), sum(false)


def brute_lag(x, k, seg):
    start, _ = drive_bounds(seg)
    return [x[t - k] if t - k >= start[t] else None for t in range(len(x))]


# --- strategies -----------------------------------------------------------------------------------

@st.composite
def drives(draw, max_drives=4, max_len=25, elements=st.booleans()):
    lengths = draw(st.lists(st.integers(1, max_len), min_size=1, max_size=max_drives))
    seg = np.repeat(np.arange(len(lengths)), lengths)
    values = draw(st.lists(elements, min_size=len(seg), max_size=len(seg)))
    return np.array(values), seg


def aligned(data, seg, elements=st.booleans(), dtype=None):
    """One drawn value per frame of ``seg``."""
    return np.array(data.draw(st.lists(elements, min_size=len(seg), max_size=len(seg))), dtype=dtype)


# bursty failures: runs of 1s, as failures come
bursts = drives(elements=st.sampled_from([0, 0, 0, 1, 1]).map(bool))


# --- episodes, onsets, recall ----------------------------------------------------------------------

@EXAMPLES
@given(bursts)
def test_episodes_are_maximal_runs_within_drives(case):
    g, seg = case
    start, stop = episodes(g, seg)
    assert list(zip(start.tolist(), stop.tolist())) == brute_runs(g.tolist(), seg.tolist())


@EXAMPLES
@given(bursts, st.integers(0, 10))
def test_fresh_onsets_match_loop(case, gap):
    g, seg = case
    assert fresh_onsets(g, seg, gap).tolist() == brute_onsets(g.tolist(), seg.tolist(), gap)


def test_fresh_onset_needs_gap_inside_its_drive():
    g = np.array([1, 0, 0, 0, 1, 0, 0, 0, 0, 1], dtype=bool)
    assert np.flatnonzero(fresh_onsets(g, None, gap=3)).tolist() == [4, 9]  # row 0: no known past
    assert np.flatnonzero(fresh_onsets(g, None, gap=4)).tolist() == [9]  # row 4: row 0 failed
    g2 = np.array([0, 0, 0, 1, 0, 0, 0, 1], dtype=bool)
    assert np.flatnonzero(fresh_onsets(g2, None, gap=3)).tolist() == [3, 7]
    g3, seg = np.array([0, 0, 0, 0, 0, 0, 1, 0], dtype=bool), np.array([0, 0, 0, 0, 1, 1, 1, 1])
    assert np.flatnonzero(fresh_onsets(g3, None, gap=3)).tolist() == [6]
    assert np.flatnonzero(fresh_onsets(g3, seg, gap=3)).tolist() == []  # its drive starts at 4
    assert fresh_onsets(g2, None, gap=0).tolist() == g2.tolist()


@EXAMPLES
@given(drives(max_len=30), st.data())
def test_onset_recall_matches_loop(case, data):
    alarms, seg = case
    g = aligned(data, seg)
    onsets = fresh_onsets(g, seg, 3)
    leads = [0, 1, 2, 4, 8, 12]
    got = onset_recall(alarms, onsets, seg, leads)
    want = [brute_recall(alarms.tolist(), onsets.tolist(), seg.tolist(), L) for L in leads]
    np.testing.assert_allclose(got, want, equal_nan=True)
    assert onset_recall(alarms, onsets, seg, 4) == pytest.approx(want[3], nan_ok=True)


def test_onset_recall_is_strictly_before_the_onset():
    onsets = np.array([0, 0, 0, 0, 1, 0], dtype=bool)
    at_onset = np.array([0, 0, 0, 0, 1, 0], dtype=bool)
    just_before = np.array([0, 0, 0, 1, 0, 0], dtype=bool)
    assert onset_recall(at_onset, onsets, None, 4) == 0.0
    assert onset_recall(just_before, onsets, None, [0, 1]).tolist() == [0.0, 1.0]
    assert math.isnan(onset_recall(just_before, np.zeros(6, bool), None, 1))
    assert onset_lead(just_before, onsets).tolist() == [1.0]


# --- false alarms ---------------------------------------------------------------------------------

@EXAMPLES
@given(bursts, st.data(), st.integers(0, 9))
def test_false_alarms_and_their_curve_match_loop(case, data, horizon):
    g, seg = case
    hours = (~g).sum() / 4 / 3600
    alarms = aligned(data, seg)
    n_runs, n_false = brute_false(alarms.tolist(), g.tolist(), seg.tolist(), horizon)
    assert false_alarms(alarms, g, seg, horizon) == (n_runs, n_false)
    want = n_false / hours if hours else math.nan
    assert false_alarms_per_hour(alarms, g, seg, horizon) == pytest.approx(want, nan_ok=True)
    # the curve: the same count at every threshold of a score at once
    scores = aligned(data, seg, st.integers(0, 6), float)
    values, rate = false_alarm_curve(scores, g, seg, horizon)
    assert values.tolist() == sorted(set(scores.tolist())) + [math.inf]
    for v, r in zip(values, rate):
        n_false = brute_false((scores >= v).tolist(), g.tolist(), seg.tolist(), horizon)[1]
        if hours:
            assert r == pytest.approx(n_false / hours)
        else:
            assert math.isnan(r)


@EXAMPLES
@given(bursts, st.data(), st.sampled_from([0.0, 100.0, 400.0, 2000.0, 1e5]))
def test_alarm_threshold_for_far_is_the_lowest_safe_threshold(case, data, far):
    g, seg = case
    scores = aligned(data, seg, st.integers(0, 6), float)
    hours = (~g).sum() / 4 / 3600
    if hours == 0:
        with pytest.raises(drivefail_core.DrivefailError, match="failure-free"):
            alarm_threshold_for_far(scores, g, seg, far)
        return
    got = alarm_threshold_for_far(scores, g, seg, far)
    candidates = sorted(set(scores.tolist())) + [math.inf]
    rate = {v: brute_false((scores >= v).tolist(), g.tolist(), seg.tolist(), 8)[1] / hours
            for v in candidates}
    want = math.inf
    for v in reversed(candidates):  # from the strictest down, while every stricter one is ok
        if rate[v] > far:
            break
        want = v
    assert got == want
    assert false_alarms_per_hour(scores >= got, g, seg) <= far


def test_f_beta():
    assert f_beta(10, 0, 0) == 1.0
    assert f_beta(5, 5, 0) == pytest.approx(10 * 5 / (10 * 5 + 9 * 5))
    assert f_beta(5, 5, 10) == pytest.approx(5 / (5 + 0.9 * 5 + 0.1 * 10))  # design's form
    assert math.isnan(f_beta(0, 0, 0)) and f_beta(0, 3, 1) == 0.0


def test_budget_threshold_and_onset_reduction():
    s = np.array([5, 4, 4, 3, 2, 1.0])
    assert budget_threshold(s, 0.0) == math.inf
    assert budget_threshold(s, 1 / 6) == 5 and budget_threshold(s, 2 / 6) == 4
    assert budget_threshold(s, 0.5) == 4 and budget_threshold(s, 4 / 6) == 3
    assert budget_threshold(s, 1.0) == 1
    g = np.array([0, 0, 0, 1, 1, 0], dtype=bool)
    np.testing.assert_allclose(onset_reduction(s, g, [0.25, 0.5], gap=3),
                               Ranking(s).reduction(fresh_onsets(g, None, 3), [0.25, 0.5]))


# --- input heuristics -----------------------------------------------------------------------------

@EXAMPLES
@given(drives(max_len=12, elements=st.floats(-40, 40, allow_nan=False)), st.data())
def test_heuristics_match_loop(case, data):
    a, seg = case
    n = len(a)
    floats = st.lists(st.floats(-40, 40, allow_nan=False), min_size=n, max_size=n)
    ap, s, sp = (np.array(data.draw(floats)) for _ in range(3))
    t_a, t_s = data.draw(st.sampled_from([(5.0, 2.0), (0.5, 10.0), (0.0, 3.0)]))
    lag1, lag2 = brute_lag(a.tolist(), 1, seg.tolist()), brute_lag(a.tolist(), 2, seg.tolist())
    slag1, slag2 = brute_lag(s.tolist(), 1, seg.tolist()), brute_lag(s.tolist(), 2, seg.tolist())
    want_rate = [MISSING_SCORE if y is None or x is None else abs(x - y) for x, y in zip(lag1, lag2)]
    want_mag = [MISSING_SCORE if x is None else abs(x) for x in lag1]
    want_speed = [MISSING_SCORE if y is None or x is None else abs(x - y) for x, y in zip(slag1, slag2)]
    np.testing.assert_allclose(steer_rate(a, seg), want_rate)
    np.testing.assert_allclose(steer_magnitude(a, seg), want_mag)
    np.testing.assert_allclose(speed_change(s, seg), want_speed)
    g = failure_flags(a, ap, s, sp, t_a, t_s)
    e = normalised_error(a, ap, s, sp, t_a, t_s)
    assert ((e >= 1) == g).all()  # g is exactly e ≥ 1
    start, _ = drive_bounds(seg.tolist())
    want_p = [MISSING_SCORE if t - 1 < start[t] else g[t - 1] + 1 - 1 / (1 + e[t - 1])
              for t in range(n)]
    got = persistence(a, ap, s, sp, t_a, t_s, seg)
    assert got.dtype == np.float32  # the float64 figure rounded once
    np.testing.assert_array_equal(got, np.asarray(want_p, dtype=np.float64).astype(np.float32))
    # ranks: every frame after a failing frame above every frame after a safe one
    after_fail = np.array([t - 1 >= start[t] and g[t - 1] for t in range(n)], dtype=bool)
    if after_fail.any() and (~after_fail).any():
        assert got[after_fail].min() > got[~after_fail].max()


def test_heuristics_restart_after_a_gap_in_t():
    a = np.array([0.0, 1.0, 3.0, 6.0, 10.0])
    t = np.array([0.0, 0.25, 0.5, 1.5, 1.75])  # a 1 s gap before row 3
    assert steer_rate(a, None, t=t).tolist() == [MISSING_SCORE, MISSING_SCORE, 1.0, MISSING_SCORE,
                                                 MISSING_SCORE]
    assert steer_magnitude(a, None, t=t).tolist() == [MISSING_SCORE, 0.0, 1.0, MISSING_SCORE, 6.0]


def test_mc_sigma_is_threshold_aware_and_optional():
    np.testing.assert_allclose(mc_sigma_score([1.0, 2.0], [0.5, 0.0], 5.0, 2.0), [0.45, 0.4])
    frames = synthetic_frames(200, n_drives=2, seed=1, grid=False)
    assert list(baseline_scores(frames, 5.0, 2.0)) == ["steer_rate", "steer_mag", "speed_change",
                                                        "persistence"]
    frames["mc_sigma_steer_deg"], frames["mc_sigma_speed_kmh"] = 1.0, 0.5
    scores = baseline_scores(frames, 5.0, 2.0)
    assert list(scores)[-1] == "mc_sigma" and np.allclose(scores["mc_sigma"], 1 / 5 + 0.5 / 2)


def test_method_scores_take_a_thresholds_own_scores_made_before():
    """The app makes a threshold's own scores once for every head (``per_threshold``): the
    same scores, in metrics.json's order, as when method_scores makes them."""
    frames = synthetic_frames(300, n_drives=2, seed=2)
    frames["mc_sigma_steer_deg"], frames["mc_sigma_speed_kmh"] = 1.0, 0.5
    col = "hazard_ta5_ts2"
    plain = method_scores(frames, col, 6.5, 2.0)
    per = threshold_baselines(frames, 6.5, 2.0)
    assert set(per) == set(THRESHOLD_BASELINES)
    given = method_scores(frames, col, 6.5, 2.0, per_threshold=per)
    assert list(given) == list(plain)
    for name in plain:
        np.testing.assert_array_equal(given[name], plain[name])
    assert given["persistence"] is per["persistence"]


def test_heuristics_are_causal():
    """Issue 10, item 6: changing the signals at or after t leaves every score at t unchanged."""
    frames = synthetic_frames(600, n_drives=2, seed=3, grid=False)
    frames["mc_sigma_steer_deg"] = np.abs(np.random.default_rng(0).normal(1, 0.3, len(frames)))
    frames["mc_sigma_speed_kmh"] = np.abs(np.random.default_rng(1).normal(1, 0.3, len(frames)))
    before = baseline_scores(frames, 5.0, 2.0)
    rng = np.random.default_rng(7)
    for t in (0, 1, 2, 3, 150, 299, 300, 301, 302, 450, 599):
        changed = frames.copy()
        later = changed.index >= t
        for col in ("steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh"):
            changed.loc[later, col] = changed.loc[later, col] + rng.normal(0, 20, later.sum())
        changed.loc[changed.index > t, ["mc_sigma_steer_deg", "mc_sigma_speed_kmh"]] = 9.0
        after = baseline_scores(changed, 5.0, 2.0)
        for name in before:
            assert np.array_equal(before[name][: t + 1], after[name][: t + 1]), (name, t)
        # and the scores do read the past: the change shows up later
        if t < 598:
            assert not np.array_equal(before["steer_mag"][t + 1:], after["steer_mag"][t + 1:])


# --- bootstrap ------------------------------------------------------------------------------------

def _ranked_case(data, n_drives=(1, 5), max_len=20, values=5):
    lengths = data.draw(st.lists(st.integers(1, max_len), min_size=n_drives[0], max_size=n_drives[1]))
    n = sum(lengths)
    seg = np.repeat(np.arange(len(lengths)), lengths)
    scores = np.array(data.draw(st.lists(st.integers(0, values), min_size=n, max_size=n)), float)
    g = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    return seg, scores, g


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_reduction_fast_path_equals_generic_bootstrap(data):
    seg, scores, g = _ranked_case(data)
    budgets = np.array([0.0, 0.1, 0.25, 0.4, 1.0])

    def stat(rows, segment):
        return Ranking(scores[rows]).reduction(g[rows], budgets)

    same_interval(reduction_interval(scores, g, seg, budgets, n_boot=40, seed=3),
                  cluster_bootstrap(stat, seg, n_boot=40, seed=3), failure_reduction(scores, g, budgets))


def same_interval(fast, generic, estimate):
    """The vectorised path gives the generic bootstrap's interval, and it holds the estimate."""
    (flo, fhi), (lo, hi) = fast, generic
    np.testing.assert_allclose(flo, lo, atol=1e-12, equal_nan=True)
    np.testing.assert_allclose(fhi, hi, atol=1e-12, equal_nan=True)
    ok = np.isfinite(estimate)
    assert (flo[ok] <= estimate[ok] + 1e-12).all() and (estimate[ok] <= fhi[ok] + 1e-12).all()


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_onset_recall_fast_path_equals_generic_bootstrap(data):
    seg, scores, g = _ranked_case(data, max_len=30)
    alarms = scores >= 3
    onsets = fresh_onsets(g, seg, 2)
    leads = [1, 4, 8]

    def stat(rows, segment):  # onsets are recomputed inside the resample: same drives, same onsets
        return onset_recall(alarms[rows], fresh_onsets(g[rows], segment, 2), segment, leads)

    same_interval(onset_recall_interval(alarms, onsets, seg, leads, n_boot=40, seed=5),
                  cluster_bootstrap(stat, seg, n_boot=40, seed=5), onset_recall(alarms, onsets, seg, leads))


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_rank_metrics_fast_path_equals_generic_bootstrap(data):
    seg, scores, g = _ranked_case(data)
    boot = ClusterResamples(seg, n_boot=40, seed=7)
    est = np.array(Ranking(scores).rank_metrics(g))

    def stat(rows, segment):
        return np.array(Ranking(scores[rows]).rank_metrics(g[rows]))

    same_interval(boot.interval(rank_metric_samples(boot, scores, g), est),
                  cluster_bootstrap(stat, seg, n_boot=40, seed=7), est)


def test_rank_metrics_beyond_exact_bins_stay_within_the_bound(monkeypatch):
    """Past EXACT_BINS groups the frames of a bin count as tied: AUROC moves by at most about
    1 / bins, AP likewise little; with every group exact they are the generic bootstrap's."""
    rng = np.random.default_rng(4)
    seg = np.repeat(np.arange(6), 400)
    scores = rng.random(len(seg))
    g = rng.random(len(seg)) < 0.3 + 0.4 * (scores > 0.7)
    boot = ClusterResamples(seg, n_boot=30, seed=2)
    exact = rank_metric_samples(boot, scores, g)
    monkeypatch.setattr(bootstrap, "EXACT_BINS", 64)
    binned = rank_metric_samples(boot, scores, g)
    np.testing.assert_allclose(binned, exact, atol=1.5 / 64)
    assert not np.allclose(binned, exact, atol=1e-12)  # the binned path did run


def test_bootstrap_is_seeded_and_resamples_clusters():
    seg, scores, g = (np.repeat(np.arange(6), 50), np.random.default_rng(0).random(300),
                      np.random.default_rng(1).random(300) < 0.3)
    a = reduction_interval(scores, g, seg, [0.25], n_boot=50, seed=11)
    b = reduction_interval(scores, g, seg, [0.25], n_boot=50, seed=11)
    c = reduction_interval(scores, g, seg, [0.25], n_boot=50, seed=12)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    boot = ClusterResamples(seg, n_boot=50, seed=11)
    assert boot.weights.shape == (50, 6) and (boot.weights.sum(axis=1) == 6).all()
    # one drive: every resample is that drive, the interval is the point
    lo, hi = reduction_interval(scores, g, np.zeros(300), [0.25], n_boot=20)
    assert lo[0] == hi[0] == pytest.approx(failure_reduction(scores, g, 0.25))


def test_rank_bins_are_exact_at_the_whole_sample_when_binned(monkeypatch):
    """Beyond EXACT_BINS tie groups the bins are coarse, but each budget's own cut stays exact."""
    monkeypatch.setattr(bootstrap, "EXACT_BINS", 4)
    monkeypatch.setattr(bootstrap, "COARSE_BINS", 3)
    monkeypatch.setattr(bootstrap, "FINE_BINS", 2)
    rng = np.random.default_rng(2)
    seg = np.repeat(np.arange(4), 250)
    scores = np.round(rng.random(1000), 2)
    g = rng.random(1000) < 0.2
    budgets = [0.1, 0.25, 0.4]
    boot = ClusterResamples(seg, n_boot=1)
    boot.weights = np.ones((1, 4))
    bins = RankBins(boot, scores, budgets)
    assert bins.n_bins < 100
    np.testing.assert_allclose(bins.reduction_samples(np.flatnonzero(g))[0],
                               failure_reduction(scores, g, budgets), atol=1e-12)


def test_bootstrap_over_episodes():
    """Clusters can be episodes: one id per item, here per onset (each in its own episode)."""
    rng = np.random.default_rng(4)
    g = np.repeat(rng.random(400) < 0.3, 3)  # bursts
    seg = np.repeat(np.arange(4), 300)
    onsets = fresh_onsets(g, seg, 2)
    episode_of_frame = np.cumsum(np.concatenate(([True], g[1:] & ~g[:-1])))  # grows at each start
    alarms = np.roll(g, -1) & ~g  # an alarm just before each episode
    est = onset_recall(alarms, onsets, seg, 1)
    lo, hi = onset_recall_interval(alarms, onsets, seg, 1, clusters=episode_of_frame, n_boot=50)
    assert lo <= est <= hi and est == 1.0
    rows = np.flatnonzero(onsets)
    generic = cluster_bootstrap(lambda r, s: float(np.mean(rows[r] % 2)), episode_of_frame[rows],
                                n_boot=50, seed=1)
    assert generic == cluster_bootstrap(lambda r, s: float(np.mean(rows[r] % 2)),
                                        episode_of_frame[rows], n_boot=50, seed=1)


def test_bad_alarm_thresholds_are_one_clear_error():
    frames = synthetic_frames(200, n_drives=1, seed=0, grid=False)
    meta = {"hazard_heads": synthetic_heads(grid=False)}
    for bad in ([1, 2], {"heads": {"hazard_ta5_ts2": {"learned": "high"}}}):
        with pytest.raises(drivefail_core.DrivefailError, match="alarm_thresholds"):
            compute_metrics(frames, {**meta, "alarm_thresholds": bad})


def test_percentile_interval_reaches_the_estimate():
    assert percentile_interval(np.arange(100.0)) == pytest.approx((2.475, 96.525))
    assert percentile_interval([1.0, 2.0, 3.0], estimate=5.0)[1] == 5.0
    lo, hi = percentile_interval(np.full((5, 2), np.nan), estimate=[0.1, np.nan])
    assert np.isnan(lo).all() and np.isnan(hi).all()


# --- metrics.json -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    return write_synthetic_run(root, "ev", n_frames=3000, n_drives=4, seed=4, grid=True)


@pytest.fixture(scope="module")
def demo_like(tmp_path_factory):
    """A run with every score column a demo run has (signals-only, now heads, σ, ensemble)."""
    root = tmp_path_factory.mktemp("data")
    return write_synthetic_run(root, "all", n_frames=2400, n_drives=5, seed=3, grid=False,
                               predictors=True)


ALL_METHODS = ["learned", "signals_only", "learned_now", "signals_only_now", "mc_dropout",
               "mc_sigma", "ensemble", "steer_rate", "steer_mag", "speed_change", "persistence"]


def test_every_predictor_column_is_a_method_and_reproduces(demo_like):
    """Each score column of frames.parquet is ranked, and its curves, event metrics and
    intervals (the gain's, the false-alarm rate's, F3's, AUROC's) reproduce from the frames
    with the public API and the generic drive bootstrap."""
    run = open_run(demo_like.path)
    frames, m = run.frames, run.metrics
    assert compute_metrics(frames, run.meta) == m
    assert m["evidence"]["methods"] == ALL_METHODS
    assert m["evidence"]["bootstrap"]["budgets"] == m["budgets"]
    budgets = np.array(m["budgets"])
    drive = frames["drive_id"].to_numpy()
    codes = pd_codes(drive)
    for head, th in zip(run.hazard_heads, m["thresholds"]):
        c, t_a, t_s = head["column"], head["t_a"], head["t_s"]
        g = failure_flags(frames["steer_deg"], frames["steer_pred_deg"], frames["speed_kmh"],
                          frames["speed_pred_kmh"], t_a, t_s)
        scores = {"learned": frames[c], "signals_only": frames["signals_" + c],
                  "learned_now": frames["now_" + c], "signals_only_now": frames["signals_now_" + c],
                  "mc_dropout": frames["mc_score"],
                  "mc_sigma": mc_sigma_score(frames["mc_sigma_steer_deg"], frames["mc_sigma_speed_kmh"], t_a, t_s),
                  "ensemble": frames["ensemble_score"], **input_baselines(frames),
                  "persistence": persistence(frames["steer_deg"], frames["steer_pred_deg"],
                                             frames["speed_kmh"], frames["speed_pred_kmh"], t_a, t_s,
                                             drive, t=frames["t"])}
        assert list(th["safety_gain"]) == ALL_METHODS
        onsets = fresh_onsets(g, drive)
        labels = horizon_flags(onsets, m=8, segment=drive)
        iv = th["intervals"]
        for name, s in scores.items():
            s = np.asarray(s, dtype=np.float64)
            r = failure_reduction(s, g, budgets)
            np.testing.assert_allclose(th["reduction"][name], r)
            np.testing.assert_allclose(th["onset_reduction"][name], onset_reduction(s, g, budgets, drive))
            # the gain's interval: the gains of the reduction interval's ends (gain is increasing
            # in the reduction at a fixed budget), the reduction's from the drive bootstrap
            lo, hi = iv["reduction"][name]["0.25"]
            assert iv["safety_gain"][name]["0.25"] == [
                _json(safety_gain(lo, 0.25)), _json(safety_gain(hi, 0.25))]
            i25 = int(np.flatnonzero(np.isclose(budgets, 0.25))[0])

            def red_stat(rows, segment):
                return Ranking(s[rows]).reduction(g[rows], 0.25)

            np.testing.assert_allclose([lo, hi], cluster_bootstrap(red_stat, codes, n_boot=200, seed=0),
                                       atol=0.01)  # RankBins: binned beyond 2048 distinct scores
            assert lo <= r[i25] <= hi
            # false alarms per hour and F3 at the top-25 % alarms, the threshold held fixed
            cut = th["events"]["by_budget"]["0.25"][name]["threshold"]
            alarms = s >= cut

            def event_stat(rows, segment):
                a, gg = alarms[rows], g[rows]
                on = fresh_onsets(gg, segment)
                n_on = int(on.sum())
                tp = round(onset_recall(a, on, segment, 8) * n_on) if n_on else 0
                nf = false_alarms(a, gg, segment)[1]
                return np.array([false_alarms_per_hour(a, gg, segment), f_beta(tp, n_on - tp, nf)])

            (far_lo, f3_lo), (far_hi, f3_hi) = cluster_bootstrap(event_stat, codes, n_boot=200, seed=0)
            ev_iv = iv["events"]["by_budget"]["0.25"][name]
            assert ev_iv["false_alarms_per_hour"] == pytest.approx([far_lo, far_hi])
            assert ev_iv["f3"]["2"] == pytest.approx([f3_lo, f3_hi], nan_ok=True)
            # AUROC / AUPRC of "an onset within 2 s"
            auroc, auprc = Ranking(s).rank_metrics(labels)
            assert th["events"]["onset_warning"][name] == {"auroc": pytest.approx(auroc),
                                                           "auprc": pytest.approx(auprc)}

            def rank_stat(rows, segment):
                return np.array(Ranking(s[rows]).rank_metrics(labels[rows]))

            lo, hi = cluster_bootstrap(rank_stat, codes, n_boot=200, seed=0)
            w_iv = iv["onset_warning"][name]
            assert [w_iv["auroc"], w_iv["auprc"]] == [pytest.approx([lo[0], hi[0]]),
                                                      pytest.approx([lo[1], hi[1]])]


def _json(v):
    return float(v) if math.isfinite(v) else None


def pd_codes(drive):
    import pandas as pd

    return pd.factorize(drive)[0]


def test_new_metrics_reproduce_from_frames_with_the_public_api(stored):
    run = open_run(stored.path)
    frames, m = run.frames, run.metrics
    assert compute_metrics(frames, run.meta) == m
    budgets = np.array(m["budgets"])
    drive = frames["drive_id"]
    base = input_baselines(frames)
    assert m["evidence"]["methods"] == ["learned", "mc_dropout", "steer_rate", "steer_mag",
                                        "speed_change", "persistence"]
    for head, th in zip(run.hazard_heads, m["thresholds"]):
        g = failure_flags(frames["steer_deg"], frames["steer_pred_deg"], frames["speed_kmh"],
                          frames["speed_pred_kmh"], head["t_a"], head["t_s"])
        p = persistence(frames["steer_deg"], frames["steer_pred_deg"], frames["speed_kmh"],
                        frames["speed_pred_kmh"], head["t_a"], head["t_s"], drive, t=frames["t"])
        scores = {"learned": frames[head["column"]].to_numpy(),
                  "mc_dropout": frames["mc_score"].to_numpy(), **base, "persistence": p}
        for name, s in scores.items():
            np.testing.assert_allclose(th["reduction"][name], failure_reduction(s, g, budgets))
        if head["kind"] == "grid":
            assert "events" not in th and "intervals" not in th
            continue
        onsets = fresh_onsets(g, drive)
        ev = th["events"]
        start, _ = episodes(g, drive)
        assert ev["n_episodes"] == len(start) and ev["n_onsets"] == onsets.sum()
        for name, s in scores.items():
            np.testing.assert_allclose(th["onset_reduction"][name], onset_reduction(s, g, budgets, drive))
            for b in ("0.1", "0.25", "0.4"):
                cut = budget_threshold(s, float(b))
                entry = ev["by_budget"][b][name]
                assert entry["threshold"] == pytest.approx(cut)
                alarms = s >= cut
                assert entry["onset_recall"]["2"] == pytest.approx(onset_recall(alarms, onsets, drive, 8))
                assert entry["onset_recall"]["0.5"] == pytest.approx(onset_recall(alarms, onsets, drive, 2))
                assert (entry["n_alarms"], entry["n_false_alarms"]) == false_alarms(alarms, g, drive)
                assert entry["false_alarms_per_hour"] == pytest.approx(false_alarms_per_hour(alarms, g, drive))
                tp = round(entry["onset_recall"]["3"] * ev["n_onsets"])
                assert entry["f3"]["3"] == pytest.approx(f_beta(tp, ev["n_onsets"] - tp, entry["n_false_alarms"]))
                for lead, (lo, hi) in th["intervals"]["onset_recall"]["by_budget"][b][name].items():
                    assert lo <= entry["onset_recall"][lead] <= hi
            iv = th["intervals"]["reduction"][name]
            for b, (lo, hi) in iv.items():
                assert lo <= th["reduction"][name][m["budgets"].index(float(b))] <= hi
        assert th["intervals"]["reduction"]["regular_interval"]["0.25"] == [0.25, 0.25]


def test_existing_keys_are_unchanged(stored):
    """The evidence is additive: what metrics.json held before is computed as before."""
    frames, m = stored.frames, stored.metrics
    budgets = np.array(m["budgets"])
    for head, th in zip(stored.hazard_heads, m["thresholds"]):
        g = failure_flags(frames["steer_deg"], frames["steer_pred_deg"], frames["speed_kmh"],
                          frames["speed_pred_kmh"], head["t_a"], head["t_s"])
        old = handover_table(g, budgets, {"learned": frames[head["column"]].to_numpy(),
                                          "mc_dropout": frames["mc_score"].to_numpy()})
        for k, v in old.items():
            assert th["reduction"][k] == [float(x) if math.isfinite(x) else None for x in v]
        assert {"t_a", "t_s", "column", "kind", "n_failures", "failure_rate", "reduction",
                "safety_gain", "warning"} <= set(th)


def test_alarm_thresholds_from_dataset_2(tmp_path):
    """Thresholds are chosen on Dataset 2 (here another synthetic table) and applied to 3."""
    heads = synthetic_heads(grid=False)
    d2 = synthetic_frames(2400, n_drives=3, seed=8, grid=False)
    chosen = alarm_thresholds(d2, heads, far_per_hour=60.0)
    assert chosen["far_per_hour"] == 60.0 and set(chosen["heads"]) == {h["column"] for h in heads}
    head = heads[0]
    g2 = failure_flags(d2["steer_deg"], d2["steer_pred_deg"], d2["speed_kmh"], d2["speed_pred_kmh"],
                       head["t_a"], head["t_s"])
    v = chosen["heads"][head["column"]]["learned"]
    assert false_alarms_per_hour(d2[head["column"]].to_numpy() >= v, g2, d2["drive_id"]) <= 60.0
    json.dumps(chosen, allow_nan=False)
    run = write_synthetic_run(tmp_path, "fixed", n_frames=2400, n_drives=3, seed=9, grid=False,
                              meta={"alarm_thresholds": chosen})
    m = run.metrics
    assert m["evidence"]["far_per_hour"] == 60.0
    th = m["thresholds"][0]
    fixed = th["events"]["at_alarm_threshold"]["learned"]
    assert fixed["threshold"] == v
    f = run.frames
    g3 = failure_flags(f["steer_deg"], f["steer_pred_deg"], f["speed_kmh"], f["speed_pred_kmh"],
                       head["t_a"], head["t_s"])
    onsets = fresh_onsets(g3, f["drive_id"])
    alarms = f[head["column"]].to_numpy() >= v
    assert fixed["onset_recall"]["1"] == pytest.approx(onset_recall(alarms, onsets, f["drive_id"], 4))
    assert set(th["intervals"]["onset_recall"]["at_alarm_threshold"]) == set(th["events"]["at_alarm_threshold"])
    assert compute_metrics(f, run.meta) == m


def test_new_names_are_public():
    for name in ("episodes", "fresh_onsets", "onset_recall", "onset_reduction", "false_alarms",
                 "false_alarms_per_hour", "alarm_threshold_for_far", "cluster_bootstrap",
                 "steer_rate", "persistence", "baseline_scores"):
        assert name in drivefail_core.__all__, name
        assert getattr(drivefail_core, name) is not None


def test_evidence_for_every_head_when_none_is_a_paper_head():
    frames = synthetic_frames(800, n_drives=2, seed=6, grid=False)
    meta = {"hazard_heads": [{"column": "hazard_ta7_ts3", "t_a": 7.5, "t_s": 3.0}]}  # kind grid
    m = compute_metrics(frames, meta)
    assert m["thresholds"][0]["kind"] == "grid" and "events" in m["thresholds"][0]
    json.dumps(m, allow_nan=False)
    perfect = frames.assign(steer_pred_deg=frames["steer_deg"], speed_pred_kmh=frames["speed_kmh"])
    m0 = compute_metrics(perfect, {"hazard_heads": synthetic_heads(grid=False)})
    json.dumps(m0, allow_nan=False)
    ev = m0["thresholds"][0]["events"]
    assert ev["n_onsets"] == 0 and ev["by_budget"]["0.25"]["learned"]["onset_recall"]["2"] is None
    assert m0["thresholds"][0]["intervals"]["reduction"]["learned"]["0.25"] == [None, None]


def test_report_shows_the_fair_evidence(stored):
    from drivefail_core.paper import format_report

    out = format_report(stored)
    assert "Fair evidence: every method at 10, 25 and 40 % budgets" in out
    assert not [line for line in out.splitlines() if line != line.rstrip()]
    th = stored.metrics["thresholds"][0]
    i = stored.metrics["budgets"].index(0.25)
    lines = out.splitlines()
    block = lines.index("   at 25% manual driving")  # the first threshold's 25 % block
    rows = {}
    for line in lines[block + 2:]:
        if not line.startswith("    "):
            break
        rows.setdefault(line.split()[0], line)
    learned = rows["learned"]
    lo, hi = th["intervals"]["reduction"]["learned"]["0.25"]
    assert learned.split()[1] == f"{th['reduction']['learned'][i]:.1%}"
    assert f"[{lo * 100:.1f}, {hi * 100:.1f}]" in learned
    recall = th["events"]["by_budget"]["0.25"]["learned"]["onset_recall"]["2"]
    assert f"{recall:.1%}" in learned
    glo, ghi = th["intervals"]["safety_gain"]["learned"]["0.25"]
    assert f"[{glo * 100:+.1f}, {ghi * 100:+.1f}]" in learned
    far_lo, far_hi = th["intervals"]["events"]["by_budget"]["0.25"]["learned"]["false_alarms_per_hour"]
    assert f"[{far_lo:.1f}, {far_hi:.1f}]" in learned
    assert rows["persistence"].startswith("    persistence *")
    assert f"{th['onset_reduction']['steer_rate'][i]:.1%}" in rows["steer_rate"]
    # the honest headline: failure rate, oracle and learned ÷ oracle beside each gain
    assert "gains over datasets with different base rates do not compare" in out
    rest = lines[lines.index(next(line for line in lines if "learned÷oracle" in line)) + 1:]
    at25 = next(line for line in rest if " 25% " in line)
    r, o = th["reduction"]["learned"][i], th["reduction"]["oracle"][i]
    assert f"{th['failure_rate']:.1%}" in at25 and f"{o:.1%}" in at25 and f"{r / o:.1%}" in at25
    assert "intervals understate the uncertainty" in out  # 4 drives
    old = dict(stored.metrics, thresholds=[{k: v for k, v in t.items() if k not in
                                            ("events", "intervals", "onset_reduction")}
                                           for t in stored.metrics["thresholds"]])

    class Old:
        run_id, path, meta, metrics = stored.run_id, stored.path, stored.meta, old

    assert "not in this run's metrics.json" in format_report(Old())


def test_threshold_metrics_is_one_entry_of_compute_metrics(demo_like):
    """The app's per-selection figures: one head's entry, from any frames table, as
    compute_metrics writes it; without intervals it is the same entry less them."""
    from drivefail_core import threshold_metrics

    frames, m = demo_like.frames, demo_like.metrics
    head = demo_like.hazard_heads[1]
    assert threshold_metrics(frames, head, demo_like.meta) == m["thresholds"][1]
    quick = threshold_metrics(frames, head, demo_like.meta, intervals=False)
    assert quick == {k: v for k, v in m["thresholds"][1].items() if k != "intervals"}
