"""``python -m drivefail_app.prepare RUN [RUN ...] [--data-root ROOT]``: make now what a run's
first session in the app makes and keeps in the run folder — its float columns and every hazard
head as raw files, the heads' sorts, the map grids and road outlines, the hotspots' road cells
(docs/run-store.md, ``cache/``) — so that even the first person to open it finds them.

A run's first session otherwise decodes Parquet and makes the map grid itself (a 10M-frame run:
the first map page 6–8 s in a browser here instead of ~4.5 s; docs/benchmarks.md). Run it after
``drivefail evaluate`` on a large run, and before a deployment goes read-only: a shared
deployment maps what is kept and writes nothing, so without it every server start would pay.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from drivefail_core.column_cache import CACHE_DIR
from drivefail_core.errors import DrivefailError
from drivefail_core.runs import default_data_root, open_run

from .analysis import RunAnalysis
from .why import of


def prepare(run) -> dict[str, float]:
    """Open ``run`` (``drivefail_core.runs.Run``), run the app's warm-up to its end, find the
    road cells, and wait for every write; returns the seconds each took."""
    if not os.access(run.path, os.W_OK):
        raise DrivefailError(f"{run.path}: the run folder is read-only: nothing can be kept")
    took = {}

    def timed(label: str, step):
        t0 = time.perf_counter()
        out = step()
        took[label] = time.perf_counter() - t0
        return out
    ana = timed("open", lambda: RunAnalysis.from_run(run))
    timed("warm-up (columns, sorts, map grids, outlines)", ana.warm)
    timed("road cells", lambda: of(ana).cells)  # the hotspots' (kept beside the cache)
    timed("writes", ana.wait_kept)
    # a write refused (a read-only mount, root or not; a full disk) keeps nothing, silently
    missing = [h["column"] for h in run.hazard_heads if run.kept_sorted(h["column"]) is None]
    if missing:
        raise DrivefailError(f"{run.path}: could not keep {len(missing)} of "
                             f"{len(run.hazard_heads)} heads' sorts (e.g. {missing[0]}) in "
                             f"{run.path / CACHE_DIR}: is the folder writable, the disk full?")
    return took


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drivefail_app.prepare",
                                 description=__doc__.splitlines()[0].split(": ", 1)[-1])
    ap.add_argument("runs", nargs="+", help="run ids (under ROOT/runs/) or run folders")
    ap.add_argument("--data-root", default=None,
                    help="where the runs are (default $DRIVEFAIL_DATA_ROOT, else data/)")
    args = ap.parse_args(argv)
    root = default_data_root(args.data_root)
    for run_id in args.runs:
        try:
            took = prepare(open_run(run_id, data_root=root))
        except DrivefailError as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        print(f"{run_id}: " + ", ".join(f"{k} {v:.1f} s" for k, v in took.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
