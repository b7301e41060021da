"""The app's plotly figures: the reduction curves (the paper's Fig. 5) and a drive's signals (Fig. 4)
with its errors against the thresholds."""
from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from drivefail_core.constants import FRAME_S

from .present import (BAND_ALPHA, CURVE_STYLE, HAZARD_RGB, HUMAN_RGB, MC_RGB, METHOD_LABELS, MODEL_PLOT_RGB,
                      SPEED_ERR_RGB, STEER_ERR_RGB, css)

WINDOW_S = 300.0     # plots of long drives show ±5 min around the cursor
SIGNAL_ROWS = (("steer_deg", "steer_pred_deg"), ("speed_kmh", "speed_pred_kmh"))
RATIO_AXIS_MAX = 3.0  # the error/threshold axis is cut here (the hover gives the exact value)


def curves_figure(curves, at: dict, budget: float, bands=None, *,
                  y_title: str = "failures removed (%)") -> go.Figure:
    """Share removed against manual driving, one line per method (legend order of
    ``CURVE_STYLE``), the operating point marked; ``bands`` (``analysis.curve_bands``) adds each
    method's 95 % band under its line, in its legend group (a click on the legend hides both)."""
    fig = go.Figure()
    by_method = {} if bands is None or not len(bands) else dict(tuple(bands.groupby("method")))
    for m, style in CURVE_STYLE.items():
        if m not in curves:
            continue
        band = by_method.get(m)
        if band is not None and m not in ("regular_interval", "random"):  # those are exact
            b = band.dropna()
            x = np.r_[b["budget"].to_numpy(), b["budget"].to_numpy()[::-1]] * 100
            y = np.r_[b["hi"].to_numpy(), b["lo"].to_numpy()[::-1]] * 100
            fig.add_trace(go.Scatter(x=x, y=y, fill="toself", mode="lines", line=dict(width=0),
                                     fillcolor=style["color"].replace("rgb(", "rgba(").replace(
                                         ")", f",{BAND_ALPHA})"),
                                     name=f"{METHOD_LABELS[m]}: 95 % band", legendgroup=m,
                                     showlegend=False, hoverinfo="skip"))
        fig.add_trace(go.Scatter(x=curves["budget"] * 100, y=curves[m] * 100,
                                 name=METHOD_LABELS[m], line=style, legendgroup=m,
                                 hovertemplate="%{x:.0f} % manual → %{y:.1f} % removed"))
        if at.get(m) == at.get(m):
            fig.add_trace(go.Scatter(x=[budget * 100], y=[at[m] * 100], mode="markers",
                                     marker=dict(color=style["color"], size=10,
                                                 line=dict(color="white", width=1.5)),
                                     legendgroup=m, showlegend=False, hoverinfo="skip"))
    fig.add_vline(x=budget * 100, line=dict(color="black", width=1, dash="dot"),
                  annotation_text=f"{budget:.0%}", annotation_position="top")
    fig.update_layout(height=520, margin=dict(l=10, r=10, t=30, b=10),
                      xaxis=dict(title="manual driving (% of frames)", range=[0, 100]),
                      yaxis=dict(title=y_title, range=[0, 101]),
                      legend=dict(orientation="h", y=-0.2), hovermode="x unified")
    return fig


def series_figure(ana, rows: np.ndarray, time_now: float, t_a: float, t_s: float) -> go.Figure:
    """Human vs network steering and speed over one drive (``rows``), the failures at
    [t_a, t_s] shaded, each error divided by its threshold (a frame fails where either reaches
    the line at 1: a 7° error is visible even on a ±500° steering axis), P(hazardous) and the
    actual failures below, and a cursor at ``time_now``."""
    t = ana.time_s[rows]
    if t[-1] - t[0] > 2 * WINDOW_S:
        keep = np.abs(t - time_now) <= WINDOW_S
        rows, t = rows[keep], t[keep]
    fig = make_subplots(rows=4, cols=1, shared_xaxes=True, vertical_spacing=0.045,
                        row_heights=[0.3, 0.3, 0.22, 0.18],
                        subplot_titles=("Steering-wheel angle (°)", "Speed (km/h)",
                                        "Error ÷ threshold: the frame fails at ≥ 1",
                                        "Prediction P(hazardous) and actual failures"))
    frames = ana.frames
    for row, (true, pred) in enumerate(SIGNAL_ROWS, start=1):
        fig.add_trace(go.Scatter(x=t, y=frames[true].to_numpy()[rows], name="Human",
                                 line=dict(color=css(HUMAN_RGB), width=2.6), legendgroup="h",
                                 showlegend=row == 1), row=row, col=1)
        fig.add_trace(go.Scatter(x=t, y=frames[pred].to_numpy()[rows], name="Network",
                                 line=dict(color=css(MODEL_PLOT_RGB), width=1.6), legendgroup="m",
                                 showlegend=row == 1), row=row, col=1)
    steer_ratio, speed_ratio = ana.error_ratios(rows, t_a, t_s)
    for ratio, name, rgb, unit, th in (
            (steer_ratio, f"|A − Â| / T_a (T_a = {t_a:g}°)", STEER_ERR_RGB, "°", t_a),
            (speed_ratio, f"|S − Ŝ| / T_s (T_s = {t_s:g} km/h)", SPEED_ERR_RGB, " km/h", t_s)):
        fig.add_trace(go.Scatter(x=t, y=ratio, name=name, line=dict(color=css(rgb), width=1.6),
                                 customdata=ratio * th,
                                 hovertemplate=f"%{{y:.2f}} × threshold (%{{customdata:.1f}}{unit})"),
                      row=3, col=1)
    fig.add_hline(y=1.0, line=dict(color=css(HAZARD_RGB), width=1.5, dash="dash"), row=3, col=1,
                  annotation_text="threshold", annotation_position="top left")
    top = float(max(steer_ratio.max(initial=0.0), speed_ratio.max(initial=0.0)))
    fig.update_yaxes(range=[0, max(1.5, min(RATIO_AXIS_MAX, top * 1.05))], row=3, col=1)
    g = ana.flags(t_a, t_s)[rows]
    fig.add_trace(go.Scatter(x=t, y=g.astype(float), name="Actual failure (g_t)", fill="tozeroy",
                             mode="none", fillcolor=css(HAZARD_RGB, 0.35), line_shape="hv"),
                  row=4, col=1)
    score = ana.hazard_score(t_a, t_s)
    if score is not None:
        fig.add_trace(go.Scatter(x=t, y=score[rows], name="Predicted P(hazardous), 2 s ahead",
                                 line=dict(color=css(MC_RGB), width=1.4)), row=4, col=1)
    if g.any():  # hazard shading in the signal rows: one bar per hazardous frame, one trace
        for r, (true, pred) in enumerate(SIGNAL_ROWS, start=1):
            y = np.r_[frames[true].to_numpy()[rows], frames[pred].to_numpy()[rows]]
            lo, hi = float(y.min()), float(y.max())
            fig.add_trace(go.Bar(x=t[g], y=np.full(int(g.sum()), hi - lo), base=lo,
                                 width=FRAME_S, marker=dict(color=css(HAZARD_RGB, 0.15),
                                                            line_width=0),
                                 hoverinfo="skip", showlegend=False), row=r, col=1)
    fig.add_vline(x=time_now, line=dict(color="black", width=1.5, dash="dot"))
    fig.update_yaxes(range=[-0.05, 1.05], row=4, col=1)
    fig.update_xaxes(title_text="time in drive (s)", row=4, col=1)
    fig.update_layout(height=720, margin=dict(l=10, r=10, t=40, b=10), bargap=0,
                      legend=dict(orientation="h", y=1.08, x=1, xanchor="right"),
                      hovermode="x unified")
    return fig
