"""The run comparison page's view logic: a cached :class:`~drivefail_core.compare.RunComparison`
per pair of runs, threshold and budget, its map (fixed / new / kept failing frames, pydeck,
offline), its overlaid reduction curves (plotly) and its display tables."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
import plotly.graph_objects as go
import pydeck as pdk

from drivefail_core.compare import FIXED, KEPT, NEW, AlignedRuns, RunComparison

from .maps import CompactDeck, category_colour_expr, json_for_script, road_layer
from .memo import Memo
from .present import HAZARD_RGB, MC_RGB, SAFE_RGB, css

CATEGORY = {FIXED: ("fixed", SAFE_RGB), NEW: ("new", HAZARD_RGB), KEPT: ("kept", MC_RGB)}
MAP_POINTS = 8000
CHANGE_COLOURS = category_colour_expr({k: rgb for k, (_, rgb) in CATEGORY.items()})
CURVE_BUDGETS = np.linspace(0, 1, 51)
_CACHE = Memo(12)  # comparisons per threshold, and per budget


_ALIGNED = Memo(2)  # the pairs of runs last compared: their alignment and columns read


def comparison(a, b, threshold, budget: float, analyses=(None, None)
               ) -> tuple[RunComparison, pd.DataFrame]:
    """The comparison of runs ``a`` and ``b`` and its delta table (cached: one alignment per
    pair of run versions, one comparison per threshold, its alarms per budget). ``analyses``:
    the runs' ``RunAnalysis`` where open — a run whose common frames are all its frames, in
    order, brings the failures the other pages made of it (flags, onsets, the head's sorted
    scores and alarms) instead of a second copy."""
    def stamp(run):
        try:
            return (str(run.path), (run.path / "run.json").stat().st_mtime_ns)
        except OSError:
            return (str(run.path), 0)
    pair = (stamp(a), stamp(b))
    th = tuple(float(v) for v in threshold)
    aligned = _ALIGNED(pair, lambda: AlignedRuns(a, b))
    for which, ana in zip("ab", analyses):  # MC dropout as the other pages keep it
        if _serves(ana, aligned, which) and ana.has_mc:
            aligned.lend_ranking(which, "mc_score", ana.ranking("mc_score"))

    def failures(at: float):
        def one(which_ana):
            which, ana = which_ana
            return ana.failure_frames(th, at) if _serves(ana, aligned, which) else None
        # the two runs' failures side by side (NumPy's passes let go of Python's lock); a pool
        # of its own: failure_frames waits on jobs in the analyses' CPU pool
        with ThreadPoolExecutor(2) as pool:
            return tuple(pool.map(one, zip("ab", analyses)))
    base = _CACHE((pair, th), lambda: RunComparison(a, b, th, budget, aligned=aligned,
                                                    failures=failures(budget)))

    def make():
        c = (base if abs(base.budget - float(budget)) < 1e-9
             else base.at_budget(budget, failures(budget)))
        return c, c.delta_table()
    return _CACHE((pair, th, round(float(budget), 6)), make)


def _serves(ana, aligned: AlignedRuns, which: str) -> bool:
    """Whether ``ana``'s arrays are the common frames of run ``which`` as they are."""
    return ana is not None and aligned.same_frames(which, ana.drive_codes)


def map_points(c: RunComparison, limit: int = MAP_POINTS) -> pd.DataFrame:
    """Failing frames of either run with their category (every ``k``-th beyond ``limit``)."""
    rows = c.mapped_changes()
    if len(rows) > limit:
        rows = rows[:: int(np.ceil(len(rows) / limit))]
    lat, lon = c.aligned.positions() or (np.zeros(0), np.zeros(0))
    cat = c.category[rows]
    # the category's name per point (categorical: no text per row) and its code, which the
    # layer colours in the browser (category_colour_expr)
    codes = sorted(CATEGORY)
    return pd.DataFrame({"lon": lon[rows], "lat": lat[rows],
                         "what": pd.Categorical.from_codes(np.searchsorted(codes, cat),
                                                           [CATEGORY[k][0] for k in codes]),
                         "c": cat.astype(np.int64)})


def compare_deck(c: RunComparison, roads: str, centre) -> CompactDeck:
    """The changes over the road outlines (``roads``: ``maps.roads_json``, written once per
    run), both layers' data as JSON from pandas' writer."""
    pts = map_points(c)
    lat, lon, zoom = centre
    raw = {"@@roads": roads, "@@changes": json_for_script(pts.to_json(orient="records",
                                                                       double_precision=6))}
    return CompactDeck(raw=raw, layers=[
        road_layer("@@roads"),
        pdk.Layer("ScatterplotLayer", id="changes", data="@@changes", get_position=["lon", "lat"],
                  get_fill_color=CHANGE_COLOURS, get_radius=3, radius_units=pdk.types.String("pixels"),
                  pickable=True)],
        map_provider=None, initial_view_state=pdk.ViewState(latitude=lat, longitude=lon, zoom=zoom),
        tooltip={"html": "{what}"})


def curves_figure(c: RunComparison, names: tuple[str, str]) -> go.Figure:
    """Both runs' reduction curves (learned solid, MC dropout dotted; A grey-blue, B red):
    plain dicts validated once, as ``charts.curves_figure``."""
    colours = {"a": css((40, 110, 230)), "b": css(HAZARD_RGB)}
    traces = []
    for key, r in c.curves(CURVE_BUDGETS).items():
        run, method = key.split(" ", 1)
        traces.append(dict(type="scatter", x=CURVE_BUDGETS * 100, y=np.asarray(r) * 100,
                           mode="lines", name=f"{names[run == 'b']} · {method}",
                           line=dict(color=colours[run],
                                     dash="solid" if method == "learned" else "dot")))
    traces.append(dict(type="scatter", x=[0, 100], y=[0, 100], mode="lines",
                       name="regular interval", line=dict(color="grey", dash="dash")))
    return go.Figure(data=traces, layout=dict(
        height=360, margin=dict(l=10, r=10, t=30, b=10),
        xaxis=dict(title=dict(text="manual driving (% of frames)")),
        yaxis=dict(title=dict(text="failures removed (%)")), legend=dict(orientation="h")))


def delta_display(table: pd.DataFrame, names: tuple[str, str]) -> pd.DataFrame:
    """The delta table with percentages and B − A [95 % bootstrap over drives] as text (the
    run names are headers: st.dataframe shows them as text)."""
    def p(v):
        return "n/a" if v != v else f"{v:.1%}"
    return pd.DataFrame({
        "figure": table["figure"], names[0]: [p(v) for v in table["a"]],
        names[1]: [p(v) for v in table["b"]],
        "B − A [95 %]": ["n/a" if d != d else f"{100 * d:+.1f} pp [{100 * lo:+.1f}, {100 * hi:+.1f}]"
                         for d, lo, hi in zip(table["delta"], table["delta_lo"], table["delta_hi"])],
    })


def counts_text(counts: dict) -> str:
    """Plain text: what B fixed, kept and added against A."""
    return (f"On {counts['frames']:,} common frames: A fails on {counts['failing_a']:,}, B on "
            f"{counts['failing_b']:,}. B fixed {counts['fixed']:,} failing frames "
            f"({counts['episodes_fixed']:,} of A's {counts['episodes_a']:,} episodes entirely), kept "
            f"{counts['kept']:,}, and added {counts['new']:,} ({counts['episodes_new']:,} of its "
            f"{counts['episodes_b']:,} episodes are new).")
