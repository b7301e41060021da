"""Time `drivefail demo` from nothing (goal: ≤ 300 s on 2 idle cores), stage by stage, with the
load average before and after (a loaded machine's figure is not the goal's figure).

    python bench/bench_demo.py                   # into a temporary data root, removed after
    python bench/bench_demo.py --data-root DIR   # keep it (then `bench/demo_claims.py DIR`)
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as the `drivefail` command sets it


def main(argv=None) -> None:
    from drivefail_core.pipeline import build_demo

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root")
    a = ap.parse_args(argv)
    root = Path(a.data_root or tempfile.mkdtemp(prefix="drivefail-bench-demo-"))
    stages, last = {}, [None, time.perf_counter()]

    def progress(label: str, fraction: float) -> None:  # time spent per stage label's first word
        key = label.split(" (")[0].split(":")[0]
        now = time.perf_counter()
        if last[0] is not None:
            stages[last[0]] = stages.get(last[0], 0.0) + now - last[1]
        last[:] = [key, now]

    load0 = os.getloadavg()
    t0 = time.perf_counter()
    try:
        build_demo(root, force=True, progress=progress, verbose=True)
        total = time.perf_counter() - t0
    finally:
        if not a.data_root:
            shutil.rmtree(root, ignore_errors=True)
    load1 = os.getloadavg()
    print(f"\ndrivefail demo: {total:.0f} s on {len(os.sched_getaffinity(0))} cores (goal ≤ 300 s "
          f"idle); load average before {load0[0]:.1f} / {load0[1]:.1f}, after {load1[0]:.1f} / "
          f"{load1[1]:.1f} (1 / 5 min)")
    for k, v in sorted(stages.items(), key=lambda kv: -kv[1]):
        print(f"  {v:6.1f} s  {k}")


if __name__ == "__main__":
    main()
