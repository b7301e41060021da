"""The hotspot map: road cells as pydeck polygons over the run's own road outlines, offline
(no basemap), coloured by failure rate; the picked cell outlined and the view centred on it."""
from __future__ import annotations

import html
import math

import numpy as np
import pandas as pd
import pydeck as pdk

from .maps import DECK_ESCAPES_TOOLTIPS, CompactDeck, DeckSpec, json_for_script, road_layer
from .memo import Memo
from .present import HAZARD_RGB

CELL_LAYER = "cells"
PICK_RGB = (20, 20, 20)


def cell_polygons(table: pd.DataFrame, cells, limit: int) -> pd.DataFrame:
    """The first ``limit`` rows of a hotspot table with their outlines and a fill colour
    (alpha grows with the failure rate; Wilson intervals in the tooltip text)."""
    t = table.head(limit)
    index = {c: i for i, c in enumerate(cells.ids)}
    rate = t["failure_rate"].to_numpy(np.float64)
    top = max(float(np.nanmax(rate)) if len(rate) else 0.0, 1e-9)
    alpha = (40 + 200 * np.clip(rate / top, 0, 1)).astype(int)
    return pd.DataFrame({
        # st.pydeck_chart escapes tooltip values itself in this Streamlit (maps.py); else we do
        "cell": list(t["cell"]) if DECK_ESCAPES_TOOLTIPS else [html.escape(c) for c in t["cell"]],
        "polygon": [cells.boundary(index[c]) for c in t["cell"]],
        "fill": [[*HAZARD_RGB, int(a)] for a in alpha],
        "failing": t["failing_frames"].astype(int), "frames": t["frames"].astype(int),
        "rate": [f"{r:.1%} [{lo:.1%}, {hi:.1%}]" for r, lo, hi in
                 zip(t.failure_rate, t.rate_lo, t.rate_hi)],
        "passes": t["passes"].astype(int),
    })


def zoom_for(width_m: float) -> float:
    """A web-Mercator zoom that shows about ``width_m`` metres across ~900 px."""
    return float(np.clip(math.log2(900 * 40_075_016 / (512 * max(width_m, 50.0))) - 0.5, 1, 19))


_SPECS = Memo(8)


def hotspot_spec(key: tuple, table: pd.DataFrame, cells, roads: str, centre: tuple,
                 picked: str | None = None, limit: int = 400) -> DeckSpec:
    """:func:`hotspot_deck` written out once per ``key`` (the caller's: run, thresholds,
    budget, order), pick and view — a rerun that changes none of them reuses the JSON."""
    key = (key, picked, tuple(round(float(v), 6) for v in centre), limit)

    def make():
        deck = hotspot_deck(table, cells, roads, centre, picked, limit)
        return DeckSpec(deck.to_json(), deck._tooltip)
    return _SPECS(key, make)


def hotspot_deck(table: pd.DataFrame, cells, roads: str, centre: tuple,
                 picked: str | None = None, limit: int = 400) -> CompactDeck:
    """The Deck: road outlines (``roads``: ``maps.roads_json``, written once per run — pydeck's
    serialisation of them took ~0.3 s of every threshold move at 10M frames), the top
    ``limit`` cells, the ``picked`` cell outlined. ``centre``: (lat, lon, zoom)."""
    polys = cell_polygons(table, cells, limit)
    raw = {"@@roads": roads, "@@cells": json_for_script(polys.to_json(orient="records"))}
    layers = [road_layer("@@roads"),
              pdk.Layer("PolygonLayer", id=CELL_LAYER, data="@@cells", get_polygon="polygon",
                        get_fill_color="fill", get_line_color=[120, 20, 20, 160],
                        line_width_min_pixels=1, stroked=True, filled=True, pickable=True,
                        auto_highlight=True)]
    if picked is not None and picked in set(table["cell"].head(limit)):
        outline = polys[(table["cell"].head(limit) == picked).to_numpy()]
        raw["@@picked"] = json_for_script(outline.to_json(orient="records"))
        layers.append(pdk.Layer("PolygonLayer", id="picked", data="@@picked",
                                get_polygon="polygon", filled=False, stroked=True,
                                get_line_color=list(PICK_RGB), line_width_min_pixels=3))
    lat, lon, zoom = centre
    return CompactDeck(raw=raw, layers=layers, map_provider=None,
                       initial_view_state=pdk.ViewState(latitude=lat, longitude=lon, zoom=zoom),
                       tooltip={"html": "<b>{cell}</b><br>{failing} of {frames} frames fail: "
                                        "{rate}<br>{passes} passes",
                                "style": {"fontSize": "12px"}})
