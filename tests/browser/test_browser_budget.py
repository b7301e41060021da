"""End to end: the Budget page in headless Chromium on a run with every predictor column — the
new baselines and predictors in the curves' legends, the onset curve beside the per-frame one,
the 95 % bands, the methods and events tables with intervals, and no exception box.

Run: pytest -m browser tests/browser/test_browser_budget.py  (needs /usr/bin/chromium)
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from drivefail_app.browser import CHROMIUM, browser, exceptions, streamlit_server, visit

NO_CHROMIUM = not Path(CHROMIUM).exists() and not os.environ.get("CI")  # CI: must be there
pytestmark = [pytest.mark.browser, pytest.mark.skipif(NO_CHROMIUM, reason=f"no {CHROMIUM}")]


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    """(url, page): the app on run "all", which has every predictor column."""
    from drivefail_core.testing import write_synthetic_run

    root = tmp_path_factory.mktemp("data")
    write_synthetic_run(root, "all", n_frames=2400, n_drives=4, seed=2, predictors=True)
    with streamlit_server(root) as url, browser() as b:
        yield url, b.new_page(viewport={"width": 1500, "height": 1200})


def test_budget_page_shows_baselines_onsets_bands_and_events(app, tmp_path):
    from drivefail_app.present import METHOD_LABELS

    server, page = app
    errors = visit(page, f"{server}/budget?run=all&ta=5&ts=2", tmp_path / "budget.png",
                   settle_ms=1500)
    assert errors == [] and exceptions(page) == []
    charts = page.query_selector_all("[data-testid='stPlotlyChart']")
    assert len(charts) == 1  # all failing frames and fresh onsets, side by side, one legend
    chart = charts[0]
    chart.wait_for_selector(".legendtext")
    legend = {e.text_content() for e in chart.query_selector_all(".legendtext")}
    for m in ("learned", "signals_only", "steer_rate", "steer_mag", "speed_change",
              "persistence", "mc_sigma", "ensemble"):
        assert METHOD_LABELS[m] in legend, (m, legend)
    titles = " ".join(e.text_content() for e in chart.query_selector_all(".annotation-text"))
    assert "Fresh onsets removed" in titles and "All failing frames removed" in titles
    # the 95 % bands: filled traces, drawn as paths of class js-fill, in both panels
    fills = [f for f in chart.query_selector_all("path.js-fill")
             if (f.get_attribute("d") or "").strip() not in ("", "M0,0Z")]
    assert len(fills) >= 2 * 4
    text = page.inner_text("[data-testid='stMain']")
    assert "95 % bootstrap bands" in text
    for words in ("onset recall 0.5 s", "onset recall 3 s", "false alarms / h", "F3 (2 s)",
                  "AUROC", "AUPRC", "Failures removed [95 %]", "learned ÷ oracle",
                  "do not compare", "shadow mode only", "Base rates at"):
        assert words in text, words
    assert METHOD_LABELS["steer_rate"] in text


def test_evidence_worked_out_in_the_background_arrives_by_itself(app, tmp_path_factory):
    """Every run "large" (DRIVEFAIL_LATER_FRAMES=1): at a threshold metrics.json does not hold,
    the evidence and, on request, its intervals come from the background; the page's polling
    fragment brings them onto the page with no action of the person, and no exception."""
    from drivefail_core.testing import write_synthetic_run

    root = tmp_path_factory.mktemp("later")
    write_synthetic_run(root, "all", n_frames=2400, n_drives=4, seed=2, predictors=True)
    _, other = app  # the module's Chromium (one Playwright per process), a page of its own
    with streamlit_server(root, env={"DRIVEFAIL_LATER_FRAMES": "1"}) as url:
        page = other.context.browser.new_page(viewport={"width": 1500, "height": 1200})
        assert visit(page, f"{url}/budget?run=all&ta=6&ts=2.5", settle_ms=500) == []
        waiting = "() => !document.body.innerText.includes('in the background')"
        page.wait_for_function(waiting, timeout=60_000)
        page.wait_for_selector("text=false alarms / h", timeout=60_000)
        page.get_by_text("Compute the 95 % intervals").click()
        page.wait_for_selector("text=resampled from the selected frames", timeout=90_000)
        page.wait_for_function(waiting, timeout=60_000)
        text = page.inner_text("[data-testid='stMain']")
        assert "Base rates at" in text and "[6°, 2.5 km/h]" in text
        assert exceptions(page) == []
