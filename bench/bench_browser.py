"""Latency as a person feels it: from an action in Chromium to the settled page.

Starts ``streamlit run app.py`` on a run (the demo run under ``--data-root`` if there is one, else
a synthetic run of demo size with video) and drives it with Playwright in Debian's Chromium, the
browser and the server on the same machine. Each action is timed from just before the click or
key press to the moment the script state returns to ``notRunning`` and stays there (a
MutationObserver on ``stApp`` records every state change with the page's clock). With
``--users 4`` four browsers (separate processes) run the same script at once.

    .venv/bin/python bench/bench_browser.py                 # 1 and 4 users, 3 rounds
    .venv/bin/python bench/bench_browser.py --users 1 --rounds 5

Goals (issue 9, this 2-core machine): p90 ≤ 1.0 s for one user, ≤ 2.0 s with four; map click to
the explorer ≤ 1.5 s. Figures go in docs/benchmarks.md.
"""
from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from drivefail_app.browser import browser, streamlit_server, wait_ready  # noqa: E402

SETTLE_MS = 400  # the state must stay notRunning this long (reruns triggered by reruns settle)
OBSERVE = """() => {
  const app = document.querySelector("[data-testid='stApp']");
  window.__st = [[performance.now(), app.getAttribute('data-test-script-state')]];
  new MutationObserver(() => window.__st.push(
      [performance.now(), app.getAttribute('data-test-script-state')]))
    .observe(app, {attributes: true, attributeFilter: ['data-test-script-state']});
}"""


def settled(page, t0: float, timeout_s: float = 30.0) -> float:
    """Seconds from ``t0`` (page clock, ms) until the script state settles on notRunning."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        now, log = page.evaluate("() => [performance.now(), window.__st]")
        after = [e for e in log if e[0] >= t0]
        last_t, last_state = log[-1]
        if after and last_state == "notRunning" and now - last_t >= SETTLE_MS:
            return (last_t - t0) / 1000.0
        if not after and now - t0 > 1500:  # the action needed no rerun at all
            return 0.0
        page.wait_for_timeout(50)
    return math.inf


def timed(page, action) -> float:
    t0 = page.evaluate("() => performance.now()")
    action()
    return settled(page, t0)


def map_point(page, run_root: Path, run_id: str):
    """Screen position of a frame on the pydeck map (web-Mercator from the page's view)."""
    from drivefail_app.analysis import RunAnalysis
    from drivefail_core.runs import open_run

    run = open_run(run_id, data_root=run_root)
    ana = RunAnalysis(run.frames, run.hazard_heads)
    lat0, lon0, zoom = ana.map.view_centre(None, width_px=1000, height_px=560)

    def world(lat, lon):
        size = 512 * 2 ** zoom
        y = math.log(math.tan(math.pi / 4 + math.radians(lat) / 2))
        return size * (lon + 180) / 360, size * (1 - y / math.pi) / 2

    row = ana.n // 3
    wx, wy = world(float(ana.frames["lat"].iat[row]), float(ana.frames["lon"].iat[row]))
    cx, cy = world(lat0, lon0)
    box = page.wait_for_selector("[data-testid='stDeckGlJsonChart'] canvas").bounding_box()
    return box["x"] + box["width"] / 2 + wx - cx, box["y"] + box["height"] / 2 + wy - cy


def user(args: tuple) -> dict[str, list[float]]:
    """One person's session: the same actions, ``rounds`` times. Returns seconds per action."""
    from playwright.sync_api import Error as PlaywrightError

    url, root, run_id, rounds, start_at = args
    out: dict[str, list[float]] = {}

    def note(name, s):
        out.setdefault(name, []).append(s)

    def act(name, action):
        # an action that cannot start (its widget disabled: the page lost its connection to
        # the server, as under four users on two cores) counts as never settling, not as a crash
        try:
            note(name, timed(page, action))
        except PlaywrightError as e:
            print(f"  {name}: did not happen ({str(e).splitlines()[0]})", flush=True)
            note(name, math.inf)

    with browser() as b:
        page = b.new_page(viewport={"width": 1500, "height": 1000})
        page.goto(f"{url}/failure_map?run={run_id}")
        wait_ready(page)
        while time.time() < start_at:  # every user starts together
            time.sleep(0.02)
        page.evaluate(OBSERVE)
        for _ in range(rounds):
            for label in ("[7°, 3 km/h]", "[10°, 5 km/h]", "[5°, 2 km/h]"):
                act("preset change", lambda: page.get_by_text(label).first.click())
            thumb = page.locator("[data-testid='stSidebar'] input[type='range']").first
            for key in ("ArrowRight", "ArrowLeft"):
                act("T_a arrow", lambda: (thumb.focus(), thumb.press(key)))
            for text in ("Side by side", "One map, toggle"):
                act("layout", lambda: page.get_by_text(text).first.click())
            page.wait_for_timeout(800)  # the deck paints before it can be hovered
            x, y = map_point(page, root, run_id)
            page.mouse.move(x, y)
            try:
                page.wait_for_selector(".deck-tooltip", state="visible", timeout=5_000)
                s = timed(page, lambda: page.mouse.click(x, y))
                if s > 0:  # 0: the click found no point (no rerun), nothing was opened
                    note("map click → explorer", s)
            except Exception:  # noqa: BLE001 - nothing under the pointer: skip this round
                pass
            page.goto(f"{url}/failure_map?run={run_id}")
            wait_ready(page)
            page.evaluate(OBSERVE)
    return out


def summary(results: list[dict]) -> dict:
    merged: dict[str, list[float]] = {}
    for r in results:
        for k, v in r.items():
            merged.setdefault(k, []).extend(v)
    rows = {k: np.array(v) for k, v in merged.items()}
    rows["all actions"] = np.concatenate(list(rows.values()))
    return rows


def run_id_and_root(data_root: str | None) -> tuple[Path, str]:
    from drivefail_core.runs import list_runs
    from drivefail_core.testing import write_synthetic_run

    if data_root:
        runs = [r.run_id for r in list_runs(data_root) if r.ok]
        if runs:
            return Path(data_root), ("demo" if "demo" in runs else runs[0])
    root = Path(tempfile.mkdtemp(prefix="drivefail-bench-browser-"))
    write_synthetic_run(root, "bench", n_frames=4800, n_drives=2, with_video=True)
    return root, "bench"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default=str(REPO / "data"),
                    help="where the run is (default data/: the demo run when built)")
    ap.add_argument("--users", type=int, nargs="+", default=[1, 4])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--baseline-app", help="app.py of another checkout (e.g. a worktree of the "
                    "previous release), measured the same way in the same run")
    args = ap.parse_args()
    root, run_id = run_id_and_root(args.data_root)
    print(f"run {run_id!r} under {root}")
    apps = ([("baseline", args.baseline_app)] if args.baseline_app else []) + [("this", None)]
    for name, app in apps:
        with streamlit_server(root, app=app) as url:
            user((url, root, run_id, 1, 0))  # warm the server's caches once, untimed
            for n in args.users:
                start_at = time.time() + 2
                with mp.get_context("spawn").Pool(n) as pool:
                    results = pool.map(user, [(url, root, run_id, args.rounds, start_at)] * n)
                print(f"\n{name} app, {n} user(s) at once, {args.rounds} round(s) each")
                print(f"  {'action':<24}{'n':>4}{'median':>9}{'p90':>9}{'worst':>9}")
                for action, v in summary(results).items():
                    print(f"  {action:<24}{len(v):>4}{np.median(v):>8.2f}s"
                          f"{np.percentile(v, 90):>8.2f}s{v.max():>8.2f}s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
