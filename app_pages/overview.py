"""Overview: the run at a glance — size, driving accuracy next to the paper, failure rates, origin."""
import json

import streamlit as st

from drivefail_app import present, widgets
from drivefail_core.constants import FPS, PAPER_THRESHOLDS

ctx = widgets.context()
run, ana = ctx.run, ctx.ana

st.title(f"Run {present.md(run.run_id)}")
st.caption(present.run_caption(run.meta, len(ctx.drives), len(ana.drive_ids), run.run_id))

s = ana.summary(ctx.mask)
c = st.columns(4)
c[0].metric("Drives", f"{s['drives']:,}")
c[1].metric("Hours", f"{s['hours']:,.2f}")
c[2].metric("Kilometres", f"{s['km']:,.1f}")
c[3].metric(f"Frames ({FPS} Hz)", f"{s['frames']:,}")

left, right = st.columns(2, gap="large")
with left:
    st.subheader("Driving accuracy (MAE)")
    st.table(present.md_table(present.mae_table(ana.mae(ctx.mask))))
    st.caption("Paper: Table 1 of Hecker, Dai, Van Gool (IV 2018), on their Swiss dataset; "
               "this run is evaluated on its own Dataset 3.")

with right:
    st.subheader("Failure rate per threshold")
    st.dataframe(present.failure_rate_table(ana, PAPER_THRESHOLDS, ctx.threshold, ctx.mask),
                 width="stretch",
                 column_config={"Failure rate": st.column_config.ProgressColumn(
                     format="percent", min_value=0.0, max_value=1.0, width="small"),
                     "Failures": st.column_config.NumberColumn(width="small")})
    st.caption("A frame fails (is actually Hazardous) when |steering error| ≥ T_a or |speed error| ≥ T_s "
               "(the paper's Eq. 1).")

st.subheader("What made this run")
st.table(present.md_table(present.run_facts(run.meta, run.hazard_heads)))  # run.json: as text
with st.expander("run.json config"):
    st.code(json.dumps(run.meta.get("config") or {}, indent=2, default=str), language="json")
