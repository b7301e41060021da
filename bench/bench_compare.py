"""The run comparison at fleet scale (issue 14): two runs of N frames over the same drives.

Times what the compare page asks of ``drivefail_app.comparing`` — the first comparison (the
alignment of the two runs and the first threshold), budget moves, threshold moves, the curves
and the map's deck — and the peak resident memory, in one process. Run B is run A's folder
hard-linked under another name (``--other copy``: the same frames, so nothing is fixed or new,
the same work) or a synthetic run of another seed on the same drives (``--other seed``: its
own errors; writing it takes minutes at 10M frames).

    python bench/bench_compare.py --frames 10000000 --data-root /tmp/bench10
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def linked_copy(src: Path, dst: Path) -> None:
    """``src`` under a new folder name, its files hard-linked (copied where links fail)."""
    for path in sorted(src.rglob("*")):
        target = dst / path.relative_to(src)
        if path.is_dir():
            target.mkdir(parents=True, exist_ok=True)
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(path, target)
        except OSError:
            shutil.copy2(path, target)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--data-root", default=str(Path(tempfile.gettempdir()) / "drivefail-bench-app"))
    ap.add_argument("--other", choices=["copy", "seed"], default="copy")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    from drivefail_app import comparing
    from drivefail_core.runs import open_run
    from drivefail_core.testing import write_synthetic_run

    root = Path(args.data_root)
    a_id = f"bench-{args.frames}"
    b_id = f"{a_id}-{args.other}"
    n_drives = max(1, args.frames // 5000)
    for run_id, seed in ((a_id, 0), (b_id, 1)):
        if (root / "runs" / run_id / "run.json").exists():
            continue
        t0 = time.perf_counter()
        if run_id == b_id and args.other == "copy":
            linked_copy(root / "runs" / a_id, root / "runs" / b_id)
        else:
            write_synthetic_run(root, run_id, n_frames=args.frames, n_drives=n_drives, seed=seed)
        print(f"run {run_id}: made in {time.perf_counter() - t0:.1f} s")
    a, b = open_run(a_id, data_root=root), open_run(b_id, data_root=root)

    def ms(s: float) -> str:
        return f"{1000 * s:7.0f} ms"

    print(f"{args.frames:,} frames, B = {args.other}; load average {os.getloadavg()[0]:.1f}")
    t0 = time.perf_counter()
    c, _ = comparing.comparison(a, b, (6.5, 2.0), 0.25)
    print(f"  {'first comparison (alignment + a threshold)':<46} {ms(time.perf_counter() - t0)}")
    t0 = time.perf_counter()
    comparing.curves_figure(c, ("A", "B"))
    comparing.compare_deck(c, "[]", (0.0, 0.0, 10.0)).to_json()
    print(f"  {'… its curves and map (columns read once)':<46} {ms(time.perf_counter() - t0)}")

    def timed(calls) -> float:
        out = []
        for call in calls:
            t0 = time.perf_counter()
            c, _ = call()
            comparing.curves_figure(c, ("A", "B"))
            comparing.compare_deck(c, "[]", (0.0, 0.0, 10.0)).to_json()
            out.append(time.perf_counter() - t0)
        return statistics.median(out)
    budgets = [0.3 + 0.02 * i for i in range(args.repeats)]
    print(f"  {'budget move (delta table, curves, map)':<46} "
          f"{ms(timed(lambda b_=b_: comparing.comparison(a, b, (6.5, 2.0), b_) for b_ in budgets))}")
    thresholds = [(7.5 + i, 2.0 + 0.5 * (i % 2)) for i in range(args.repeats)]
    print(f"  {'threshold move (failures of both runs, …)':<46} "
          f"{ms(timed(lambda t_=t_: comparing.comparison(a, b, t_, 0.25) for t_ in thresholds))}")
    print(f"  peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
