"""Failure map: where the driving model fails (the paper's Fig. 3), without and with failure
prediction at a manual-driving budget. Offline by default: the roads are the run's own GPS traces."""
import json

import numpy as np
import pandas as pd
import pydeck as pdk
from pydeck.bindings.json_tools import serialize
import streamlit as st

from drivefail_core.analysis import HAZARD_RGB, HUMAN_RGB, SAFE_RGB, TOOLTIP_HTML
from pages import _ui

ctx = _ui.context()
ana = ctx.ana

st.title("Failure map")
if not ana.has_gps:
    st.info("This run has no GPS (lat/lon), so there is nothing to draw on a map. "
            "The frame explorer and the budget page work without it.")
    st.stop()

c1, c2, c3, c4 = st.columns([1.1, 1.4, 2.2, 1.3])
with c1:
    _ui.bound(st.radio, "Map engine", "engine", options=["pydeck", "folium"], horizontal=True,
              help="pydeck: WebGL, fast for very large runs. folium: Leaflet, canvas-drawn.")
with c2:
    _ui.bound(st.radio, "Layout", "layout", options=["toggle", "side"], horizontal=True,
              format_func={"side": "Side by side", "toggle": "One map, toggle"}.get)
with c3:
    _ui.bound(st.slider, "Manual driving (% of frames handed to the human)", "budget_pct",
              min_value=0, max_value=100, step=1, format="%d %%")
with c4:
    show_human = st.toggle("Show handovers", value=False,
                           help="Draw the frames handed over to the human in blue instead of "
                                "green (the paper counts them as Safe).")
    basemap = st.toggle("Basemap (needs internet)", value=False)

budget = st.session_state["budget_pct"] / 100
choice = ana.hazard_choice(ctx.t_a, ctx.t_s)
engine, layout = st.session_state["engine"], st.session_state["layout"]
# what one map sends at most (more frames are aggregated into cells): two maps side by side
# share a smaller budget so the page opens as fast as one map
max_points = {("pydeck", "toggle"): 10_000, ("pydeck", "side"): 6_000,
              ("folium", "toggle"): 3_000, ("folium", "side"): 2_000}[engine, layout]
lat0, lon0, zoom = ana.view_centre(ctx.mask, width_px=520 if layout == "side" else 1000,
                                  height_px=560)
left_title = f"(a) Driving model at {ctx.threshold_label}"
right_title = f"(b) With failure prediction at {budget:.0%} manual driving"


@st.cache_data(max_entries=4, show_spinner=False)
def roads_json(run_key: str, _ana) -> str:
    """The road outlines as LineLayer segments (JSON), once per run. A PathLayer of long paths
    takes deck.gl seconds to tessellate on a CPU-only browser; segments draw at once."""
    segs = [np.hstack((p[:-1], p[1:])) for p in _ana.road_paths()]
    if not segs:
        return "[]"
    df = pd.DataFrame(np.vstack(segs), columns=["x0", "y0", "x1", "y1"])
    return df.to_json(orient="records", double_precision=5)


def open_in_explorer(row: int) -> None:
    """A picked frame opens in the frame explorer (state → URL there)."""
    st.session_state["fx_drive"] = str(ana.frames["drive_id"].iat[row])
    st.session_state["fx_t"] = float(ana.t_s[row])
    st.switch_page(st.session_state["_pages"]["explorer"])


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


# colour picked in the browser from a small code: 0 Safe, 1 human-driven, 2 Hazardous
COLOUR_EXPR = (f"c == 2 ? {list(HAZARD_RGB)} : c == 1 ? {list(HUMAN_RGB)} : {list(SAFE_RGB)}")


def deck_points(layer) -> pd.DataFrame:
    """Only the columns the browser needs, so the map's JSON stays small."""
    pts = layer.points
    code = np.where(pts["r"].to_numpy() == HAZARD_RGB[0], 2,
                    np.where(pts["b"].to_numpy() == HUMAN_RGB[2], 1, 0))
    keep = ["lon", "lat", "row", "drive", "t", "se", "ve", "p", "verdict"]
    if layer.aggregated:
        keep += ["n_frames", "n_hazardous"]
    out = pts[keep].copy()
    out["c"] = code
    return out


def pydeck_map(layer, key: str) -> None:
    raw = {"@@roads": roads_json(str(ctx.run.path), ana),
           "@@frames": deck_points(layer).to_json(orient="records", double_precision=6)}
    roads = pdk.Layer("LineLayer", data="@@roads", get_source_position=["x0", "y0"],
                      get_target_position=["x1", "y1"], get_color=[140, 140, 140, 170],
                      get_width=2, width_min_pixels=1,
                      # a plain string would become an accessor expression ("@@=pixels")
                      width_units=pdk.types.String("pixels"))
    points = pdk.Layer("ScatterplotLayer", id="frames", data="@@frames",
                       get_position=["lon", "lat"], get_fill_color=COLOUR_EXPR,
                       get_radius=layer.cell_m * 0.6 if layer.aggregated else 4,
                       radius_min_pixels=2.5, radius_max_pixels=14,
                       pickable=True, opacity=0.85, auto_highlight=True)
    deck = CompactDeck(raw=raw, layers=[roads, points],
                       initial_view_state=pdk.ViewState(latitude=lat0, longitude=lon0, zoom=zoom),
                       # no basemap: leave map_style unset (pydeck's sentinel); map_style=None
                       # makes st.pydeck_chart fetch a Carto style from the internet
                       **({"map_provider": "carto", "map_style": "light"} if basemap
                          else {"map_provider": None}),
                       tooltip={"html": TOOLTIP_HTML if layer.aggregated else TOOLTIP_HTML.split(
                           "<br/>{n_frames}")[0], "style": {"fontSize": "12px"}})
    event = st.pydeck_chart(deck, on_select="rerun", selection_mode="single-object", key=key,
                            height=560)
    picked = (event.selection.get("objects") or {}).get("frames") if event else None
    if picked:
        row = int(picked[0]["row"])
        if st.session_state.get(f"_picked_{key}") != row:  # a new pick, not the remembered one
            st.session_state[f"_picked_{key}"] = row
            open_in_explorer(row)


def folium_map(layer, key: str) -> None:
    import folium
    from streamlit_folium import st_folium

    m = folium.Map(location=[lat0, lon0], zoom_start=int(round(zoom)), prefer_canvas=True,
                   tiles="CartoDB positron" if basemap else None, control_scale=True)
    # Leaflet from this server (static/leaflet), not from CDNs: the map works offline. The
    # other folium defaults (jQuery, Bootstrap, awesome-markers) are not needed here.
    m.default_js = [("leaflet", "/app/static/leaflet/leaflet.js")]
    m.default_css = [("leaflet_css", "/app/static/leaflet/leaflet.css")]
    if not basemap:  # a plain light background so the roads read without tiles
        m.get_root().header.add_child(folium.Element(
            "<style>.leaflet-container{background:#f4f4f2}</style>"))
    pts = layer.points
    if len(pts):  # Leaflet fits the drawn frames itself
        m.fit_bounds([[float(pts["lat"].min()), float(pts["lon"].min())],
                      [float(pts["lat"].max()), float(pts["lon"].max())]])
    paths = [p[:, ::-1].tolist() for p in ana.road_paths()]
    if paths:
        folium.PolyLine(paths, color="#8c8c8c", weight=2, opacity=0.7).add_to(m)
    colours = ["#%02x%02x%02x" % rgb for rgb in zip(pts["r"], pts["g"], pts["b"])]
    features = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [lo, la]},
         "properties": {"c": c, "tip": t}}
        for lo, la, c, t in zip(pts["lon"].tolist(), pts["lat"].tolist(), colours,
                                layer.tooltips().tolist())]}
    folium.GeoJson(
        features, marker=folium.CircleMarker(radius=4, fill=True, fill_opacity=0.85, weight=0),
        style_function=lambda f: {"fillColor": f["properties"]["c"], "color": f["properties"]["c"]},
        tooltip=folium.GeoJsonTooltip(fields=["tip"], labels=False),
    ).add_to(m)
    out = st_folium(m, key=key, height=560, use_container_width=True,
                    returned_objects=["last_object_clicked"])
    click = (out or {}).get("last_object_clicked")
    if click and st.session_state.get(f"_picked_{key}") != click:
        st.session_state[f"_picked_{key}"] = click
        d = (pts["lat"].to_numpy() - click["lat"]) ** 2 + (pts["lon"].to_numpy() - click["lng"]) ** 2
        open_in_explorer(int(pts["row"].iat[int(np.argmin(d))]))


def draw(layer, key: str) -> None:
    with st.container(border=True):
        (pydeck_map if engine == "pydeck" else folium_map)(layer, f"{engine}_{key}")
    st.caption(layer.note())


def model_layer():
    return ana.map_layer(ctx.t_a, ctx.t_s, mask=ctx.mask, max_points=max_points)


def predicted_layer():
    return ana.map_layer(ctx.t_a, ctx.t_s, budget=budget, mask=ctx.mask, max_points=max_points,
                         show_handover=show_human)


items = [("Safe", SAFE_RGB), ("Hazardous", HAZARD_RGB)]
if show_human:
    items.append(("Human-driven (handed over)", HUMAN_RGB))
_ui.legend(*items)
if choice.column is None:
    st.warning("This run has no failure predictor, so (b) cannot be drawn.")
elif not choice.exact:
    st.caption(f"ℹ️ {choice.describe()}.")

if layout == "side":
    a, b = st.columns(2)
    with a:
        st.markdown(f"**{left_title}**")
        draw(model_layer(), "a")
    with b:
        st.markdown(f"**{right_title}**")
        if choice.column is not None:
            draw(predicted_layer(), "b")
else:
    which = st.segmented_control("Show", ["a", "b"], default="a", key="map_which",
                                 format_func={"a": left_title, "b": right_title}.get) or "a"
    if which == "a" or choice.column is None:
        draw(model_layer(), "a")
    else:
        draw(predicted_layer(), "b")

cur = ana.reduction_curves(ctx.t_a, ctx.t_s, [budget], ctx.mask).iloc[0]
if "learned" in cur and cur["learned"] == cur["learned"]:
    st.markdown(f"At **{budget:.0%}** manual driving the failure predictor removes "
                f"**{cur['learned']:.0%}** of the hazardous frames "
                f"(regular intervals: {cur['regular_interval']:.0%}). "
                "Click a point to open that frame in the frame explorer.")
