"""AppTest: the app's page logic — presets, sliders, query parameters, empty and broken data."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest
from streamlit.testing.v1 import AppTest

from drivefail_core.analysis import RunAnalysis
from drivefail_core.testing import write_synthetic_run

APP = str(Path(__file__).resolve().parents[1] / "app.py")
PAGES = ["pages/overview.py", "pages/failure_map.py", "pages/frame_explorer.py",
         "pages/budget.py", "pages/build_demo.py"]


@pytest.fixture(autouse=True)
def navigation_v2(monkeypatch):
    """AppTest (Streamlit 1.68) resets PagesManager.uses_pages_directory before every run, so from
    the second run on, a `pages/` folder beside app.py is taken for the old v1 multipage layout and
    the page file runs without app.py. A real server keeps the flag st.navigation set (False);
    do the same here."""
    from streamlit.runtime.pages_manager import PagesManager

    init = PagesManager.__init__

    def patched(self, *args, **kwargs):
        init(self, *args, **kwargs)
        PagesManager.uses_pages_directory = False
    monkeypatch.setattr(PagesManager, "__init__", patched)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    write_synthetic_run(root, "synthetic", n_frames=2400, n_drives=3, with_video=True, seed=1)
    return root


def app(monkeypatch, root, **params) -> AppTest:
    monkeypatch.setenv("DRIVEFAIL_DATA_ROOT", str(root))
    at = AppTest.from_file(APP, default_timeout=60)
    for k, v in params.items():
        at.query_params[k] = v
    return at.run()


def assert_clean(at: AppTest) -> None:
    assert not at.exception, [e.value for e in at.exception]


def test_every_page_renders(monkeypatch, root):
    at = app(monkeypatch, root)
    assert_clean(at)
    assert not at.error
    assert at.title[0].value == "Run synthetic"
    assert [m.value for m in at.metric][0] == "3"  # drives
    for page in PAGES:
        at.switch_page(page).run()
        assert_clean(at)
        assert not at.error, (page, [e.value for e in at.error])


def test_preset_sets_both_sliders_and_the_url(monkeypatch, root):
    at = app(monkeypatch, root)
    at.radio(key="w_preset").set_value("paper-7-3").run()
    assert_clean(at)
    assert at.slider(key="w_t_a").value == 7.0
    assert at.slider(key="w_t_s").value == 3.0
    assert at.query_params["ta"] == "7" and at.query_params["ts"] == "3"


def test_slider_off_preset_reads_custom(monkeypatch, root):
    at = app(monkeypatch, root)
    at.slider(key="w_t_a").set_value(8.5).run()
    assert at.radio(key="w_preset").value == "Custom"
    assert at.query_params["ta"] == "8.5"
    # the failure-rate table follows: the current threshold is added to the paper's three
    table = at.dataframe[0].value
    assert any("8.5°, 2 km/h" in str(i) for i in table.index)


def test_state_survives_page_switches(monkeypatch, root):
    at = app(monkeypatch, root)
    at.slider(key="w_t_s").set_value(4.0).run()
    at.switch_page("pages/budget.py").run()
    at.slider(key="w_budget_pct").set_value(40).run()
    at.switch_page("pages/overview.py").run()
    at.switch_page("pages/budget.py").run()
    assert at.slider(key="w_t_s").value == 4.0
    assert at.slider(key="w_budget_pct").value == 40
    assert at.query_params["budget"] == "40"


def test_query_params_round_trip(monkeypatch, root):
    drives = RunAnalysis(__import__("drivefail_core").open_run("synthetic", data_root=root).frames
                         ).drive_ids
    at = app(monkeypatch, root, run="synthetic", ta="10", ts="5", budget="35",
             drives=drives[1], engine="folium")
    assert_clean(at)
    assert at.radio(key="w_preset").value == "paper-10-5"
    assert at.multiselect(key="w_drives").value == [drives[1]]
    assert at.metric[0].value == "1"
    got = {k: at.query_params[k] for k in ("run", "ta", "ts", "budget", "drives", "engine")}
    assert got == {"run": "synthetic", "ta": "10", "ts": "5", "budget": "35",
                   "drives": drives[1], "engine": "folium"}
    at.switch_page("pages/budget.py").run()
    assert at.slider(key="w_budget_pct").value == 35
    assert "35% manual driving" in at.markdown[0].value


def test_bad_query_params_fall_back_with_a_note(monkeypatch, root):
    at = app(monkeypatch, root, run="nope", ta="abc", ts="99", budget="-3", drives="ghost")
    assert_clean(at)
    notes = " ".join(w.value for w in at.warning)
    for part in ("'nope'", "ta='abc'", "ts='99'", "budget='-3'", "ghost"):
        assert part in notes
    assert at.slider(key="w_t_a").value == 5.0 and at.slider(key="w_t_s").value == 2.0
    assert at.query_params["run"] == "synthetic"
    assert "ta" not in at.query_params


def test_empty_data_root_opens_the_build_page(monkeypatch, tmp_path):
    at = app(monkeypatch, tmp_path)
    assert_clean(at)
    assert at.title[0].value == "Build the demo"
    assert any("drivefail --data-root" in c.value and "demo" in c.value for c in at.code)
    assert at.button[0].label == "Build the demo"


def test_broken_run_is_an_error_not_a_traceback(monkeypatch, tmp_path):
    write_synthetic_run(tmp_path, "broken", n_frames=200, n_drives=1)
    (tmp_path / "runs" / "broken" / "frames.parquet").write_bytes(b"not parquet at all")
    at = app(monkeypatch, tmp_path)
    assert_clean(at)
    assert at.error, "expected st.error"
    msg = at.error[0].value
    assert "broken" in msg and "frames.parquet" in msg and "Parquet" in msg
    # the sidebar still offers the run picker, so another run can be chosen
    assert at.selectbox(key="w_run").value == "broken"


def test_explorer_gallery_open_button_moves_the_cursor(monkeypatch, root):
    at = app(monkeypatch, root)
    at.switch_page("pages/frame_explorer.py").run()
    assert_clean(at)
    assert any("What the model saw" in m.value for m in at.markdown)
    btn = at.button(key="open_Safe_high")
    btn.click().run()
    assert_clean(at)
    t = at.slider(key="w_fx_t").value
    assert at.query_params["t"] == f"{t:g}"
    assert at.query_params["drive"] == at.selectbox(key="w_fx_drive").value
    before = t
    at.button[1].click().run()  # "−¼ s"
    assert at.slider(key="w_fx_t").value == max(before - 0.25, 0.0)


@pytest.mark.parametrize("params", [{"engine": "folium"}, {"layout": "side"},
                                    {"engine": "folium", "layout": "side", "drives": "sim-0002"}])
def test_map_engines_and_layouts(monkeypatch, root, params):
    at = app(monkeypatch, root, **params)
    at.switch_page("pages/failure_map.py").run()
    assert_clean(at)
    captions = " ".join(c.value for c in at.caption)
    assert "frames drawn" in captions
    if params.get("layout") != "side":  # the toggle shows (b) on request
        at.segmented_control(key="map_which").set_value("b").run()
        assert_clean(at)
        assert "handed to the human driver" in " ".join(c.value for c in at.caption)


def test_build_page_runs_the_job_and_reports_failure(monkeypatch, tmp_path):
    """The build button starts the background job; a failing build is an error box with its
    last log line (a stand-in child replaces the real pipeline)."""
    import drivefail_core.jobs as jobs

    script = ("import sys\n"
              "print('@@progress {\"stage\": \"generate\", \"fraction\": 0.1}')\n"
              "print('drivefail: error: no OSM extract')\n"
              "sys.exit(1)\n")
    init = jobs.DemoBuild.__init__

    def stand_in(self, data_root, force=False, command=None):
        init(self, data_root, force, [sys.executable, "-c", script])
    monkeypatch.setattr(jobs.DemoBuild, "__init__", stand_in)
    at = app(monkeypatch, tmp_path)
    at.button[0].click().run()
    assert_clean(at)
    for _ in range(50):
        at.run()
        if at.error:
            break
        time.sleep(0.1)
    assert at.error and "no OSM extract" in at.error[0].value


def test_run_without_gps_or_video_still_renders(monkeypatch, tmp_path):
    """comma2k19-like runs: no GPS on some drives, no video at all — no page breaks."""
    from drivefail_core.runs import write_run
    from drivefail_core.testing import synthetic_frames, synthetic_heads

    f = synthetic_frames(1200, 2, seed=4, grid=False)
    f["lat"], f["lon"] = float("nan"), float("nan")
    write_run(tmp_path, "nogps", f, {"source": "test", "splits": {"3": ["sim-0001", "sim-0002"]},
                                     "config": {}, "mc_passes": 5,
                                     "hazard_heads": synthetic_heads(grid=False)})
    at = app(monkeypatch, tmp_path, ta="6", ts="2.5")  # no head of its own: nearest is used
    for page in PAGES:
        at.switch_page(page).run()
        assert_clean(at)
        assert not at.error, (page, [e.value for e in at.error])
    at.switch_page("pages/failure_map.py").run()
    assert "no GPS" in at.info[0].value
    at.switch_page("pages/budget.py").run()
    assert "nearest head" in at.caption[0].value


def test_play_stops_at_the_end_of_the_drive(monkeypatch, root):
    at = app(monkeypatch, root)
    at.switch_page("pages/frame_explorer.py").run()
    end = at.slider(key="w_fx_t").max
    at.slider(key="w_fx_t").set_value(end).run()
    at.toggle(key="fx_play").set_value(True).run()
    assert_clean(at)
    assert at.toggle(key="fx_play").value is False and at.slider(key="w_fx_t").value == end
