"""The failure map in headless Chromium: hostile drive ids stay text in both engines' tooltips
(no script runs, in the page or in folium's iframe), folium's side-by-side maps move together,
and a click on a folium point opens it in the frame explorer.

Run: pytest -m browser tests/browser/test_browser_map.py  (needs /usr/bin/chromium; `.ci/run` installs it)
"""
from __future__ import annotations

import math
import os
import time

import pytest

from drivefail_app.browser import CHROMIUM, browser, exceptions, streamlit_server, visit, wait_ready
from drivefail_core.testing import write_synthetic_run

NO_CHROMIUM = not os.path.exists(CHROMIUM) and not os.environ.get("CI")  # CI: must be there
pytestmark = [pytest.mark.browser, pytest.mark.skipif(NO_CHROMIUM, reason=f"no {CHROMIUM}")]

HOSTILE = ["<img src=x onerror=window.__pwned=1>", "<svg onload=window.__pwned=2> **b** {t}"]
FOLIUM = "iframe[title*='streamlit_folium']"


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    """(url, data root, page): the app on run "h" with hostile drive ids, one Chromium page."""
    root = tmp_path_factory.mktemp("data")
    write_synthetic_run(root, "h", 1600, 2, with_video=True, drive_names=HOSTILE)
    with streamlit_server(root) as url, browser() as b:
        yield url, root, b.new_page(viewport={"width": 1500, "height": 1000})


def pwned(page) -> list:
    return [f.evaluate("() => window.__pwned === undefined ? null : window.__pwned")
            for f in page.frames]


def folium_frames(page):
    return [f for f in page.frames if "streamlit_folium" in f.url]


def folium_marker(page, which: int = 0, at: float = 0.5) -> tuple[float, float]:
    """Page coordinates of a circle marker inside the view of the ``which``-th folium map."""
    frame = folium_frames(page)[which]
    frame.wait_for_function("() => window.map && Object.values(window.map._layers)"
                            ".some(l => l instanceof L.CircleMarker)", timeout=30_000)
    iframe = page.query_selector_all(FOLIUM)[which]
    iframe.scroll_into_view_if_needed()  # else a click's focus scrolls the page under the mouse
    box = iframe.bounding_box()
    x, y = frame.evaluate("""(at) => {
        const b = window.map.getBounds().pad(-0.15);
        const ms = Object.values(window.map._layers)
            .filter(l => l instanceof L.CircleMarker && b.contains(l.getLatLng()));
        const p = window.map.latLngToContainerPoint(ms[Math.floor(ms.length * at)].getLatLng());
        const r = document.getElementById('map_div').getBoundingClientRect();
        return [p.x + r.left, p.y + r.top]; }""", at)
    return box["x"] + x, box["y"] + y


def folium_view(page) -> list[tuple[float, float, float]]:
    return [tuple(f.evaluate("() => { const c = window.map.getCenter(); "
                             "return [c.lat, c.lng, window.map.getZoom()]; }"))
            for f in folium_frames(page)]


def folium_views_agreeing(page, timeout_s: float = 20.0) -> list[tuple[float, float, float]]:
    """Both maps' views once they agree (a drag can end in an inertial glide: (b)'s last move
    reaches (a) a rerun later), or the last pair seen when they never do."""
    deadline = time.monotonic() + timeout_s
    while True:
        wait_ready(page)
        a, b = views = folium_view(page)
        if a == pytest.approx(b, abs=1e-6) or time.monotonic() > deadline:
            return views
        page.wait_for_timeout(250)


def deck_pixel(page, ana, row: int) -> tuple[float, float]:
    """Page position of frame ``row`` on the one-map pydeck map: web-Mercator pixels (deck.gl:
    512·2^zoom round the world) from the map's centre, which is the canvas's centre."""
    from drivefail_app.maps import HEIGHT_PX, WIDTH_PX

    lat0, lon0, zoom = ana.map.view_centre(None, width_px=WIDTH_PX["toggle"], height_px=HEIGHT_PX)
    k = 256 * 2 ** zoom / math.pi
    lat, lon = float(ana.frames["lat"].iat[row]), float(ana.frames["lon"].iat[row])
    north = [math.log(math.tan(math.pi / 4 + math.radians(v) / 2)) for v in (lat, lat0)]
    box = page.wait_for_selector("[data-testid='stDeckGlJsonChart'] canvas").bounding_box()
    return (box["x"] + box["width"] / 2 + k * math.radians(lon - lon0),
            box["y"] + box["height"] / 2 - k * (north[0] - north[1]))


def test_hostile_drive_ids_stay_text_in_both_maps(app):
    from drivefail_app.analysis import RunAnalysis
    from drivefail_core.runs import open_run

    url, root, page = app
    ana = RunAnalysis(open_run("h", data_root=root).frames)
    assert visit(page, f"{url}/failure_map?run=h", settle_ms=1500) == []
    page.mouse.move(*deck_pixel(page, ana, ana.n // 4))
    tip = page.wait_for_selector(".deck-tooltip", state="visible", timeout=10_000)
    assert any(name in tip.inner_text() for name in HOSTILE), (tip.inner_text(), tip.inner_html())
    assert not page.query_selector_all(".deck-tooltip img, .deck-tooltip svg")
    assert pwned(page) == [None] * len(page.frames)

    # folium: hover a circle marker inside the map's iframe
    assert visit(page, f"{url}/failure_map?run=h&engine=folium", settle_ms=500) == []
    page.mouse.move(*folium_marker(page))
    frame = folium_frames(page)[0]
    tip = frame.wait_for_selector(".leaflet-tooltip", state="visible", timeout=10_000)
    assert any(name in tip.inner_text() for name in HOSTILE)
    assert not frame.query_selector_all(".leaflet-tooltip img, .leaflet-tooltip svg")
    assert pwned(page) == [None] * len(page.frames)


def test_side_by_side_folium_maps_move_together(app):
    url, _, page = app
    assert visit(page, f"{url}/failure_map?run=h&engine=folium&layout=side", settle_ms=500) == []
    assert len(folium_frames(page)) == 2
    first, _ = folium_view(page)
    page.mouse.move(*folium_marker(page, 0))
    page.mouse.wheel(0, -400)  # zoom in on (a)
    for frame in folium_frames(page):  # (a) zooms, and (b) follows after a rerun
        frame.wait_for_function("(z) => window.map.getZoom() > z + 0.5", arg=first[2],
                                timeout=20_000)
    a, b = folium_views_agreeing(page)
    assert a[2] > first[2] + 0.5 and b == pytest.approx(a, abs=1e-6)
    box = page.query_selector_all(FOLIUM)[1].bounding_box()  # drag (b): (a) follows
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 80, y + 50, steps=6)
    page.mouse.up()
    folium_frames(page)[0].wait_for_function(
        "(c) => Math.abs(window.map.getCenter().lat - c) > 1e-6", arg=a[0], timeout=20_000)
    a2, b2 = folium_views_agreeing(page)
    assert b2[:2] != pytest.approx(b[:2], abs=1e-7) and a2 == pytest.approx(b2, abs=1e-6)
    assert exceptions(page) == []


def test_clicking_a_folium_point_opens_it_in_the_explorer(app):
    url, _, page = app
    assert visit(page, f"{url}/failure_map?run=h&engine=folium", settle_ms=500) == []
    page.mouse.click(*folium_marker(page, 0, at=0.3))
    page.wait_for_url("**/frame_explorer?**", timeout=30_000)
    wait_ready(page)
    assert "drive=" in page.url and "t=" in page.url and exceptions(page) == []
    assert pwned(page) == [None] * len(page.frames)
