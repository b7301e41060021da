"""Manual-driving budget: what x % of human driving buys (the paper's Fig. 5 and Table 2)."""
import streamlit as st

from drivefail_app import present, widgets
from drivefail_app.analysis import gain_pivot, head_fields, with_current
from drivefail_app.charts import curves_figure
from drivefail_core.constants import PAPER_THRESHOLDS
from drivefail_core.paper import PAPER_GAIN_BUDGETS

ctx = widgets.context()
ana, run, state = ctx.ana, ctx.run, widgets.view()
current = ctx.threshold
thresholds = with_current(PAPER_THRESHOLDS, current)  # every table has the current thresholds
file_stem = present.safe_filename(run.run_id)

st.title("Manual-driving budget")
st.caption(present.budget_caption(current, ana.hazard_choice(*current), len(ctx.drives)))


@st.fragment
def curves_view():
    """Only this reruns when the budget moves: the curves themselves depend on thresholds only."""
    budget = widgets.budget_slider(state, "Manual driving (% of driving time handed to the human)")
    curves = ana.reduction_curves(*current, mask=ctx.mask)
    at = ana.reduction_curves(*current, [budget], mask=ctx.mask).iloc[0].to_dict()
    st.markdown(f"#### {present.reading_sentence(at, budget)}")
    st.plotly_chart(curves_figure(curves, at, budget), width="stretch",
                    config={"displaylogo": False})
    st.caption("Random handover and regular intervals coincide in expectation (both remove the "
               "budget's share of failures); the oracle hands over exactly the failing frames.")
    st.download_button("Download the curves (CSV)",
                       present.curves_csv(curves, current, run.run_id, drives=ctx.drives,
                                          head=head_fields(ana.hazard_choice(*current))),
                       file_name=present.curves_filename(current, run.run_id), mime="text/csv")
    widgets.sync_url()


curves_view()

st.subheader("Safety gain over regular intervals (the paper's Table 2)")
st.caption("Gain = (failures left by regular intervals) / (failures left by the predictor) − 1, "
           "per manual-driving budget and threshold. " + present.heads_note(ana, thresholds) + ".")
gains = ana.gains(thresholds, PAPER_GAIN_BUDGETS, mask=ctx.mask)
ours = gain_pivot(gains, "learned")
a, b = st.columns(2)
with a:
    st.markdown("**This run**" + (f" ({len(ctx.drives)} drives selected)" if ctx.drives else ""))
    st.table(present.gain_display(ours, current))
with b:
    st.markdown("**Paper (Hecker et al., Table 2)**")
    st.table(present.gain_display(present.paper_gain_table(thresholds, ours.index), current))
if ana.has_mc:
    with st.expander("MC dropout's safety gain over regular intervals (same layout)"):
        st.table(present.gain_display(gain_pivot(gains, "mc_dropout"), current))
st.download_button("Download the gain table (CSV)", present.gain_csv(gains, run.run_id, ctx.drives),
                   file_name=f"{file_stem}_safety_gain.csv", mime="text/csv")

st.subheader("As a warning system: precision / recall / F1 at 1–3 s")
st.caption("How the misbehaviour-prediction literature reads a failure predictor: warn when "
           "P(hazardous) ≥ 0.5; positive = a failure within the next 1, 2 or 3 s. From the run's "
           "metrics.json where it holds the threshold and all drives are shown, else computed "
           "from the frames of the selected drives.")
warnings = ana.warnings(run.metrics, thresholds, mask=ctx.mask)
labels = list(dict.fromkeys(warnings["label"]))
cols = [c for _ in range(0, len(labels), 2) for c in st.columns(2)]  # two a row: all columns show
for col, label in zip(cols, labels):
    col.markdown(f"**{present.current_mark(label, current)}**")
    w = present.warning_display(warnings, label)
    col.dataframe(w, width="stretch", column_config={
        k: st.column_config.NumberColumn(format="%.3f") for k in w.columns})
    col.caption(present.warning_source(warnings, label))
if not labels:
    st.info("This run has no hazard head, so there are no warning metrics.")
else:
    st.download_button("Download the warning metrics (CSV)",
                       present.warnings_csv(warnings, run.run_id, ctx.drives),
                       file_name=f"{file_stem}_warning_metrics.csv", mime="text/csv")
