"""Start the app with `streamlit run` and drive it in Debian's Chromium via Playwright.

Test and benchmark tooling, not part of the app (Playwright is a test dependency, imported only
when a browser starts): the browser tests, bench/screenshots.py, bench/bench_app.py and
bench/bench_browser.py share it. Never runs `playwright install`: it uses /usr/bin/chromium
(`.ci/run` installs it when missing).
"""
from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = os.environ.get("DRIVEFAIL_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]
READY = "[data-testid='stApp'][data-test-script-state='notRunning']"
PAGES = {  # url path → file name of the screenshot
    "": "overview", "failure_map": "failure_map", "frame_explorer": "frame_explorer",
    "budget": "budget", "build_demo": "build_demo",
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def streamlit_server(data_root, port: int | None = None, timeout_s: float = 60.0, *, app=None,
                     env: dict | None = None):
    """``streamlit run serve.py`` (the app as the README starts it) on a free port with
    DRIVEFAIL_DATA_ROOT=data_root; yields the URL.

    ``app``: another entry point, or another checkout's (benchmarks compare against a
    baseline); ``env``: more environment variables for the server."""
    app = Path(app) if app else REPO / "serve.py"
    port = port or free_port()
    env = dict(os.environ, DRIVEFAIL_DATA_ROOT=str(data_root),
               STREAMLIT_BROWSER_GATHER_USAGE_STATS="false", **(env or {}))
    proc = subprocess.Popen(
        [sys.executable, "-m", "streamlit", "run", str(app), "--server.headless",
         "true", "--server.port", str(port), "--server.address", "127.0.0.1",
         "--browser.gatherUsageStats", "false", "--server.fileWatcherType", "none"],
        cwd=app.parent, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + timeout_s
        while True:
            try:
                with urllib.request.urlopen(url + "/_stcore/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if proc.poll() is not None or time.time() > deadline:
                out = proc.stdout.read() if proc.poll() is not None else ""
                raise RuntimeError(f"streamlit did not start on {url}: {out[-2000:]}")
            time.sleep(0.3)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


@contextlib.contextmanager
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


def wait_ready(page, timeout_ms: float = 60_000) -> None:
    """Wait until the script has finished (and stays finished for a moment: reruns settle)."""
    page.wait_for_selector("[data-testid='stApp']", timeout=timeout_ms)
    page.wait_for_timeout(300)
    page.wait_for_selector(READY, timeout=timeout_ms)
    page.wait_for_timeout(500)
    page.wait_for_selector(READY, timeout=timeout_ms)


def wait_for_url_parts(page, *parts: str, timeout_ms: float = 30_000) -> None:
    """Wait until the address holds every part, then for the script: the app writes its
    query params after a rerun starts, which on a loaded machine can take longer than
    ``wait_ready``'s first pause."""
    page.wait_for_function("parts => parts.every(p => window.location.href.includes(p))",
                           arg=list(parts), timeout=timeout_ms)
    wait_ready(page, timeout_ms)


def exceptions(page) -> list[str]:
    return [e.inner_text()[:2000] for e in page.query_selector_all("[data-testid='stException']")]


def visit(page, url: str, shot: Path | None = None, settle_ms: int = 1500) -> list[str]:
    """Open ``url``, wait for the script, optionally screenshot; returns exception texts."""
    page.goto(url)
    wait_ready(page)
    page.wait_for_timeout(settle_ms)  # let maps, charts and images paint
    if shot is not None:
        screenshot(page, shot)
    return exceptions(page)


def screenshot(page, path: Path) -> None:
    """The whole page: Streamlit scrolls inside its main block, so grow the viewport to it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    size = page.viewport_size
    height = page.evaluate(
        "() => Math.max(...[...document.querySelectorAll('[data-testid=stMain], "
        "[data-testid=stMainBlockContainer]')].map(e => e.scrollHeight), window.innerHeight)")
    page.set_viewport_size({"width": size["width"], "height": int(min(height + 40, 6000))})
    page.wait_for_timeout(800)
    page.screenshot(path=str(path))
    page.set_viewport_size(size)


def watch_remote(page) -> list[str]:
    """Record every request ``page`` makes to a host other than this machine in
    ``page.remote`` (the offline checks: it should stay empty); returns that list."""
    import urllib.parse

    page.remote = []
    page.on("request", lambda r: page.remote.append(r.url)
            if urllib.parse.urlsplit(r.url).hostname not in (None, "127.0.0.1", "localhost")
            and not r.url.startswith(("data:", "blob:", "about:")) else None)
    return page.remote
