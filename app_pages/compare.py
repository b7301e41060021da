"""Run comparison: two runs over the same drives (two driving models, presets or seeds; e.g.
``drivefail demo --seed 1`` beside ``demo``) — failures fixed / new / kept on one map, both
curve sets overlaid, and a delta table with 95 % bootstrap intervals over drives."""
import streamlit as st

from drivefail_app import comparing, present, widgets
from drivefail_core.errors import BadDataError, DisjointRunsError

ctx = widgets.context()
ana, state = ctx.ana, widgets.view()

st.title("Compare two runs")
picked = widgets.other_run(state, ctx.run.run_id)
if picked is None:
    st.info("There is no other run to compare with. Build a second variant on the same drives "
            "with `drivefail demo --seed 1` (run demo-s1), or evaluate another model.")
    st.stop()
other, other_ana = picked
names = (f"A: {ctx.run.path.name}", f"B: {other.path.name}")


@st.fragment
def compare() -> None:
    budget = widgets.budget_slider(state, "Handover and alarms: top % of frames")
    try:
        with st.spinner("Comparing …"):
            c, deltas = comparing.comparison(ctx.run, other, ctx.threshold, budget,
                                             analyses=(ana, other_ana))
    except DisjointRunsError as e:  # a pick that does not fit, not broken data
        st.warning(present.md(f"{e}. Pick another run as B."))
        return
    except BadDataError as e:
        st.error(present.md(e))
        return
    st.markdown(present.md(comparing.counts_text(c.counts())))
    st.dataframe(comparing.delta_display(deltas, names), hide_index=True, width="stretch")
    st.caption(present.md(f"{ctx.threshold.label}; B − A in percentage points, 95 % bootstrap "
                          "intervals resampling drives; alarms are each run's top "
                          f"{budget:.0%} of the common frames."))
    left, right = st.columns(2)
    with left:
        st.markdown("**Failing frames: fixed (green), new (red), kept (orange)**")
        st.pydeck_chart(comparing.compare_deck(c, widgets.roads_json(str(ctx.run.path), ana),
                                               ana.map.view_centre(ctx.mask, width_px=560)),
                        height=420, key="cmp_map")
    with right:
        st.markdown("**Failure reduction of both runs**")
        st.plotly_chart(comparing.curves_figure(c, names), width="stretch",
                        config={"displaylogo": False}, key="cmp_curves")
    widgets.sync_url()


compare()
