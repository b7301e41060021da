"""A/B of the budget page's and the why-and-where pages' interactions on one synthetic run,
through APIs that older checkouts have too: run it once per code base on the same run, back to
back (PYTHONPATH picks the checkout).

    PYTHONPATH=<old checkout> python bench/ab_interactions.py --data-root /tmp/bench10
    PYTHONPATH=. python bench/ab_interactions.py --data-root /tmp/bench10

The run is the one ``bench/bench_app.py --frames N --data-root ROOT`` wrote (``bench-N``). A
budget move stays at [7°, 3 km/h]; a new-threshold move goes to a threshold never seen before.
Median of 5 per interaction, wall time (a new threshold twice: on a head not seen yet, and on
one another threshold just used); figures go in docs/benchmarks.md. ``--malloc default``
measures with glibc's own policy (freed arrays unmapped), which the app changes.
"""
from __future__ import annotations

import argparse
import ctypes
import resource
import statistics
import time
from pathlib import Path

import numpy as np

from drivefail_app import why
from drivefail_app.analysis import RunAnalysis
from drivefail_core.constants import PAPER_THRESHOLDS, Threshold
from drivefail_core.runs import open_run


def median_ms(fn, repeats: int = 5) -> float:
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        fn(i)
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default="/tmp/bench10")
    ap.add_argument("--frames", type=int, default=10_000_000)
    ap.add_argument("--malloc", choices=("keep", "default"), default="keep",
                    help="keep: the process keeps freed memory, as app.py has it do "
                         "(drivefail_app/allocator.py), for every checkout alike")
    args = ap.parse_args()
    if args.malloc == "keep":  # inline, so that checkouts without the allocator module match
        mallopt = ctypes.CDLL(None).mallopt
        mallopt(-4, 0)          # M_MMAP_MAX: large arrays from the heap
        mallopt(-1, 2**31 - 1)  # M_TRIM_THRESHOLD: keep what is freed
    print(f"malloc: {args.malloc}")
    run = open_run(f"bench-{args.frames}", data_root=Path(args.data_root))
    ana = RunAnalysis.from_run(run)
    ana.reduction_curves(5, 2, [0.25], methods=("learned",))  # the map page's first paint
    ana.warm()                                                # what the app's thread does next

    off_head = (Threshold(6.0, 2.5), Threshold(8.5, 4.0), Threshold(12.0, 6.0))
    cycle = [th for pair in zip(PAPER_THRESHOLDS, off_head) for th in pair]

    def budget_page(i):
        th = cycle[(i + 1) % len(cycle)]
        ana._flags.clear()  # as bench_app: a threshold's flags not cached
        ana.reduction_curves(*th)
        ana.reduction_curves(*th, [0.25])

    print(f"budget page: threshold move  {median_ms(budget_page):.0f} ms")
    ww = why.of(ana)
    ww.cells, ww.conditions, ww.encoded  # noqa: B018 - the per-run work, once (the warm-up
    # thread may still be coding the labels: wait for it, not time pages beside it)
    steady = (7.0, 3.0)
    # pairs of thresholds never seen before that one head scores: the first pays for the head
    # (its column read and sorted), the second finds it (what a real run's few heads give)
    # (bench-N's heads: 15 distinct ones, none a paper threshold's)
    pairs = iter([((a1, t_s), (a2, t_s)) for t_s in (1.2, 3.8, 6.5)
                  for a1, a2 in ((4.5, 5.5), (6.5, 8.0), (9.0, 11.0), (13.0, 15.5), (2.1, 2.3))])
    budgets = iter(np.linspace(0.05, 0.95, 91))
    def listed(th, b):  # the page's rows: through the episode list where the checkout has one
        if hasattr(ww, "listed_episodes"):
            return ww.listed_episodes(th, b, {})[1]
        return why.filter_episodes(ww.episodes(th, b), {}).head(why.EPISODE_ROWS)

    pages = {
        "hotspots": lambda th, b: why.hotspot_display(ww.hotspots(th, b), "failing frames"),
        "causes": lambda th, b: why.cause_display(ww.causes(th, b)),
        "episodes": lambda th, b: why.episode_display(listed(th, b), {}),
    }
    for name, page in pages.items():
        page(steady, 0.25)  # the page opened once
        moved = median_ms(lambda i: page(steady, round(float(next(budgets)), 4)))
        fresh, seen = [], []
        for _ in range(5):
            first, second = next(pairs)
            fresh.append(median_ms(lambda i: page(first, 0.25), repeats=1))
            seen.append(median_ms(lambda i: page(second, 0.25), repeats=1))
        print(f"{name}: budget move {moved:.0f} ms, new threshold {statistics.median(fresh):.0f} ms"
              f" (new head), {statistics.median(seen):.0f} ms (head seen)")
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
