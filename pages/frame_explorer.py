"""Frame explorer: what the model saw and what happened next (the paper's Fig. 4 and Fig. 6)."""
import numpy as np
import plotly.graph_objects as go
import streamlit as st
from plotly.subplots import make_subplots

from drivefail_core.analysis import FPS
from drivefail_core.errors import DrivefailError
from drivefail_core.overlays import draw_overlay, placeholder_frame
from pages import _ui

ctx = _ui.context()
ana, run = ctx.ana, ctx.run
frames = ana.frames
has_video = "video" in frames.columns and "video_frame" in frames.columns
BEFORE = (-3, -2, -1, 0)      # the k = 4 frames the model saw (t−0.75 s … t)
AFTER = (FPS, 2 * FPS)        # and what happened 1 s and 2 s later
WINDOW_S = 300.0              # plots of long drives show ±5 min around the cursor

st.title("Frame explorer")
drives = ctx.drives or ana.drive_ids
if st.session_state.get("fx_drive") not in drives:
    st.session_state["fx_drive"] = drives[0]


@st.cache_data(max_entries=64, show_spinner=False)
def video_frames(run_key: str, drive_id: str, video_rows: tuple, _run) -> np.ndarray | None:
    """Decoded RGB frames of one drive (None when the drive has no video)."""
    try:
        return _run.read_frames(drive_id, list(video_rows))
    except DrivefailError:
        return None


def strip_images(drive_id: str, rows: np.ndarray, i: int):
    """(image, caption) for the frames around row index ``i`` of ``rows`` (one drive)."""
    offsets = [o for o in BEFORE + AFTER if 0 <= i + o < len(rows)]
    sel = rows[[i + o for o in offsets]]
    imgs = None
    if has_video:
        vf = frames["video_frame"].to_numpy()[sel]
        if np.isfinite(vf.astype(float)).all():
            imgs = video_frames(str(run.path), drive_id, tuple(int(v) for v in vf), run)
    score = ana.hazard_score(ctx.t_a, ctx.t_s)
    out = []
    for k, (o, r) in enumerate(zip(offsets, sel)):
        base = imgs[k] if imgs is not None else placeholder_frame(480, 270)
        label = "t" if o == 0 else (f"t - {-o / FPS:.2f} s" if o < 0 else f"t + {o / FPS:g} s")
        img = draw_overlay(base, steer_deg=float(frames["steer_deg"].iat[r]),
                           steer_pred_deg=float(frames["steer_pred_deg"].iat[r]),
                           speed_kmh=float(frames["speed_kmh"].iat[r]),
                           speed_pred_kmh=float(frames["speed_pred_kmh"].iat[r]),
                           p_hazard=None if score is None else float(score[r]),
                           highlight=o == 0)
        out.append((img, label))
    return out


def series_figure(rows: np.ndarray, t_now: float) -> go.Figure:
    t = ana.t_s[rows]
    if t[-1] - t[0] > 2 * WINDOW_S:
        keep = np.abs(t - t_now) <= WINDOW_S
        rows, t = rows[keep], t[keep]
    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.04,
                        row_heights=[0.4, 0.4, 0.2],
                        subplot_titles=("Steering-wheel angle (°)", "Speed (km/h)",
                                        "Hazard: P(hazardous) and actual failures"))
    human, model = "rgb(40,110,230)", "rgb(30,170,60)"
    for row, (true, pred) in enumerate((("steer_deg", "steer_pred_deg"),
                                        ("speed_kmh", "speed_pred_kmh")), start=1):
        fig.add_trace(go.Scatter(x=t, y=frames[true].to_numpy()[rows], name="Human",
                                 line=dict(color=human, width=2.6), legendgroup="h",
                                 showlegend=row == 1), row=row, col=1)
        fig.add_trace(go.Scatter(x=t, y=frames[pred].to_numpy()[rows], name="Network",
                                 line=dict(color=model, width=1.6), legendgroup="m",
                                 showlegend=row == 1), row=row, col=1)
    g = ana.flags(ctx.t_a, ctx.t_s)[rows]
    fig.add_trace(go.Scatter(x=t, y=g.astype(float), name="Failure (g_t)", fill="tozeroy",
                             mode="none", fillcolor="rgba(220,35,35,0.35)", line_shape="hv"),
                  row=3, col=1)
    score = ana.hazard_score(ctx.t_a, ctx.t_s)
    if score is not None:
        fig.add_trace(go.Scatter(x=t, y=score[rows], name="P(hazardous)",
                                 line=dict(color="rgb(230,140,20)", width=1.4)), row=3, col=1)
    if g.any():  # hazard shading in the signal rows: one bar per hazardous frame, one trace
        for r, (true, pred) in enumerate((("steer_deg", "steer_pred_deg"),
                                          ("speed_kmh", "speed_pred_kmh")), start=1):
            y = np.r_[frames[true].to_numpy()[rows], frames[pred].to_numpy()[rows]]
            lo, hi = float(y.min()), float(y.max())
            fig.add_trace(go.Bar(x=t[g], y=np.full(int(g.sum()), hi - lo), base=lo,
                                 width=1.0 / FPS, marker=dict(color="rgba(220,35,35,0.15)",
                                                              line_width=0),
                                 hoverinfo="skip", showlegend=False), row=r, col=1)
    fig.add_vline(x=t_now, line=dict(color="black", width=1.5, dash="dot"))
    fig.update_yaxes(range=[-0.05, 1.05], row=3, col=1)
    fig.update_xaxes(title_text="time in drive (s)", row=3, col=1)
    fig.update_layout(height=560, margin=dict(l=10, r=10, t=40, b=10), bargap=0,
                      legend=dict(orientation="h", y=1.1, x=1, xanchor="right"),
                      hovermode="x unified")
    return fig


def step(delta_rows: int):
    rows = ana.drive_rows(st.session_state["fx_drive"])
    t = ana.t_s[rows]
    i = int(np.clip(np.searchsorted(t, st.session_state["fx_t"] or 0.0) + delta_rows, 0, len(t) - 1))
    st.session_state["fx_t"] = float(t[i])


if st.session_state.pop("_play_end", False):  # the drive ended while playing: stop
    st.session_state["fx_play"] = False
playing = st.toggle("Play (real time)", key="fx_play",
                    help="Steps through the drive at 4 frames per second of drive per second")


@st.fragment(run_every=0.5 if playing else None)
def explorer():
    if playing:
        rows_now = ana.drive_rows(st.session_state["fx_drive"])
        if (st.session_state.get("fx_t") or 0.0) >= ana.t_s[rows_now[-1]]:
            st.session_state["_play_end"] = True
            st.rerun()  # a full rerun turns the toggle (and the timer) off
        step(2)  # 0.5 s of drive per 0.5 s tick: real time
    c1, c2 = st.columns([1, 3])
    with c1:
        _ui.bound(st.selectbox, "Drive", "fx_drive", options=drives,
                  on_change=lambda: st.session_state.update(fx_t=None))
    drive_id = st.session_state["fx_drive"]
    rows = ana.drive_rows(drive_id)
    t = ana.t_s[rows]
    if st.session_state.get("fx_t") is None:  # default: the drive's most hazardous moment
        score = ana.hazard_score(ctx.t_a, ctx.t_s)
        key = score[rows] if score is not None else ana.steer_err_deg[rows]
        st.session_state["fx_t"] = float(t[int(np.nanargmax(key))])
    i = int(np.clip(np.searchsorted(t, st.session_state["fx_t"] - 1e-9), 0, len(t) - 1))
    st.session_state["fx_t"] = float(t[i])
    with c2:
        _ui.bound(st.slider, "Time in drive (s)", "fx_t", min_value=float(t[0]),
                  max_value=float(t[-1]), step=1.0 / FPS, format="%.2f s")
    b = st.columns([1, 1, 1, 1, 6])
    b[0].button("−1 s", icon=":material/fast_rewind:", on_click=step, args=(-FPS,), width="stretch")
    b[1].button("−¼ s", icon=":material/chevron_left:", on_click=step, args=(-1,), width="stretch")
    b[2].button("+¼ s", icon=":material/chevron_right:", on_click=step, args=(1,), width="stretch")
    b[3].button("+1 s", icon=":material/fast_forward:", on_click=step, args=(FPS,), width="stretch")
    r = rows[i]
    g = bool(ana.flags(ctx.t_a, ctx.t_s)[r])
    score = ana.hazard_score(ctx.t_a, ctx.t_s)
    b[4].markdown(
        f"**{drive_id}** at **{t[i]:.2f} s** — actual: "
        + (":red[**Hazardous**]" if g else ":green[**Safe**]")
        + f" (errors {ana.steer_err_deg[r]:.1f}°, {ana.speed_err_kmh[r]:.1f} km/h at "
          f"{ctx.threshold_label})"
        + ("" if score is None else f" · predictor P(hazardous) = **{score[r]:.2f}**"))
    images = strip_images(drive_id, rows, i)
    st.markdown("**What the model saw** (t − 0.75 s … t) **and what came next** (t + 1 s, t + 2 s)"
                + ("" if has_video else " — this run has no video, gauges only"))
    cols = st.columns(3) + st.columns(3)  # two rows of three: big enough to read the gauges
    for col, (img, label) in zip(cols, images):
        col.image(img, width="stretch", output_format="JPEG", caption=("**t (now)**" if label == "t" else label)
                  .replace("t - ", "t − "))
    st.plotly_chart(series_figure(rows, float(t[i])), width="stretch",
                    config={"displaylogo": False})
    _ui.sync_url()


explorer()

st.subheader("Gallery: Safe / Hazardous × confidence (the paper's Fig. 6)")
st.caption("Rows: the predictor's verdict (Hazardous when P ≥ 0.5). Columns: how confident it is. "
           "Blue: human; green: network. The verdict looks 2 s ahead; steering and speed are now.")
gal = ana.gallery(ctx.t_a, ctx.t_s, ctx.mask)
if gal.empty:
    st.info("This run has no hazard head, so there is no gallery.")
for verdict in ("Safe", "Hazardous"):
    picks = gal[gal["verdict"] == verdict]
    if picks.empty:
        continue
    cols = st.columns(3)
    for col, (_, p) in zip(cols, picks.iterrows()):
        r = int(p["row"])
        drive_id = str(p["drive_id"])
        img = None
        if has_video:
            got = video_frames(str(run.path), drive_id, (int(frames["video_frame"].iat[r]),), run)
            img = None if got is None else got[0]
        img = draw_overlay(img if img is not None else placeholder_frame(480, 270),
                           steer_deg=float(frames["steer_deg"].iat[r]),
                           steer_pred_deg=float(frames["steer_pred_deg"].iat[r]),
                           speed_kmh=float(frames["speed_kmh"].iat[r]),
                           speed_pred_kmh=float(frames["speed_pred_kmh"].iat[r]),
                           p_hazard=float(p["p_hazard"]))
        with col:
            st.image(img, width="stretch", output_format="JPEG")
            st.caption(f"**{verdict}, {p['confidence']} confidence** · {drive_id} at {p['t']:.2f} s · "
                       f"P = {p['p_hazard']:.2f} · actually "
                       + ("failed" if p["failed"] else "safe"))
            st.button("Open", key=f"open_{verdict}_{p['confidence']}",
                      on_click=lambda d=drive_id, tt=float(p["t"]): st.session_state.update(
                          fx_drive=d, fx_t=tt))
