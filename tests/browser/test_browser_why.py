"""The why-and-where pages in headless Chromium (issue 12): a hotspot row → its cell on the map →
the explorer at its worst frame; an episode tagged, the page reloaded, the tag still there; two
runs compared; the HTML report and an episode clip downloaded and checked to open and decode.

Same set-up as tests/browser/test_browser.py (Debian's Chromium through drivefail_app/browser.py).
Run: pytest -m browser tests/browser/test_browser_why.py
"""
from __future__ import annotations

import io
import os
import urllib.parse
from pathlib import Path

import pytest

from drivefail_app import browser as bu

NO_BROWSER = not (Path(bu.CHROMIUM).exists() or os.environ.get("CI"))
pytestmark = [pytest.mark.browser, pytest.mark.skipif(NO_BROWSER, reason=f"no {bu.CHROMIUM}")]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from drivefail_core.testing import write_synthetic_run

    root = tmp_path_factory.mktemp("data")
    write_synthetic_run(root, "b", n_frames=1600, n_drives=2, seed=2)
    write_synthetic_run(root, "a", n_frames=1600, n_drives=2, seed=1, with_video=True)
    return root


@pytest.fixture(scope="module")
def server(data):
    with bu.streamlit_server(data) as url:
        yield url


@pytest.fixture(scope="module")
def page():
    with bu.browser() as b:
        ctx = b.new_context(viewport={"width": 1500, "height": 1100}, accept_downloads=True)
        p = ctx.new_page()
        bu.watch_remote(p)
        yield p


def main_text(page) -> str:
    return page.inner_text("[data-testid='stMain']")


def click_first_row(page, table_index: int = 0) -> None:
    """Tick the selection box of the first row of a st.dataframe (a canvas grid)."""
    grid = page.locator("[data-testid='stDataFrame']").nth(table_index)
    box = grid.bounding_box()
    page.mouse.click(box["x"] + 14, box["y"] + 35 + 17)
    bu.wait_ready(page)


def test_hotspot_row_zooms_the_map_and_opens_the_explorer(server, page, data):
    from drivefail_core import open_run
    from drivefail_core.failures import FailureFrames
    from drivefail_core.hotspots import hotspot_table, road_cells

    run = open_run("a", data_root=data)
    table = hotspot_table(FailureFrames.of_run(run, (5.0, 2.0)),
                          road_cells(run.frames["lat"], run.frames["lon"]))
    top = table.iloc[0]
    assert not bu.visit(page, f"{server}/hotspots?run=a", settle_ms=2000)
    assert "Cell " not in main_text(page)
    click_first_row(page)
    bu.wait_for_url_parts(page, f"cell={top['cell']}")  # the pick is in the link
    assert f"Cell {top['cell']}: {int(top['failing_frames'])} of {int(top['frames'])} frames fail" \
        in main_text(page)
    page.get_by_role("button", name="Open its worst frame in the explorer").click()
    page.wait_for_url("**/frame_explorer**", timeout=30_000)
    bu.wait_ready(page)
    row = int(top["worst_row"])
    drive, t = run.frames["drive_id"].iat[row], run.frames["t"].iat[row]
    assert f"drive={drive}" in page.url and f"t={t:g}" in page.url
    assert f"{drive} at {t:.2f} s" in main_text(page)
    assert "Orange: the predictor alarms" in main_text(page)
    assert not bu.exceptions(page) and not page.remote


def test_tag_survives_a_reload_and_exports(server, page, data, tmp_path):
    assert not bu.visit(page, f"{server}/episodes?run=a", settle_ms=1000)
    click_first_row(page)
    bu.wait_for_url_parts(page, "ep=")
    key = urllib.parse.unquote(urllib.parse.parse_qs(urllib.parse.urlsplit(page.url).query)["ep"][0])
    tags = page.locator("[data-testid='stMultiSelect']", has_text="Tags")
    tags.locator("input").click()
    tags.locator("input").press_sequentially("needs-review", delay=30)  # as a user types
    page.wait_for_timeout(600)
    page.keyboard.press("Enter")
    page.keyboard.press("Escape")
    page.get_by_role("button", name="Save").click()
    bu.wait_ready(page)
    page.reload()
    bu.wait_ready(page)
    page.wait_for_timeout(800)
    assert "needs-review" in page.locator("[data-testid='stMultiSelect']", has_text="Tags").inner_text()
    from drivefail_core.triage import read_notes
    assert read_notes(data / "runs" / "a")[key]["tags"] == ["needs-review"]
    # the notes as JSON, the HTML report and the episode's clip
    with page.expect_download() as dl:
        page.get_by_role("button", name="Notes (JSON)").click()
    assert b"needs-review" in Path(dl.value.path()).read_bytes()
    page.get_by_role("button", name="Make the HTML report (hotspots, causes, episodes, curves)").click()
    bu.wait_ready(page)
    with page.expect_download() as dl:
        page.get_by_role("button", name="Download report-a.html").click()
    report = tmp_path / "report.html"
    dl.value.save_as(report)
    text = report.read_text(encoding="utf-8")
    assert "<h1>drivefail report: run a</h1>" in text and "needs-review" in text
    viewer = page.context.new_page()
    viewer.goto(report.as_uri())
    assert viewer.locator("h1").inner_text() == "drivefail report: run a"
    assert viewer.evaluate("() => [...document.images].every(i => i.complete && i.naturalWidth > 0)")
    viewer.close()
    page.get_by_role("button", name="Export as an MP4 clip (H.264)").click()
    bu.wait_ready(page)
    with page.expect_download() as dl:
        page.get_by_role("button", name="Download episode-").click()
    import av
    with av.open(io.BytesIO(Path(dl.value.path()).read_bytes())) as c:
        assert c.streams.video[0].codec_context.name == "h264"
        assert sum(1 for _ in c.decode(video=0)) >= 1
    assert not bu.exceptions(page) and not page.remote


def test_compare_two_runs(server, page):
    assert not bu.visit(page, f"{server}/compare?run=a&vs=b", settle_ms=2000)
    text = main_text(page)
    assert "B fixed" in text and "common frames" in text and "bootstrap" in text
    assert page.locator("[data-testid='stDataFrame']").count() == 1  # the delta table
    assert page.locator("[data-testid='stDeckGlJsonChart']").count() == 1
    assert page.locator(".js-plotly-plot").count() == 1
    assert not bu.exceptions(page) and not page.remote
