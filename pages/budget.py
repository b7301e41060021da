"""Manual-driving budget: what x % of human driving buys (the paper's Fig. 5 and Table 2)."""
import numpy as np
import pandas as pd
import plotly.graph_objects as go
import streamlit as st

from drivefail_core import paper
from drivefail_core.analysis import (GAIN_BUDGETS, METHOD_LABELS, PAPER_THRESHOLDS, curves_csv,
                                     reading_sentence, warning_table)
from pages import _ui

ctx = _ui.context()
ana, run = ctx.ana, ctx.run
STYLE = {
    "learned": dict(color="rgb(220,35,35)", width=3),
    "mc_dropout": dict(color="rgb(230,140,20)", width=2),
    "regular_interval": dict(color="rgb(40,110,230)", width=2, dash="dash"),
    "random": dict(color="rgb(120,120,120)", width=1.5, dash="dot"),
    "oracle": dict(color="rgb(30,160,70)", width=1.5, dash="dashdot"),
}

st.title("Manual-driving budget")
choice = ana.hazard_choice(ctx.t_a, ctx.t_s)
st.caption(f"Thresholds {ctx.threshold_label} · {choice.describe()}"
           + (f" · {len(ctx.drives)} drives selected" if ctx.drives else ""))


@st.fragment
def curves_view():
    """Only this reruns when the budget moves: the curves themselves depend on thresholds only."""
    _ui.bound(st.slider, "Manual driving (% of driving time handed to the human)", "budget_pct",
              min_value=0, max_value=100, step=1, format="%d %%")
    budget = st.session_state["budget_pct"] / 100
    curves = ana.reduction_curves(ctx.t_a, ctx.t_s, mask=ctx.mask)
    at = ana.reduction_curves(ctx.t_a, ctx.t_s, [budget], mask=ctx.mask).iloc[0].to_dict()
    st.markdown(f"#### {reading_sentence(at, budget)}")
    fig = go.Figure()
    for m, style in STYLE.items():
        if m not in curves:
            continue
        fig.add_trace(go.Scatter(x=curves["budget"] * 100, y=curves[m] * 100,
                                 name=METHOD_LABELS[m], line=style,
                                 hovertemplate="%{x:.0f} % manual → %{y:.1f} % removed"))
        if at.get(m) == at.get(m):
            fig.add_trace(go.Scatter(x=[budget * 100], y=[at[m] * 100], mode="markers",
                                     marker=dict(color=style["color"], size=10,
                                                 line=dict(color="white", width=1.5)),
                                     showlegend=False, hoverinfo="skip"))
    fig.add_vline(x=budget * 100, line=dict(color="black", width=1, dash="dot"),
                  annotation_text=f"{budget:.0%}", annotation_position="top")
    fig.update_layout(height=460, margin=dict(l=10, r=10, t=30, b=10),
                      xaxis=dict(title="manual driving (% of frames)", range=[0, 100]),
                      yaxis=dict(title="failures removed (%)", range=[0, 101]),
                      legend=dict(orientation="h", y=-0.2), hovermode="x unified")
    st.plotly_chart(fig, width="stretch", config={"displaylogo": False})
    st.caption("Random handover and regular intervals coincide in expectation (both remove the "
               "budget's share of failures); the oracle hands over exactly the failing frames.")
    st.download_button("Download the curves (CSV)", curves_csv(curves, ctx.t_a, ctx.t_s, run.run_id),
                       file_name=f"{run.run_id}_reduction_ta{ctx.t_a:g}_ts{ctx.t_s:g}.csv",
                       mime="text/csv")
    _ui.sync_url()


curves_view()

st.subheader("Safety gain over regular intervals (the paper's Table 2)")
st.caption("Gain = (failures left by regular intervals) / (failures left by the predictor) − 1, "
           "per manual-driving budget and threshold; each threshold uses its own hazard head.")
ours = ana.gain_table(PAPER_THRESHOLDS, GAIN_BUDGETS, mask=ctx.mask)
theirs = pd.DataFrame({f"[{t_a:g}°, {t_s:g} km/h]": paper.PAPER_GAIN[(t_a, t_s)]
                       for t_a, t_s in PAPER_THRESHOLDS}, index=ours.index)


def fmt(v):
    return "n/a" if v != v else ("∞" if np.isinf(v) else f"{v:+.1%}")


a, b = st.columns(2)
with a:
    st.markdown("**This run**")
    st.table(ours.map(fmt))
with b:
    st.markdown("**Paper (Hecker et al., Table 2)**")
    st.table(theirs.map(fmt))
mc = ana.gain_table(PAPER_THRESHOLDS, GAIN_BUDGETS, method="mc_dropout", mask=ctx.mask) \
    if ana.has_mc else None
if mc is not None:
    with st.expander("MC dropout's safety gain over regular intervals (same layout)"):
        st.table(mc.map(fmt))
st.download_button("Download the gain table (CSV)", ours.to_csv(float_format="%.6g").encode(),
                   file_name=f"{run.run_id}_safety_gain.csv", mime="text/csv")

st.subheader("As a warning system: precision / recall / F1 at 1–3 s")
st.caption("How the misbehaviour-prediction literature reads a failure predictor: warn when "
           "P(hazardous) ≥ 0.5; positive = a failure within the next 1, 2 or 3 s. From the run's "
           "metrics.json (all drives).")
shown = False
cols = st.columns(3)
for col, (t_a, t_s) in zip(cols, PAPER_THRESHOLDS):
    w = warning_table(run.metrics, t_a, t_s)
    if w is not None:
        shown = True
        col.markdown(f"**[{t_a:g}°, {t_s:g} km/h]**")
        col.dataframe(w, width="stretch", column_config={
            k: st.column_config.NumberColumn(format="%.3f") for k in w.columns})
if not shown:
    st.info("This run's metrics.json has no warning metrics.")
