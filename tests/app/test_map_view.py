"""The failure map: both engines draw the same points by one stated rule, every data value that
reaches a tooltip or caption is escaped, the maps share their view, and the page keeps its state
(which map, engine, layout, budget) through layout changes and opens a clicked frame."""
from __future__ import annotations

import json
import math
import re

import numpy as np
import pandas as pd
import pytest
from pathlib import Path

from streamlit.testing.v1 import AppTest

from drivefail_app import PAGE_FILES
from drivefail_app.analysis import RunAnalysis
from drivefail_app.mapgrid import (EARTH_M_PER_DEG, HAZARDOUS, MAX_POINTS, ROAD_TOL_M, road_paths,
                                   simplify)
from drivefail_app.maps import (DECK_ESCAPES_TOOLTIPS, RADIUS_PX, MapView, deck_layer_points, deck_spec, folium_data,
                                folium_map, folium_points, map_data_element, map_points,
                                moved_view, pydeck_deck, reported_view, roads_json)
from drivefail_app.present import (html_text, legend_html, map_rule, tooltip_html, tooltips,
                                   view_note)
from drivefail_core.testing import synthetic_frames, synthetic_heads, write_synthetic_run

MAP = PAGE_FILES["map"]
APP = str(Path(__file__).resolve().parents[2] / "app.py")
HOSTILE = ["<img src=x onerror=window.__pwned=1>", "{{ 'ji' ~ 'nja' }} **b** [l](javascript:x) {t}"]
KEY = ["lon", "lat", "c", "row"]


@pytest.fixture(scope="module")
def ana():
    frames = synthetic_frames(3000, 2, seed=5)
    frames["drive_id"] = frames["drive_id"].map(dict(zip(["sim-0001", "sim-0002"], HOSTILE)))
    return RunAnalysis(frames, synthetic_heads())


def hostile_run(root, names=HOSTILE, video: bool = False):
    """A run "h" of two drives named ``names`` (markup, templates) under ``root``; returns root."""
    write_synthetic_run(root, "h", n_frames=1600, n_drives=2, with_video=video,
                        drive_names=list(names), meta={"source": "<img src=x onerror=alert(1)>"})
    return root


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return hostile_run(tmp_path_factory.mktemp("data"))


def _view(ana, **kw):
    return MapView(*ana.map.view_centre(), **kw)


@pytest.mark.parametrize("max_points", [100_000, 400])
def test_both_engines_draw_the_same_points_by_one_rule(ana, max_points):
    layer = ana.map_layer(5, 2, budget=0.3, max_points=max_points)
    view = _view(ana, show_handover=True)
    deck = deck_layer_points(deck_spec(layer, roads_json(ana.map.road_paths()), view).json)
    leaflet = folium_points(folium_map(layer, ana.map.road_paths(), view))
    assert len(deck) == len(leaflet) == len(layer.points)
    pd.testing.assert_frame_equal(deck[KEY], leaflet[KEY], check_dtype=False)
    assert (deck["c"].to_numpy() == layer.points["category"].to_numpy()).all()
    # the same tooltip fields and template in both
    assert list(deck.columns) == list(leaflet.columns) == list(map_points(layer).columns)
    payload = folium_data(folium_map(layer, [], view))
    spec = json.loads(deck_spec(layer, "[]", view).json)
    frames = next(lyr for lyr in spec["layers"] if lyr.get("id") == "frames")
    assert payload["tip"] == tooltip_html(layer.aggregated)
    assert payload["radius"] == frames["getRadius"] == RADIUS_PX[layer.aggregated]
    assert frames["radiusUnits"] == "pixels" and payload["opacity"] == frames["opacity"]
    # the rule, stated: one dot per frame, or cells red when any of their frames is hazardous
    rule = map_rule(layer)
    if layer.aggregated:
        assert f"{layer.cell_m:g} m" in rule and "any of its frames is hazardous" in rule
        red = deck["c"] == HAZARDOUS
        assert (red.to_numpy() == (layer.points["n_hazardous"] > 0).to_numpy()).all()
    else:
        assert rule.startswith("Each dot is one frame")


def test_a_click_on_the_deck_is_not_held_back_for_a_double_click(ana):
    """deck.gl delays every click ~300 ms while double-click zoom is on; st.pydeck_chart turns
    the Deck's own controller on, so the map's view carries the setting."""
    layer = ana.map_layer(5, 2, budget=0.3)
    spec = json.loads(deck_spec(layer, "[]", _view(ana)).json)
    (view,) = spec["views"]
    assert view["@@type"] == "MapView" and view["controller"] == {"doubleClickZoom": False}


def test_one_point_budget_per_layout_for_both_engines():
    for layout in ("toggle", "side"):
        assert MAX_POINTS["pydeck", layout] == MAX_POINTS["folium", layout]
    assert MAX_POINTS["pydeck", "side"] <= MAX_POINTS["pydeck", "toggle"]


def test_leaflet_shows_the_scale_pydeck_shows(ana):
    view = _view(ana)
    m = folium_map(ana.map_layer(5, 2, max_points=400), [], view)
    # deck.gl's world is 512·2^z px, Leaflet's 256·2^z: the same scale is one zoom level more
    assert m.options["zoom"] == pytest.approx(view.zoom + 1) and m.options["zoom_snap"] == 0
    assert m.location == [view.lat, view.lon]


def test_hostile_drive_ids_are_escaped_in_both_engines(ana):
    layer = ana.map_layer(5, 2, max_points=100_000)
    assert set(layer.points["drive"]) == set(HOSTILE)
    deck = pydeck_deck(layer, roads_json(ana.map.road_paths()), _view(ana)).to_json()
    m = folium_map(layer, ana.map.road_paths(), _view(ana))
    page = m.get_root().render()
    for text in (deck, page):  # no markup from data in the JSON nor in the page
        assert "<img" not in text and "**b**" in text
    assert "{{" not in page and "jinja" not in page  # folium's Jinja never ran a drive id
    # pydeck's values: escaped here, or as they are where Streamlit escapes them when filling in
    want = set(HOSTILE) if DECK_ESCAPES_TOOLTIPS else {html_text(d) for d in HOSTILE}
    assert set(deck_layer_points(deck)["drive"]) == want
    assert set(folium_points(m)["drive"]) == {html_text(d) for d in HOSTILE}
    assert tooltip_html(False).endswith("{drive}")  # filled in last: no field inside an id
    # what st_folium sends: the element's script as it is, data JSON-escaped for a <script>
    script = next(c for c in m._children.values() if isinstance(c, map_data_element()))
    text = script._template.module.script(script)
    assert "<" not in text.split("var d = ", 1)[1].split(";\n", 1)[0]
    # the template-less text and the legend are escaped too
    assert all("<img" not in t for t in tooltips(layer))
    assert legend_html([("<b>x</b>", (1, 2, 3))]).endswith("&lt;b&gt;x&lt;/b&gt;")


def test_roads_are_simplified_within_their_tolerance():
    t = np.linspace(0, 1, 2000)
    lat, lon = 60 + 0.01 * t, 25 + 0.004 * np.sin(6 * t)  # a bend, a frame every ~0.6 m
    seg = np.zeros(2000)
    (path,) = road_paths(lat, lon, seg, tol_m=ROAD_TOL_M)
    assert 10 < len(path) < 400 and path[0, 1] == 60.0 and path[-1, 1] == pytest.approx(60.01)
    k = math.cos(math.radians(60))
    x, y = path[:, 0] * k * EARTH_M_PER_DEG, path[:, 1] * EARTH_M_PER_DEG
    px, py = lon * k * EARTH_M_PER_DEG, lat * EARTH_M_PER_DEG
    ax, ay, dx, dy = x[:-1], y[:-1], np.diff(x), np.diff(y)  # each frame to each segment
    s = np.clip(((px[:, None] - ax) * dx + (py[:, None] - ay) * dy) / (dx * dx + dy * dy), 0, 1)
    d = np.hypot(px[:, None] - ax - s * dx, py[:, None] - ay - s * dy).min(axis=1)
    assert d.max() < ROAD_TOL_M + 1.5  # + the 1e-5° rounding of the outline
    straight = simplify(np.arange(50.0), np.zeros(50), np.r_[True, np.zeros(48, bool), True], 0.1)
    assert straight.sum() == 2


def test_shared_view_follows_the_map_that_moved():
    init = (60.0, 25.0, 13.0)
    assert moved_view(None, init, init) is None  # a map reporting its own start: no move
    moved = moved_view(None, (60.001, 25.0, 14.0), init)
    assert moved == (60.001, 25.0, 14.0)
    assert moved_view(moved, (60.001 + 1e-9, 25.0, 14.0), init) == moved  # the echo of a follow
    assert moved_view(moved, (60.002, 25.0, 14.0), init) == (60.002, 25.0, 14.0)
    assert moved_view(moved, None, init) == moved
    assert reported_view({"center": {"lat": 60.0, "lng": 25.0}, "zoom": 12}) == (60.0, 25.0, 12.0)
    assert reported_view({"center": None}) is None
    assert view_note("folium", "side").startswith("The two maps move together")
    assert "does not report its view" in view_note("pydeck", "side")
    assert view_note("pydeck", "toggle") is None


def _app(monkeypatch, root, **params) -> AppTest:
    """The map page of run "h" in a fresh session, opened from a link with ``params``."""
    monkeypatch.setenv("DRIVEFAIL_DATA_ROOT", str(root))
    at = AppTest.from_file(APP, default_timeout=60)
    at.query_params.update(run="h", **params)
    return at.run().switch_page(MAP).run()


UNESCAPED = re.compile(r"(?<!\\)[\[\]*_`<>$]")


@pytest.mark.parametrize("engine", ["pydeck", "folium"])
def test_map_page_text_is_plain_and_layout_round_trip_keeps_b(monkeypatch, root, engine):
    at = _app(monkeypatch, root, engine=engine)
    assert not at.exception, [e.value for e in at.exception]
    for c in at.caption:
        assert not UNESCAPED.search(c.value), c.value  # captions are Markdown: all escaped
    assert any("Each dot is one frame" in c.value for c in at.caption)
    at.segmented_control(key="map_which").set_value("b").run()
    assert "handed to the human driver" in " ".join(c.value for c in at.caption)
    at.slider(key="w_budget_pct").set_value(40).run()
    at.radio(key="w_layout").set_value("side").run()
    assert not at.exception
    assert len([m for m in at.markdown if m.value.startswith("**")]) >= 2  # both titles
    at.radio(key="w_layout").set_value("toggle").run()
    assert at.segmented_control(key="map_which").value == "b"  # (b) survives the round trip
    assert at.slider(key="w_budget_pct").value == 40 and at.radio(key="w_engine").value == engine
    assert at.query_params["budget"] == "40"


def test_a_clicked_point_opens_in_the_explorer(monkeypatch, root):
    at = _app(monkeypatch, root)
    ana = RunAnalysis(__import__("drivefail_core").open_run("h", data_root=root).frames)
    row = ana.n // 3
    at.session_state["_map_open_row"] = row  # what a map click's callback leaves
    at.run()
    assert not at.exception
    assert at.query_params["drive"] == ana.drive_ids[ana.drive_codes[row]]
    assert float(at.query_params["t"]) == pytest.approx(ana.time_s[row])


def test_html_text_leaves_nothing_to_interpret():
    assert html_text("<a href='x'>{t}</a>") == "&lt;a href=&#x27;x&#x27;&gt;&#123;t&#125;&lt;/a&gt;"
