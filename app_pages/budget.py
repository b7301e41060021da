"""Manual-driving budget: what x % of human driving buys (the paper's Fig. 5 and Table 2)."""
import streamlit as st

from drivefail_app import present, widgets
from drivefail_app.charts import curves_figure
from drivefail_core.constants import PAPER_THRESHOLDS
from drivefail_core.paper import PAPER_GAIN_BUDGETS

ctx = widgets.context()
ana, run, state = ctx.ana, ctx.run, widgets.view()

st.title("Manual-driving budget")
st.caption(present.budget_caption(ctx.threshold, ana.hazard_choice(*ctx.threshold),
                                  len(ctx.drives)))


@st.fragment
def curves_view():
    """Only this reruns when the budget moves: the curves themselves depend on thresholds only."""
    budget = widgets.budget_slider(state, "Manual driving (% of driving time handed to the human)")
    curves = ana.reduction_curves(*ctx.threshold, mask=ctx.mask)
    at = ana.reduction_curves(*ctx.threshold, [budget], mask=ctx.mask).iloc[0].to_dict()
    st.markdown(f"#### {present.reading_sentence(at, budget)}")
    st.plotly_chart(curves_figure(curves, at, budget), width="stretch",
                    config={"displaylogo": False})
    st.caption("Random handover and regular intervals coincide in expectation (both remove the "
               "budget's share of failures); the oracle hands over exactly the failing frames.")
    st.download_button("Download the curves (CSV)",
                       present.curves_csv(curves, ctx.threshold, run.run_id),
                       file_name=present.curves_filename(ctx.threshold, run.run_id),
                       mime="text/csv")
    widgets.sync_url()


curves_view()

st.subheader("Safety gain over regular intervals (the paper's Table 2)")
st.caption("Gain = (failures left by regular intervals) / (failures left by the predictor) − 1, "
           "per manual-driving budget and threshold; each threshold uses its own hazard head.")
ours = ana.gain_table(PAPER_THRESHOLDS, PAPER_GAIN_BUDGETS, mask=ctx.mask)
a, b = st.columns(2)
with a:
    st.markdown("**This run**")
    st.table(ours.map(present.gain))
with b:
    st.markdown("**Paper (Hecker et al., Table 2)**")
    st.table(present.paper_gain_table(PAPER_THRESHOLDS, ours.index).map(present.gain))
if ana.has_mc:
    with st.expander("MC dropout's safety gain over regular intervals (same layout)"):
        mc = ana.gain_table(PAPER_THRESHOLDS, PAPER_GAIN_BUDGETS, method="mc_dropout",
                            mask=ctx.mask)
        st.table(mc.map(present.gain))
st.download_button("Download the gain table (CSV)", present.gain_csv(ours),
                   file_name=f"{run.run_id}_safety_gain.csv", mime="text/csv")

st.subheader("As a warning system: precision / recall / F1 at 1–3 s")
st.caption("How the misbehaviour-prediction literature reads a failure predictor: warn when "
           "P(hazardous) ≥ 0.5; positive = a failure within the next 1, 2 or 3 s. From the run's "
           "metrics.json (all drives).")
tables = [(th, present.warning_table(run.metrics, th)) for th in PAPER_THRESHOLDS]
for col, (th, w) in zip(st.columns(3), tables):
    if w is None:
        continue
    col.markdown(f"**{th.label}**")
    col.dataframe(w, width="stretch", column_config={
        k: st.column_config.NumberColumn(format="%.3f") for k in w.columns})
if all(w is None for _, w in tables):
    st.info("This run's metrics.json has no warning metrics.")
