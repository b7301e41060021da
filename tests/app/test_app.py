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
from drivefail_app.present import md_plain as shown
from drivefail_app.state import CUSTOM
from drivefail_core.testing import write_synthetic_run

REPO = Path(__file__).resolve().parents[2]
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
    """Every module of drivefail_app but widgets (the view modules, and the test tooling beside
    them) imports without Streamlit or torch."""
    listed = {p.stem for p in (REPO / "drivefail_app").glob("*.py")} - {"__init__", "widgets"}
    assert set(VIEW_MODULES) <= listed
    code = ("import sys; " + "; ".join(f"import drivefail_app.{m}" for m in sorted(listed))
            + "; print('streamlit' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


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
    assert at.radio(key="w_preset").value == CUSTOM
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
    notes = shown(" ".join(w.value for w in at.warning))
    for part in ("'nope'", "ta='abc'", "ts='99'", "budget='-3'", "ghost"):
        assert part in notes
    assert at.slider(key="w_t_a").value == 5.0 and at.slider(key="w_t_s").value == 2.0
    assert at.query_params["run"] == "synthetic"
    assert "ta" not in at.query_params


def test_empty_data_root_opens_the_first_run_page(monkeypatch, tmp_path):
    """What the app is, what the build does and how long it takes, how to bring one's drives."""
    at = app(monkeypatch, tmp_path)
    assert_clean(at)
    assert "drivefail" in at.title[0].value
    text = " ".join(m.value for m in at.markdown)
    assert "driving model" in text and "failure predictor" in text  # what the app is
    assert "6 drives of 10 minutes" in text and "about 2 minutes on 2 idle CPU cores" in text
    assert "docs/formats.md" in text
    codes = " ".join(c.value for c in at.code)
    assert "drivefail --data-root" in codes and "demo" in codes
    for cmd in ("drivefail validate", "drivefail generate", "drivefail train", "evaluate"):
        assert cmd in codes
    assert at.button[0].label == "Build the demo"
    # a recorded build is quoted instead of the documented figure
    from drivefail_core.jobs import record_build
    record_build(tmp_path, 150.0)
    at = app(monkeypatch, tmp_path)
    assert "The last build here took 2.5 min" in " ".join(m.value for m in at.markdown)


def test_broken_run_is_an_error_not_a_traceback(monkeypatch, tmp_path):
    write_synthetic_run(tmp_path, "broken", n_frames=200, n_drives=1)
    (tmp_path / "runs" / "broken" / "frames" / "part-00000-00000.parquet").write_bytes(b"not parquet at all")
    at = app(monkeypatch, tmp_path)
    assert_clean(at)
    assert at.error, "expected st.error"
    msg = shown(at.error[0].value)
    assert "broken" in msg and "part-00000-00000.parquet" in msg and "Parquet" in msg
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


# -- issue 9 ------------------------------------------------------------------------------------

def test_custom_stays_custom_on_a_paper_threshold(monkeypatch, root):
    """Choosing Custom while the sliders sit on [5°, 2 km/h] keeps Custom, in the URL too."""
    at = app(monkeypatch, root)
    at.radio(key="w_preset").set_value(CUSTOM).run()
    assert_clean(at)
    assert at.radio(key="w_preset").value == CUSTOM
    assert (at.slider(key="w_t_a").value, at.slider(key="w_t_s").value) == (5.0, 2.0)
    assert at.query_params["preset"] == CUSTOM
    at.slider(key="w_t_a").set_value(7.0).run()
    at.slider(key="w_t_s").set_value(3.0).run()  # onto another paper threshold: still Custom
    assert at.radio(key="w_preset").value == CUSTOM
    assert app_like(at, OVERVIEW).radio(key="w_preset").value == CUSTOM  # the link keeps it
    at.radio(key="w_preset").set_value("paper-10-5").run()
    assert at.slider(key="w_t_a").value == 10.0 and "preset" not in at.query_params


@pytest.mark.parametrize("ta, ts, head", [("3", "1", "own head"), ("3.5", "1", "nearest head")])
def test_budget_tables_include_the_current_threshold(monkeypatch, root, ta, ts, head):
    at = app(monkeypatch, root, ta=ta, ts=ts)
    at.switch_page(BUDGET).run()
    assert_clean(at)
    label = f"[{ta}°, {ts} km/h]"
    gain = next(t.value for t in at.table if f"{label}  ← current" in list(t.value.columns))
    assert gain[f"{label}  ← current"].str.match(r"[+−-]?[\d.]+%|∞|n/a").all()
    captions = " ".join(c.value for c in at.caption)
    assert f"{label} {head}" in captions
    bold = [m.value for m in at.markdown]
    assert f"**{label}  ← current**" in bold  # a warning table of its own
    assert "computed from the frames" in captions


def test_budget_page_on_a_large_run_shows_the_rest_while_the_evidence_is_worked_out(
        monkeypatch, tmp_path):
    """Above LATER_FRAMES, a threshold metrics.json does not hold: curves and gains at once, a
    line where the evidence and its warning metrics will be; once the background has them, the
    page's rerun shows them."""
    import threading

    import drivefail_app.analysis as analysis
    from drivefail_app.memo import Later

    write_synthetic_run(tmp_path, "large", n_frames=2400, n_drives=4, seed=3, predictors=True)
    monkeypatch.setattr(analysis, "LATER_FRAMES", 1000)
    release = threading.Event()
    make_newest = Later._make_newest

    def held(self):  # the background is as slow as on a 10M-frame run until released
        release.wait(60)
        return make_newest(self)
    monkeypatch.setattr(Later, "_make_newest", held)
    at = app(monkeypatch, tmp_path, run="large", ta="6", ts="2.5")
    at.switch_page(BUDGET).run()
    assert_clean(at)
    label = "[6°, 2.5 km/h]"
    assert len(at.get("plotly_chart")) == 1  # the curves, at once
    assert any(f"{label}  ← current" in t.value.columns for t in at.table)  # the gains
    waiting = [i.value for i in at.info] + [c.value for c in at.caption]
    assert sum("in the background" in w for w in waiting) == 3  # base rates, evidence, warnings
    assert not any("false alarms / h" in t.value.columns for t in at.table)
    release.set()
    deadline = time.monotonic() + 60
    while any("in the background" in w for w in [i.value for i in at.info]
                                                + [c.value for c in at.caption]):
        assert time.monotonic() < deadline, "the evidence never arrived"
        time.sleep(0.2)
        at.run()  # what the page's polling fragment has it do once the background is done
        assert_clean(at)
    assert any("false alarms / h" in t.value.columns for t in at.table)
    assert "Base rates at " + label in " ".join(shown(c.value) for c in at.caption)
    assert f"**{label}  ← current**" in [m.value for m in at.markdown]
    assert "computed from the frames" in " ".join(c.value for c in at.caption)


def test_hostile_run_values_and_links_are_text(monkeypatch, tmp_path):
    """Markup in drive ids, run.json and query values is escaped wherever it reaches Markdown."""
    from drivefail_app.present import md

    drives = ["[d](http://evil.invalid/d) <img src=x>", "**b** `c` $x$"]
    source = "![t](http://evil.invalid/t.png) [s](http://evil.invalid/s)"
    write_synthetic_run(tmp_path, "h", n_frames=800, n_drives=2, with_video=True,
                        drive_names=drives, meta={"source": source})
    at = app(monkeypatch, tmp_path, run="h", drive=drives[0], t="20",
             budget="[b](http://evil.invalid/b)")
    assert_clean(at)
    assert md(source) in at.caption[0].value
    assert "budget='[b](http://evil.invalid/b)':" in shown(at.warning[0].value)
    assert "`http://evil.invalid/b)':`" in at.warning[0].value  # verbatim, not a link
    facts = at.table[-1].value
    assert md(source) in " ".join(map(str, facts.to_numpy().ravel()))
    at.switch_page(EXPLORER).run()
    assert_clean(at)
    assert at.selectbox(key="w_drive").value == drives[0]
    line = next(m.value for m in at.markdown if "actual:" in m.value)
    assert f"**{md(drives[0])}**" in line
    assert any(md(drives[0]) in c.value for c in at.caption)  # the gallery names it as text


def test_links_cannot_leave_the_data_root(monkeypatch, root):
    at = app(monkeypatch, root, run="../..")
    assert_clean(at)
    assert "no run '../..'" in shown(at.warning[0].value)
    assert at.title[0].value == "Run synthetic"
    from drivefail_app.widgets import load_run
    from drivefail_core.errors import NotFoundError
    with pytest.raises(NotFoundError):
        load_run.__wrapped__(str(root), "../..", 0.0)


def test_a_copied_run_folder_is_its_own_run(monkeypatch, tmp_path):
    """A copy under a new name (its run.json still says run_id "demo") is listed beside the
    original and opens as itself."""
    import json
    import shutil

    write_synthetic_run(tmp_path, "demo", n_frames=600, n_drives=2, meta={"source": "original"})
    copy = tmp_path / "runs" / "demo-copy"
    shutil.copytree(tmp_path / "runs" / "demo", copy)
    meta = json.loads((copy / "run.json").read_text())
    assert meta["run_id"] == "demo"
    meta["source"] = "the copy"
    (copy / "run.json").write_text(json.dumps(meta))
    at = app(monkeypatch, tmp_path, run="demo-copy")
    assert_clean(at)
    picker = at.selectbox(key="w_run")
    assert sorted(picker.options, key=len)[0].startswith("demo  ·")
    assert any(o.startswith("demo-copy  ·") for o in picker.options) and len(picker.options) == 2
    assert at.title[0].value == "Run demo\\-copy"
    assert "the copy" in at.caption[0].value and "written as run “demo”" in at.caption[0].value
    picker.set_value("demo").run()
    assert at.title[0].value == "Run demo" and "original" in at.caption[0].value


def test_shared_deployment_is_read_only(monkeypatch, root, tmp_path):
    monkeypatch.setenv("DRIVEFAIL_SHARED", "1")
    at = app(monkeypatch, root)
    assert_clean(at)
    with pytest.raises(ValueError, match="navigation page"):  # no build page to go to
        at.switch_page(PAGE_FILES["build"])
    empty = app(monkeypatch, tmp_path)  # no run: the first-run words, no build button
    assert_clean(empty)
    assert not [b for b in empty.button if b.label == "Build the demo"]
    assert "read-only" in empty.info[0].value
    assert not (tmp_path / "runs").exists()


AUTH = {"redirect_uri": "http://localhost:8501/oauth2callback", "cookie_secret": "not-a-secret",
        "client_id": "drivefail", "client_secret": "x",
        "server_metadata_url": "https://idp.invalid/.well-known/openid-configuration"}


def test_login_is_required_when_auth_is_configured(monkeypatch, root):
    """[auth] in the secrets: a logged-out user gets the login (or, without Authlib, the reason
    it cannot run) and nothing of the runs; a logged-in user gets the app and a log-out."""
    import importlib.util

    monkeypatch.setenv("DRIVEFAIL_DATA_ROOT", str(root))
    at = AppTest.from_file(APP, default_timeout=60)
    at.secrets["auth"] = AUTH
    at.user = {"is_logged_in": False}
    at.run()
    assert_clean(at)
    assert at.title[0].value == "drivefail" and not at.metric and not at.selectbox
    if importlib.util.find_spec("authlib"):
        assert [b.label for b in at.button] == ["Log in"]
    else:
        assert "Authlib" in at.error[0].value and not at.button
    at.user = {"is_logged_in": True, "email": "ana@example.org"}
    at.run()
    assert_clean(at)
    assert at.title[0].value == "Run synthetic"
    assert any(b.label == "Log out" for b in at.button)
    assert any("ana" in c.value for c in at.caption)


def test_xsrf_protection_stays_on():
    import tomllib

    cfg = tomllib.loads((REPO / ".streamlit" / "config.toml").read_text())
    assert cfg["server"]["enableXsrfProtection"] is True
    assert cfg["server"].get("enableCORS", True) is True


def test_gallery_open_shows_the_frame_in_view(monkeypatch, root):
    """The gallery is in the explorer's fragment, under the frame view; "Open" asks the page to
    scroll the frame view into sight (one constant script, no data in it)."""
    at = app(monkeypatch, root)
    at.switch_page(EXPLORER).run()
    heads = [h.value for h in at.subheader]
    assert "Frame" in heads
    at.button(key="open_Hazardous_low").click().run()
    assert_clean(at)
    scripts = [e for e in at.get("html")]
    assert scripts and "scrollIntoView" in scripts[-1].proto.body
    assert "frame-view" in scripts[-1].proto.body


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """Runs of an imported driving model (drivefail_core.testing.imported_example): the world's
    with video and a camera-based predictor, comma2k19's blocks without video, signals-only."""
    from drivefail_core.testing import imported_example

    root = tmp_path_factory.mktemp("byom")
    runs = imported_example(root)
    return root / "data", runs


@pytest.mark.parametrize("run_id, inputs", [("byom-world", "camera-based"),
                                            ("byom-comma", "signals-only")])
def test_imported_runs_open_on_every_page(monkeypatch, imported, run_id, inputs):
    data, runs = imported
    if run_id not in runs:
        pytest.skip("the comma2k19 fixture segment is not on this machine")
    at = app(monkeypatch, data, run=run_id)
    assert_clean(at)
    facts = shown(" ".join(str(t.value) for t in at.table))
    assert inputs in facts and "imported predictions" in facts
    visit_every_page(at)
    at.switch_page(EXPLORER).run()
    assert_clean(at)
    note = " ".join(m.value for m in at.markdown)
    video = run_id == "byom-world"
    assert ("this run has no video, gauges only" in note) is not video
    assert len(at.get("plotly_chart")) >= 1  # the signals and errors, frames or not
    assert len(at.get("image")) >= 6  # the strip: camera frames or placeholders with gauges


def test_budget_page_shows_every_method_the_onset_curve_bands_and_events(monkeypatch, tmp_path):
    """A run with every predictor column: both curves with their bands, every method in the
    tables with intervals (from metrics.json), the events table and the honest headline; at
    another threshold the intervals are resampled from the frames on request."""
    from drivefail_app.present import METHOD_LABELS

    write_synthetic_run(tmp_path, "all", n_frames=2400, n_drives=4, seed=2, predictors=True)
    at = app(monkeypatch, tmp_path, run="all", ta="7", ts="3")
    at.switch_page(BUDGET).run()
    assert_clean(at)
    charts = [c for c in at.get("plotly_chart")]
    assert len(charts) == 1  # both panels, one legend
    import json

    fig = json.loads(charts[0].proto.spec)
    for axis in ("x", "x2"):  # all failing frames on the left, fresh onsets on the right
        names = {t.get("name") for t in fig["data"] if t.get("xaxis", "x") == axis}
        for m in ("learned", "signals_only", "steer_rate", "steer_mag", "speed_change",
                  "persistence", "mc_sigma", "ensemble", "learned_now"):
            assert METHOD_LABELS[m] in names, (axis, m)
        assert any(t.get("fill") == "toself" for t in fig["data"]  # the 95 % bands
                   if t.get("xaxis", "x") == axis)
    titles = " ".join(a["text"] for a in fig["layout"]["annotations"])
    assert "Fresh onsets removed" in titles and "All failing frames removed" in titles
    tables = [t.value for t in at.table]
    methods = next(t for t in tables if "Fresh onsets removed [95 %]" in t.columns)
    assert METHOD_LABELS["persistence"] in methods.index
    assert methods["Failures removed [95 %]"].str.match(r"\d+ % \[\d+, \d+\]|\d+ %").all()
    assert methods.loc[METHOD_LABELS["learned"], "Failures removed [95 %]"].count("[") == 1
    events = next(t for t in tables if "false alarms / h" in t.columns)
    assert {"onset recall 0.5 s", "onset recall 3 s", "F3 (2 s)", "AUROC", "AUPRC"} <= set(events.columns)
    assert "[" in events.loc[METHOD_LABELS["steer_rate"], "AUROC"]
    head = next(t for t in tables if "failure rate" in t.columns)
    assert any("learned ÷ oracle" in c for c in head.columns)
    captions = " ".join(c.value for c in at.caption)
    assert "do not compare" in captions and "metrics.json" in captions
    assert "Base rates at" in captions
    # a threshold without a stored entry: no bands until asked, then resampled from the frames
    at = app(monkeypatch, tmp_path, run="all", ta="6", ts="3")
    at.switch_page(BUDGET).run()
    assert_clean(at)
    assert "No 95 % bands" in " ".join(c.value for c in at.caption)
    at.toggle(key="w_intervals").set_value(True).run()
    assert_clean(at)
    assert "resampled from the selected frames" in " ".join(c.value for c in at.caption)
