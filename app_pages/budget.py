"""Manual-driving budget: what x % of human driving buys (the paper's Fig. 5 and Table 2), beside
every baseline, over fresh onsets too, with 95 % drive-bootstrap intervals."""
from functools import partial

import streamlit as st

from drivefail_app import present, widgets
from drivefail_app.analysis import (EVIDENCE_BUDGETS, PENDING, base_rates, curve_bands,
                                    events_table, gain_pivot, head_fields, methods_table,
                                    with_current)
from drivefail_app.charts import curves_figure
from drivefail_core.constants import PAPER_THRESHOLDS
from drivefail_core.paper import PAPER_GAIN_BUDGETS

ctx = widgets.context()
ana, run, state = ctx.ana, ctx.run, widgets.view()
current = ctx.threshold
ana.start_curves(*current, mask=ctx.mask)  # a large run's new threshold: drawn meanwhile
thresholds = with_current(PAPER_THRESHOLDS, current)  # every table has the current thresholds
file_stem = present.safe_filename(run.run_id)

st.title("Manual-driving budget")
st.caption(present.budget_caption(current, ana.hazard_choice(*current), len(ctx.drives)))


def evidence(intervals: bool = False) -> tuple[dict | None, str]:
    """On a large run, what metrics.json does not hold is made in the background: PENDING."""
    return ana.evidence(run.metrics, *current, mask=ctx.mask, intervals=intervals, wait=False)


entry, source = evidence()
pending = source == PENDING
wants_intervals = False
if entry is not None and "intervals" not in entry:
    wants_intervals = st.toggle(
        "Compute the 95 % intervals for these thresholds and drives", key="w_intervals",
        help="metrics.json holds them for the run's own heads over all drives; here they are "
             "resampled from the selected frames (a few seconds, then kept)")
if wants_intervals:
    with st.spinner("Resampling drives …"):
        full, full_source = evidence(intervals=True)
    if full_source == PENDING:
        pending = True
        st.caption(present.pending_text("the 95 % intervals", ana.n))
    else:
        entry, source = full, full_source
bands = {k: curve_bands(entry, k) for k in ("reduction", "onset_reduction")}
if entry is not None:
    st.caption(present.md(present.base_rate_text(base_rates(entry), current)))
elif source == PENDING:
    st.caption(present.pending_text("the base rates and every method's evidence", ana.n))


@st.fragment
def curves_view():
    """Only this reruns when the budget moves: the curves themselves depend on thresholds only."""
    budget = widgets.budget_slider(state, "Manual driving (% of driving time handed to the human)")
    curves = ana.reduction_curves(*current, mask=ctx.mask)
    onsets = ana.onset_curves(*current, mask=ctx.mask)
    at = ana.reduction_curves(*current, [budget], mask=ctx.mask).iloc[0].to_dict()
    at_onset = ana.onset_curves(*current, [budget], mask=ctx.mask).iloc[0].to_dict()
    st.markdown(f"#### {present.reading_sentence(at, budget)}")
    st.plotly_chart(curves_figure(curves, at, budget, bands["reduction"], onsets=onsets,
                                  at_onsets=at_onset, onset_bands=bands["onset_reduction"]),
                    width="stretch", config={"displaylogo": False}, key="curves")
    st.caption(present.bands_caption(len(bands["reduction"]) > 0, source,
                                     ana.summary(ctx.mask)["drives"]))
    st.caption("Random handover and regular intervals coincide in expectation (both remove the "
               "budget's share of failures); the oracle hands over exactly the failing frames. "
               "A failing frame right after another is easy to flag; a fresh onset is not — "
               "the right-hand curve counts only those.")
    # the CSVs are written when a person clicks (st.download_button calls the function then),
    # not on every rerun: 20–60 ms of pandas each at 10M frames' curves and tables
    st.download_button("Download the curves (CSV)",
                       partial(present.curves_csv, curves, current, run.run_id, drives=ctx.drives,
                               head=head_fields(ana.hazard_choice(*current))),
                       file_name=present.curves_filename(current, run.run_id), mime="text/csv")
    widgets.sync_url()


# the curves' place, filled last: the tables below are drawn while their thread makes them
curves_slot = st.container()



@st.fragment
def evidence_view(entry: dict):
    """Only this reruns when its budget changes: every method's figures at 10 / 25 / 40 %."""
    st.subheader("Every method at 10, 25 and 40 % manual driving")
    st.caption(f"{current.label}: the learned predictor beside its camera-free ablation, MC "
               "dropout, the ensemble and the one-line heuristics of its own inputs; 95 % "
               "intervals resample drives, not frames. " + present.HONEST_NOTE)
    b = st.radio("Manual driving (the tables' budget; alarms = the top … of frames by each "
                 "score)", EVIDENCE_BUDGETS, index=1, format_func=lambda v: f"{v:.0%}",
                 horizontal=True, key="w_evidence_budget")
    table = methods_table(entry, EVIDENCE_BUDGETS)
    st.table(present.methods_display(table, b))
    note = present.shadow_note(table["method"])
    if note:
        st.caption(note)
    st.markdown("**Events: fresh onsets warned ahead, false alarms**")
    st.caption("Onset recall at L s: fresh onsets with an alarm in the L s before them; false "
               "alarms per hour of failure-free driving (consecutive alarms are one); F3 weighs a "
               "missed onset 9 times a false alarm; AUROC / AUPRC against \"a fresh onset within "
               "2 s\". docs/evaluation.md defines each.")
    st.table(present.events_display(events_table(entry, b)))


if entry is not None:
    evidence_view(entry)
elif source == PENDING:
    st.subheader("Every method at 10, 25 and 40 % manual driving")
    st.info(present.pending_text("every method's figures and events at this threshold", ana.n))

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
st.markdown("**What each gain rests on**: the failure rate, what the oracle removes, and "
            "learned ÷ oracle")
st.table(present.headline_display(ana.headline_table(thresholds, EVIDENCE_BUDGETS, ctx.mask),
                                  current))
st.caption(present.HONEST_NOTE)
if ana.has_mc:
    with st.expander("MC dropout's safety gain over regular intervals (same layout)"):
        st.table(present.gain_display(gain_pivot(gains, "mc_dropout"), current))
st.download_button("Download the gain table (CSV)",
                   partial(present.gain_csv, gains, run.run_id, ctx.drives),
                   file_name=f"{file_stem}_safety_gain.csv", mime="text/csv")

st.subheader("As a warning system: precision / recall / F1 at 1–3 s")
st.caption("How the misbehaviour-prediction literature reads a failure predictor: warn when "
           "P(hazardous) ≥ 0.5; positive = a failure within the next 1, 2 or 3 s. From the run's "
           "metrics.json where it holds the threshold and all drives are shown, else computed "
           "from the frames of the selected drives.")
warnings, later = ana.warnings_soon(run.metrics, thresholds, mask=ctx.mask)
pending = pending or bool(later)
labels = [th.label for th in thresholds if th.label in set(warnings["label"]) | set(later)]
cols = [c for _ in range(0, len(labels), 2) for c in st.columns(2)]  # two a row: all columns show
for col, label in zip(cols, labels):
    col.markdown(f"**{present.current_mark(label, current)}**")
    if label in later:
        col.caption(present.pending_text("these warning metrics", ana.n))
        continue
    w = present.warning_display(warnings, label)
    col.dataframe(w, width="stretch", column_config={
        k: st.column_config.NumberColumn(format="%.3f") for k in w.columns})
    col.caption(present.warning_source(warnings, label))
if not labels:
    st.info("This run has no hazard head, so there are no warning metrics.")
else:
    st.download_button("Download the warning metrics (CSV)",
                       partial(present.warnings_csv, warnings, run.run_id, ctx.drives),
                       file_name=f"{file_stem}_warning_metrics.csv", mime="text/csv")
with curves_slot:
    curves_view()
if pending:  # the page comes back as soon as the background has this page's figures (asking
    # again also queues again what newer requests of other sessions pushed out)
    widgets.rerun_when(lambda: evidence()[1] != PENDING
                       and (not wants_intervals or evidence(intervals=True)[1] != PENDING)
                       and not ana.warnings_soon(run.metrics, thresholds, mask=ctx.mask)[1])
