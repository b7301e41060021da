"""AppTest: the app's page logic — presets, sliders, query parameters, empty and broken data —
and the app's layout rules (pages hold UI only, the view logic imports without Streamlit)."""
from __future__ import annotations

import ast
import subprocess
import sys
import time
from pathlib import Path

import pytest
from streamlit.testing.v1 import AppTest

from drivefail_app.analysis import RunAnalysis
from drivefail_app import PAGE_FILES
from drivefail_core.testing import write_synthetic_run

REPO = Path(__file__).resolve().parents[1]
APP = str(REPO / "app.py")
PAGES = list(PAGE_FILES.values())
OVERVIEW, MAP, EXPLORER, BUDGET = (PAGE_FILES[k] for k in ("overview", "map", "explorer", "budget"))
VIEW_MODULES = ("analysis", "mapgrid", "present", "state", "charts", "maps", "overlays", "memo")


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


def app_like(other: AppTest, page: str) -> AppTest:
    """A fresh session opened on ``other``'s URL (same data root) and ``page``."""
    at = AppTest.from_file(APP, default_timeout=60)
    for k in other.query_params:
        at.query_params[k] = other.query_params[k]
    at.run()
    return at.switch_page(page).run()


def assert_clean(at: AppTest) -> None:
    assert not at.exception, [e.value for e in at.exception]


def visit_every_page(at: AppTest) -> None:
    for page in PAGES:
        at.switch_page(page).run()
        assert_clean(at)
        assert not at.error, (page, [e.value for e in at.error])


def test_pages_hold_ui_only():
    """No page file defines a class; each is a script of widgets over drivefail_app."""
    files = sorted((REPO / "app_pages").glob("*.py"))
    assert {str(f.relative_to(REPO)) for f in files} == set(PAGES)
    for f in files:
        classes = [n.name for n in ast.walk(ast.parse(f.read_text())) if isinstance(n, ast.ClassDef)]
        assert not classes, f"{f.name} defines {classes}: move them into drivefail_app"
    assert not (REPO / "pages").exists()  # the legacy folder Streamlit would take for v1 pages


def test_view_modules_import_without_streamlit():
    code = ("import sys; " + "; ".join(f"import drivefail_app.{m}" for m in VIEW_MODULES)
            + "; print('streamlit' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
    listed = {p.stem for p in (REPO / "drivefail_app").glob("*.py")} - {"__init__", "widgets"}
    assert listed == set(VIEW_MODULES)


def test_core_never_imports_the_app():
    for f in (REPO / "drivefail_core").rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not any(n.split(".")[0] in ("drivefail_app", "streamlit") for n in names), f


def test_every_page_renders(monkeypatch, root):
    at = app(monkeypatch, root)
    assert_clean(at)
    assert not at.error
    assert at.title[0].value == "Run synthetic"
    assert [m.value for m in at.metric][0] == "3"  # drives
    visit_every_page(at)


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
    at.switch_page(BUDGET).run()
    at.slider(key="w_budget_pct").set_value(40).run()
    at.switch_page(OVERVIEW).run()
    at.switch_page(BUDGET).run()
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
    at.switch_page(BUDGET).run()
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
    at.switch_page(EXPLORER).run()
    assert_clean(at)
    assert any("What the model saw" in m.value for m in at.markdown)
    btn = at.button(key="open_Safe_high")
    btn.click().run()
    assert_clean(at)
    t = at.slider(key="w_time_s").value
    assert at.query_params["t"] == f"{t:g}"
    assert at.query_params["drive"] == at.selectbox(key="w_drive").value
    before = t
    at.button[1].click().run()  # "−¼ s"
    assert at.slider(key="w_time_s").value == max(before - 0.25, 0.0)
    # the URL opens the same frame in a fresh session
    again = app_like(at, page=EXPLORER)
    assert again.slider(key="w_time_s").value == at.slider(key="w_time_s").value
    assert again.selectbox(key="w_drive").value == at.selectbox(key="w_drive").value


@pytest.mark.parametrize("params", [{"engine": "folium"}, {"layout": "side"},
                                    {"engine": "folium", "layout": "side", "drives": "sim-0002"}])
def test_map_engines_and_layouts(monkeypatch, root, params):
    at = app(monkeypatch, root, **params)
    at.switch_page(MAP).run()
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
    visit_every_page(at)
    at.switch_page(MAP).run()
    assert "no GPS" in at.info[0].value
    at.switch_page(BUDGET).run()
    assert "nearest head" in at.caption[0].value


def test_play_stops_at_the_end_of_the_drive(monkeypatch, root):
    at = app(monkeypatch, root)
    at.switch_page(EXPLORER).run()
    end = at.slider(key="w_time_s").max
    at.slider(key="w_time_s").set_value(end).run()
    at.toggle(key="fx_play").set_value(True).run()
    assert_clean(at)
    assert at.toggle(key="fx_play").value is False and at.slider(key="w_time_s").value == end
