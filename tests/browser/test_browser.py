"""End to end: every page of the real app in headless Chromium, no exception box, one screenshot
per page. Screenshots go to $DRIVEFAIL_SCREENSHOTS (e.g. docs/screenshots) or a temp folder.

Run: pytest -m browser tests/browser/test_browser.py  (needs /usr/bin/chromium; `.ci/run` installs it)
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from drivefail_app.browser import (CHROMIUM, PAGES, browser, exceptions, streamlit_server, visit,
                                   wait_for_url_parts, wait_ready)  # noqa: E402

# Skipped only on a developer machine without chromium; in CI (.ci/run installs it) a missing
# browser is a failure, never a silent skip.
pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(not Path(CHROMIUM).exists() and not os.environ.get("CI"),
                                 reason=f"{CHROMIUM} missing (apt-get install chromium)")]


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    env = os.environ.get("DRIVEFAIL_SCREENSHOTS")
    return Path(env) if env else tmp_path_factory.mktemp("screenshots")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    from drivefail_core.testing import write_synthetic_run

    root = os.environ.get("DRIVEFAIL_BROWSER_DATA_ROOT")  # e.g. data/ with the demo run
    if not root:
        root = tmp_path_factory.mktemp("data")
        write_synthetic_run(root, "synthetic", n_frames=4800, n_drives=4, with_video=True)
    with streamlit_server(root) as url:
        yield url, Path(root)


@pytest.fixture(scope="module")
def page():
    with browser() as b:
        p = b.new_page(viewport={"width": 1500, "height": 1000})
        yield p


@pytest.mark.parametrize("path", list(PAGES))
def test_page_renders_without_exception(server, page, shots, path):
    url, _ = server
    errors = visit(page, f"{url}/{path}", shots / f"{PAGES[path]}.png")
    assert errors == []
    assert (shots / f"{PAGES[path]}.png").stat().st_size > 10_000
    if path == "failure_map":
        assert page.query_selector_all("canvas"), "the pydeck map drew no canvas"
    if path == "frame_explorer":
        assert len(page.query_selector_all("[data-testid='stImage'] img")) >= 6 + 6  # strip + gallery


def test_thresholds_go_into_the_url_and_survive_navigation(server, page):
    server, _ = server
    visit(page, f"{server}/", settle_ms=200)
    # the preset's own label (the overview's tables name the thresholds too)
    page.locator("[data-testid='stSidebar']").get_by_text("[7°, 3 km/h]", exact=True).click()
    wait_for_url_parts(page, "ta=7", "ts=3")
    page.get_by_text("Manual-driving budget").first.click()
    wait_for_url_parts(page, "/budget", "ta=7")
    assert exceptions(page) == []
    # a shared link opens the same view in a fresh session
    visit(page, f"{server}/budget?ta=10&ts=5&budget=40", settle_ms=200)
    text = page.inner_text("[data-testid='stMain']")
    assert "With 40% manual driving" in text and "[10°, 5 km/h]" in text


def test_empty_data_root_opens_the_build_page(tmp_path, page):
    with streamlit_server(tmp_path) as url:
        assert visit(page, url, settle_ms=200) == []
        text = page.inner_text("[data-testid='stMain']")
        assert "Build the demo" in text and "drivefail --data-root" in text


def test_clicking_a_map_point_opens_it_in_the_frame_explorer(server, page):
    """Hover a frame's pixel (web-Mercator from the map's centre and zoom), click it: the
    explorer opens on that drive and time, in the URL too."""
    import math

    from drivefail_app.analysis import RunAnalysis
    from drivefail_app.maps import HEIGHT_PX, WIDTH_PX
    from drivefail_core.runs import list_runs, open_run

    url, root = server
    run = open_run(list_runs(root)[0].run_id, data_root=root)
    ana = RunAnalysis(run.frames, run.hazard_heads)
    lat0, lon0, zoom = ana.map.view_centre(None, width_px=WIDTH_PX["toggle"], height_px=HEIGHT_PX)

    def world(lat, lon):
        size = 512 * 2 ** zoom
        y = math.log(math.tan(math.pi / 4 + math.radians(lat) / 2))
        return size * (lon + 180) / 360, size * (1 - y / math.pi) / 2

    visit(page, f"{url}/failure_map?run={run.run_id}", settle_ms=200)
    canvas = page.wait_for_selector("[data-testid='stDeckGlJsonChart'] canvas")
    page.wait_for_timeout(1500)
    box = canvas.bounding_box()
    row = ana.n // 2
    wx, wy = world(float(ana.frames["lat"].iat[row]), float(ana.frames["lon"].iat[row]))
    cx, cy = world(lat0, lon0)
    x, y = box["x"] + box["width"] / 2 + wx - cx, box["y"] + box["height"] / 2 + wy - cy
    page.mouse.move(x, y)
    page.wait_for_selector(".deck-tooltip", state="visible", timeout=10_000)
    page.mouse.click(x, y)
    page.wait_for_url("**/frame_explorer?**", timeout=30_000)
    wait_ready(page)
    assert "drive=" in page.url and "t=" in page.url and exceptions(page) == []
    drive = page.url.split("drive=")[1].split("&")[0]
    assert drive in page.inner_text("[data-testid='stMain']")


def test_maps_work_offline(server, page):
    """Neither engine asks the internet for anything (no tiles, styles, scripts or fonts)."""
    url, _ = server
    remote = []
    page.on("request", lambda r: remote.append(r.url) if "127.0.0.1" not in r.url
            and not r.url.startswith(("data:", "blob:")) else None)
    visit(page, f"{url}/failure_map", settle_ms=1500)
    # drawn once its chunk has loaded: seconds on a busy machine, so wait for it, then count
    page.wait_for_selector("[data-testid='stDeckGlJsonChart'] canvas", timeout=30_000)
    visit(page, f"{url}/failure_map?engine=folium", settle_ms=3000)
    frame = next(f for f in page.frames if "streamlit_folium" in f.url)
    frame.wait_for_selector(".leaflet-container path, .leaflet-container canvas", timeout=30_000)
    assert remote == []


def test_imported_runs_open_on_every_page(tmp_path, page):
    """The README's "bring your own driving model" example at test size: the world's run (video,
    camera-based) and comma2k19's blocks (no video, signals-only) in the real app."""
    from drivefail_core.testing import imported_example

    runs = imported_example(tmp_path)
    with streamlit_server(tmp_path / "data") as url:
        for run_id in runs:
            for path in PAGES:
                assert visit(page, f"{url}/{path}?run={run_id}", settle_ms=300) == [], (run_id, path)
            visit(page, f"{url}/?run={run_id}", settle_ms=300)
            text = page.inner_text("[data-testid='stMain']")
            assert "imported predictions" in text
            assert ("signals-only" if run_id == "byom-comma" else "camera-based") in text
            visit(page, f"{url}/frame_explorer?run={run_id}", settle_ms=800)
            text = page.inner_text("[data-testid='stMain']")
            assert ("this run has no video, gauges only" in text) == (run_id == "byom-comma")
            assert len(page.query_selector_all("[data-testid='stImage'] img")) >= 6
            assert page.query_selector_all(".js-plotly-plot"), "no signals chart"
