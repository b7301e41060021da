"""The budget page on a large run, in Chromium: what a threshold move costs the person moving it.

On the run ``bench/bench_app.py --frames N --data-root ROOT`` wrote (``bench-N``), or any run
(``--run``), with ``streamlit run app.py`` and Debian's Chromium on the same machine:

1. the page at a custom threshold: T_a moved by one arrow key (a threshold never seen before),
   timed to the settled page (curves, gains, headline: what the script computes) and on to the
   moment the background's evidence and warning metrics are on the page (the polling fragment
   reruns it by itself);
2. the budget slider moved by one arrow key (the curves' fragment only).

    .venv/bin/python bench/bench_budget_page.py --data-root /tmp/bench10 --frames 10000000

Goal (issue 14): ≤ 300 ms of server time per interaction; here the whole page as a person
sees it, browser included. Figures go in docs/benchmarks.md.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from bench_browser import OBSERVE, timed  # noqa: E402

from drivefail_app.browser import browser, exceptions, streamlit_server, wait_ready  # noqa: E402

PENDING_TEXT = "in the background"  # present.pending_text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default="/tmp/bench10")
    ap.add_argument("--frames", type=int, default=10_000_000)
    ap.add_argument("--run", help="run id (default bench-FRAMES)")
    ap.add_argument("--moves", type=int, default=4, help="threshold moves (and budget moves)")
    args = ap.parse_args()
    run_id = args.run or f"bench-{args.frames}"
    with streamlit_server(args.data_root, timeout_s=120) as url, browser() as b:
        page = b.new_page(viewport={"width": 1500, "height": 1000})
        t0 = time.perf_counter()
        page.goto(f"{url}/budget?run={run_id}&ta=6&ts=2")
        wait_ready(page, timeout_ms=900_000)
        page.wait_for_function(f"() => !document.body.innerText.includes({PENDING_TEXT!r})",
                               timeout=600_000)
        wait_ready(page, timeout_ms=600_000)
        print(f"run {run_id}: budget page at [6°, 2 km/h], first open with its evidence "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
        page.evaluate(OBSERVE)
        sliders = page.locator("[data-testid='stSidebar'] input[type='range']")
        t_a = sliders.first
        moves, ready, shown = [], [], []
        for _ in range(args.moves):
            t1 = time.perf_counter()
            moves.append(timed(page, lambda: (t_a.focus(), t_a.press("ArrowRight"))))
            shown.append(PENDING_TEXT in page.inner_text("body"))
            page.wait_for_function(f"() => !document.body.innerText.includes({PENDING_TEXT!r})",
                                   timeout=600_000)
            wait_ready(page, timeout_ms=600_000)
            ready.append(time.perf_counter() - t1)
        budget = page.locator("[data-testid='stMain'] input[type='range']").first
        budget_moves = [timed(page, lambda: (budget.focus(), budget.press("ArrowRight")))
                        for _ in range(args.moves)]
        bad = exceptions(page)
    print(f"T_a arrow (new threshold) → settled page: {', '.join(f'{s:.2f}' for s in moves)} s "
          f"(median {statistics.median(moves):.2f}); 'working out' shown: {sum(shown)} of "
          f"{len(shown)}")
    print(f"  … → evidence and warning metrics on the page: "
          f"{', '.join(f'{s:.1f}' for s in ready)} s (median {statistics.median(ready):.1f})")
    print(f"budget arrow → settled: {', '.join(f'{s:.2f}' for s in budget_moves)} s "
          f"(median {statistics.median(budget_moves):.2f})")
    print(f"exceptions on the page: {bad or 'none'}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
