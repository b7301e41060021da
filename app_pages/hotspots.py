"""Hotspots: which road cells fail most — failures, failure rate and exposure (frames, separate
passes) with Wilson intervals, and how many onsets the predictor warned of. A row or a cell on
the map picks the cell; "Open in the explorer" shows its worst frame."""
import streamlit as st

from drivefail_app import present, widgets, why
from drivefail_app.hotmap import CELL_LAYER, hotspot_spec, zoom_for

ctx = widgets.context()
ana, state = ctx.ana, widgets.view()
ww = why.of(ana)

st.title("Hotspots")
if not ana.has_gps:
    st.info("This run has no GPS (lat/lon), so its frames cannot be put into road cells. "
            "The causes and episodes pages work without it.")
    st.stop()


@st.fragment
def hotspots() -> None:
    budget = widgets.budget_slider(state, "Alarms: the predictor's top % of frames")
    table = ww.hotspots(ctx.threshold, budget)
    cells = ww.cells
    kind = ("H3 hexagons (resolution 10, about 66 m across an edge)" if cells.kind == "h3"
            else f"{cells.grid_m:g} m squares")
    st.caption(present.md(
        f"{len(table):,} road cells ({kind}) at {ctx.threshold.label}; "
        f"{why.base_rate_text(table)}. A pass is one drive's stay in a cell; an onset is "
        f"warned when an alarm (top {budget:.0%} of frames by the predictor) came in the 2 s "
        "before it. Intervals: Wilson 95 %."))
    sort = widgets.choice("Rank by", why.HOTSPOT_SORTS, key="hot_sort", horizontal=True)
    shown = why.hotspot_display(table, sort)
    pick = widgets.table_pick(shown, key="hot_table", height=320)
    if pick is not None:
        state.cell = str(shown["cell"].iat[pick])
    ordered = ww.ordered_hotspots(ctx.threshold, budget, sort)
    picked = table[table["cell"] == state.cell]
    if len(picked):
        row = picked.iloc[0]
        centre = (float(row["lat"]), float(row["lon"]), zoom_for(400))
    else:
        centre = ana.map.view_centre(ctx.mask)
    deck = hotspot_spec((str(ctx.run.path), id(ana), *ctx.threshold, budget, sort), ordered,
                        cells, widgets.roads_json(str(ctx.run.path), ana), centre, state.cell,
                        limit=why.MAP_CELLS)
    clicked = widgets.deck_pick(deck, key=f"hot_map_{state.cell}", layer=CELL_LAYER)
    if clicked is not None and clicked.get("cell") != state.cell:
        state.cell = str(clicked["cell"])
        st.rerun()
    if len(picked):
        row = picked.iloc[0]
        st.markdown(present.md(
            f"Cell {row['cell']}: {int(row['failing_frames'])} of {int(row['frames'])} frames "
            f"fail ({why.interval_text(row['failure_rate'], row['rate_lo'], row['rate_hi'])}, "
            f"{row['lift']:.1f}× the base rate) over {int(row['passes'])} passes of "
            f"{int(row['drives'])} drive(s)."))
        if st.button("Open its worst frame in the explorer", icon=":material/movie:",
                     key="hot_open", type="primary"):
            widgets.open_frame(ana, int(row["worst_row"]))
    elif state.cell:
        st.caption(present.md(f"Cell {state.cell} has no frames in this run."))
    st.download_button("Download the hotspot table (CSV)",
                       lambda: why.table_csv(table, ctx.run.run_id, ctx.threshold, budget),
                       file_name=f"hotspots-{present.safe_filename(ctx.run.run_id)}.csv",
                       mime="text/csv", key="hot_csv")
    widgets.sync_url()


hotspots()
