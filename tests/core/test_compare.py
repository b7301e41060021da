"""Run comparison (issue 12, part 5): fixed / new / kept failures and the delta table against a
brute-force recomputation with the public API."""
from __future__ import annotations

import numpy as np
import pytest

from drivefail_core import failure_flags, failure_reduction, open_run, write_run
from drivefail_core.compare import FIXED, KEPT, NEW, RunComparison, align_runs
from drivefail_core.errors import DisjointRunsError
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
