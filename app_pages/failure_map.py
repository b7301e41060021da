"""Failure map: where the driving model fails (the paper's Fig. 3), without and with failure
prediction at a manual-driving budget. Offline by default: the roads are the run's own GPS traces.

The map controls and the maps are one fragment: a change there reruns only the maps."""
import streamlit as st

from drivefail_app import maps, present, widgets
from drivefail_app.mapgrid import MAX_POINTS
from drivefail_app.maps import HEIGHT_PX, WIDTH_PX, MapView

ctx = widgets.context()
ana, state = ctx.ana, widgets.view()
run_key = f"{ctx.run.path}:{id(ana)}"

st.title("Failure map")
if not ana.has_gps:
    st.info("This run has no GPS (lat/lon), so there is nothing to draw on a map. "
            "The frame explorer and the budget page work without it.")
    st.stop()

choice = ana.hazard_choice(*ctx.threshold)
# always one element here, so that the note coming and going with the thresholds does not move
# the maps below it in the page's tree: a moved map is a new WebGL map (~0.7 s on a CPU browser)
head_note = st.empty()
if choice.column is None:
    head_note.warning("This run has no failure predictor, so (b) cannot be drawn.")
elif not choice.exact:
    head_note.caption(present.md(f"ℹ️ {present.describe_choice(choice)}."))


@st.fragment
def map_panel() -> None:
    row = maps.take_pick()
    if row is not None:  # a click on a map point: open it before drawing anything
        widgets.open_frame(ana, row)

    c1, c2, c3, c4 = st.columns([1.1, 1.4, 2.2, 1.3])
    with c1:
        engine = widgets.engine_picker(state)
    with c2:
        layout = widgets.layout_picker(state)
    with c3:
        budget = widgets.budget_slider(state, "Manual driving (% of frames handed to the human)")
    with c4:
        show_human = st.toggle("Show handovers", value=False, key="map_show_handover",
                               help="Draw the frames handed over to the human in blue instead of "
                                    "green (the paper counts them as Safe).")
        basemap = st.toggle("Basemap (needs internet)", value=False, key="map_basemap")

    max_points = MAX_POINTS[engine, layout]
    view = MapView(*ana.map.view_centre(ctx.mask, width_px=WIDTH_PX[layout], height_px=HEIGHT_PX),
                   basemap=basemap, show_handover=show_human)  # one view for both maps
    titles = present.map_titles(ctx.threshold, budget)
    view_key = (run_key, str(ctx.drives))

    def layer_of(which: str):
        return maps.map_layer(ana, run_key, ctx.threshold, budget if which == "b" else None,
                              ctx.mask, max_points)

    def draw(which: str, key: str) -> None:
        layer = layer_of(which)
        with st.container(border=True):
            if engine == "pydeck":
                maps.show_pydeck(maps.deck_for(ana, run_key, ctx.threshold,
                                               budget if which == "b" else None, ctx.mask,
                                               max_points, view,
                                               widgets.roads_json(str(ctx.run.path), ana)),
                                 key=key, height=HEIGHT_PX)
            else:
                maps.show_folium(maps.folium_map(layer, ana.map.road_paths(), view), layer.points,
                                 key=key, height=HEIGHT_PX, view_key=view_key,
                                 initial=maps.leaflet_view(view), share=layout == "side")
        st.caption(present.md(present.layer_note(layer)))

    widgets.legend(present.legend_items(show_human))
    # the same column tree in both layouts (one map: a hair-thin second column), so the first
    # map stays mounted through a layout change — a new WebGL map costs a second in a CPU browser
    side = layout == "side"
    left, right = st.columns([1, 1] if side else [1, 1e-6], gap="medium" if side else None)
    with left:
        if side or choice.column is None:
            st.markdown(f"**{present.md(titles['a'])}**")
            which = "a"
        else:
            which = maps.which_picker(titles)
        draw(which, f"{engine}_a")  # one key: the map keeps its view from (a) to (b)
    if side and choice.column is not None:
        with right:
            st.markdown(f"**{present.md(titles['b'])}**")
            draw("b", f"{engine}_b")
    # under the maps (above them, they would start below a laptop's fold): the rule both
    # engines draw by, and what side-by-side maps share
    st.caption(present.md(present.map_rule(layer_of("a"))))
    note = present.view_note(engine, layout)
    if note:
        st.caption(present.md(note))

    sentence = present.map_sentence(
        ana.reduction_curves(*ctx.threshold, [budget], ctx.mask, methods=("learned",))
        .iloc[0].to_dict(), budget)
    if sentence:
        st.markdown(sentence)
    widgets.sync_url()  # a fragment rerun skips app.py, which mirrors the state otherwise


map_panel()
