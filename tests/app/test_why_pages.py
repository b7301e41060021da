"""AppTest: the why-and-where pages (hotspots, causes, episodes; issue 12). What they show
reproduces from the run's files with the public API; tags survive a reload; data text is text."""
from __future__ import annotations

import csv
import io

import numpy as np
import pytest
from streamlit.testing.v1 import AppTest

from drivefail_app import PAGE_FILES, why
from drivefail_app.present import md, md_plain as shown
from drivefail_core import open_run
from drivefail_core.causes import cause_sentence, cause_table, condition_columns
from drivefail_core.failures import FailureFrames
from drivefail_core.hotspots import hotspot_table, road_cells
from drivefail_core.rates import wilson_interval
from drivefail_core.testing import write_synthetic_run
from drivefail_core.triage import episode_table, read_notes, update_note

APP = str(__import__("pathlib").Path(__file__).resolve().parents[2] / "app.py")
HOT, WHY, EPS, EXPLORER = (PAGE_FILES[k] for k in ("hotspots", "causes", "episodes", "explorer"))


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    write_synthetic_run(root, "synthetic", n_frames=2400, n_drives=3, seed=4)
    return root


def app(monkeypatch, root, page=None, **params) -> AppTest:
    monkeypatch.setenv("DRIVEFAIL_DATA_ROOT", str(root))
    at = AppTest.from_file(APP, default_timeout=90)
    for k, v in params.items():
        at.query_params[k] = v
    at.run()
    if page:
        at.switch_page(page).run()
    assert not at.exception, [e.value for e in at.exception]
    assert not at.error, [e.value for e in at.error]
    return at


def tags_of(at: AppTest):
    return next(m for m in at.multiselect if m.label == "Tags")


def test_hotspots_page_reproduces_from_the_run(monkeypatch, root):
    run = open_run("synthetic", data_root=root)
    ff = FailureFrames.of_run(run, (5.0, 2.0), 0.25)
    table = hotspot_table(ff, road_cells(run.frames["lat"], run.frames["lon"]))
    top = table.iloc[0]
    at = app(monkeypatch, root, HOT, cell=top["cell"])
    lo, hi = wilson_interval(int(ff.g.sum()), ff.n)
    caption = shown(at.caption[0].value)
    assert f"{len(table):,} road cells" in caption
    assert f"base rate {ff.g.mean():.1%} [{100 * lo:.1f}, {100 * hi:.1f}]" in caption
    df = at.dataframe[0].value
    assert df["cell"].iat[0] == top["cell"] and df["failing frames"].iat[0] == top["failing_frames"]
    line = next(shown(m.value) for m in at.markdown if m.value.startswith("Cell "))
    assert (f"{int(top['failing_frames'])} of {int(top['frames'])} frames fail "
            f"({top['failure_rate']:.1%} [{100 * top['rate_lo']:.1f}, {100 * top['rate_hi']:.1f}]"
            in line)
    # ranked by exposure instead
    at.radio(key="hot_sort").set_value("exposure (passes)").run()
    df = at.dataframe[0].value
    assert list(df["passes"]) == sorted(df["passes"], reverse=True)
    # the worst frame opens in the explorer
    at.button(key="hot_open").click().run()
    assert not at.exception
    rows = np.flatnonzero(ff.error_ratio() == ff.error_ratio()[int(top["worst_row"])])
    assert at.session_state["view"].drive == run.frames["drive_id"].iat[rows[0]]
    assert at.session_state["view"].time_s == pytest.approx(run.frames["t"].iat[int(top["worst_row"])])


def test_causes_page_reproduces_from_the_run(monkeypatch, root):
    run = open_run("synthetic", data_root=root)
    ff = FailureFrames.of_run(run, (7.0, 3.0), 0.10)
    table = cause_table(ff, condition_columns(run.frames), intervals=False)
    at = app(monkeypatch, root, WHY, preset="paper-7-3", budget="10")
    assert shown(at.markdown[0].value) == cause_sentence(table)
    df = at.dataframe[0].value
    first = table.iloc[0]
    assert (df["attribute"].iat[0], df["value"].iat[0]) == (first["attribute"], first["value"])
    assert df["failure rate [95 %]"].iat[0].startswith(f"{first['failure_rate']:.1%} [")
    at.selectbox(key="why_attr").set_value("scene_weather").run()
    df = at.dataframe[0].value
    assert set(df["attribute"]) == {"scene_weather"}
    assert df["frames"].sum() == len(run.frames)


def test_episodes_tag_survives_a_reload(monkeypatch, tmp_path):
    drives = ["<b>x</b> [l](http://evil.invalid)", "plain"]
    write_synthetic_run(tmp_path, "r", n_frames=1200, n_drives=2, seed=2, drive_names=drives)
    run = open_run("r", data_root=tmp_path)
    ff = FailureFrames.of_run(run, (5.0, 2.0), 0.25)
    eps = episode_table(ff)
    key = eps["key"].iat[0]
    at = app(monkeypatch, tmp_path, EPS, ep=key)
    assert md(f"Episode {key}") in [s.value for s in at.subheader]
    n, k = len(eps), int(eps["warned"].sum())
    assert shown(at.markdown[0].value).startswith(f"{n:,} failure episodes; the predictor warned of {k:,}")
    tags_of(at).set_value(["needs data", "<i>hostile</i>"])
    at.text_area[0].input("[a](http://evil.invalid) note")
    next(b for b in at.button if b.label == "Save").click().run()
    assert not at.exception, [e.value for e in at.exception]
    notes = read_notes(run.path)
    assert sorted(notes[key]["tags"]) == ["<i>hostile</i>", "needs data"]
    assert notes[key]["note"] == "[a](http://evil.invalid) note"
    # meanwhile another session adds a tag: both survive the next save of this one
    update_note(run.path, key, drive_id=eps["drive_id"].iat[0], frame=int(eps["frame"].iat[0]),
                add_tags=["other session"])
    again = app(monkeypatch, tmp_path, EPS, ep=key)  # a reload: a new session on the same link
    assert sorted(tags_of(again).value) == ["<i>hostile</i>", "needs data", "other session"]
    df = again.dataframe[0].value
    assert "needs data" in df.loc[df["episode"] == key, "tags"].iat[0]
    again.selectbox(key="ep_tag").set_value("needs data").run()
    assert list(again.dataframe[0].value["episode"]) == [key]


def test_shared_deployment_cannot_write_notes(monkeypatch, root):
    monkeypatch.setenv("DRIVEFAIL_SHARED", "1")
    run = open_run("synthetic", data_root=root)
    key = episode_table(FailureFrames.of_run(run, (5.0, 2.0)))["key"].iat[0]
    at = app(monkeypatch, root, EPS, ep=key)
    assert tags_of(at).disabled and at.text_area[0].disabled
    assert not (run.path / "notes").exists()


def test_explorer_bands_and_cause(monkeypatch, root):
    at = app(monkeypatch, root, EXPLORER)
    run = open_run("synthetic", data_root=root)
    state = at.session_state["view"]
    rows = np.flatnonzero(run.frames["drive_id"].to_numpy() == state.drive)
    ff = FailureFrames.of_run(run, (5.0, 2.0), 0.25)
    from drivefail_app.analysis import RunAnalysis
    g, alarms = why.of(RunAnalysis(run.frames, run.hazard_heads)).bands((5.0, 2.0), 0.25, rows)
    assert np.array_equal(g, ff.g[rows]) and np.array_equal(alarms, ff.alarms[rows])
    img = why.band_image(ff.g[rows], ff.alarms[rows])
    assert (img[6:, :, 0] == 220).any() and (img[:6, :, 0] == 230).any()  # red and orange lit
    assert not (img[6:, :, 0] == 220).all()
    row = rows[np.searchsorted(run.frames["t"].to_numpy()[rows], state.time_s)]
    table = cause_table(ff, condition_columns(run.frames), intervals=False)
    from drivefail_core.causes import likely_cause
    expected = why.cause_text(likely_cause(table, condition_columns(run.frames), [row])[0])
    captions = [shown(c.value) for c in at.caption]
    if expected is None:
        assert not any(c.startswith("Likely cause") for c in captions)
    else:
        assert expected in captions


def test_compare_page_reproduces_from_the_runs(monkeypatch, tmp_path):
    from drivefail_app.comparing import counts_text
    from drivefail_core.compare import RunComparison

    write_synthetic_run(tmp_path, "a", n_frames=1600, n_drives=2, seed=1)
    write_synthetic_run(tmp_path, "b", n_frames=1600, n_drives=2, seed=2)
    at = app(monkeypatch, tmp_path, PAGE_FILES["compare"], run="a", vs="b")
    c = RunComparison(open_run("a", data_root=tmp_path), open_run("b", data_root=tmp_path),
                      (5.0, 2.0), 0.25)
    assert shown(at.markdown[0].value) == counts_text(c.counts())
    t = c.delta_table()
    df = at.dataframe[0].value
    assert df["A: a"].iat[0] == f"{t['a'].iat[0]:.1%}" and df["B: b"].iat[0] == f"{t['b'].iat[0]:.1%}"
    assert df["B − A [95 %]"].iat[0].startswith(f"{100 * t['delta'].iat[0]:+.1f} pp [")
    alone = app(monkeypatch, tmp_path / "none", None)  # no runs at all: nothing to compare
    assert not alone.exception


def test_compare_page_without_a_second_run(monkeypatch, root):
    at = app(monkeypatch, root, PAGE_FILES["compare"])
    assert "no other run" in at.info[0].value


def test_more_like_this_shows_the_nearest_failing_frames(monkeypatch, tmp_path):
    import dataclasses

    import torch

    from drivefail_core.models.rcnet import RCNet
    from drivefail_core.similar import compute_embeddings, nearest, read_embeddings, write_embeddings

    run = write_synthetic_run(tmp_path, "e", n_frames=400, n_drives=2, seed=3, with_video=True)
    torch.manual_seed(0)
    model = RCNet("small", "driving")
    state = {"model": model.state_dict(), "model_config": dataclasses.asdict(model.config),
             "config": {"resize": 72, "crop": 64}}
    write_embeddings(run, compute_embeddings(run, state), "test")
    ff = FailureFrames.of_run(run, (5.0, 2.0))
    e = episode_table(ff).iloc[0]
    rows = np.arange(e["row"], e["row"] + e["frames"])
    worst = int(rows[np.argmax(ff.error_ratio()[rows])])
    near, sims = nearest(read_embeddings(run), worst, run.frames["drive_id"].factorize()[0],
                         run.frames["t"].to_numpy(), k=6, candidates=ff.g)
    at = app(monkeypatch, tmp_path, EPS, ep=e["key"])
    captions = [shown(c.value) for c in at.caption]
    for r, s in zip(near, sims):
        line = f"{s:.3f} · {run.frames['drive_id'].iat[r]} at {run.frames['t'].iat[r]:.2f} s"
        assert line in captions


def test_bookmarks_in_links_are_checked():
    from drivefail_app.state import MAX_BOOKMARK_CHARS, ViewState, parse_params

    s, notes = parse_params({"cell": "8a1126d338dffff", "ep": "<b>d</b>@12", "vs": "b"},
                            runs=["a", "b"])
    assert (s.cell, s.episode, s.other) == ("8a1126d338dffff", "<b>d</b>@12", "b") and not notes
    assert parse_params(s.to_params(), runs=["a", "b"])[0] == s
    bad, notes = parse_params({"cell": "x" * (MAX_BOOKMARK_CHARS + 1), "ep": "a\nb", "vs": "zz"},
                              runs=["a"])
    assert (bad.cell, bad.episode, bad.other) == (None, None, None) and len(notes) == 3
    assert ViewState().to_params() == {}


def test_the_explorers_likely_cause_is_the_tables(root):
    from drivefail_app.analysis import RunAnalysis
    from drivefail_core.causes import likely_cause

    run = open_run("synthetic", data_root=root)
    ww = why.of(RunAnalysis(run.frames, run.hazard_heads))
    for th in ((5.0, 2.0), (7.0, 3.0), (12.0, 6.0)):
        table = cause_table(FailureFrames.of_run(run, th), condition_columns(run.frames),
                            reductions=False, intervals=False)
        for row in (0, 100, 1200, 2399):
            assert ww.likely_cause(th, 0.25, row) == likely_cause(
                table, condition_columns(run.frames), [row])[0]


def test_episode_csv_escapes_formulas_in_every_text_column(tmp_path):
    """A drive id a spreadsheet would run as a formula reaches the CSV with an apostrophe: in
    the episode table's categorical drive column and its text key column alike (pandas 3 text
    is not ``object``, so a check for object columns alone would miss both)."""
    drives = ["=HYPERLINK(\"http://evil.invalid\")", "+1", "-2", "@SUM(A1)", "plain"]
    write_synthetic_run(tmp_path, "r", n_frames=1500, n_drives=5, seed=3, drive_names=drives)
    run = open_run("r", data_root=tmp_path)
    eps = episode_table(FailureFrames.of_run(run, (5.0, 2.0), 0.25))
    assert set(eps["drive_id"]) == set(drives)
    header, *cells = csv.reader(io.StringIO(why.table_csv(eps, "=run", (5.0, 2.0), 0.25).decode()))
    col = {name: i for i, name in enumerate(header)}
    for c in cells:
        for name in ("run", "key", "drive_id"):
            assert c[col[name]][:1] not in "=+-@", (name, c[col[name]])
        assert c[col["drive_id"]].lstrip("'") in drives
    assert float(cells[0][col["t_a_deg"]]) == 5.0  # numbers stay numbers


def test_comparison_on_the_analyses_failures_equals_its_own(tmp_path):
    """Where a run's common frames are all its frames, the comparison takes the failures its
    analysis keeps for the other pages — the same counts, deltas and curves as reading the
    runs itself, at a threshold and after a budget move; a run with frames B lacks is not."""
    import pandas as pd

    from drivefail_app import comparing
    from drivefail_app.analysis import RunAnalysis
    from drivefail_core import write_run
    from drivefail_core.testing import synthetic_heads

    a = write_synthetic_run(tmp_path, "a", n_frames=2400, n_drives=3, seed=5, predictors=True)
    b = write_synthetic_run(tmp_path, "b", n_frames=2400, n_drives=3, seed=6, predictors=True)
    ana_a, ana_b = RunAnalysis.from_run(a), RunAnalysis.from_run(b)
    from drivefail_app.analysis import CURVE_BUDGETS
    # MC dropout's rankings as a large run's warm-up keeps them: sorted, with cut codes
    coded = ana_a.ranking("mc_score").prepare().keep_cuts(CURVE_BUDGETS)
    for budget in (0.25, 0.4):
        mine, mine_t = comparing.comparison(a, b, (6.0, 2.5), budget, analyses=(ana_a, ana_b))
        own = comparing.RunComparison(a, b, (6.0, 2.5), budget)  # reads the runs itself
        theirs, theirs_t = own.counts(), own.delta_table()
        assert mine.fa is ana_a.failure_frames((6.0, 2.5), budget)  # the analysis's own
        assert mine.aligned.ranking("a", "mc_score") is coded  # … and its MC ranking
        assert mine.counts() == theirs
        pd.testing.assert_frame_equal(mine_t, theirs_t)
        own_curves = own.curves(comparing.CURVE_BUDGETS)
        assert set(own_curves) == set(mine.curves(comparing.CURVE_BUDGETS))
        for k, v in mine.curves(comparing.CURVE_BUDGETS).items():
            np.testing.assert_array_equal(v, own_curves[k])  # counted from codes, to the bit
    shorter = a.frames.iloc[:-50]
    write_run(tmp_path, "c", shorter, {**{k: a.meta[k] for k in ("source", "splits", "mc_passes")},
                                       "hazard_heads": synthetic_heads()})
    c_run = open_run("c", data_root=tmp_path)
    mixed, _ = comparing.comparison(a, c_run, (6.0, 2.5), 0.25,
                                    analyses=(ana_a, RunAnalysis.from_run(c_run)))
    assert mixed.fa is not ana_a.failure_frames((6.0, 2.5), 0.25)  # A has 50 frames C lacks
    assert mixed.aligned.ranking("a", "mc_score") is not coded
    assert mixed.n == 2350


def test_the_episode_list_filters_and_finds_as_the_whole_table(root):
    """The episodes page reads every episode's few columns and makes whole rows only for those
    it shows: the same rows, filters and picks as the whole table's."""
    from drivefail_app.analysis import RunAnalysis

    run = open_run("synthetic", data_root=root)
    th, budget = (5.0, 2.0), 0.25
    ww = why.of(RunAnalysis.from_run(run, keep_derived=False))
    whole = why.of(RunAnalysis.from_run(run, keep_derived=False)).episodes(th, budget)
    listing = ww.episode_list(th, budget)
    assert len(listing) == len(whole) > 6 and "key" not in listing.columns
    pick = listing.index[[1, 4, 5]]
    rows = ww.episode_rows(th, budget, pick)
    for c in whole.columns:
        a, b = rows[c], whole[c].iloc[pick]
        assert [str(x) for x in a] == [str(x) for x in b], c
    # a budget move: the same rows as a fresh analysis's whole table at that budget (the
    # likely causes read lifts, which the budget does not change)
    other = why.of(RunAnalysis.from_run(run, keep_derived=False)).episodes(th, 0.4)
    moved = ww.episode_rows(th, 0.4, pick)
    for c in other.columns:
        assert [str(x) for x in moved[c]] == [str(x) for x in other[c].iloc[pick]], c
    keys = list(whole["key"].iloc[pick])
    notes = {keys[0]: {"tags": ["a"]}, keys[1]: {"tags": ["a", "b"]}, keys[2]: {"tags": []},
             "not-a-key": {"tags": ["a"]}, "nowhere@12345678": {"tags": ["b"]}}
    for f in ({"which": "tagged"}, {"tag": "b"}, {"which": "missed", "tag": "a"},
              {"drives": [whole["drive_id"].iat[0]], "min_duration_s": 0.5}):
        assert list(why.filter_episodes(listing, notes, **f).index) == list(
            why.filter_episodes(whole, notes, **f).index), f
    tagged = [i for i, k in enumerate(whole["key"]) if notes.get(k, {}).get("tags")]
    assert list(why.filter_episodes(listing, notes, which="tagged").index) == tagged == list(pick[:2])
    assert list(why.find_episode(listing, keys[2])) == [pick[2]]
    assert len(why.find_episode(listing, "nowhere@3")) == len(why.find_episode(listing, "")) == 0
    assert len(ww.episode_rows(th, budget, why.find_episode(listing, "x@1"))) == 0


def test_the_comparison_map_colours_each_change_in_the_browser(tmp_path):
    """The changes' layer sends a category code per point, and its colour accessor gives each
    category its colour (read here as Python: ``c == k ? rgb : …``)."""
    import json
    import re

    from drivefail_app.comparing import CATEGORY, CHANGE_COLOURS, compare_deck, map_points
    from drivefail_core.compare import RunComparison

    write_synthetic_run(tmp_path, "a", n_frames=1600, n_drives=2, seed=1)
    write_synthetic_run(tmp_path, "b", n_frames=1600, n_drives=2, seed=2)
    c = RunComparison(open_run("a", data_root=tmp_path), open_run("b", data_root=tmp_path),
                      (5.0, 2.0), 0.25)
    pts = map_points(c)
    rows = c.mapped_changes()
    assert len(pts) == len(rows) > 0 and set(np.unique(c.category[rows])) == set(CATEGORY)
    assert list(pts["c"]) == list(c.category[rows])
    assert list(pts["what"].astype(str)) == [CATEGORY[k][0] for k in c.category[rows]]
    as_python = re.sub(r"c == (\d+) \? (\[[^\]]*\]) : ", r"\2 if c == \1 else ", CHANGE_COLOURS)
    for k, (_, rgb) in CATEGORY.items():
        assert eval(as_python, {"c": k}) == list(rgb)
    deck = json.loads(compare_deck(c, "[]", (0.0, 0.0, 10)).to_json())
    layer = next(x for x in deck["layers"] if x["id"] == "changes")
    assert layer["getFillColor"] == "@@=" + CHANGE_COLOURS
