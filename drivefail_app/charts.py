"""The app's plotly figures: the reduction curves (the paper's Fig. 5) and a drive's signals (Fig. 4)
with its errors against the thresholds."""
from __future__ import annotations

import copy
import functools

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from drivefail_core.constants import FRAME_S

from .present import (BAND_ALPHA, BAND_METHODS, CURVE_STYLE, SHOWN_METHODS, HAZARD_RGB, HUMAN_RGB, MC_RGB, METHOD_LABELS, MODEL_PLOT_RGB,
                      SPEED_ERR_RGB, STEER_ERR_RGB, css)

WINDOW_S = 300.0     # plots of long drives show ±5 min around the cursor
SIGNAL_ROWS = (("steer_deg", "steer_pred_deg"), ("speed_kmh", "speed_pred_kmh"))
RATIO_AXIS_MAX = 3.0  # the error/threshold axis is cut here (the hover gives the exact value)


def curves_figure(curves, at: dict, budget: float, bands=None, *, onsets=None,
                  at_onsets: dict | None = None, onset_bands=None) -> go.Figure:
    """Share removed against manual driving, one line per method (legend order of
    ``CURVE_STYLE``), the operating point marked; ``bands`` (``analysis.curve_bands``) adds 95 %
    bands under the lines of ``BAND_METHODS`` (every method's intervals are in the page's
    tables). With ``onsets`` (``RunAnalysis.onset_curves``) a second panel on the right shows
    the share of fresh onsets removed; both panels share one legend, whose click hides a
    method, its band and its point in both; the methods outside ``SHOWN_METHODS`` start hidden
    (a legend click draws them). The traces are plain dicts validated once, in one
    Figure: one chart with a few dozen traces keeps a slider move fast in the browser."""
    panels = [("x", "y", curves, at, bands)]
    if onsets is not None:
        panels.append(("x2", "y2", onsets, at_onsets or {}, onset_bands))
    traces = []
    for k, (xa, ya, cur, point, band_rows) in enumerate(panels):
        by_method = ({} if band_rows is None or not len(band_rows)
                     else dict(tuple(band_rows.groupby("method"))))
        for m, style in CURVE_STYLE.items():
            if m not in cur:
                continue
            band = by_method.get(m) if m in BAND_METHODS else None
            if band is not None:
                b = band.dropna()
                x = b["budget"].to_numpy()
                traces.append(dict(
                    type="scatter", xaxis=xa, yaxis=ya, x=np.r_[x, x[::-1]] * 100,
                    y=np.r_[b["hi"].to_numpy(), b["lo"].to_numpy()[::-1]] * 100, fill="toself",
                    mode="lines", line=dict(width=0), name=f"{METHOD_LABELS[m]}: 95 % band",
                    fillcolor=style["color"].replace("rgb(", "rgba(").replace(")", f",{BAND_ALPHA})"),
                    legendgroup=m, showlegend=False, hoverinfo="skip"))
            traces.append(dict(type="scatter", xaxis=xa, yaxis=ya, x=cur["budget"].to_numpy() * 100,
                               y=cur[m].to_numpy() * 100, name=METHOD_LABELS[m], line=style,
                               legendgroup=m, showlegend=k == 0,
                               visible=True if m in SHOWN_METHODS else "legendonly",
                               hovertemplate="%{x:.0f} % manual → %{y:.1f} % removed"))
        # the operating point of every method: one trace (tens of traces slow the browser down)
        marked = [m for m in CURVE_STYLE if m in cur and m in SHOWN_METHODS
                  and point.get(m) == point.get(m)]
        traces.append(dict(type="scatter", xaxis=xa, yaxis=ya, x=[budget * 100] * len(marked),
                           y=[point[m] * 100 for m in marked], mode="markers", showlegend=False,
                           hoverinfo="skip", name="operating point",
                           marker=dict(color=[CURVE_STYLE[m]["color"] for m in marked], size=10,
                                       line=dict(color="white", width=1.5))))
    two = len(panels) == 2
    layout = dict(
        height=560, margin=dict(l=10, r=10, t=40, b=10),
        legend=dict(orientation="h", y=-0.18), hovermode="x unified",
        xaxis=dict(title=dict(text="manual driving (% of frames)"), range=[0, 100],
                   domain=[0, 0.48] if two else [0, 1]),
        yaxis=dict(title=dict(text="removed (%)"), range=[0, 101]),
        shapes=[dict(type="line", x0=budget * 100, x1=budget * 100, y0=0, y1=1,
                     xref=xa, yref=f"{ya} domain", line=dict(color="black", width=1, dash="dot"))
                for xa, ya, *_ in panels],
        annotations=[dict(x=0.24 if two else 0.5, y=1.0, xref="paper", yref="paper",
                          text="<b>All failing frames removed</b>", showarrow=False,
                          yanchor="bottom")])
    if two:
        layout["xaxis2"] = dict(title=dict(text="manual driving (% of frames)"), range=[0, 100],
                                domain=[0.52, 1])
        layout["yaxis2"] = dict(range=[0, 101], anchor="x2")
        layout["annotations"].append(dict(
            x=0.76, y=1.0, xref="paper", yref="paper", showarrow=False, yanchor="bottom",
            text="<b>Fresh onsets removed</b> (first failing frame after 2 s without one)"))
    return go.Figure(data=traces, layout=layout)


SERIES_TITLES = ("Steering-wheel angle (°)", "Speed (km/h)",
                 "Error ÷ threshold: the frame fails at ≥ 1",
                 "Prediction P(hazardous) and actual failures")


@functools.cache
def _series_axes() -> dict:
    """The four stacked panels' axes and titles (``make_subplots``, a quarter of a second of
    plotly's Python: made once, then copied into each figure's layout dict)."""
    layout = make_subplots(rows=4, cols=1, shared_xaxes=True, vertical_spacing=0.045,
                           row_heights=[0.3, 0.3, 0.22, 0.18],
                           subplot_titles=SERIES_TITLES).layout.to_plotly_json()
    layout.pop("template", None)
    return layout


def series_figure(ana, rows: np.ndarray, time_now: float, t_a: float, t_s: float) -> go.Figure:
    """Human vs network steering and speed over one drive (``rows``), the failures at
    [t_a, t_s] shaded, each error divided by its threshold (a frame fails where either reaches
    the line at 1: a 7° error is visible even on a ±500° steering axis), P(hazardous) and the
    actual failures below, and a cursor at ``time_now``. Like :func:`curves_figure`, plain
    dicts validated once in one Figure (a T_a move redraws it: plotly's ``add_*`` calls took
    half a second)."""
    t = ana.time_s[rows]
    if t[-1] - t[0] > 2 * WINDOW_S:
        keep = np.abs(t - time_now) <= WINDOW_S
        rows, t = rows[keep], t[keep]
    frames = ana.frames

    def axes(row: int) -> dict:
        return dict(xaxis=f"x{row}" if row > 1 else "x", yaxis=f"y{row}" if row > 1 else "y")

    traces = []
    for row, (true, pred) in enumerate(SIGNAL_ROWS, start=1):
        traces.append(dict(type="scatter", x=t, y=frames[true].to_numpy()[rows], name="Human",
                           line=dict(color=css(HUMAN_RGB), width=2.6), legendgroup="h",
                           showlegend=row == 1, **axes(row)))
        traces.append(dict(type="scatter", x=t, y=frames[pred].to_numpy()[rows], name="Network",
                           line=dict(color=css(MODEL_PLOT_RGB), width=1.6), legendgroup="m",
                           showlegend=row == 1, **axes(row)))
    steer_ratio, speed_ratio = ana.error_ratios(rows, t_a, t_s)
    for ratio, name, rgb, unit, th in (
            (steer_ratio, f"|A − Â| / T_a (T_a = {t_a:g}°)", STEER_ERR_RGB, "°", t_a),
            (speed_ratio, f"|S − Ŝ| / T_s (T_s = {t_s:g} km/h)", SPEED_ERR_RGB, " km/h", t_s)):
        traces.append(dict(type="scatter", x=t, y=ratio, name=name,
                           line=dict(color=css(rgb), width=1.6), customdata=ratio * th,
                           hovertemplate=f"%{{y:.2f}} × threshold (%{{customdata:.1f}}{unit})",
                           **axes(3)))
    top = float(max(steer_ratio.max(initial=0.0), speed_ratio.max(initial=0.0)))
    g = ana.flags(t_a, t_s)[rows]
    traces.append(dict(type="scatter", x=t, y=g.astype(float), name="Actual failure (g_t)",
                       fill="tozeroy", mode="none", fillcolor=css(HAZARD_RGB, 0.35),
                       line_shape="hv", **axes(4)))
    score = ana.hazard_score(t_a, t_s)
    if score is not None:
        traces.append(dict(type="scatter", x=t, y=score[rows],
                           name="Predicted P(hazardous), 2 s ahead",
                           line=dict(color=css(MC_RGB), width=1.4), **axes(4)))
    if g.any():  # hazard shading in the signal rows: one bar per hazardous frame, one trace
        for r, (true, pred) in enumerate(SIGNAL_ROWS, start=1):
            y = np.r_[frames[true].to_numpy()[rows], frames[pred].to_numpy()[rows]]
            lo, hi = float(y.min()), float(y.max())
            traces.append(dict(type="bar", x=t[g], y=np.full(int(g.sum()), hi - lo), base=lo,
                               width=FRAME_S, marker=dict(color=css(HAZARD_RGB, 0.15),
                                                          line_width=0),
                               hoverinfo="skip", showlegend=False, **axes(r)))
    layout = copy.deepcopy(_series_axes())
    layout["yaxis3"]["range"] = [0, max(1.5, min(RATIO_AXIS_MAX, top * 1.05))]
    layout["yaxis4"]["range"] = [-0.05, 1.05]
    layout["xaxis4"]["title"] = dict(text="time in drive (s)")
    threshold = dict(color=css(HAZARD_RGB), width=1.5, dash="dash")
    cursor = dict(color="black", width=1.5, dash="dot")
    layout["shapes"] = [dict(type="line", xref="x3 domain", x0=0, x1=1, yref="y3", y0=1.0,
                             y1=1.0, line=threshold)]
    layout["shapes"] += [dict(type="line", xref=a["xaxis"], x0=time_now, x1=time_now,
                              yref=f"{a['yaxis']} domain", y0=0, y1=1, line=cursor)
                         for a in map(axes, range(1, 5))]
    layout["annotations"].append(dict(text="threshold", showarrow=False, xref="x3 domain", x=0,
                                      xanchor="left", yref="y3", y=1.0, yanchor="bottom"))
    layout.update(height=720, margin=dict(l=10, r=10, t=40, b=10), bargap=0,
                  legend=dict(orientation="h", y=1.08, x=1, xanchor="right"),
                  hovermode="x unified")
    return go.Figure(data=traces, layout=layout)
