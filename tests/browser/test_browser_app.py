"""The app's words and views in headless Chromium (issue 9): the Fig. 6 gallery's "Open" shows
its frame in view, the first-run page says what the app is and how to start, and data and link
text shows as text (no link, image, formula or request from it).

Same set-up as tests/browser/test_browser.py (Debian's Chromium through drivefail_app/browser.py); in CI a
missing browser fails, never skips. Run: pytest -m browser tests/browser/test_browser_app.py
"""
from __future__ import annotations

import os
import urllib.parse
from pathlib import Path

import pytest

from drivefail_app import browser as bu

NO_BROWSER = not (Path(bu.CHROMIUM).exists() or os.environ.get("CI"))
pytestmark = [pytest.mark.browser, pytest.mark.skipif(NO_BROWSER, reason=f"no {bu.CHROMIUM}")]

EVIL = "evil.invalid"
DRIVES = [f"[d](http://{EVIL}/d) <img src=x>", "**d2** :smile: $x^2$"]
SOURCE = (f"[click](http://{EVIL}/b) ![t](http://{EVIL}/t.png) <b>bold</b> `code` $x^2$ "
          f":red[red] www.{EVIL} **strong**")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    from drivefail_core.testing import write_synthetic_run

    root = tmp_path_factory.mktemp("data")
    write_synthetic_run(root, "h", n_frames=2400, n_drives=2, with_video=True, drive_names=DRIVES,
                        meta={"source": SOURCE})
    with bu.streamlit_server(root) as url:
        yield url


@pytest.fixture(scope="module")
def page():
    with bu.browser() as b:
        p = b.new_page(viewport={"width": 1500, "height": 1000})
        bu.watch_remote(p)
        yield p


def in_view(page, selector: str) -> bool:
    """True when the element's top half is inside the viewport."""
    return page.eval_on_selector(selector, """e => { const r = e.getBoundingClientRect();
        return r.top >= -1 && r.top + r.height / 2 <= window.innerHeight; }""")


def test_gallery_open_brings_the_frame_into_view(server, page):
    bu.visit(page, f"{server}/frame_explorer", settle_ms=2000)
    main = page.inner_text("[data-testid='stMain']")
    assert "within 2 s" in main and "actually" not in main  # judged against its own window
    assert "predicted Hazardous" in main and "actual:" in main
    opens = page.locator("[data-testid='stButton'] button", has_text="Open")
    assert opens.count() == 6
    last = opens.nth(5)
    last.scroll_into_view_if_needed()
    page.mouse.wheel(0, 600)  # the user has scrolled down to the gallery and past it
    page.wait_for_timeout(300)
    assert not in_view(page, "#frame-view")
    caption = page.locator("[data-testid='stCaptionContainer']", has_text="low confidence").last
    t = caption.inner_text().split(" at ")[1].split(" s")[0]
    last.click()
    bu.wait_for_url_parts(page, f"t={float(t):g}")
    page.wait_for_timeout(800)  # the scroll into view
    assert in_view(page, "#frame-view"), "after Open the frame view is out of sight"
    line = page.locator("[data-testid='stMarkdownContainer']", has_text="actual:").first
    assert f"at {t} s" in line.inner_text()
    assert bu.exceptions(page) == [] and page.remote == []


def test_first_run_page_says_what_this_is(tmp_path, page):
    with bu.streamlit_server(tmp_path) as url:
        assert bu.visit(page, url, settle_ms=300) == []
        text = page.inner_text("[data-testid='stMain']")
        for words in ("where and when a driving model fails", "failure predictor",
                      "Build the demo", "about 2 minutes on 2 idle CPU cores",
                      "Evaluate your own drives", "drivefail validate", "drivefail train",
                      "evaluate my_dataset --models my_models", "drivefail --data-root"):
            assert words in text, words
        link = page.get_by_role("link", name="docs/formats.md")
        assert link.get_attribute("href") == "docs/formats.md"  # relative: nothing fetched
        assert page.get_by_role("button", name="Build the demo").is_visible()
        assert page.remote == []


def test_data_and_link_text_shows_as_text(server, page):
    link = urllib.parse.urlencode({"ta": f"[7](http://{EVIL}/ta)",
                                   "drives": f"![i](http://{EVIL}/d.png)"})
    bu.visit(page, f"{server}/?{link}", settle_ms=1500)
    main = page.inner_text("[data-testid='stMain']")
    assert f"ta='[7](http://{EVIL}/ta)'" in main  # the note quotes the value, as text
    assert SOURCE in main  # run.json's source, exactly as written
    bu.visit(page, f"{server}/frame_explorer?" + urllib.parse.urlencode({"drive": DRIVES[1]}),
          settle_ms=2000)
    assert DRIVES[1] in page.inner_text("[data-testid='stMain']")
    for sel in (f"a[href*='{EVIL}']", f"img[src*='{EVIL}']", "img[src='x']", ".katex",
                "strong:text-is('strong')", "strong:text-is('d2')", "b:text-is('bold')"):
        assert not page.query_selector_all(sel), sel
    assert bu.exceptions(page) == [] and page.remote == []
