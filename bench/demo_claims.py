"""The demo's claims, measured: failing frames and fresh onsets removed at 10 / 25 / 40 % manual
driving by every learned head and every input heuristic, per paper threshold, with 95 %
bootstrap intervals over Dataset 3's drives; the number of onsets; the overlap. Markdown.

    python bench/demo_claims.py DATA_ROOT [--run demo]      # after `drivefail demo`

It reads only the run's ``frames.parquet`` and ``run.json`` through the public API, as
``tests/core/test_demo_claims.py`` does.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import drivefail_core as dfc  # noqa: E402
from drivefail_core.baselines import baseline_scores  # noqa: E402
from drivefail_core.bootstrap import reduction_interval  # noqa: E402
from drivefail_core.baselines import learned_scores  # noqa: E402
from drivefail_core.events import fresh_onsets  # noqa: E402

BUDGETS = [0.10, 0.25, 0.40]


def scores_of(frames: pd.DataFrame, column: str, t_a: float, t_s: float) -> dict[str, np.ndarray]:
    """Every score the claims compare for one paper head: learned heads, heuristics, MC dropout."""
    return {**learned_scores(frames, column), **baseline_scores(frames, t_a, t_s),
            "mc_dropout": frames["mc_score"].to_numpy()}


def claims(f: pd.DataFrame, heads: list[dict]) -> dict:
    """The figures of a frames table (a run's, or a validation part's) for its paper ``heads``."""
    drive = pd.factorize(f["drive_id"])[0]
    out = {"n_frames": len(f), "n_drives": int(drive.max() + 1), "thresholds": []}
    for h in (h for h in heads if h.get("kind", "paper") == "paper"):
        g = dfc.failure_flags(f["steer_deg"].to_numpy(), f["steer_pred_deg"].to_numpy(),
                              f["speed_kmh"].to_numpy(), f["speed_pred_kmh"].to_numpy(),
                              h["t_a"], h["t_s"])
        onsets = fresh_onsets(g, drive)
        entry = {"t_a": h["t_a"], "t_s": h["t_s"], "failure_rate": float(g.mean()),
                 "n_onsets": int(onsets.sum()), "methods": {}}
        for name, s in scores_of(f, h["column"], h["t_a"], h["t_s"]).items():
            m = {}
            for key, y in (("frames", g), ("onsets", onsets)):
                r = dfc.failure_reduction(s, y, BUDGETS)
                lo, hi = reduction_interval(s, y, drive, BUDGETS)
                m[key] = [(float(a), float(b), float(c)) for a, b, c in zip(r, lo, hi)]
            entry["methods"][name] = m
        out["thresholds"].append(entry)
    return out


def markdown(c: dict, what: str = "Dataset 3") -> str:
    lines = [f"{what}: {c['n_drives']} drives, {c['n_frames']:,} frames. "
             "Removed at 10 / 25 / 40 % (95 % interval over drives):", ""]
    for th in c["thresholds"]:
        lines += [f"**[{th['t_a']:g}°, {th['t_s']:g} km/h]**: {th['failure_rate']:.1%} of frames "
                  f"fail, {th['n_onsets']} fresh onsets", "",
                  "| score | failing frames | fresh onsets |", "|---|---|---|"]
        for name, m in th["methods"].items():
            cell = {k: " / ".join(f"{100 * r:.0f} [{100 * lo:.0f}–{100 * hi:.0f}]"
                                  for r, lo, hi in v) for k, v in m.items()}
            lines.append(f"| {name} | {cell['frames']} | {cell['onsets']} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data_root")
    ap.add_argument("--run", default="demo")
    ap.add_argument("--json", help="also write the figures here")
    a = ap.parse_args(argv)
    run = dfc.open_run(a.run, data_root=a.data_root)
    c = claims(run.frames, run.hazard_heads)
    overlap = json.loads((Path(a.data_root) / "demo-dataset" / "dataset.json").read_text()) \
        .get("overlap") if (Path(a.data_root) / "demo-dataset" / "dataset.json").exists() else None
    c["overlap"] = overlap
    print(markdown(c))
    print("overlap:", json.dumps(overlap))
    if a.json:
        Path(a.json).write_text(json.dumps(c, indent=1))


if __name__ == "__main__":
    main()
