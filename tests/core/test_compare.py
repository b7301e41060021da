"""Run comparison (issue 12, part 5): fixed / new / kept failures and the delta table against a
brute-force recomputation with the public API."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from drivefail_core import failure_flags, failure_reduction, open_run, write_run
from drivefail_core.compare import FIXED, KEPT, NEW, RunComparison, align_runs
from drivefail_core.errors import BadDataError, DisjointRunsError
from drivefail_core.testing import synthetic_heads, write_synthetic_run


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("cmp")
    a = write_synthetic_run(root, "a", n_frames=3000, n_drives=3, seed=7)
    f = a.frames.copy()
    # B: the same drives; the model is perfect on the first drive's first half, worse elsewhere,
    # and B did not evaluate the last 100 frames
    first = (f["drive_id"] == "sim-0001").to_numpy() & (f["frame"] < 500).to_numpy()
    f.loc[first, "steer_pred_deg"] = f.loc[first, "steer_deg"]
    f.loc[first, "speed_pred_kmh"] = f.loc[first, "speed_kmh"]
    f.loc[~first, "steer_pred_deg"] += 2.0
    f = f.iloc[:-100]
    write_run(root, "b", f, {**{k: a.meta[k] for k in ("source", "splits", "mc_passes")},
                             "hazard_heads": synthetic_heads()})
    return a, open_run("b", data_root=root), root


def test_fixed_new_kept_brute_force(runs):
    a, b, _ = runs
    c = RunComparison(a, b, (5.0, 2.0), 0.25)
    fa, fb = align_runs(a, b)
    assert len(fa) == len(a.frames) - 100 and (fa["frame"].to_numpy() == fb["frame"].to_numpy()).all()
    ga = failure_flags(fa.steer_deg, fa.steer_pred_deg, fa.speed_kmh, fa.speed_pred_kmh, 5, 2)
    gb = failure_flags(fb.steer_deg, fb.steer_pred_deg, fb.speed_kmh, fb.speed_pred_kmh, 5, 2)
    counts = c.counts()
    assert counts["fixed"] == (ga & ~gb).sum() and counts["new"] == (~ga & gb).sum()
    assert counts["kept"] == (ga & gb).sum()
    assert ((c.category == FIXED) == (ga & ~gb)).all() and ((c.category == KEPT) == (ga & gb)).all()
    assert ((c.category == NEW) == (~ga & gb)).all()
    first = (fa["drive_id"] == "sim-0001").to_numpy() & (fa["frame"] < 500).to_numpy()
    assert not gb[first].any() and (c.category[first & ga] == FIXED).all()
    assert counts["episodes_fixed"] >= 1
    # an A episode is fixed when none of its frames fails in B; a B episode new likewise
    assert counts["episodes_fixed"] == sum(not gb[s:e].any() for s, e in zip(c.fa.start, c.fa.stop))
    assert counts["episodes_new"] == sum(not ga[s:e].any() for s, e in zip(c.fb.start, c.fb.stop))


def test_delta_table_brute_force(runs):
    a, b, _ = runs
    c = RunComparison(a, b, (5.0, 2.0), 0.25)
    t = c.delta_table(n_boot=60)
    fa, fb = align_runs(a, b)
    ga = failure_flags(fa.steer_deg, fa.steer_pred_deg, fa.speed_kmh, fa.speed_pred_kmh, 5, 2)
    gb = failure_flags(fb.steer_deg, fb.steer_pred_deg, fb.speed_kmh, fb.speed_pred_kmh, 5, 2)
    assert t["a"].iat[0] == pytest.approx(ga.mean()) and t["b"].iat[0] == pytest.approx(gb.mean())
    assert t["a"].iat[1] == pytest.approx(failure_reduction(fa["hazard_ta5_ts2"], ga, 0.25))
    assert t["b"].iat[1] == pytest.approx(failure_reduction(fb["hazard_ta5_ts2"], gb, 0.25))
    assert np.allclose(t["delta"], t["b"] - t["a"])
    ok = t["delta"].notna()
    assert ((t["delta_lo"] <= t["delta"] + 1e-12) & (t["delta"] <= t["delta_hi"] + 1e-12))[ok].all()
    curves = c.curves([0.0, 0.5, 1.0])
    assert set(curves) == {"a learned", "b learned", "a mc_dropout", "b mc_dropout"}
    assert curves["a learned"][-1] == pytest.approx(1.0)


def test_runs_without_common_frames_are_refused(runs, tmp_path):
    a, _, _ = runs
    other = write_synthetic_run(tmp_path, "o", n_frames=400, n_drives=1, seed=1,
                                drive_names=["elsewhere"])
    with pytest.raises(DisjointRunsError, match="share no"):
        RunComparison(a, other, (5.0, 2.0))


def test_delta_intervals_are_the_drive_bootstrap_with_alarms_held_fixed(runs):
    """Every figure of a resample is a ratio of sums over its drives (each run's top-b alarms
    on all common frames held fixed): the same intervals as resampling the frames drive by
    drive with the public API, draw for draw; the onset recall is ``onset_recall``'s."""
    from drivefail_core import fresh_onsets, onset_recall
    from drivefail_core.bootstrap import cluster_bootstrap

    a, b, _ = runs
    c = RunComparison(a, b, (5.0, 2.0), 0.25)
    t = c.delta_table(n_boot=80, seed=3)
    code = c.aligned.code
    alarms = {"a": c.fa.alarms, "b": c.fb.alarms}
    g = {"a": c.fa.g, "b": c.fb.g}

    def figures(rows, seg):
        out = []
        for k in ("a", "b"):
            gk, al = g[k][rows], alarms[k][rows]
            on = fresh_onsets(gk, seg)
            out.append([gk.mean(), (gk & al).sum() / gk.sum() if gk.any() else np.nan,
                        onset_recall(al, on, seg) if on.any() else np.nan])
        return np.array(out[1]) - np.array(out[0])
    lo, hi = cluster_bootstrap(figures, code, n_boot=80, seed=3)
    est = t["delta"].to_numpy()
    want_lo, want_hi = np.minimum(lo, est), np.maximum(hi, est)  # reaching the estimate
    np.testing.assert_allclose(t["delta_lo"], want_lo, atol=1e-12)
    np.testing.assert_allclose(t["delta_hi"], want_hi, atol=1e-12)
    for k, ff in (("a", c.fa), ("b", c.fb)):
        on = fresh_onsets(g[k], code)
        assert t[k].iat[2] == pytest.approx(onset_recall(alarms[k], on, code))


def test_alignment_reads_keys_not_row_order(tmp_path):
    """B stores its drives in reverse order, one drive missing and one of its own: the common
    frames come out in (drive, frame) order, each matched to its own row; a frame number
    stored twice in a drive is refused with its row."""
    a = write_synthetic_run(tmp_path, "a", n_frames=1200, n_drives=3, seed=4)
    f = a.frames
    keep = f[f["drive_id"] != "sim-0002"]
    reversed_drives = pd.concat([keep[keep["drive_id"] == d]
                                 for d in sorted(keep["drive_id"].unique(), reverse=True)])
    extra = f[f["drive_id"] == "sim-0002"].assign(drive_id="elsewhere")
    meta = {k: a.meta[k] for k in ("source", "splits", "mc_passes")}
    write_run(tmp_path, "b", pd.concat([extra, reversed_drives]),
              {**meta, "hazard_heads": synthetic_heads()})
    b = open_run("b", data_root=tmp_path)
    fa, fb = align_runs(a, b)
    want = keep.sort_values(["drive_id", "frame"]).reset_index(drop=True)
    assert list(fa["drive_id"].astype(str)) == list(want["drive_id"].astype(str))
    assert (fa["frame"].to_numpy() == want["frame"].to_numpy()).all()
    assert (fb["frame"].to_numpy() == fa["frame"].to_numpy()).all()
    assert (fb["drive_id"].astype(str).to_numpy() == fa["drive_id"].astype(str).to_numpy()).all()
    assert np.array_equal(fb["steer_pred_deg"], fa["steer_pred_deg"])  # the same frame, matched
    c = RunComparison(a, b, (5.0, 2.0), 0.25)
    counts = c.counts()
    assert counts["frames"] == len(keep) and counts["fixed"] == counts["new"] == 0
    twice = f.copy()
    twice.loc[11, "frame"] = twice.loc[10, "frame"]  # time still increases: the writer takes it
    write_run(tmp_path, "c", twice, {**meta, "hazard_heads": synthetic_heads()})
    with pytest.raises(BadDataError, match="row 11: a \\(drive_id, frame\\) seen before"):
        align_runs(a, open_run("c", data_root=tmp_path))


def test_a_budget_move_redoes_only_the_alarms(runs):
    a, b, _ = runs
    c = RunComparison(a, b, (5.0, 2.0), 0.25)
    moved = c.at_budget(0.4)
    fresh = RunComparison(a, b, (5.0, 2.0), 0.4, aligned=c.aligned)
    pd.testing.assert_frame_equal(moved.delta_table(n_boot=40), fresh.delta_table(n_boot=40))
    assert moved.fa.g is c.fa.g and moved.aligned is c.aligned
    lat, lon = fa_positions = c.aligned.positions()
    fa, _ = align_runs(a, b)
    np.testing.assert_array_equal(fa_positions[0], fa["lat"].to_numpy())
    want = np.flatnonzero((c.category != 0) & np.isfinite(lat) & np.isfinite(lon))
    np.testing.assert_array_equal(moved.mapped_changes(), want)  # the same at every budget


def test_alignment_says_when_a_runs_own_arrays_serve(runs):
    """B lacks A's last 100 frames: B's own rows are the common frames (its analysis's arrays
    serve as they are), A's are not; the drive bounds are where each drive's common rows start."""
    a, b, _ = runs
    c = RunComparison(a, b, (5.0, 2.0), 0.25)
    al = c.aligned
    assert not al.whole("a") and al.whole("b")
    codes_b = pd.factorize(b.frames["drive_id"])[0]
    assert al.same_frames("b", codes_b) and not al.same_frames("a", codes_b)
    assert not al.same_frames("b", codes_b[::-1].copy())  # another array: looked at anew
    np.testing.assert_array_equal(np.diff(al.drive_bounds()),
                                  np.bincount(al.code, minlength=len(al.drive_ids)))


def test_changes_without_gps_are_not_mapped(tmp_path):
    a = write_synthetic_run(tmp_path, "a", n_frames=900, n_drives=3, seed=5)
    f = a.frames.copy()
    f["steer_pred_deg"] += 3.0
    f.loc[f.index[::7], ["lat", "lon"]] = np.nan
    write_run(tmp_path, "b", f, {**{k: a.meta[k] for k in ("source", "splits", "mc_passes")},
                                 "hazard_heads": synthetic_heads()})
    b = open_run("b", data_root=tmp_path)
    c = RunComparison(b, a, (5.0, 2.0), 0.25)  # positions come from run A of the pair: b
    assert not c.aligned.gps_everywhere()
    lat, lon = c.aligned.positions()
    want = np.flatnonzero((c.category != 0) & np.isfinite(lat) & np.isfinite(lon))
    assert 0 < len(want) < np.count_nonzero(c.category)
    np.testing.assert_array_equal(c.mapped_changes(), want)
    counts = c.counts()
    assert counts == c.at_budget(0.4).counts()  # the threshold's, kept at every budget
    assert counts["fixed"] + counts["kept"] == counts["failing_a"]
