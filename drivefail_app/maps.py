"""The map objects of a map layer: a pydeck Deck (WebGL) or a folium Map (Leaflet), offline.

No basemap unless asked: the roads are the run's own GPS traces (:mod:`.mapgrid`), and folium's
Leaflet is served by the app itself (``static/leaflet``). The page only hands them to Streamlit.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pydeck as pdk
from pydeck.bindings.json_tools import serialize

from .mapgrid import HAZARDOUS, HUMAN_DRIVEN, SAFE, MapLayer, road_segments
from .present import ROAD_RGBA, hex_colour, palette, tooltip_html, tooltips, verdicts

HEIGHT_PX = 560
WIDTH_PX = {"toggle": 1000, "side": 520}   # a map's width for its zoom, by page layout
LEAFLET = "/app/static/leaflet"   # static/leaflet, served by the app (.streamlit/config.toml)


@dataclass(frozen=True)
class MapView:
    """Where the map looks, and how it is drawn."""

    lat: float
    lon: float
    zoom: float
    basemap: bool = False
    show_handover: bool = False


class CompactDeck(pdk.Deck):
    """A Deck whose layer data is JSON made by pandas' C writer, spliced into compact JSON.

    pydeck would turn each DataFrame into a list of dicts and json.dumps it with a Python
    callback per object (about 4x slower on 8,000 points), and indents it for st.pydeck_chart.
    Layers get ``data=<placeholder>``; ``raw`` maps each placeholder to its JSON text.
    """

    def __init__(self, *, raw: dict[str, str], **kwargs):
        super().__init__(**kwargs)
        self._raw = raw

    def to_json(self):
        raw = self.__dict__.pop("_raw")  # pydeck serialises every attribute
        try:
            text = serialize(self, compact=True)
        finally:
            self._raw = raw
        for placeholder, data in raw.items():
            text = text.replace(json.dumps(placeholder), data, 1)
        return text


def roads_json(paths: list[np.ndarray]) -> str:
    """The road outlines as LineLayer segments (JSON records x0, y0, x1, y1)."""
    segs = road_segments(paths)
    if not len(segs):
        return "[]"
    return pd.DataFrame(segs, columns=["x0", "y0", "x1", "y1"]).to_json(orient="records",
                                                                          double_precision=5)


def colour_expr(show_handover: bool) -> str:
    """deck.gl accessor: a point's colour picked in the browser from its category ``c``."""
    pal = palette(show_handover)
    return (f"c == {HAZARDOUS} ? {list(pal[HAZARDOUS])} : c == {HUMAN_DRIVEN} ? "
            f"{list(pal[HUMAN_DRIVEN])} : {list(pal[SAFE])}")


def deck_points(layer: MapLayer) -> pd.DataFrame:
    """Only the columns the browser needs, so the map's JSON stays small."""
    keep = ["lon", "lat", "row", "drive", "t", "se", "ve", "p"]
    if layer.aggregated:
        keep += ["n_frames", "n_hazardous"]
    out = layer.points[keep].copy()
    out.insert(keep.index("p") + 1, "verdict", verdicts(layer.points["category"]))
    out["c"] = layer.points["category"].to_numpy()
    return out


def pydeck_deck(layer: MapLayer, roads: str, view: MapView) -> CompactDeck:
    """The Deck of one layer over the road outlines (``roads``: :func:`roads_json`)."""
    raw = {"@@roads": roads,
           "@@frames": deck_points(layer).to_json(orient="records", double_precision=6)}
    road_layer = pdk.Layer("LineLayer", data="@@roads", get_source_position=["x0", "y0"],
                           get_target_position=["x1", "y1"], get_color=list(ROAD_RGBA),
                           get_width=2, width_min_pixels=1,
                           # a plain string would become an accessor expression ("@@=pixels")
                           width_units=pdk.types.String("pixels"))
    points = pdk.Layer("ScatterplotLayer", id="frames", data="@@frames",
                       get_position=["lon", "lat"], get_fill_color=colour_expr(view.show_handover),
                       get_radius=layer.cell_m * 0.6 if layer.aggregated else 4,
                       radius_min_pixels=2.5, radius_max_pixels=14,
                       pickable=True, opacity=0.85, auto_highlight=True)
    return CompactDeck(raw=raw, layers=[road_layer, points],
                       initial_view_state=pdk.ViewState(latitude=view.lat, longitude=view.lon,
                                                        zoom=view.zoom),
                       # no basemap: leave map_style unset (pydeck's sentinel); map_style=None
                       # makes st.pydeck_chart fetch a Carto style from the internet
                       **({"map_provider": "carto", "map_style": "light"} if view.basemap
                          else {"map_provider": None}),
                       tooltip={"html": tooltip_html(layer.aggregated),
                                "style": {"fontSize": "12px"}})


def folium_map(layer: MapLayer, paths: list[np.ndarray], view: MapView):
    """The folium Map of one layer over the road outlines ``paths`` (Leaflet, canvas-drawn)."""
    import folium

    m = folium.Map(location=[view.lat, view.lon], zoom_start=int(round(view.zoom)),
                   prefer_canvas=True, tiles="CartoDB positron" if view.basemap else None,
                   control_scale=True)
    # Leaflet from this server (static/leaflet), not from CDNs: the map works offline. The
    # other folium defaults (jQuery, Bootstrap, awesome-markers) are not needed here.
    m.default_js = [("leaflet", f"{LEAFLET}/leaflet.js")]
    m.default_css = [("leaflet_css", f"{LEAFLET}/leaflet.css")]
    if not view.basemap:  # a plain light background so the roads read without tiles
        m.get_root().header.add_child(folium.Element(
            "<style>.leaflet-container{background:#f4f4f2}</style>"))
    pts = layer.points
    if len(pts):  # Leaflet fits the drawn frames itself
        m.fit_bounds([[float(pts["lat"].min()), float(pts["lon"].min())],
                      [float(pts["lat"].max()), float(pts["lon"].max())]])
    lines = [p[:, ::-1].tolist() for p in paths]
    if lines:
        folium.PolyLine(lines, color=hex_colour(ROAD_RGBA), weight=2, opacity=0.7).add_to(m)
    colours = {c: hex_colour(rgb) for c, rgb in palette(view.show_handover).items()}
    features = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [lo, la]},
         "properties": {"c": colours[c], "tip": t}}
        for lo, la, c, t in zip(pts["lon"].tolist(), pts["lat"].tolist(),
                                pts["category"].tolist(), tooltips(layer).tolist())]}
    folium.GeoJson(
        features, marker=folium.CircleMarker(radius=4, fill=True, fill_opacity=0.85, weight=0),
        style_function=lambda f: {"fillColor": f["properties"]["c"], "color": f["properties"]["c"]},
        tooltip=folium.GeoJsonTooltip(fields=["tip"], labels=False),
    ).add_to(m)
    return m
