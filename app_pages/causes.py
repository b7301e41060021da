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
        f"Onsets warned (an alarm in the 2 s before a fresh onset) and reduction (failing frames "
        f"among the value's own top {budget:.0%} by the predictor): 95 % bootstrap over drives, "
        f"for the first {why.CAUSE_INTERVAL_ROWS} rows and every value of the attribute picked "
        f"(reductions for the first {why.CAUSE_REDUCTION_ROWS}; n/a: not computed or no failure). "
        "Ground truth: the "
        "simulator's scene columns; derived: from the signals and GPS of any run."))
    shown = why.cause_display(table, picked)
    st.dataframe(shown, hide_index=True, width="stretch", height=460)
    st.download_button("Download the causes table (CSV)",
                       lambda: why.table_csv(table, ctx.run.run_id, ctx.threshold, budget),
                       file_name=f"causes-{present.safe_filename(ctx.run.run_id)}.csv",
                       mime="text/csv", key="why_csv")


causes()
