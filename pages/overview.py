"""Overview: the run at a glance — size, driving accuracy next to the paper, failure rates, origin."""
import json

import pandas as pd
import streamlit as st

from drivefail_core import paper
from drivefail_core.analysis import PAPER_THRESHOLDS
from pages import _ui

ctx = _ui.context()
run, ana = ctx.run, ctx.ana
meta = run.meta

st.title(f"Run {run.run_id}")
st.caption(f"Source: **{meta.get('source', '?')}** · created {str(meta.get('created', '?'))[:19]} · "
           f"drivefail {meta.get('drivefail_version', '?')}"
           + (f" · showing {len(ctx.drives)} of {len(ana.drive_ids)} drives" if ctx.drives else ""))

s = ana.summary(ctx.mask)
c = st.columns(4)
c[0].metric("Drives", f"{s['drives']:,}")
c[1].metric("Hours", f"{s['hours']:,.2f}")
c[2].metric("Kilometres", f"{s['km']:,.1f}")
c[3].metric("Frames (4 Hz)", f"{s['frames']:,}")

left, right = st.columns(2, gap="large")
with left:
    st.subheader("Driving accuracy (MAE)")
    m = ana.mae(ctx.mask)
    base = paper.PAPER_MAE_BASELINES["CNN+LSTM"]

    def num(v):
        return "n/a" if v is None or v != v else f"{v:.2f}"
    rows = [  # the paper's Table 1 reports N.A. where it has no figure
        ("Steering-wheel angle (°)", m["steer_deg"], paper.PAPER_MAE["steer_deg"], base["steer_deg"]),
        ("Speed (m/s)", m["speed_ms"], paper.PAPER_MAE["speed_ms"], base["speed_ms"]),
        ("Speed (km/h)", m["speed_kmh"], paper.PAPER_MAE["speed_ms"] * 3.6,
         None if base["speed_ms"] is None else base["speed_ms"] * 3.6),
    ]
    st.table(pd.DataFrame([[num(v) for v in r[1:]] for r in rows], index=[r[0] for r in rows],
                          columns=["This run", "Paper: our model", "Paper: CNN+LSTM"]))
    st.caption("Paper: Table 1 of Hecker, Dai, Van Gool (IV 2018), on their Swiss dataset; "
               "this run is evaluated on its own Dataset 3.")

with right:
    st.subheader("Failure rate per threshold")
    thresholds = list(PAPER_THRESHOLDS)
    if (ctx.t_a, ctx.t_s) not in thresholds:
        thresholds.append((ctx.t_a, ctx.t_s))
    rate_rows = []
    for t_a, t_s in thresholds:
        g = ana.flags(t_a, t_s)
        if ctx.mask is not None:
            g = g[ctx.mask]
        choice = ana.hazard_choice(t_a, t_s)
        rate_rows.append({
            "Threshold [T_a, T_s]": f"[{t_a:g}°, {t_s:g} km/h]"
                                    + ("  ← current" if (t_a, t_s) == (ctx.t_a, ctx.t_s) else ""),
            "Failures": int(g.sum()),
            "Failure rate": float(g.mean()) if len(g) else float("nan"),
            "Predictor head": ("own" if choice.exact else
                               "none" if choice.column is None else
                               f"nearest [{choice.t_a:g}°, {choice.t_s:g}]"),
        })
    st.dataframe(pd.DataFrame(rate_rows).set_index("Threshold [T_a, T_s]"), width="stretch",
                 column_config={"Failure rate": st.column_config.ProgressColumn(
                     format="percent", min_value=0.0, max_value=1.0, width="small"),
                     "Failures": st.column_config.NumberColumn(width="small")})
    st.caption("A frame is Hazardous when |steering error| ≥ T_a or |speed error| ≥ T_s "
               "(the paper's Eq. 1).")

st.subheader("What made this run")
cfg = meta.get("config") or {}


def _model_line(cfg: dict) -> str:
    """e.g. "RCNet · resnet18 encoder · preset cpu · 8 epochs · cpu" from run.json's config."""
    drv = cfg.get("driving") if isinstance(cfg.get("driving"), dict) else {}
    parts = []
    if drv.get("encoder"):
        parts += ["RCNet", f"{drv['encoder']} encoder"]
    if cfg.get("preset"):
        parts.append(f"preset {cfg['preset']}")
    if drv.get("epochs"):
        parts.append(f"{drv['epochs']} epochs")
    if cfg.get("device"):
        parts.append(str(cfg["device"]))
    return " · ".join(parts) or str(cfg.get("model") or cfg.get("generator") or "?")


splits = meta.get("splits") or {}
facts = {
    "Data": meta.get("source", "?"),
    "Splits (drives)": " · ".join(f"Dataset {k}: {len(v)}" for k, v in sorted(splits.items())) or "?",
    "Model": _model_line(cfg),
    "Frame rate / horizon": f"{meta.get('fps', 4)} Hz · m = {meta.get('horizon', 8)} frames",
    "MC-dropout passes": meta.get("mc_passes", "?"),
    "Hazard heads": ", ".join(f"[{h['t_a']:g}°, {h['t_s']:g}]" for h in run.hazard_heads
                              if h.get("kind", "paper") == "paper")
                    + (f" + {sum(h.get('kind') == 'grid' for h in run.hazard_heads)} grid heads"
                       if any(h.get("kind") == "grid" for h in run.hazard_heads) else ""),
}
st.table(pd.DataFrame({"": list(facts), " ": [str(v) for v in facts.values()]}).set_index(""))
with st.expander("run.json config"):
    st.code(json.dumps(cfg, indent=2, default=str), language="json")
