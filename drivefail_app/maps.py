"""The map objects of a map layer: a pydeck Deck (WebGL) or a folium Map (Leaflet), offline.

Both engines draw the same thing: the points of :func:`map_points` (one per frame, or per cell of
the layer's grid — the aggregation rule is :mod:`.mapgrid`'s, the same for both), in the same
order, colours, pixel radius and opacity, at the same scale for the same view, with the same
tooltip template (:func:`.present.tooltip_html`). Both engines show a filled-in tooltip as HTML,
so every text value in it is HTML-escaped: here, on the server, or — for pydeck on a Streamlit
that does it (:data:`DECK_ESCAPES_TOOLTIPS`) — by st.pydeck_chart as it fills the template in.

No basemap unless asked: the roads are the run's own GPS traces (:mod:`.mapgrid`), and folium's
Leaflet is served by the app itself (``static/leaflet``). The rendering functions at the end
(:func:`show_pydeck`, :func:`show_folium`, :func:`which_picker`, :func:`take_pick` and the
cached builders) are the only ones that import Streamlit; the page calls them.
"""
from __future__ import annotations

import json
import math
from dataclasses import astuple, dataclass

import numpy as np
import pandas as pd
import pydeck as pdk
from pydeck.bindings.json_tools import serialize

from .mapgrid import HAZARDOUS, HUMAN_DRIVEN, SAFE, MapLayer, road_segments
from .memo import mask_key
from .present import (ROAD_RGBA, hex_colour, html_text, p_text, palette, tooltip_html,
                      verdicts)

HEIGHT_PX = 560
WIDTH_PX = {"toggle": 1000, "side": 520}   # a map's width for its zoom, by page layout
LEAFLET = "/app/static/leaflet"   # static/leaflet, served by the app (.streamlit/config.toml)
RADIUS_PX = {False: 3.0, True: 4.0}   # a frame's dot, a cell's dot (pixels, both engines)
OPACITY = 0.85
LEAFLET_ZOOM_OFFSET = 1.0   # Leaflet's zoom z shows what deck.gl's z − 1 shows (256 vs 512 px tiles)
CELL_FIELDS = ["n_frames", "n_hazardous"]   # a cell's tooltip fields, after the frame's


@dataclass(frozen=True)
class MapView:
    """Where the map looks (deck.gl's zoom), and how it is drawn."""

    lat: float
    lon: float
    zoom: float
    basemap: bool = False
    show_handover: bool = False


def _streamlit_escapes_deck_tooltips() -> bool:
    """Whether st.pydeck_chart HTML-escapes the values it fills into an ``html`` tooltip itself
    (Streamlit 1.68 does, as checked in its frontend; earlier versions may not)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = tuple(int(p) for p in version("streamlit").split(".")[:2])
    except (PackageNotFoundError, ValueError):
        return False
    return v >= (1, 68)


DECK_ESCAPES_TOOLTIPS = _streamlit_escapes_deck_tooltips()


def map_points(layer: MapLayer, *, escape: bool = True) -> pd.DataFrame:
    """What both engines draw, one row per point of ``layer`` in drawing order (hazardous last):
    position, category ``c``, the ``row`` a click opens, and the tooltip fields — numbers short
    (``p`` as text: "0.42" or "n/a"), text HTML-escaped when ``escape`` (the browser shows the
    filled-in template as HTML; pass False only where the browser escapes the values itself)."""
    pts = layer.points
    drive = pts["drive"].astype(str)
    names = pd.unique(drive)
    safe = dict(zip(names, (html_text(n) if escape else n for n in names)))
    out = pd.DataFrame({
        "lon": pts["lon"].to_numpy(), "lat": pts["lat"].to_numpy(),
        "c": pts["category"].to_numpy(dtype=np.int64), "row": pts["row"].to_numpy(),
        "verdict": verdicts(pts["category"]), "drive": drive.map(safe).to_numpy(dtype=object),
        "t": pts["t"].to_numpy(), "se": pts["se"].to_numpy(), "ve": pts["ve"].to_numpy(),
        "p": p_text(pts["p"])})
    if layer.aggregated:
        for c in CELL_FIELDS:
            out[c] = pts[c].to_numpy()
    return out


def json_for_script(text: str) -> str:
    """JSON text that is safe inside an HTML ``<script>``: ``<``, ``>``, ``&`` and the JS line
    separators as ``\\u`` escapes (the same JSON value)."""
    for ch, esc in (("<", "\\u003c"), (">", "\\u003e"), ("&", "\\u0026"),
                    ("\u2028", "\\u2028"), ("\u2029", "\\u2029")):
        text = text.replace(ch, esc)
    return text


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


@dataclass(frozen=True)
class DeckSpec:
    """A Deck already written out (what st.pydeck_chart reads of one), so it can be cached."""

    json: str
    _tooltip: dict

    def to_json(self) -> str:
        return self.json


def roads_json(paths: list[np.ndarray]) -> str:
    """The road outlines as LineLayer segments (JSON records x0, y0, x1, y1)."""
    segs = road_segments(paths)
    if not len(segs):
        return "[]"
    return pd.DataFrame(segs, columns=["x0", "y0", "x1", "y1"]).to_json(orient="records",
                                                                          double_precision=5)


def road_layer(data: str) -> pdk.Layer:
    """The road outlines' layer over ``data`` (a :class:`CompactDeck` placeholder for
    :func:`roads_json`), the same on every map; a fixed id: a new one (pydeck's default is a
    fresh uuid) makes deck.gl build the layer anew on every update."""
    return pdk.Layer("LineLayer", id="roads", data=data, get_source_position=["x0", "y0"],
                     get_target_position=["x1", "y1"], get_color=list(ROAD_RGBA), get_width=2,
                     width_min_pixels=1,
                     # a plain string would become an accessor expression ("@@=pixels")
                     width_units=pdk.types.String("pixels"))


def colour_expr(show_handover: bool) -> str:
    """deck.gl accessor: a point's colour picked in the browser from its category ``c``."""
    pal = palette(show_handover)
    return category_colour_expr({k: pal[k] for k in (HAZARDOUS, HUMAN_DRIVEN, SAFE)})


def category_colour_expr(colours: dict) -> str:
    """deck.gl accessor: the colour of a point's category ``c`` (``colours``: category → RGB,
    the last one for any other ``c``), picked in the browser — a number per point in the page,
    not a colour."""
    *first, (_, last) = colours.items()
    return "".join(f"c == {int(k)} ? {list(rgb)} : " for k, rgb in first) + str(list(last))


def deck_points(layer: MapLayer) -> pd.DataFrame:
    """The pydeck layer's data: :func:`map_points` (only what the browser needs), text escaped
    unless st.pydeck_chart escapes tooltip values itself (escaping twice would show "&lt;")."""
    return map_points(layer, escape=not DECK_ESCAPES_TOOLTIPS)


def pydeck_deck(layer: MapLayer, roads: str, view: MapView) -> CompactDeck:
    """The Deck of one layer over the road outlines (``roads``: :func:`roads_json`)."""
    raw = {"@@roads": roads,
           "@@frames": json_for_script(deck_points(layer).to_json(orient="records",
                                                                  double_precision=6))}
    # a fixed id, as the roads': deck.gl then updates only what changed
    points = pdk.Layer("ScatterplotLayer", id="frames", data="@@frames",
                       get_position=["lon", "lat"], get_fill_color=colour_expr(view.show_handover),
                       get_radius=RADIUS_PX[layer.aggregated],
                       radius_units=pdk.types.String("pixels"), stroked=False,
                       pickable=True, opacity=OPACITY)
    return CompactDeck(raw=raw, layers=[road_layer("@@roads"), points],
                       # deck.gl holds every click back ~300 ms to tell it from a double click
                       # (zoom): a click on a frame opens it at once; the wheel zooms. On the
                       # view: st.pydeck_chart sets the Deck's own controller to "on"
                       views=[pdk.View(type="MapView", controller={"doubleClickZoom": False})],
                       initial_view_state=pdk.ViewState(latitude=view.lat, longitude=view.lon,
                                                        zoom=view.zoom),
                       # no basemap: leave map_style unset (pydeck's sentinel); map_style=None
                       # makes st.pydeck_chart fetch a Carto style from the internet
                       **({"map_provider": "carto", "map_style": "light"} if view.basemap
                          else {"map_provider": None}),
                       tooltip={"html": tooltip_html(layer.aggregated),
                                "style": {"fontSize": "12px"}})


def deck_spec(layer: MapLayer, roads: str, view: MapView) -> DeckSpec:
    deck = pydeck_deck(layer, roads, view)
    return DeckSpec(deck.to_json(), deck._tooltip)


def deck_layer_points(spec_json: str) -> pd.DataFrame:
    """The points a Deck's JSON draws (its "frames" layer), for tests and checks."""
    deck = json.loads(spec_json)
    frames = next(lyr for lyr in deck["layers"] if lyr.get("id") == "frames")
    return pd.DataFrame(frames["data"])


# -- folium -------------------------------------------------------------------------------------

def map_data_element():
    """The folium element class that draws a map's roads and points (made on first use: folium
    is imported lazily)."""
    global _MapData
    if _MapData is None:
        from branca.element import Element, MacroElement
        from jinja2 import Template

        class RawScript(Element):
            """Script text put into the page as it is. (folium would compile a MacroElement's
            rendered script as a Jinja template again: slow for large data, and data holding
            ``{{ … }}`` would run on the server.)"""

            _template = Template("{{ this.text }}")

            def __init__(self, text: str):
                super().__init__()
                self.text = text

        class MapData(MacroElement):
            """The road outlines and a layer's points as canvas vectors, from one compact JSON
            (no GeoJSON): circle markers with the pydeck map's tooltip template, filled in by the
            browser from the (escaped) fields."""

            _template = Template(r"""
{% macro script(this, kwargs) %}
(function () {
  var d = {{ this.payload }};
  var map = {{ this._parent.get_name() }};
  if (d.roads.length) {
    L.polyline(d.roads, {color: d.road.colour, weight: d.road.weight, opacity: d.road.opacity,
                         interactive: false}).addTo(map);
  }
  var fill = function (p) {
    return d.tip.replace(/\{(\w+)\}/g, function (m, k) {
      var i = d.fields.indexOf(k); return i < 0 ? m : String(p[i]); });
  };
  var group = L.featureGroup();
  d.rows.forEach(function (p) {
    L.circleMarker([p[1], p[0]], {radius: d.radius, stroke: false, fill: true,
                                  fillColor: d.colours[p[2]], fillOpacity: d.opacity})
      .bindTooltip(function () { return fill(p); }, {sticky: true}).addTo(group);
  });
  group.addTo(map);
})();
{% endmacro %}
""")

            def __init__(self, payload: str):
                super().__init__()
                self._name = "MapData"
                self.payload = payload

            def render(self, **kwargs):
                script = self._template.module.__dict__["script"](self, kwargs)
                self.get_root().script.add_child(RawScript(script), name=self.get_name())

        _MapData = MapData
    return _MapData


_MapData = None


def folium_payload(layer: MapLayer, paths: list[np.ndarray], show_handover: bool) -> str:
    """What the folium map's data element reads, as JSON safe in a script: the roads (lat, lon
    polylines), field names, rows (arrays in field order), colour per category, the tooltip
    template, radius and opacity."""
    pts = map_points(layer)
    head = json.dumps({"fields": list(pts.columns),
                       "colours": {str(c): hex_colour(rgb)
                                   for c, rgb in palette(show_handover).items()},
                       "tip": tooltip_html(layer.aggregated), "radius": RADIUS_PX[layer.aggregated],
                       "opacity": OPACITY,
                       "road": {"colour": hex_colour(ROAD_RGBA), "weight": 2, "opacity": 0.7}},
                      separators=(",", ":"), ensure_ascii=False)
    roads = "[" + ",".join(pd.DataFrame(p[:, ::-1]).to_json(orient="values", double_precision=5)
                           for p in paths) + "]"
    rows = pts.to_json(orient="values", double_precision=6, force_ascii=False)
    return json_for_script(f'{head[:-1]},"roads":{roads},"rows":{rows}}}')


def folium_map(layer: MapLayer, paths: list[np.ndarray], view: MapView):
    """The folium Map of one layer over the road outlines ``paths`` (Leaflet, canvas-drawn), at
    the scale pydeck shows ``view`` at (fractional zoom, no snapping)."""
    import folium

    m = folium.Map(location=[view.lat, view.lon], zoom_start=view.zoom + LEAFLET_ZOOM_OFFSET,
                   zoom_snap=0, zoom_delta=0.5, prefer_canvas=True,
                   tiles="CartoDB positron" if view.basemap else None, control_scale=True)
    # Leaflet from this server (static/leaflet), not from CDNs: the map works offline. The
    # other folium defaults (jQuery, Bootstrap, awesome-markers) are not needed here.
    m.default_js = [("leaflet", f"{LEAFLET}/leaflet.js")]
    m.default_css = [("leaflet_css", f"{LEAFLET}/leaflet.css")]
    if not view.basemap:  # a plain light background so the roads read without tiles
        m.get_root().header.add_child(folium.Element(
            "<style>.leaflet-container{background:#f4f4f2}</style>"))
    map_data_element()(folium_payload(layer, paths, view.show_handover)).add_to(m)
    return m


def folium_data(m) -> dict:
    """What a folium Map from :func:`folium_map` reads (:func:`folium_payload`), for checks."""
    cls = map_data_element()
    return json.loads(next(c for c in m._children.values() if isinstance(c, cls)).payload)


def folium_points(m) -> pd.DataFrame:
    """The points a folium Map from :func:`folium_map` draws, for tests and checks."""
    d = folium_data(m)
    return pd.DataFrame(d["rows"], columns=d["fields"])


# -- views shared between maps ------------------------------------------------------------------

def leaflet_view(view: MapView) -> tuple[float, float, float]:
    """(lat, lon, Leaflet zoom) of a view."""
    return view.lat, view.lon, view.zoom + LEAFLET_ZOOM_OFFSET


def moved_view(shared, report, initial=None, tol: float = 1e-7):
    """The view (lat, lon, Leaflet zoom) the folium maps share after one of them reported
    ``report``: the report when it differs from ``shared`` (the user moved that map), else
    ``shared``. A map's first report of its own ``initial`` view is no move (None stays None)."""
    def close(u, v):
        return all(abs(a - b) <= tol * (1 if i < 2 else 100) for i, (a, b) in enumerate(zip(u, v)))
    if report is None:
        return shared
    if shared is None:
        return None if initial is not None and close(report, initial) else tuple(report)
    return shared if close(report, shared) else tuple(report)


def reported_view(out) -> tuple[float, float, float] | None:
    """(lat, lon, zoom) from what st_folium returned, or None."""
    centre, zoom = (out or {}).get("center"), (out or {}).get("zoom")
    if not centre or zoom is None:
        return None
    lat, lon = centre.get("lat"), centre.get("lng")
    if lat is None or lon is None or not all(map(math.isfinite, (lat, lon, zoom))):
        return None
    return float(lat), float(lon), float(zoom)


# -- rendering (Streamlit) ----------------------------------------------------------------------
_OPEN = "_map_open_row"          # a clicked frame, for the page to open
_WHICH = "_map_which"            # the toggle layout's map, (a) or (b), kept across layouts
_FOLIUM_VIEW = "_map_folium_view"  # the folium maps' shared view, per run and drive selection


def cached(fn, **kwargs):
    """``st.cache_data(**kwargs)(fn)``, made on first use (this module imports without Streamlit)."""
    import streamlit as st

    key = (fn.__module__, fn.__qualname__)
    if key not in _CACHED:
        _CACHED[key] = st.cache_data(show_spinner=False, **kwargs)(fn)
    return _CACHED[key]


_CACHED: dict = {}


def _layer(run_key: str, t_a: float, t_s: float, budget, mask_key, max_points: int, _ana, _mask):
    return _ana.map_layer(t_a, t_s, budget=budget, mask=_mask, max_points=max_points)


def _deck(run_key: str, t_a: float, t_s: float, budget, mask_key, max_points: int, view: tuple,
          _ana, _mask, _roads: str) -> DeckSpec:
    layer = map_layer(_ana, run_key, (t_a, t_s), budget, _mask, max_points)
    return deck_spec(layer, _roads, MapView(*view))


def map_layer(ana, run_key: str, threshold, budget, mask, max_points: int) -> MapLayer:
    """``ana.map_layer`` cached per run, thresholds, budget (None: map (a)), drive selection and
    point budget (a few of each, for every session)."""
    t_a, t_s = (float(v) for v in threshold)
    return cached(_layer, max_entries=32)(run_key, t_a, t_s, budget, mask_key(mask), max_points,
                                          ana, mask)


def deck_for(ana, run_key: str, threshold, budget, mask, max_points: int, view: MapView,
             roads: str) -> DeckSpec:
    """The written-out Deck of a map, cached like :func:`map_layer` (and per view)."""
    t_a, t_s = (float(v) for v in threshold)
    return cached(_deck, max_entries=32)(run_key, t_a, t_s, budget, mask_key(mask), max_points,
                                         astuple(view), ana, mask, roads)


def take_pick() -> int | None:
    """The frame a click on a map asked to open (once), or None."""
    import streamlit as st

    row = st.session_state.pop(_OPEN, None)
    return None if row is None else int(row)


def which_picker(titles: dict[str, str]) -> str:
    """(a) or (b) for the one-map layout, remembered while side by side (and back)."""
    import streamlit as st

    from .present import md

    st.session_state["map_which"] = st.session_state.get(_WHICH, "a")

    def changed():
        st.session_state[_WHICH] = st.session_state.get("map_which") or "a"
    st.segmented_control("Show", ["a", "b"], key="map_which", on_change=changed,
                         format_func=lambda w: md(titles[w]))
    return st.session_state.get(_WHICH, "a")


def show_pydeck(spec, *, key: str, height: int) -> None:
    """A Deck (or :class:`DeckSpec`); a click on a point asks for its frame (:func:`take_pick`)."""
    import streamlit as st

    def picked():
        event = st.session_state.get(key) or {}
        objs = ((event.get("selection") or {}).get("objects") or {}).get("frames")
        if objs:
            st.session_state[_OPEN] = int(objs[0]["row"])
    st.pydeck_chart(spec, on_select=picked, selection_mode="single-object", key=key,
                    height=height)


def show_folium(m, points: pd.DataFrame, *, key: str, height: int, view_key, initial,
                share: bool) -> None:
    """A folium map. With ``share`` its view is shared with the page's other folium maps of
    ``view_key`` (a run and drive selection): a pan or zoom reruns the map fragment, which moves
    the others there; without, it opens at the shared view. A click on a point asks for the
    frame nearest to it (:func:`take_pick`)."""
    import streamlit as st
    from streamlit_folium import st_folium

    lat, lon, row = (points[c].to_numpy() for c in ("lat", "lon", "row"))
    views = st.session_state.setdefault(_FOLIUM_VIEW, {})

    def changed():
        out = st.session_state.get(key) or {}
        click = out.get("last_object_clicked")
        seen = st.session_state.get(f"_clicked_{key}")
        st.session_state[f"_clicked_{key}"] = click
        if click and click != seen and len(row):
            d = (lat - click["lat"]) ** 2 + (lon - click["lng"]) ** 2
            st.session_state[_OPEN] = int(row[int(np.argmin(d))])
        elif share:
            views[view_key] = moved_view(views.get(view_key), reported_view(out), initial)
    shared = views.get(view_key)
    st_folium(m, key=key, height=height, use_container_width=True, on_change=changed,
              returned_objects=["last_object_clicked"] + (["center", "zoom"] if share else []),
              center=None if shared is None else list(shared[:2]),
              zoom=None if shared is None else shared[2])
