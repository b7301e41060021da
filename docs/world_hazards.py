"""Failures of a "lagged human" stand-in driving model on a generated dataset, per scene hazard.

The stand-in sees only the past signals: Â(t) = exponential low-pass (α = 0.5) of A up to t−1,
Ŝ(t) = S(t−1). It fails (``failure_flags``, the paper's ≥) where the human does something the
past signals do not show. Printed as markdown, per paper threshold: the failure share per
``scene_hazard`` kind (turns with ``scene_route_choice`` apart), the fresh onsets (g = 1 after
≥ 8 failure-free frames in the same drive) in all drives and in Dataset 3, the share of
fresh onsets the steering-rate heuristic |A(t−1) − A(t−2)| ranks in its top 25 % of frames, and
the share the past signals announce (the step into t − 1 ≥ 1.5° or ≥ 1 km/h).

    python docs/world_hazards.py DATASET            # a folder written by `drivefail generate`
    python docs/world_hazards.py --simulate 6x10    # simulate (signals only, no video), seed 0
    python docs/world_hazards.py --run DATA_ROOT    # the demo run's driving model, Dataset 3

``--run``: the same breakdown for the trained driving model on a run's Dataset 3
(``frames.parquet``), with each kind's onset recall: the share of its fresh onsets that land in
the top 25 % of frames of the learned onset head, its signals-only twin, and the steering rate;
then the two heads' onset recall at 10 and 25 % on the onsets the signals announce at t − 1 and on
the calm ones (what only the camera could foresee).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivefail_core import failure_flags, failure_reduction  # noqa: E402
from drivefail_core.constants import FIRST_T, HORIZON, PAPER_THRESHOLDS  # noqa: E402

ALPHA = 0.5
BUDGET = 0.25
# an onset is "announced" at t − 1 when the step into t − 1 is beyond the noise: about twice the
# std of the 4 Hz changes on straights (0.70° and 0.54 km/h, docs/world.md "The noise floor")
ANNOUNCED_DEG, ANNOUNCED_KMH = 1.5, 1.0


def announced(steer: np.ndarray, speed: np.ndarray, first: np.ndarray | None = None) -> np.ndarray:
    """|A(t−1) − A(t−2)| ≥ 1.5° or |S(t−1) − S(t−2)| ≥ 1 km/h: what the past signals show at t.

    ``first``: True on each drive's first row (a step across two drives is no step)."""
    first = np.zeros(len(steer), bool) if first is None else np.asarray(first, bool)
    first = first.copy()
    first[0] = True
    step_a = np.where(first, 0.0, np.abs(np.diff(steer, prepend=steer[:1])))
    step_s = np.where(first, 0.0, np.abs(np.diff(speed, prepend=speed[:1])))
    prev = lambda x: np.concatenate([[0.0], x[:-1]]) * ~first  # noqa: E731
    return (prev(step_a) >= ANNOUNCED_DEG) | (prev(step_s) >= ANNOUNCED_KMH)


def stand_in(steer: np.ndarray, speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Â(t) = low-pass of A(≤ t−1), Ŝ(t) = S(t−1), for one drive (row 0 predicts itself)."""
    ema = np.empty_like(steer)
    ema[0] = steer[0]
    for i in range(1, len(steer)):
        ema[i] = ALPHA * steer[i] + (1 - ALPHA) * ema[i - 1]
    a_hat = np.concatenate([steer[:1], ema[:-1]])
    s_hat = np.concatenate([speed[:1], speed[:-1]])
    return a_hat, s_hat


def fresh_onsets(g: np.ndarray, quiet: int = HORIZON) -> np.ndarray:
    """g = 1 with g = 0 on the ``quiet`` frames before it (one drive; the first frames never)."""
    c = np.concatenate([[0], np.cumsum(g)])
    i = np.arange(len(g))
    before = c[i] - c[np.maximum(i - quiet, 0)]
    return g & (i >= quiet) & (before == 0)


def analyse(tables: dict[str, pd.DataFrame], d3: set[str]) -> str:
    rows = []
    for drive_id, t in tables.items():
        a, s = t["steer_deg"].to_numpy(float), t["speed_kmh"].to_numpy(float)
        a_hat, s_hat = stand_in(a, s)
        rate = np.concatenate([[0, 0], np.abs(a[1:-1] - a[:-2])])  # |A(t−1) − A(t−2)|
        none = pd.Series("none", index=t.index)
        df = pd.DataFrame({"drive": drive_id, "d3": drive_id in d3, "rate": rate,
                           "announced": announced(a, s),
                           "hazard": t.get("scene_hazard", none).astype(str),
                           "route": t.get("scene_route_choice", none == "").astype(bool)})
        for th in PAPER_THRESHOLDS:
            g = failure_flags(a, a_hat, s, s_hat, th.t_a_deg, th.t_s_kmh)
            df[f"g{th.label}"] = g
            df[f"o{th.label}"] = fresh_onsets(g)
        rows.append(df.iloc[FIRST_T:])
    f = pd.concat(rows, ignore_index=True)
    kind = np.where((f["hazard"] == "none") & f["route"], "none, route choice", f["hazard"])
    f["kind"] = kind
    out = [f"{len(tables)} drives, {len(f)} evaluated frames ({f['d3'].sum()} in Dataset 3)\n"]
    head = "| scene_hazard | frames | " + " | ".join(
        f"fail {th.label} | onsets" for th in PAPER_THRESHOLDS) + " |"
    out += [head, "|---|---|" + "---|---|" * len(PAPER_THRESHOLDS)]
    # the steering-rate heuristic's alarm: its top 25 % of frames, ties shared in expectation
    rate = f["rate"].to_numpy()
    cut = np.sort(rate)[::-1][int(BUDGET * len(rate))]
    above, tied = (rate > cut).sum(), (rate == cut).sum()
    share_tied = (BUDGET * len(rate) - above) / tied
    f["alarm"] = np.where(rate > cut, 1.0, np.where(rate == cut, share_tied, 0.0))
    order = f["kind"].value_counts().index
    for k in order:
        sel = f[f["kind"] == k]
        cells = [f"{100 * sel[f'g{th.label}'].mean():.1f} % | {int(sel[f'o{th.label}'].sum())}"
                 for th in PAPER_THRESHOLDS]
        out.append(f"| {k} | {100 * len(sel) / len(f):.1f} % | " + " | ".join(cells) + " |")
    cells = [f"{100 * f[f'g{th.label}'].mean():.1f} % | {int(f[f'o{th.label}'].sum())}"
             for th in PAPER_THRESHOLDS]
    out.append("| **all** | 100 % | " + " | ".join(cells) + " |")
    out.append("")
    out.append("Fresh onsets per kind and the share of them in the steering-rate heuristic's "
               f"top {BUDGET:.0%}:\n")
    out.append("| scene_hazard | " + " | ".join(th.label for th in PAPER_THRESHOLDS) + " |")
    out.append("|---|" + "---|" * len(PAPER_THRESHOLDS))
    for k in order:
        sel = f[f["kind"] == k]
        cells = []
        for th in PAPER_THRESHOLDS:
            on = sel[f"o{th.label}"].to_numpy()
            cells.append(f"{on.sum()} ({100 * sel['alarm'].to_numpy()[on].mean():.0f} %)"
                         if on.any() else "0")
        out.append(f"| {k} | " + " | ".join(cells) + " |")
    out.append("")
    out.append("| | " + " | ".join(th.label for th in PAPER_THRESHOLDS) + " |")
    out.append("|---|" + "---|" * len(PAPER_THRESHOLDS))
    for name, sel in (("all drives", np.ones(len(f), bool)), ("Dataset 3", f["d3"].to_numpy())):
        sub = f[sel]
        if not len(sub):
            continue
        n_on = [int(sub[f"o{th.label}"].sum()) for th in PAPER_THRESHOLDS]
        caught = [failure_reduction(sub["rate"].to_numpy(), sub[f"o{th.label}"].to_numpy(), BUDGET)
                  for th in PAPER_THRESHOLDS]
        quiet = ["none", "none, route choice"]
        hazard_share = [sub.loc[sub[f"o{th.label}"], "kind"].isin(quiet).mean()
                        for th in PAPER_THRESHOLDS]
        out.append(f"| fresh onsets, {name} | " + " | ".join(map(str, n_on)) + " |")
        out.append(f"| … caught by steering rate in its top {BUDGET:.0%}, {name} | "
                   + " | ".join(f"{100 * c:.0f} %" for c in caught) + " |")
        out.append(f"| … during a scene hazard, {name} | "
                   + " | ".join(f"{100 * (1 - h):.0f} %" for h in hazard_share) + " |")
        told = [sub.loc[sub[f"o{th.label}"], "announced"].mean() for th in PAPER_THRESHOLDS]
        out.append(f"| … announced at t − 1 (a step ≥ {ANNOUNCED_DEG}° or ≥ {ANNOUNCED_KMH:g} "
                   f"km/h), {name} | " + " | ".join(f"{100 * x:.0f} %" for x in told) + " |")
    return "\n".join(out)


def _taken(score: np.ndarray, budget: float) -> np.ndarray:
    """Each frame's chance to be among the budget·N highest scores, ties in random order."""
    k = budget * len(score)
    cut = np.sort(score)[::-1][min(len(score) - 1, int(np.ceil(k)) - 1)]
    above, tied = (score > cut).sum(), (score == cut).sum()
    return np.where(score > cut, 1.0, np.where(score == cut, (k - above) / tied, 0.0))


def run_table(frames: pd.DataFrame) -> str:
    """Per ``scene_hazard`` kind of a run's frames: share of frames, failure rate and fresh
    onsets per paper threshold, and the onsets the learned heads and the steering rate catch in
    their top 25 % (over all of Dataset 3, ties in expectation)."""
    from drivefail_core.baselines import consecutive_segments, steer_rate
    from drivefail_core.baselines import learned_scores
    from drivefail_core.events import fresh_onsets as onsets_of
    f = frames
    drive = pd.factorize(f["drive_id"])[0]
    kind = np.where((f["scene_hazard"] == "none") & f["scene_route_choice"].astype(bool),
                    "none, route choice", f["scene_hazard"].astype(str))
    order = pd.Series(kind).value_counts().index
    rate = steer_rate(f["steer_deg"].to_numpy(), consecutive_segments(f))
    out = [f"Dataset 3: {f['drive_id'].nunique()} drives, {len(f):,} frames\n",
           "| scene_hazard | frames | " + " | ".join(f"fail {th.label} | onsets" for th in
                                                   PAPER_THRESHOLDS) + " |",
           "|---|---|" + "---|---|" * len(PAPER_THRESHOLDS)]
    per = {}
    for th in PAPER_THRESHOLDS:
        g = failure_flags(f["steer_deg"], f["steer_pred_deg"], f["speed_kmh"], f["speed_pred_kmh"],
                          th.t_a_deg, th.t_s_kmh)
        learned = learned_scores(f, th.column)
        head = "learned_onset" if "learned_onset" in learned else "learned_now"
        scores = {"learned": learned[head],
                  "signals": learned["signals_only" + head.removeprefix("learned")],
                  "steer rate": rate}
        # each frame's chance of being handed over at a 25 % budget (ties in expectation)
        taken = {k: _taken(np.asarray(v, float), BUDGET) for k, v in scores.items()}
        per[th] = (np.asarray(g), onsets_of(g, drive), taken, head)
    for k in list(order) + ["**all**"]:
        sel = np.ones(len(f), bool) if k == "**all**" else kind == k
        cells = [f"{100 * g[sel].mean():.1f} % | {int(o[sel].sum())}" for g, o, _, _ in per.values()]
        out.append(f"| {k} | {sel.sum():,} | " + " | ".join(cells) + " |")
    head = next(iter(per.values()))[3]
    out += ["", f"Onset recall per kind at a {BUDGET:.0%} budget (fresh onsets in the top "
            f"{BUDGET:.0%} of frames): learned ({head.replace('learned_', '')} head) / signals "
            "only / steering rate\n",
            "| scene_hazard | " + " | ".join(th.label for th in PAPER_THRESHOLDS) + " |",
            "|---|" + "---|" * len(PAPER_THRESHOLDS)]
    for k in list(order) + ["**all**"]:
        sel = np.ones(len(f), bool) if k == "**all**" else kind == k
        cells = []
        for g, o, taken, _ in per.values():
            on = o & sel
            cells.append(f"{on.sum()}: " + " / ".join(f"{100 * t[on].mean():.0f}" for t in
                                                     taken.values()) if on.any() else "0")
        out.append(f"| {k} | " + " | ".join(cells) + " |")
    # what the camera could add: the onsets the past signals do not announce
    told = announced(f["steer_deg"].to_numpy(float), f["speed_kmh"].to_numpy(float),
                     np.concatenate([[True], drive[1:] != drive[:-1]]))
    out += ["", "Onset recall of the learned / signals-only head, split by what the signals "
            f"show at t − 1 (announced: a step ≥ {ANNOUNCED_DEG}° or ≥ {ANNOUNCED_KMH:g} km/h "
            "into t − 1; calm: neither), at 10 % and 25 % budgets\n",
            "| onsets | " + " | ".join(th.label for th in PAPER_THRESHOLDS) + " |",
            "|---|" + "---|" * len(PAPER_THRESHOLDS)]
    for name, mask in (("calm at t − 1", ~told), ("announced at t − 1", told)):
        for budget in (0.10, BUDGET):
            cells = []
            for th, (g, o, _, hd) in per.items():
                on = o & mask
                learned = learned_scores(f, th.column)
                pair = [learned[hd], learned["signals_only" + hd.removeprefix("learned")]]
                got = [100 * _taken(np.asarray(v, float), budget)[on].mean() for v in pair]
                cells.append(f"{on.sum()}: {got[0]:.0f} / {got[1]:.0f}" if on.any() else "0")
            out.append(f"| {name}, {budget:.0%} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def _from_folder(folder: Path):
    splits = json.loads((folder / "splits.json").read_text())
    tables = {p.parent.name: pd.read_parquet(p) for p in sorted(folder.glob("*/signals.parquet"))}
    return tables, set(splits["3"])


def _simulated(spec: str, seed: int):
    drives, minutes = spec.lower().split("x")
    from drivefail_core.world.generate import simulate_dataset

    tables, splits = simulate_dataset(int(drives), float(minutes), seed)
    return tables, set(splits["3"])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset", nargs="?")
    ap.add_argument("--simulate", help="DRIVESxMINUTES, signals only (no rendering)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--run", help="a data root with the demo run: its driving model's failures")
    args = ap.parse_args()
    if args.run:
        from drivefail_core import open_run

        print(run_table(open_run("demo", data_root=args.run).frames))
        return
    tables, d3 = _simulated(args.simulate, args.seed) if args.simulate else \
        _from_folder(Path(args.dataset))
    print(analyse(tables, d3))


if __name__ == "__main__":
    main()
