"""Hostile data and links in a real browser: drive ids, run metadata, a run folder's name and
query values that carry markup, script and external links. Fails on any executed script, any
rendered payload element (an <img>, <script> or link that came from data) and any request that
leaves the machine, on every page and in the maps' iframes.

Run: pytest -m browser tests/browser/test_browser_hostile.py
"""
from __future__ import annotations

import os
import shutil
import urllib.parse
from pathlib import Path

import pytest

from drivefail_app.browser import CHROMIUM, browser, exceptions, streamlit_server, visit  # noqa: E402

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(not Path(CHROMIUM).exists() and not os.environ.get("CI"),
                                 reason=f"{CHROMIUM} missing (apt-get install chromium)")]

EVIL = "evil.invalid"  # any request to it means the page rendered a payload
DRIVES = [
    '<img src=x onerror="window.__pwned=1">',
    f'<script>window.__pwned=2</script>**bold** [link](http://{EVIL}/a) ![i](http://{EVIL}/i.png)',
]
SOURCE = (f'[click me](http://{EVIL}/b) ![tracker](http://{EVIL}/t.png) '
          '<img src=y onerror="window.__pwned=3"> <b>bold</b> `code` $x^2$')
FOLDER = '<img src=z onerror="window.__pwned=4">'
PAYLOAD_SELECTORS = ("img[src='x']", "img[src='y']", "img[src='z']", f"img[src*='{EVIL}']",
                     f"a[href*='{EVIL}']", "script:not([src])[data-payload]", "b:text-is('bold')", "strong:text-is('bold')", ".katex")


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    from drivefail_core.testing import write_synthetic_run

    root = tmp_path_factory.mktemp("hostile")
    run = write_synthetic_run(root, "hostile", n_frames=1600, n_drives=2, with_video=True,
                              drive_names=DRIVES, meta={"source": SOURCE,
                                                         "config": {"note": SOURCE}})
    # a copy under a name full of markup: it must be listed, escaped, and open as itself
    shutil.copytree(run.path, root / "runs" / FOLDER)
    with streamlit_server(root) as url:
        yield url, root


@pytest.fixture(scope="module")
def page():
    with browser() as b:
        p = b.new_page(viewport={"width": 1400, "height": 1000})
        p.remote, p.dialogs = [], []
        p.on("request", lambda r: p.remote.append(r.url)
             if not urllib.parse.urlsplit(r.url).hostname in (None, "127.0.0.1", "localhost")
             and not r.url.startswith(("data:", "blob:", "about:")) else None)
        p.on("dialog", lambda d: (p.dialogs.append(d.message), d.dismiss()))
        yield p


def _check(page) -> None:
    """No script ran, no payload element exists, nothing was fetched from outside."""
    for frame in page.frames:
        try:
            assert frame.evaluate("() => window.__pwned") is None, f"script ran in {frame.url}"
        except Exception as e:  # a frame that went away while we looked
            if "pwned" in str(e) or "script ran" in str(e):
                raise
            continue
        for sel in PAYLOAD_SELECTORS:
            assert not frame.query_selector_all(sel), f"rendered payload {sel} in {frame.url}"
    assert page.dialogs == [], page.dialogs
    assert page.remote == [], page.remote
    assert exceptions(page) == []


def _q(**params) -> str:
    return urllib.parse.urlencode(params)


@pytest.mark.parametrize("path", ["", "failure_map", "failure_map?engine=folium",
                                  "failure_map?layout=side", "frame_explorer", "budget"])
def test_hostile_run_renders_as_text(hostile, page, path):
    url, _ = hostile
    sep = "&" if "?" in path else "?"
    visit(page, f"{url}/{path}{sep}{_q(run='hostile')}", settle_ms=2500)
    _check(page)


def test_hostile_drive_is_shown_as_its_text(hostile, page):
    url, _ = hostile
    visit(page, f"{url}/frame_explorer?{_q(run='hostile', drive=DRIVES[0], t='20')}", settle_ms=2500)
    _check(page)
    assert DRIVES[0] in page.inner_text("[data-testid='stMain']")


def test_hostile_links_give_plain_notes(hostile, page):
    """Query values that are Markdown, HTML or paths outside the data root are ignored with a
    note that shows them as text."""
    url, _ = hostile
    link = _q(run=f"../../[x](http://{EVIL}/r)", drives=f"![i](http://{EVIL}/d.png)",
              drive='<img src=x onerror="window.__pwned=5">', ta=f"[7](http://{EVIL}/ta)",
              engine="<b>bold</b>")
    visit(page, f"{url}/?{link}", settle_ms=1500)
    _check(page)
    text = page.inner_text("[data-testid='stMain']")
    assert f"http://{EVIL}/ta" in text  # shown, as text


def test_copied_folder_opens_as_itself(hostile, page):
    url, _ = hostile
    visit(page, f"{url}/?{_q(run=FOLDER)}", settle_ms=1500)
    _check(page)
    sidebar = page.inner_text("[data-testid='stSidebar']")
    assert FOLDER in sidebar
