"""The app's view logic (drivefail_app): analysis against the public metrics, the map grid, words
and tables, view state, map objects, overlays, road outlines, and the build job."""
from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pytest

from drivefail_app.analysis import RunAnalysis, hazard_for_threshold
from drivefail_app.mapgrid import HAZARDOUS, HUMAN_DRIVEN, road_paths
from drivefail_app.overlays import HAZARD, HUMAN, MODEL, SAFE, draw_overlay, placeholder_frame
from drivefail_app.present import (curves_csv, describe_choice, layer_note, reading_sentence,
                                   tooltips)
from drivefail_app.state import PARAM, ViewState, parse_params
from drivefail_core import failure_flags, failure_reduction
from drivefail_core.constants import GRID_T_A_DEG, GRID_T_S_KMH, PAPER_THRESHOLDS, Threshold
from drivefail_core.errors import BadDataError, DrivefailError, NotFoundError
from drivefail_core.jobs import MARK, DemoBuild
from drivefail_core.paper import PAPER_GAIN_BUDGETS
from drivefail_core.testing import synthetic_frames, synthetic_heads


@pytest.fixture(scope="module")
def frames():
    return synthetic_frames(6000, 5, seed=3)


@pytest.fixture(scope="module")
def ana(frames):
    return RunAnalysis(frames, synthetic_heads())


def test_flags_match_the_public_equation(ana):
    f = ana.frames
    for t_a, t_s in ((5, 2), (7.5, 3.5), (1, 0.5)):
        want = failure_flags(f["steer_deg"], f["steer_pred_deg"], f["speed_kmh"],
                             f["speed_pred_kmh"], t_a, t_s)
        np.testing.assert_array_equal(ana.flags(t_a, t_s), want)


def test_reduction_curves_equal_failure_reduction(ana):
    f = ana.frames
    budgets = np.linspace(0, 1, 41)
    for t_a, t_s in ((5, 2), (10, 5), (6, 2.5)):
        g = ana.flags(t_a, t_s)
        cur = ana.reduction_curves(t_a, t_s, budgets)
        col = ana.hazard_choice(t_a, t_s).column
        np.testing.assert_allclose(cur["learned"], failure_reduction(f[col], g, budgets))
        np.testing.assert_allclose(cur["mc_dropout"], failure_reduction(f["mc_score"], g, budgets))
        np.testing.assert_allclose(cur["oracle"], failure_reduction(g, g, budgets))
        np.testing.assert_allclose(cur["regular_interval"], budgets)


def test_a_threshold_curve_sorts_its_onset_positives_meanwhile(ana):
    """The failures' curve of a new threshold leaves every method's scores of its fresh onsets
    sorted (made on the core the threshold's own sort leaves free), so the onset curve that the
    page reads next gathers nothing; its numbers are the core's."""
    t_a, t_s = 6.25, 2.25
    ana.reduction_curves(t_a, t_s)
    onsets = ana.onsets(t_a, t_s)
    rankings = ana.handover_scores(t_a, t_s)
    assert {"learned", "persistence", "steer_rate"} <= set(rankings)
    for r in rankings.values():
        pos, is_sorted = r._kept_positives(onsets)
        assert is_sorted and np.array_equal(pos, np.sort(r.scores[onsets]))
    on = ana.onset_curves(t_a, t_s)
    for name, r in rankings.items():
        np.testing.assert_allclose(on[name], failure_reduction(r.scores, onsets, on["budget"]))


def test_curves_started_ahead_are_the_ones_the_page_reads(frames, monkeypatch):
    """``start_curves`` on a large run makes a new threshold's curves on a thread of their own
    (the page's calls then wait for them, not make them again); a small run, or a threshold
    whose curves are kept, starts nothing."""
    import threading

    from drivefail_app import analysis

    fresh = RunAnalysis(frames, synthetic_heads())
    a = RunAnalysis(frames, synthetic_heads())
    a.start_curves(6.75, 2.5)  # small: nothing started
    assert not [t for t in threading.enumerate() if t.name == "drivefail-curves"]
    monkeypatch.setattr(analysis, "LATER_FRAMES", 1000)
    made = []
    real = a._curve_table
    monkeypatch.setattr(a, "_curve_table", lambda *args: made.append(
        threading.current_thread().name) or real(*args))
    a.start_curves(6.75, 2.5)
    for t in [t for t in threading.enumerate() if t.name == "drivefail-curves"]:
        t.join(timeout=60)
    assert made == ["drivefail-curves"] * 2  # failures, then onsets
    for m in ("reduction_curves", "onset_curves"):
        pd.testing.assert_frame_equal(getattr(a, m)(6.75, 2.5), getattr(fresh, m)(6.75, 2.5))
    a.start_curves(6.75, 2.5)  # kept: nothing more
    assert made == ["drivefail-curves"] * 2


def test_reduction_with_ties_and_a_drive_filter():
    rng = np.random.default_rng(0)
    f = synthetic_frames(3000, 3, seed=5)
    f["hazard_ta5_ts2"] = np.round(rng.random(len(f)), 1)  # heavy ties
    a = RunAnalysis(f, [{"column": "hazard_ta5_ts2", "t_a": 5.0, "t_s": 2.0}])
    mask = a.drive_mask([a.drive_ids[0], a.drive_ids[2]])
    budgets = np.linspace(0, 1, 21)
    got = a.reduction_curves(5, 2, budgets, mask=mask)
    sub = a.frames[mask]
    g = a.flags(5, 2)[mask]
    np.testing.assert_allclose(got["learned"], failure_reduction(sub["hazard_ta5_ts2"], g, budgets))
    assert a.summary(mask)["drives"] == 2 and a.summary(mask)["frames"] == int(mask.sum())


def test_nearest_head_on_log_axes(ana):
    exact = ana.hazard_choice(7, 3)
    assert exact.exact and exact.column == "hazard_ta7_ts3"
    assert describe_choice(exact) == "hazard head trained for [7°, 3 km/h]"
    near = ana.hazard_choice(6.5, 2.5)
    assert not near.exact and "nearest" in describe_choice(near)
    assert near.threshold in {(7.0, 3.0), (7.0, 2.0), (5.0, 3.0)}


def test_map_layer_never_hides_hazardous_frames(ana):
    g = ana.flags(5, 2)
    full = ana.map_layer(5, 2, max_points=100_000)
    assert not full.aggregated and len(full.points) == ana.n
    assert int(full.points["n_hazardous"].sum()) == int(g.sum())
    thin = ana.map_layer(5, 2, max_points=500)
    assert thin.aggregated and len(thin.points) <= 500
    pts = thin.points
    assert int(pts["n_frames"].sum()) == ana.n
    assert int(pts["n_hazardous"].sum()) == int(g.sum())  # every hazardous frame is counted
    red = pts["category"] == HAZARDOUS
    assert (red == (pts["n_hazardous"] > 0)).all()  # and any cell holding one is Hazardous
    assert pts["n_hazardous"].is_monotonic_increasing  # hazardous drawn last (on top)
    assert g[pts.loc[pts["n_hazardous"] > 0, "row"]].all()  # a click opens a hazardous frame
    assert "none hidden" in layer_note(thin)
    tips = tooltips(thin)
    assert len(tips) == len(pts) and tips[-1].startswith(f"{pts['n_frames'].iat[-1]:,} frames, ")
    assert "shown: Hazardous · " in tips[-1]


def test_map_with_handover_removes_the_handed_frames(ana):
    budget = 0.25
    hand = ana.handover_mask(5, 2, budget)
    assert hand.sum() == round(budget * ana.n)
    layer = ana.map_layer(5, 2, budget=budget, max_points=100_000)
    g = ana.flags(5, 2)
    assert layer.n_hazardous == int((g & ~hand).sum()) and layer.n_handed_over == int(hand.sum())
    # the removed share equals the learned curve at that budget (up to tie order)
    removed = 1 - layer.n_hazardous / g.sum()
    cur = ana.reduction_curves(5, 2, [budget]).iloc[0]
    assert abs(removed - cur["learned"]) < 0.01
    human = (layer.points["category"] == HUMAN_DRIVEN).sum()
    assert human == int(hand.sum())  # every handed-over frame, failures it removed included


def test_gain_table_layout_and_values(ana):
    t = ana.gain_table()
    assert list(t.index) == ["10.0%", "15.0%", "20.0%", "25.0%", "30.0%", "35.0%", "40.0%"]
    assert list(t.columns) == ["[5°, 2 km/h]", "[7°, 3 km/h]", "[10°, 5 km/h]"]
    cur = ana.reduction_curves(7, 3, [0.25]).iloc[0]
    assert t.loc["25.0%", "[7°, 3 km/h]"] == pytest.approx(
        (1 - cur["regular_interval"]) / (1 - cur["learned"]) - 1)


def test_gallery_picks_one_frame_per_class_and_confidence(ana):
    gal = ana.gallery(5, 2)
    assert list(zip(gal["verdict"], gal["confidence"])) == [
        ("Safe", "high"), ("Safe", "medium"), ("Safe", "low"),
        ("Hazardous", "high"), ("Hazardous", "medium"), ("Hazardous", "low")]
    p = ana.hazard_score(5, 2)
    safe = p[p < 0.5]
    assert gal.iloc[0]["p_hazard"] == pytest.approx(safe.min())
    assert gal.iloc[3]["p_hazard"] == pytest.approx(p.max())
    assert gal["row"].is_unique


def test_explorer_times_steps_and_strip(ana):
    rows = ana.drive_rows(ana.drive_ids[1])
    t = ana.time_s[rows]
    assert ana.time_index(rows, t[10] + 0.1) == 11 and ana.time_index(rows, None) == 0
    assert ana.step_time(ana.drive_ids[1], t[10], -4) == t[6]
    assert ana.step_time(ana.drive_ids[1], t[-1], 4) == t[-1]  # clipped at the end
    hot = ana.hottest_time(ana.drive_ids[1], 5, 2)
    assert ana.hazard_score(5, 2)[rows][t == hot][0] == ana.hazard_score(5, 2)[rows].max()
    strip = ana.strip(rows, 2)  # near the start: the frames before the drive are left out
    assert [o for o, _ in strip] == [-2, -1, 0, 4, 8] and strip[2][1] == rows[2]
    assert set(ana.signals_at(int(rows[0]))) == {"steer_deg", "steer_pred_deg", "speed_kmh",
                                                 "speed_pred_kmh"}


def test_overview_tables(ana):
    from drivefail_app.present import failure_rate_table, mae_table, run_facts

    current = Threshold(8.5, 2.0)
    table = failure_rate_table(ana, PAPER_THRESHOLDS, current)
    assert list(table.index) == [th.label for th in PAPER_THRESHOLDS] + ["[8.5°, 2 km/h]  ← current"]
    assert table["Failures"].iloc[0] == int(ana.flags(5, 2).sum())
    assert table["Failure rate"].iloc[1] == pytest.approx(ana.flags(7, 3).mean())
    assert table["Predictor head"].iloc[0] == "own"
    assert table["Predictor head"].iloc[3].startswith("nearest [")
    assert mae_table(ana.mae()).loc["Speed (km/h)", "Paper: CNN+LSTM"] == "n/a"
    facts = run_facts({"source": "x", "config": {"preset": "cpu"}}, synthetic_heads())
    assert facts.loc["Hazard heads", " "].startswith("[5°, 2 km/h], [7°, 3 km/h], [10°, 5 km/h] + ")
    assert facts.loc["Frame rate / horizon", " "] == "4 Hz · m = 8 frames"


def test_map_objects_are_compact_and_offline(ana):
    import json
    import re

    from drivefail_app.maps import MapView, deck_points, folium_map, pydeck_deck, roads_json

    layer = ana.map_layer(5, 2, budget=0.25, max_points=500)
    view = MapView(*ana.map.view_centre(), show_handover=True)
    deck_obj = pydeck_deck(layer, roads_json(ana.map.road_paths()), view)
    deck = json.loads(deck_obj.to_json())
    frames = next(lyr for lyr in deck["layers"] if lyr["id"] == "frames")
    assert len(frames["data"]) == len(layer.points)
    assert frames["data"][0].keys() == set(deck_points(layer).columns)
    assert "40, 110, 230" in frames["getFillColor"]  # handovers drawn blue when shown
    assert "{n_frames}" in deck_obj._tooltip["html"]  # st.pydeck_chart sends the tooltip itself
    html = folium_map(layer, ana.map.road_paths(), view).get_root().render()
    assert "/app/static/leaflet/leaflet.js" in html  # no script or stylesheet from elsewhere
    assert not re.search(r'<(script|link)[^>]+(src|href)="https?:', html)
    row = int(layer.points["row"].iat[3])
    assert layer.nearest_row(layer.points["lat"].iat[3], layer.points["lon"].iat[3]) == row


def test_bad_frames_are_user_errors(frames):
    with pytest.raises(BadDataError, match="missing column"):
        RunAnalysis(frames.drop(columns=["steer_pred_deg"]))
    bad = frames.copy()
    bad.loc[7, "speed_pred_kmh"] = np.nan
    with pytest.raises(BadDataError, match="speed_pred_kmh.*row 7") as e:
        RunAnalysis(bad)
    assert (e.value.column, e.value.row) == ("speed_pred_kmh", 7)
    with pytest.raises(NotFoundError, match="no drive"):
        RunAnalysis(frames).drive_rows("nope")
    assert issubclass(NotFoundError, DrivefailError)


def test_sentence_csv_and_warning_table(ana):
    row = ana.reduction_curves(5, 2, [0.25]).iloc[0].to_dict()
    s = reading_sentence(row, 0.25)
    assert s.startswith("With 25% manual driving the failure predictor removes "
                        f"{row['learned']:.0%} of failures")
    assert "regular intervals remove 25%" in s
    none = reading_sentence({"budget": 0.1, "regular_interval": np.nan, "random": np.nan,
                             "oracle": np.nan, "learned": np.nan}, 0.1)
    assert "no failures" in none
    csv = curves_csv(ana.reduction_curves(5, 2), Threshold(5, 2), "r1").decode().splitlines()
    assert csv[0].startswith("run_id,drives,t_a_deg,t_s_kmh,") and len(csv) == 102
    assert ",budget,learned," in csv[0]
    metrics = {"thresholds": [{"t_a": 5.0, "t_s": 2.0, "warning": {
        "2": {"precision": 0.5, "recall": 0.25, "f1": 1 / 3}, "1": {"precision": 1, "recall": 1,
                                                                   "f1": 1}}}]}
    from drivefail_app.present import warning_display
    w = ana.warnings(metrics, [Threshold(5, 2), Threshold(7, 3)])
    shown = warning_display(w, "[5°, 2 km/h]")
    assert list(shown.index) == ["1 s", "2 s"] and shown.loc["2 s", "recall"] == 0.25
    assert set(w.loc[w["label"] == "[5°, 2 km/h]", "source"]) == {"metrics.json"}
    # a threshold metrics.json lacks is computed from the frames, at every horizon
    assert list(w.loc[w["label"] == "[7°, 3 km/h]", "source"]) == ["frames"] * 3


def test_view_state_round_trip_and_validation():
    vs = ViewState(run="r", t_a=7.5, t_s=3.0, drives=["a", "b"], budget_pct=40, drive="a",
                   time_s=12.25, engine="folium", layout="toggle")
    back, notes = parse_params(vs.to_params(), runs=["q", "r"], drive_ids=["a", "b"])
    assert back == vs and notes == []
    bad, notes = parse_params({"run": "x", "ta": "nan", "ts": "0.1", "budget": "101",
                               "engine": "leaflet", "preset": "paper-9", "drive": "z"},
                              runs=["q"], drive_ids=["a"])
    assert bad.run == "q" and (bad.t_a, bad.t_s, bad.budget_pct) == (5.0, 2.0, 25)
    assert bad.engine == "pydeck" and bad.drive is None and len(notes) == 7
    snapped, _ = parse_params({"ta": "7.3", "preset": "paper-10-5"}, runs=[])
    assert (snapped.t_a, snapped.t_s) == (7.5, 5.0)  # free value wins over preset, on the 0.5 grid
    # one name per field; the URL's names are the documented query parameters
    assert PARAM == {"run": "run", "t_a": "ta", "t_s": "ts", "preset": "preset", "drives": "drives",
                     "budget_pct": "budget", "drive": "drive", "time_s": "t", "engine": "engine",
                     "layout": "layout", "cell": "cell", "episode": "ep", "other": "vs"}
    assert ViewState().to_params() == {}
    assert ViewState(t_a=10.0).to_params() == {"ta": "10", "ts": "2"}  # thresholds go together


def test_overlay_draws_both_drivers_and_the_verdict():
    frame = np.full((96, 128, 3), 128, dtype=np.uint8)
    haz = draw_overlay(frame, steer_deg=30, steer_pred_deg=-30, speed_kmh=50,
                       speed_pred_kmh=20, p_hazard=0.9, caption="t")
    assert haz.shape[1] == 320 and haz.dtype == np.uint8  # upscaled for readable text
    colours = {tuple(c) for c in haz.reshape(-1, 3)}
    for c in (HUMAN, MODEL, HAZARD):
        assert c in colours
    safe = draw_overlay(frame, steer_deg=0, steer_pred_deg=0, speed_kmh=50, speed_pred_kmh=50,
                        p_hazard=0.1)
    assert SAFE in {tuple(c) for c in safe.reshape(-1, 3)}
    assert HAZARD not in {tuple(c) for c in safe.reshape(-1, 3)}
    big = draw_overlay(np.zeros((874, 1164, 3), np.uint8), steer_deg=0, steer_pred_deg=0,
                       speed_kmh=0, speed_pred_kmh=0)
    assert big.shape[1] == 640
    assert placeholder_frame(480, 270).shape == (270, 480, 3)


def test_road_paths_split_at_drives_and_gaps():
    lat = np.r_[np.linspace(60, 60.001, 50), np.linspace(60.01, 60.011, 50)]
    lon = np.full(100, 25.0)
    seg = np.r_[np.zeros(50), np.ones(50)]
    paths = road_paths(lat, lon, seg, max_vertices=1000)
    assert len(paths) == 2 and all(len(p) == 50 for p in paths)
    lat2 = lat.copy()
    lat2[25:] += 0.01  # a 1 km jump inside drive 0
    assert len(road_paths(lat2, lon, seg)) == 3
    thin = road_paths(lat, lon, seg, max_vertices=10)
    assert sum(len(p) for p in thin) <= 20 and thin[0][0, 1] == 60.0 and thin[0][-1, 1] == 60.001


def test_demo_build_job_reports_progress(tmp_path):
    script = ("import time\n"
              f"print('{MARK}' + '{{\"stage\": \"train\", \"fraction\": 0.5}}', flush=True)\n"
              "print('epoch 1 loss 0.3', flush=True)\n")
    job = DemoBuild(tmp_path, command=[sys.executable, "-c", script])
    job.start()
    assert job.wait(30) == 0
    snap = job.snapshot()
    assert snap["stage"] == "done" and snap["fraction"] == 1.0
    assert snap["log"] == ["epoch 1 loss 0.3"]
    failing = DemoBuild(tmp_path, command=[sys.executable, "-c", "import sys; print('boom'); sys.exit(3)"])
    failing.start()
    assert failing.wait(30) == 3 and failing.snapshot()["log"][-1] == "boom"


def test_shuffled_frames_give_the_same_analysis(frames, ana):
    shuffled = RunAnalysis(frames.sample(frac=1.0, random_state=0), synthetic_heads())
    assert shuffled.drive_ids == ana.drive_ids
    np.testing.assert_array_equal(shuffled.time_s, ana.time_s)
    np.testing.assert_array_equal(shuffled.flags(7, 3), ana.flags(7, 3))
    pd.testing.assert_frame_equal(shuffled.reduction_curves(7, 3), ana.reduction_curves(7, 3))


def test_hazard_for_threshold_follows_the_run_heads(tmp_path):
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "r", n_frames=400, n_drives=1)
    p, choice = hazard_for_threshold(run, 7, 3)
    assert choice.exact and np.array_equal(p, run.frames["hazard_ta7_ts3"].to_numpy(np.float64))
    _, near = hazard_for_threshold(run, 13, 7.5)
    # on the product grid, the nearest head on log axes is the nearest value on each axis
    def nearest(values, v):
        return min(values, key=lambda x: abs(np.log(x / v)))
    assert not near.exact
    assert near.threshold == (nearest(GRID_T_A_DEG, 13), nearest(GRID_T_S_KMH, 7.5))


def test_app_numbers_equal_the_run_metrics_json(tmp_path):
    """What the pages show is what metrics.json holds (runs.compute_metrics)."""
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "r", n_frames=3000, n_drives=3, seed=2)
    a = RunAnalysis(run.frames, run.hazard_heads)
    budgets = np.asarray(run.metrics["budgets"], dtype=float)
    gain = a.gain_table()
    for th in run.metrics["thresholds"]:
        t_a, t_s = th["t_a"], th["t_s"]
        cur = a.reduction_curves(t_a, t_s, budgets)
        shown = [m for m in cur.columns if m != "budget"]  # every curve the app draws
        assert set(shown) <= set(th["reduction"]), (shown, list(th["reduction"]))
        for method in shown:
            np.testing.assert_allclose(cur[method], np.asarray(th["reduction"][method], dtype=float),
                                       atol=1e-9, err_msg=f"{method} at [{t_a}, {t_s}]")
        assert a.failure_rate(t_a, t_s) == pytest.approx(th["failure_rate"])
        label = Threshold(t_a, t_s).label
        if label in gain.columns:
            want = np.interp(PAPER_GAIN_BUDGETS, budgets,
                             np.asarray(th["safety_gain"]["learned"], dtype=float))
            np.testing.assert_allclose(gain[label].to_numpy(), want, rtol=1e-9)


# -- issue 9: what is true, hostile text, custom thresholds, deployment ----------------------------

def _one_drive(steer_err, p_hazard):
    """One drive, steering errors and P(hazardous) as given, everything else calm."""
    n = len(steer_err)
    return RunAnalysis(pd.DataFrame({
        "drive_id": "d", "t": np.arange(n) * 0.25, "steer_deg": np.asarray(steer_err, float),
        "steer_pred_deg": 0.0, "speed_kmh": 30.0, "speed_pred_kmh": 30.0,
        "hazard_ta5_ts2": np.asarray(p_hazard, float)}),
        [{"column": "hazard_ta5_ts2", "t_a": 5.0, "t_s": 2.0}])


def test_a_2s_verdict_is_judged_against_its_own_window():
    """The reported case: a Hazardous verdict on a safe frame whose failure comes 1.75 s later
    is a correct warning, not a false alarm; a failure 2.25 s later is outside its window."""
    from drivefail_app.present import frame_line, gallery_caption

    err = np.zeros(40)
    err[[17, 39]] = 7.0                          # failures at 4.25 s and at the drive's end
    p = np.full(40, 0.1)
    p[10], p[20], p[30] = 0.5, 0.95, 0.7         # warnings at 2.5 s, 5.0 s, 7.5 s
    a = _one_drive(err, p)
    gal = a.gallery(5, 2)
    haz = {r["confidence"]: r for _, r in gal[gal["verdict"] == "Hazardous"].iterrows()}
    low = haz["low"]                             # P = 0.50 at 2.5 s: the failure at 4.25 s
    assert (low["t"], bool(low["failed"]), bool(low["failed_now"])) == (2.5, True, False)
    assert low["first_failure_s"] == 4.25
    caption = gallery_caption(low)
    assert "predicted Hazardous" in caption and "failed within 2 s (at 4.25 s)" in caption
    assert "correct warning" in caption and "actually safe" not in caption
    high = haz["high"]                           # 5.0 s: nothing until 9.75 s
    assert not high["failed"] and "no failure within 2 s — false alarm" in gallery_caption(high)
    assert not haz["medium"]["failed"]           # 7.5 s: the failure at 9.75 s is 2.25 s away
    np.testing.assert_array_equal(
        a.flags_ahead(5, 2), __import__("drivefail_core").horizon_flags(a.flags(5, 2), m=8))
    # the frame line: actual now and within 2 s, then the prediction, in two words
    line = frame_line("d", 2.5, a.outcome(10, 5, 2), 0.0, 0.0, Threshold(5, 2), 0.5)
    assert "actual: :green[**Safe now**], :red[**fails at 4.25 s**]" in line
    assert "predicted **Hazardous** for the next 2 s (P = 0.50)" in line
    assert "no failure within 2 s" in frame_line("d", 5.0, a.outcome(20, 5, 2), 0, 0,
                                                 Threshold(5, 2), 0.95)
    assert a.outcome(39, 5, 2) == {"failed_now": True, "failed_ahead": True,
                                   "first_failure_s": 9.75}


def test_error_ratio_panel_shows_small_failures_against_the_line_at_one(ana):
    from drivefail_app.charts import series_figure

    rows = ana.drive_rows(ana.drive_ids[0])
    steer, speed = ana.error_ratios(rows, 7, 3)
    np.testing.assert_allclose(steer, ana.steer_err_deg[rows] / 7)
    np.testing.assert_array_equal((steer >= 1) | (speed >= 1), ana.flags(7, 3)[rows])
    fig = series_figure(ana, rows, float(ana.time_s[rows[5]]), 7, 3)
    ratio = [tr for tr in fig.data if tr.name and tr.name.startswith("|A − Â| / T_a")]
    assert len(ratio) == 1 and ratio[0].yaxis == "y3"
    np.testing.assert_allclose(ratio[0].y, steer)
    lines = [s for s in fig.layout.shapes if s.type == "line" and s.y0 == 1.0 and s.y1 == 1.0]
    assert lines and lines[0].yref == "y3"


def test_overlay_badge_says_it_is_a_prediction():
    import cv2

    frame = np.full((270, 480, 3), 128, dtype=np.uint8)
    img = draw_overlay(frame, steer_deg=0, steer_pred_deg=0, speed_kmh=0, speed_pred_kmh=0,
                       p_hazard=0.5)
    (tw, _), _ = cv2.getTextSize("predicted Hazardous", cv2.FONT_HERSHEY_SIMPLEX, 0.55, 2)
    red = np.all(img[:34] == HAZARD, axis=-1).any(axis=0)
    assert red.sum() >= tw  # the badge is wide enough for the words, not just "Hazardous"


def test_current_threshold_is_in_every_table_with_its_head(ana):
    """[3°, 1 km/h] has its own (grid) head; [3.5°, 1 km/h] takes the nearest; both go into
    the gain and warning tables and their CSVs, as numbers, with the head and drive filter."""
    import io

    from drivefail_app.analysis import gain_pivot, with_current
    from drivefail_app.present import gain_csv, heads_note, warnings_csv

    assert with_current(PAPER_THRESHOLDS, (7, 3)) == list(PAPER_THRESHOLDS)
    for current, match in ((Threshold(3, 1), "exact"), (Threshold(3.5, 1), "nearest")):
        ths = with_current(PAPER_THRESHOLDS, current)
        assert ths[-1] == current
        gains = ana.gains(ths, PAPER_GAIN_BUDGETS)
        table = gain_pivot(gains)
        assert list(table.columns)[-1] == current.label
        cur = ana.reduction_curves(*current, [0.25]).iloc[0]
        assert table.loc["25.0%", current.label] == pytest.approx(
            (1 - cur["regular_interval"]) / (1 - cur["learned"]) - 1)
        drives = ana.drive_ids[:2]
        csv = pd.read_csv(io.BytesIO(gain_csv(gains, "r1", drives)))
        mine = csv[(csv["t_a_deg"] == current.t_a_deg) & (csv["t_s_kmh"] == current.t_s_kmh)]
        assert set(mine["head_match"]) == {match} and set(mine["method"]) == {"learned", "mc_dropout"}
        assert mine["budget"].between(0, 1).all() and mine["gain"].dtype == float
        assert set(csv["drives"]) == {'["' + '", "'.join(drives) + '"]'}
        assert not any("%" in str(v) for v in csv.to_numpy().ravel())
        note = heads_note(ana, ths)
        assert f"{current.label} " + ("own head" if match == "exact" else "nearest head") in note
        w = ana.warnings({}, ths)
        assert set(w["label"]) == {th.label for th in ths} and set(w["source"]) == {"frames"}
        wcsv = pd.read_csv(io.BytesIO(warnings_csv(w, "r1")))
        assert set(wcsv["drives"]) == {"all"} and wcsv["recall"].dtype == float
    near = ana.hazard_choice(3.5, 1)
    row = pd.read_csv(io.BytesIO(curves_csv(ana.reduction_curves(3.5, 1), Threshold(3.5, 1),
                                            "r1", head=__import__("drivefail_app.analysis")
                                            .analysis.head_fields(near)))).iloc[0]
    assert (row["head_match"], row["head_t_a_deg"], row["head_t_s_kmh"]) == (
        "nearest", near.threshold.t_a_deg, near.threshold.t_s_kmh)


def test_warnings_from_frames_equal_metrics_json(tmp_path):
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "r", n_frames=2400, n_drives=3, seed=6)
    a = RunAnalysis(run.frames, run.hazard_heads)
    for entry in run.metrics["thresholds"][:4]:
        mine = a.warning_table(entry["t_a"], entry["t_s"])
        for _, r in mine.iterrows():
            want = entry["warning"][f"{r['horizon_s']:g}"]
            for k in ("precision", "recall", "f1", "auroc", "auprc"):
                assert r[k] == pytest.approx(np.nan if want[k] is None else want[k], nan_ok=True)
    # a drive filter: computed from the selected frames, never metrics.json's all-drives value
    mask = a.drive_mask(a.drive_ids[:1])
    w = a.warnings(run.metrics, PAPER_THRESHOLDS, mask=mask)
    assert set(w["source"]) == {"frames"}


HOSTILE = ['[x](http://evil.invalid/a) ![i](http://evil.invalid/i.png) <img src=x onerror=1>',
           "**bold** _it_ `code` $x^2$ :red[red] # head\n> quote\n| a | b |", "www.evil.invalid",
           "\\[already\\] \\\\ escaped", "=HYPERLINK(\"http://evil.invalid\")"]


@pytest.mark.parametrize("text", HOSTILE)
def test_markdown_escape_leaves_no_markup(text):
    """Outside code spans every punctuation character is escaped; what GFM would link after
    parsing (URLs, www., e-mail) is in a code span; the shown text is the text."""
    import re

    from drivefail_app.present import md, md_plain

    out = md(text)
    assert "\n" not in out and "\r" not in out
    outside = re.sub(r"(?<!\\)(`+).+?(?<!`)\1(?!`)", " ", out)
    assert not re.search(r"(?<!\\)(?:\\\\)*[!-/:-@\[-`{-~]", re.sub(r"\\[!-/:-@\[-`{-~]", "", outside))
    assert not re.search(r"https?://|www\.|@\w", outside, re.IGNORECASE)
    assert md_plain(out) == " ".join(text.splitlines())


def test_tables_and_file_names_from_data_are_text():
    from drivefail_app.present import md, md_table, run_caption, run_facts, safe_filename

    facts = md_table(run_facts({"source": HOSTILE[0], "config": {"preset": "**p**"}}, []))
    cells = " ".join(map(str, facts.to_numpy().ravel())) + " ".join(facts.index)
    assert md(HOSTILE[0]) in cells and "\\*\\*p\\*\\*" in cells
    cap = run_caption({"source": HOSTILE[0], "run_id": "demo"}, 0, 2, "demo-copy")
    assert md(HOSTILE[0]) in cap and "written as run “demo”" in cap
    assert safe_filename('../<img src=x>"; rm') == "img_src_x_rm"


def test_custom_preset_is_kept_in_the_view_state():
    from drivefail_app.state import CUSTOM

    vs = ViewState()
    assert vs.preset_choice == "paper-5-2"
    vs.set_preset(CUSTOM)
    assert vs.preset_choice == CUSTOM and vs.threshold == (5, 2)  # the sliders stay
    assert vs.to_params() == {"preset": CUSTOM}
    back, notes = parse_params(vs.to_params(), runs=[])
    assert back.preset_choice == CUSTOM and notes == []
    vs.set_preset("paper-7-3")
    assert (vs.preset, vs.preset_choice, vs.threshold) == (None, "paper-7-3", (7, 3))
    vs.t_a = 8.0
    assert vs.preset_choice == CUSTOM


def test_names_from_links_and_data_stay_under_the_data_root(tmp_path):
    from drivefail_app.state import inside, run_folder

    (tmp_path / "runs" / "demo").mkdir(parents=True)
    (tmp_path / "outside").mkdir()
    (tmp_path / "runs" / "link").symlink_to(tmp_path / "outside")
    assert run_folder(tmp_path, "demo") == (tmp_path / "runs" / "demo").resolve()
    for bad in ("../..", "..", ".", "", None, "demo/../..", "/etc", "../outside", "link",
                ".hidden", "a\\b"):
        assert run_folder(tmp_path, bad) is None, bad
    run = tmp_path / "runs" / "demo"
    assert inside(run, "media/d.mp4") == (run / "media" / "d.mp4").resolve()
    for bad in ("../../outside/x.mp4", "/etc/passwd", "", "media/../../x"):
        assert inside(run, bad) is None, bad


def test_deployment_modes_and_login_branches():
    from drivefail_app.state import Deployment

    assert Deployment.of({}, {}) == Deployment()
    assert Deployment.of({"DRIVEFAIL_SHARED": "1"}, {}).shared
    assert Deployment.of({"DRIVEFAIL_SHARED": "0"}, {}).shared is False
    assert Deployment.of({}, {"drivefail": {"shared": True}}).shared
    auth = {"redirect_uri": "http://localhost:8501/oauth2callback", "cookie_secret": "s",
            "client_id": "c", "client_secret": "x", "server_metadata_url": "https://idp/.well-known"}
    one = Deployment.of({}, {"auth": auth})
    assert one.auth and one.providers == (None,) and not one.shared
    named = Deployment.of({}, {"auth": {"redirect_uri": "r", "cookie_secret": "s",
                                        "google": {"client_id": "c"}, "okta": {"client_id": "d"}}})
    assert named.providers == ("google", "okta")
    assert Deployment().access(logged_in=False) == "open"          # no [auth]: no login
    assert one.access(logged_in=False) == "login"
    assert one.access(logged_in=True) == "open"
    assert one.access(logged_in=False, can_login=False) == "unavailable"  # fail closed


def test_a_build_records_how_long_it_took(tmp_path):
    from drivefail_core.jobs import LAST_BUILD, last_build

    assert last_build(tmp_path) is None
    job = DemoBuild(tmp_path, command=[sys.executable, "-c", "print('ok')"])
    job.start()
    assert job.wait(30) == 0
    rec = last_build(tmp_path)
    assert rec is not None and 0 <= rec["elapsed_s"] < 30 and rec["finished"]
    (tmp_path / LAST_BUILD).write_text("{not json")
    assert last_build(tmp_path) is None


def test_every_method_and_the_onset_curves_equal_metrics_json(tmp_path):
    """The budget page's curves, bands and tables are metrics.json's numbers (all drives), and
    for a drive selection what ``threshold_metrics`` gives on those frames."""
    from drivefail_app.analysis import curve_bands, events_table, methods_table
    from drivefail_core import threshold_metrics
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "all", n_frames=2400, n_drives=4, seed=5, grid=False,
                              predictors=True)
    a = RunAnalysis(run.frames, run.hazard_heads)
    budgets = np.asarray(run.metrics["budgets"], dtype=float)
    for th in run.metrics["thresholds"]:
        t_a, t_s = th["t_a"], th["t_s"]
        cur, on = a.reduction_curves(t_a, t_s, budgets), a.onset_curves(t_a, t_s, budgets)
        assert [c for c in cur.columns if c != "budget"] == list(th["reduction"])
        for method in th["reduction"]:
            np.testing.assert_allclose(cur[method], np.asarray(th["reduction"][method], float),
                                       atol=1e-9, err_msg=method)
            np.testing.assert_allclose(on[method], np.asarray(th["onset_reduction"][method], float),
                                       atol=1e-9, err_msg=method)
        entry, source = a.evidence(run.metrics, t_a, t_s)
        assert source == "metrics.json" and entry is th
        bands = curve_bands(entry)
        lo, hi = th["intervals"]["reduction"]["signals_only"]["0.25"]
        row = bands[(bands["method"] == "signals_only") & np.isclose(bands["budget"], 0.25)].iloc[0]
        assert (row["lo"], row["hi"]) == (lo, hi)
        table = methods_table(entry)
        r = table[(table["method"] == "steer_rate") & np.isclose(table["budget"], 0.4)].iloc[0]
        i = list(budgets).index(0.4)
        assert r["reduction"] == th["reduction"]["steer_rate"][i]
        assert r["of_oracle"] == pytest.approx(th["reduction"]["steer_rate"][i] / th["reduction"]["oracle"][i])
        assert [r["gain_lo"], r["gain_hi"]] == th["intervals"]["safety_gain"]["steer_rate"]["0.4"]
        ev = events_table(entry, 0.1).set_index("method")
        stored = th["events"]["by_budget"]["0.1"]["ensemble"]
        assert ev.loc["ensemble", "recall_0p5"] == stored["onset_recall"]["0.5"]
        assert ev.loc["ensemble", "far"] == stored["false_alarms_per_hour"]
        assert [ev.loc["ensemble", "auprc_lo"], ev.loc["ensemble", "auprc_hi"]] == \
            th["intervals"]["onset_warning"]["ensemble"]["auprc"]
    # computed from the frames: the same function as metrics.json, on the selected drives
    drives = a.drive_ids[1:3]
    mask = a.drive_mask(drives)
    got, source = a.evidence(run.metrics, 7, 3, mask=mask)
    assert source == "frames" and "intervals" not in got
    sel = run.frames[run.frames["drive_id"].isin(drives)].reset_index(drop=True)
    head = {"column": "hazard_ta7_ts3", "t_a": 7.0, "t_s": 3.0, "kind": "paper"}
    assert got == threshold_metrics(sel, head, {"fps": 4}, intervals=False)
    on = a.onset_curves(7, 3, budgets, mask=mask)
    np.testing.assert_allclose(on["persistence"], np.asarray(got["onset_reduction"]["persistence"], float))
    full, _ = a.evidence(run.metrics, 7, 3, mask=mask, intervals=True)
    assert full == threshold_metrics(sel, head, {"fps": 4}, intervals=True)


def test_analysis_from_the_run_store_reads_columns_on_demand(tmp_path):
    """RunAnalysis.from_run reads the EAGER columns only (drive_id as a categorical), the rest
    when a view asks — and every answer equals the in-memory analysis of the whole table."""
    from drivefail_app.analysis import EAGER
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "lazy", n_frames=3000, n_drives=4, seed=2, with_video=True)
    whole = RunAnalysis(run.frames, run.hazard_heads)
    lazy = RunAnalysis.from_run(run)
    assert list(lazy.frames.columns) == [c for c in EAGER if c in run.columns]
    assert isinstance(lazy.frames["drive_id"].dtype, pd.CategoricalDtype)
    assert lazy.drive_ids == whole.drive_ids and lazy.has_video and lazy.has_mc
    for t_a, t_s in ((5, 2), (6, 2.5)):
        pd.testing.assert_frame_equal(lazy.reduction_curves(t_a, t_s), whole.reduction_curves(t_a, t_s))
        a = lazy.map_layer(t_a, t_s, budget=0.2, max_points=300)
        b = whole.map_layer(t_a, t_s, budget=0.2, max_points=300)
        pd.testing.assert_frame_equal(a.points, b.points)
    pd.testing.assert_frame_equal(lazy.gain_table(), whole.gain_table())
    drive = lazy.drive_ids[1]
    rows = lazy.drive_rows(drive)
    assert lazy.video_of(drive) == whole.video_of(drive) == f"media/{drive}.mp4"
    assert lazy.video_frames_of(rows[:5]) == whole.video_frames_of(rows[:5])
    with pytest.raises(NotFoundError, match="no column 'nope'"):
        lazy.column("nope")


def test_map_grid_levels_match_the_linear_search(ana):
    """The binary search over the nested grids picks the finest level that fits, as growing
    the cells one level at a time does."""
    for max_points in (50, 400, 3000):
        grid = ana.map.grid(None, max_points)
        rows = grid["rows"]
        level = int(round(np.log2(grid["cell_m"] / 5.0)))
        assert ana.map._occupied(level, rows) <= max_points
        assert level == 0 or ana.map._occupied(level - 1, rows) > max_points
        assert len(grid["cells"]) == ana.map._occupied(level, rows)


def test_warm_up_reads_the_heads_ahead_nearest_first_within_its_bytes(tmp_path):
    """After the warm-up every head's column is in memory (no disk read on a threshold move),
    and so are the score columns every threshold's methods read (MC dropout); with a small
    allowance those, then only the heads nearest a paper threshold, the paper heads first."""
    from drivefail_app.analysis import METHOD_SCORE_COLUMNS
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "ahead", n_frames=2000, n_drives=2, seed=4)
    ana = RunAnalysis.from_run(run, keep_derived=False)
    ana.warm()
    heads = [h["column"] for h in ana.heads]
    assert len(heads) > 3 and set(heads) <= set(ana._ahead_columns)
    assert "mc_score" in ana._ahead_columns
    np.testing.assert_array_equal(ana.column(heads[-1]), run.frames[heads[-1]].to_numpy())
    # the nearest heads are sorted too, kept beside the cache of recent rankings
    from drivefail_app.analysis import SORTED_AHEAD_HEADS
    nearest = list(ana._ahead_rankings)
    assert len(nearest) == min(SORTED_AHEAD_HEADS, len(heads))
    assert {th.column for th in PAPER_THRESHOLDS} <= set(nearest)
    for col in nearest:
        r = ana.ranking(col)
        assert r is ana._ahead_rankings[col] and "sorted" in r.__dict__
        np.testing.assert_array_equal(r.sorted, np.sort(run.frames[col].to_numpy()))
    far = heads[-1] if heads[-1] not in nearest else None
    assert far is None or "sorted" not in ana.ranking(far).__dict__
    few = RunAnalysis.from_run(run, keep_derived=False)
    shared = [c for c in METHOD_SCORE_COLUMNS if c in few.columns]
    few._read_heads_ahead(max_bytes=sum(few.column(c).nbytes for c in shared)
                          + 3 * few.column(heads[0]).nbytes)
    kept = list(few._ahead_columns)
    assert kept[:len(shared)] == shared and len(kept) == len(shared) + 3
    assert {th.column for th in PAPER_THRESHOLDS} <= set(kept[len(shared):])


def _until_idle(a: RunAnalysis, timeout_s: float = 60.0) -> None:
    import time

    deadline = time.monotonic() + timeout_s
    while not a.later_idle():
        assert time.monotonic() < deadline, "the background never finished"
        time.sleep(0.02)


def test_large_runs_work_out_evidence_and_warnings_in_the_background(tmp_path, monkeypatch):
    """``wait=False`` above LATER_FRAMES: PENDING (and the thresholds pending) first, then
    exactly what waiting gives; at or below it, the same call computes at once."""
    import drivefail_app.analysis as analysis
    from drivefail_app.analysis import PENDING
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "big", n_frames=2400, n_drives=4, seed=6, grid=False,
                              predictors=True)
    ths = [*PAPER_THRESHOLDS, Threshold(6.0, 2.5)]
    reference = RunAnalysis(run.frames, run.hazard_heads)
    want_entry, _ = reference.evidence(run.metrics, 6.0, 2.5)
    # all drives: from the analysis's own parts, exactly what threshold_metrics gives
    from drivefail_core import threshold_metrics

    head = {"column": reference.hazard_choice(6.0, 2.5).column, "t_a": 6.0, "t_s": 2.5}
    assert want_entry == threshold_metrics(run.frames, head, {"fps": 4}, intervals=False)
    assert reference.evidence(run.metrics, 6.0, 2.5, intervals=True)[0] == \
        threshold_metrics(run.frames, head, {"fps": 4}, intervals=True)
    want_warnings = reference.warnings(run.metrics, ths)

    now = RunAnalysis(run.frames, run.hazard_heads)  # small: no background at all
    assert now.evidence(run.metrics, 6.0, 2.5, wait=False) == (want_entry, "frames")
    table, pending = now.warnings_soon(run.metrics, ths)
    assert pending == [] and now.later_idle()
    pd.testing.assert_frame_equal(table, want_warnings)

    monkeypatch.setattr(analysis, "LATER_FRAMES", 1000)  # "large" from here on
    a = RunAnalysis(run.frames, run.hazard_heads)
    stored = a.evidence(run.metrics, 7, 3, wait=False)  # metrics.json holds it: no waiting
    assert stored[1] == "metrics.json"
    assert a.evidence(run.metrics, 6.0, 2.5, wait=False) == (None, PENDING)
    table, pending = a.warnings_soon(run.metrics, ths)
    assert pending == [Threshold(6.0, 2.5).label]  # the paper thresholds come from metrics.json
    assert set(table["label"]) == {th.label for th in PAPER_THRESHOLDS}
    _until_idle(a)
    assert a.evidence(run.metrics, 6.0, 2.5, wait=False) == (want_entry, "frames")
    table, pending = a.warnings_soon(run.metrics, ths)
    assert pending == []
    pd.testing.assert_frame_equal(table, want_warnings)
    # a drive selection is evidence metrics.json never holds: the background makes it too
    mask = a.drive_mask(a.drive_ids[:2])
    assert a.evidence(run.metrics, 7, 3, mask=mask, wait=False) == (None, PENDING)
    _until_idle(a)
    assert a.evidence(run.metrics, 7, 3, mask=mask, wait=False) == \
        reference.evidence(run.metrics, 7, 3, mask=reference.drive_mask(a.drive_ids[:2]))


def test_tables_kept_per_threshold_equal_a_fresh_analysis(tmp_path):
    """The curves, gains, headline and summary a page asks again come from the cache: the same
    numbers as an analysis that never saw the run, and a caller's change does not reach it."""
    from drivefail_app.analysis import EVIDENCE_BUDGETS
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "kept", n_frames=2400, n_drives=4, seed=7, grid=False,
                              predictors=True)
    a = RunAnalysis(run.frames, run.hazard_heads)
    current = Threshold(6.5, 2.0)
    ths = [*PAPER_THRESHOLDS, current]
    mask = a.drive_mask(a.drive_ids[1:])
    for _ in range(2):  # the second pass reads the cache, after other thresholds moved it
        for m in (None, mask):
            fresh = RunAnalysis(run.frames, run.hazard_heads)
            fm = None if m is None else fresh.drive_mask(a.drive_ids[1:])
            curves = a.reduction_curves(*current, mask=m)
            pd.testing.assert_frame_equal(curves, fresh.reduction_curves(*current, mask=fm))
            pd.testing.assert_frame_equal(a.onset_curves(*current, mask=m),
                                          fresh.onset_curves(*current, mask=fm))
            pd.testing.assert_frame_equal(a.gains(ths, mask=m), fresh.gains(ths, mask=fm))
            pd.testing.assert_frame_equal(a.headline_table(ths, EVIDENCE_BUDGETS, m),
                                          fresh.headline_table(ths, EVIDENCE_BUDGETS, fm))
            assert a.summary(m) == fresh.summary(fm)
            curves.loc[:, "learned"] = -1.0  # the caller's copy
            a.summary(m)["drives"] = -1
    assert (a.reduction_curves(*current)["learned"] >= 0).all() and a.summary()["drives"] == 4


def test_warm_up_starts_once_the_page_that_opened_the_run_is_drawn_and_yields_to_pages(tmp_path):
    """The app's warm-up thread waits for every page script to end before it starts, and again
    before each step (a 10M-frame warm-up is ~10 s of CPU; beside the first page it took half of
    both cores from it); ``warm(pause=…)`` calls ``pause`` before each step."""
    import threading
    import time

    from drivefail_app import widgets
    from drivefail_app.memo import DRAWING
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "paused", n_frames=2000, n_drives=2, seed=5)
    ana = RunAnalysis.from_run(run, keep_derived=False)
    pauses = []
    ana.warm(pause=lambda: pauses.append(len(ana._ahead_rankings)))
    # a pause before each method of each paper threshold, each head read and sorted ahead
    assert len(pauses) >= len(PAPER_THRESHOLDS) * 3 + len(ana._ahead_rankings)
    assert pauses == sorted(pauses) and pauses[-1] < len(ana._ahead_rankings)

    events = []

    class Stub:
        def warm(self, pause):
            events.append(("start", time.monotonic()))
            pause()  # a step while another page is drawn: waits for it
            events.append(("step", time.monotonic()))
    with DRAWING:  # the page that opened the run
        worker = threading.Thread(target=widgets._warm, args=(Stub(),), daemon=True)
        worker.start()
        time.sleep(0.3)
        assert events == []  # not while that page is drawn
    drawn = time.monotonic()
    deadline = time.monotonic() + 10
    while not events and time.monotonic() < deadline:
        time.sleep(0.01)
    assert events and events[0][1] >= drawn
    worker.join(10)
    assert [e for e, _ in events] == ["start", "step"]


def test_the_warm_up_keeps_the_columns_it_reads_and_the_next_opening_maps_them(tmp_path,
                                                                                monkeypatch):
    """The warm-up keeps the eager float columns and every head — those held in memory and,
    past the memory allowance, the rest — in the run folder; a later opening maps them instead
    of decoding Parquet, and gives the same analysis to the bit. A column read on demand is
    kept too, in the background. With ``keep_derived=False`` nothing is written."""
    import threading
    import time

    import drivefail_app.analysis as analysis_mod
    from drivefail_core import column_cache
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "kept", n_frames=3000, n_drives=3, seed=6)
    RunAnalysis.from_run(run, keep_derived=False).warm()
    assert not (run.path / column_cache.CACHE_DIR).exists()
    def keeping_done():  # columns read on demand are kept by threads of their own
        deadline = time.monotonic() + 20
        while (any(t.name == "keep-column" for t in threading.enumerate())
               and time.monotonic() < deadline):
            time.sleep(0.05)
    monkeypatch.setattr(analysis_mod, "HEADS_AHEAD_BYTES", 3 * 3000 * 4)  # most heads past it
    first = RunAnalysis.from_run(run)
    first.warm()
    keeping_done()
    heads = [h["column"] for h in first.heads]
    assert len(first._ahead_columns) < len(heads)
    kept = {p.stem for p in (run.path / column_cache.CACHE_DIR).rglob("*.npy")}
    eager_floats = {c for c in first.frames.columns if first.frames[c].dtype.kind == "f"}
    assert eager_floats | set(heads) | {"mc_score"} <= kept

    from drivefail_core.runs import open_run

    again = RunAnalysis.from_run(open_run("kept", data_root=tmp_path))
    for c in eager_floats:
        assert not again.frames[c].to_numpy().flags.writeable  # mapped, read-only
        np.testing.assert_array_equal(again.frames[c].to_numpy(), first.frames[c].to_numpy())
    th = PAPER_THRESHOLDS[1]
    np.testing.assert_array_equal(again.flags(*th), first.flags(*th))
    pd.testing.assert_frame_equal(again.reduction_curves(*th), first.reduction_curves(*th))
    for col in heads:
        np.testing.assert_array_equal(again.column(col), run.frames[col].to_numpy())
        r = again.ranking(col)  # sorted in the first one's warm-up: mapped, not sorted again
        assert isinstance(r.__dict__.get("sorted"), np.memmap), col
        np.testing.assert_array_equal(r.sorted, np.sort(run.frames[col].to_numpy()))
    # a shared deployment (keep_derived=False) maps what is kept and writes nothing
    before = sorted((run.path / column_cache.CACHE_DIR).rglob("*"))
    reader = RunAnalysis.from_run(open_run("kept", data_root=tmp_path), keep_derived=False)
    assert isinstance(reader.ranking(heads[-1]).__dict__.get("sorted"), np.memmap)
    reader.column("scene_curvature_1pm")
    keeping_done()
    assert sorted((run.path / column_cache.CACHE_DIR).rglob("*")) == before

    # a column read on demand (not a head: no warm-up keeps it) is kept in the background
    other = "scene_traffic"
    again.column(other)
    keeping_done()
    assert other in {p.stem for p in (run.path / column_cache.CACHE_DIR).rglob("*.npy")}


def test_the_run_list_changes_when_a_run_folder_does_and_only_then(tmp_path, monkeypatch):
    """The sidebar's run list is listed again when a run appears, goes or is rewritten — at
    once, with no time-to-live — and not on a rerun that changes nothing (it opens every run's
    JSON and footers)."""
    import shutil

    from drivefail_app import widgets
    from drivefail_core import runs as runs_mod
    from drivefail_core.testing import write_synthetic_run

    write_synthetic_run(tmp_path, "one", n_frames=300, n_drives=1, seed=1)
    calls = []
    real = runs_mod.list_runs
    monkeypatch.setattr(widgets, "list_runs", lambda root: calls.append(root) or real(root))
    root = str(tmp_path)
    assert [r[0] for r in widgets.runs_under(root)] == ["one"]
    assert [r[0] for r in widgets.runs_under(root)] == ["one"] and len(calls) == 1
    write_synthetic_run(tmp_path, "two", n_frames=300, n_drives=1, seed=2)
    assert sorted(r[0] for r in widgets.runs_under(root)) == ["one", "two"] and len(calls) == 2
    write_synthetic_run(tmp_path, "two", n_frames=400, n_drives=1, seed=3)  # rewritten
    widgets.runs_under(root)
    assert len(calls) == 3
    shutil.rmtree(tmp_path / "runs" / "one")
    assert [r[0] for r in widgets.runs_under(root)] == ["two"] and len(calls) == 4


def test_the_whole_runs_map_grid_and_road_outlines_are_kept_and_the_next_opening_maps_them(tmp_path):
    """The map grid of all frames (per point budget) and the road outlines, made once, are kept
    in the run folder; a later opening maps them and draws the same layer to the bit. A drive
    selection's grid is made, not kept; a shared deployment writes nothing."""
    import threading
    import time

    from drivefail_core import column_cache
    from drivefail_core.runs import open_run
    from drivefail_core.testing import write_synthetic_run

    run = write_synthetic_run(tmp_path, "map", n_frames=6000, n_drives=3, seed=8)
    derived = run.path / column_cache.CACHE_DIR

    def written():
        deadline = time.monotonic() + 20
        while any(t.name == "keep-map" for t in threading.enumerate()) and time.monotonic() < deadline:
            time.sleep(0.05)
        return sorted(p.name for p in derived.rglob("derived/*"))
    reader = RunAnalysis.from_run(run, keep_derived=False)
    reader.map_layer(5.0, 2.0, max_points=500)
    reader.map.road_paths()
    assert written() == []
    first = RunAnalysis.from_run(run)
    want = first.map_layer(5.0, 2.0, max_points=500).points
    roads = first.map.road_paths()
    mask = first.drive_mask([first.drive_ids[0]])
    first.map_layer(5.0, 2.0, mask=mask, max_points=500)
    kept = written()
    assert len(kept) == 2 and any(k.startswith("map-grid-") and k.endswith("-500") for k in kept)
    assert any(k.startswith("road-paths-") for k in kept)

    again = RunAnalysis.from_run(open_run("map", data_root=tmp_path))
    made = []
    make = again.map._make_grid
    again.map._make_grid = lambda *a: made.append(a) or make(*a)
    assert again.map.grid(None, 500)["aggregated"] and made == []  # kept: not made again
    pd.testing.assert_frame_equal(again.map_layer(5.0, 2.0, max_points=500).points, want)
    got = again.map.road_paths()
    assert len(got) == len(roads) and all(np.array_equal(a, b) for a, b in zip(got, roads))
    # another budget: made and kept beside it
    again.map_layer(7.0, 3.0, max_points=200)
    assert len(made) == 1 and len(written()) == 3


@pytest.mark.parametrize("column", ["steer_deg", "steer_pred_deg", "speed_kmh", "speed_pred_kmh"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_signal_that_is_not_a_number_is_named_with_its_row(column, bad):
    frames = synthetic_frames(600, 2, seed=5)
    frames.loc[[37, 401], column] = bad
    with pytest.raises(BadDataError, match=rf"column {column} has a NaN/inf value in row 37"):
        RunAnalysis(frames, synthetic_heads())
    # finite values whose sum overflows are numbers: they open
    big = synthetic_frames(600, 2, seed=5)
    big[column] = big[column].astype(np.float64)
    big.loc[[3, 4], column] = 1.7e308
    assert RunAnalysis(big, synthetic_heads()).n == 600


def test_gps_is_there_when_any_frame_has_it():
    frames = synthetic_frames(9000, 3, seed=6)
    frames["lat"] = np.nan
    assert not RunAnalysis(frames, synthetic_heads()).has_gps
    frames.loc[8500, "lat"] = 60.17  # beyond the first frames looked at
    assert RunAnalysis(frames, synthetic_heads()).has_gps


def test_the_gallery_from_sorted_scores_picks_the_scans_frames():
    """With the head's scores sorted (kept, or sorted ahead), the gallery's six frames are found
    by binary search and one pass: the same rows as the passes over every frame, ties included."""
    from drivefail_app.analysis import _gallery_picks, _gallery_scan

    rng = np.random.default_rng(0)
    answered = 0
    for trial in range(1500):
        n = int(rng.integers(1, 80))
        p = [rng.random(n).astype(np.float32), (rng.integers(0, 9, n) / 8).astype(np.float32),
             rng.choice([0.5, 0.25, 0.75, 0.0, 1.0, 0.4999999, 0.5000001], n).astype(np.float32),
             rng.random(n) ** 6][trial % 4]
        if trial % 3 == 0:
            p = p.copy()
            p[rng.random(n) < 0.2] = np.nan
        picks = _gallery_picks(p, np.sort(p))
        if picks is not None:  # None: a pick's frames all picked already (the scan answers)
            answered += 1
            assert picks == _gallery_scan(p, np.isfinite(p)), p
    assert answered > 1000
    # through the analysis: a sorted head's gallery is the one of a head never sorted
    frames = synthetic_frames(3000, 3, seed=8)
    sorted_ahead, fresh = RunAnalysis(frames, synthetic_heads()), RunAnalysis(frames, synthetic_heads())
    col = sorted_ahead.hazard_choice(5.0, 2.0).column
    sorted_ahead.ranking(col).prepare()
    pd.testing.assert_frame_equal(sorted_ahead.gallery(5.0, 2.0), fresh.gallery(5.0, 2.0))
    assert "sorted" not in fresh.ranking(col).__dict__
