"""Failure map: where the driving model fails (the paper's Fig. 3), without and with failure
prediction at a manual-driving budget. Offline by default: the roads are the run's own GPS traces."""
import streamlit as st

from drivefail_app import present, widgets
from drivefail_app.maps import HEIGHT_PX, WIDTH_PX, MapView, folium_map, pydeck_deck
from drivefail_app.mapgrid import MAX_POINTS

ctx = widgets.context()
ana, state = ctx.ana, widgets.view()

st.title("Failure map")
if not ana.has_gps:
    st.info("This run has no GPS (lat/lon), so there is nothing to draw on a map. "
            "The frame explorer and the budget page work without it.")
    st.stop()

c1, c2, c3, c4 = st.columns([1.1, 1.4, 2.2, 1.3])
with c1:
    engine = widgets.engine_picker(state)
with c2:
    layout = widgets.layout_picker(state)
with c3:
    budget = widgets.budget_slider(state, "Manual driving (% of frames handed to the human)")
with c4:
    show_human = st.toggle("Show handovers", value=False,
                           help="Draw the frames handed over to the human in blue instead of "
                                "green (the paper counts them as Safe).")
    basemap = st.toggle("Basemap (needs internet)", value=False)

choice = ana.hazard_choice(*ctx.threshold)
max_points = MAX_POINTS[engine, layout]
view = MapView(*ana.map.view_centre(ctx.mask, width_px=WIDTH_PX[layout], height_px=HEIGHT_PX),
               basemap=basemap, show_handover=show_human)
titles = present.map_titles(ctx.threshold, budget)


def pydeck_map(layer, key: str) -> None:
    deck = pydeck_deck(layer, widgets.roads_json(str(ctx.run.path), ana), view)
    event = st.pydeck_chart(deck, on_select="rerun", selection_mode="single-object", key=key,
                            height=HEIGHT_PX)
    picked = (event.selection.get("objects") or {}).get("frames") if event else None
    if picked and widgets.new_pick(key, int(picked[0]["row"])):
        widgets.open_frame(ana, int(picked[0]["row"]))


def leaflet_map(layer, key: str) -> None:
    from streamlit_folium import st_folium

    out = st_folium(folium_map(layer, ana.map.road_paths(), view), key=key, height=HEIGHT_PX,
                    use_container_width=True, returned_objects=["last_object_clicked"])
    click = (out or {}).get("last_object_clicked")
    if click and widgets.new_pick(key, click):
        widgets.open_frame(ana, layer.nearest_row(click["lat"], click["lng"]))


def draw(which: str) -> None:
    layer = ana.map_layer(*ctx.threshold, budget=budget if which == "b" else None,
                          mask=ctx.mask, max_points=max_points)
    with st.container(border=True):
        (pydeck_map if engine == "pydeck" else leaflet_map)(layer, f"{engine}_{which}")
    st.caption(present.layer_note(layer))


widgets.legend(present.legend_items(show_human))
if choice.column is None:
    st.warning("This run has no failure predictor, so (b) cannot be drawn.")
elif not choice.exact:
    st.caption(f"ℹ️ {present.describe_choice(choice)}.")

if layout == "side":
    a, b = st.columns(2)
    with a:
        st.markdown(f"**{titles['a']}**")
        draw("a")
    with b:
        st.markdown(f"**{titles['b']}**")
        if choice.column is not None:
            draw("b")
else:
    which = st.segmented_control("Show", ["a", "b"], default="a", key="map_which",
                                 format_func=titles.get) or "a"
    draw("a" if choice.column is None else which)

sentence = present.map_sentence(
    ana.reduction_curves(*ctx.threshold, [budget], ctx.mask).iloc[0].to_dict(), budget)
if sentence:
    st.markdown(sentence)
