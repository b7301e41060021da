"""Causes: under which conditions the model fails — failure rate, onset recall and the
predictor's reduction per value of every scene attribute and of attributes derived for any run,
with intervals and lift over the base rate."""
import streamlit as st

from drivefail_app import present, widgets, why
from drivefail_core.causes import cause_sentence

ctx = widgets.context()
ana, state = ctx.ana, widgets.view()
ww = why.of(ana)

st.title("Failure causes")


@st.fragment
def causes() -> None:
    budget = widgets.budget_slider(state, "Alarms and handover: the predictor's top % of frames")
    attrs = ["every attribute"] + sorted(ww.encoded.attributes)
    attribute = widgets.choice("Attribute", attrs, key="why_attr")
    picked = None if attribute == attrs[0] else attribute
    with st.spinner("Scoring every condition …"):
        table = ww.causes(ctx.threshold, budget, picked)
    st.markdown(present.md(cause_sentence(table)))
    st.caption(present.md(
        f"{ctx.threshold.label}, {why.base_rate_text(table)}. Failure rate: Wilson 95 %. "
        f"Alarms: the predictor's top {budget:.0%} of all frames, as on every page. Onsets "
        "warned: its fresh onsets with an alarm in the 2 s before. Failures removed: its failing "
        "frames among the alarms (the run's reduction, value by value). Both with a 95 % "
        "bootstrap over drives, the alarms held fixed (n/a: no onset or no failing frame). "
        "Ground truth: the "
        "simulator's scene columns; derived: from the signals and GPS of any run."))
    shown = why.cause_display(table, picked)
    st.dataframe(shown, hide_index=True, width="stretch", height=460)
    st.download_button("Download the causes table (CSV)",
                       lambda: why.table_csv(table, ctx.run.run_id, ctx.threshold, budget),
                       file_name=f"causes-{present.safe_filename(ctx.run.run_id)}.csv",
                       mime="text/csv", key="why_csv")


causes()
