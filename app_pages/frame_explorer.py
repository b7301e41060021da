"""Frame explorer: what the model saw and what happened next (the paper's Fig. 4 and Fig. 6)."""
import streamlit as st

from drivefail_app import present, widgets, why
from drivefail_app.charts import series_figure
from drivefail_app.overlays import frame_with_gauges
from drivefail_core.errors import BadDataError

ctx = widgets.context()
ana, run, state = ctx.ana, ctx.run, widgets.view()
FRAME_ANCHOR = "frame-view"

st.title("Frame explorer")
drives = ctx.drives or ana.drive_ids
if state.drive not in drives:
    state.drive = drives[0]


VIDEO_ERRORS: set[str] = set()  # drives whose video could not be decoded, said once per rerun


def images(drive_id: str, rows) -> list | None:
    """Decoded camera frames of ``rows`` of one drive (None without video, or a damaged one)."""
    video_rows = ana.video_frames_of(rows)
    if video_rows is None:
        return None
    try:
        return widgets.video_frames(str(run.path), drive_id, video_rows, run, ana)
    except BadDataError as e:
        if drive_id not in VIDEO_ERRORS:
            VIDEO_ERRORS.add(drive_id)
            st.error(present.md(str(e)), icon=":material/broken_image:")
        return None


def strip_images(drive_id: str, rows, i: int):
    """(image, caption) for the frames around index ``i`` of ``rows`` (one drive)."""
    strip = ana.strip(rows, i)
    imgs = images(drive_id, [r for _, r in strip])
    score = ana.hazard_score(*ctx.threshold)
    return [(frame_with_gauges(None if imgs is None else imgs[k], ana.signals_at(r),
                               p_hazard=None if score is None else float(score[r]),
                               highlight=o == 0), present.strip_caption(o))
            for k, (o, r) in enumerate(strip)]


def open_pick(drive_id: str, time_s: float) -> None:
    widgets.set_frame(drive_id, time_s)
    widgets.scroll_here(FRAME_ANCHOR)  # the frame view is above the gallery: bring it in view


def gallery() -> None:
    """Fig. 6 under the frame view, in the same fragment: "Open" shows its frame right above."""
    st.markdown("**Gallery: predicted Safe / Hazardous × confidence** (the paper's Fig. 6)")
    st.caption("The predictor's verdict looks 2 s ahead (Hazardous when P ≥ 0.5), so each is "
               "judged against the failures in its own 2 s window. Blue: human; green: network; "
               "the gauges show the frame itself.")
    gal = ana.gallery(*ctx.threshold, ctx.mask)
    if gal.empty:
        st.info("This run has no hazard head, so there is no gallery.")
        return
    for col, (_, p) in zip(st.columns(6), gal.iterrows()):
        r, drive_id = int(p["row"]), str(p["drive_id"])
        imgs = images(drive_id, [r])
        with col:
            st.image(frame_with_gauges(None if imgs is None else imgs[0], ana.signals_at(r),
                                       p_hazard=float(p["p_hazard"])),
                     width="stretch", output_format="JPEG")
            st.caption(present.gallery_caption(p))
            st.button("Open", key=f"open_{p['verdict']}_{p['confidence']}", on_click=open_pick,
                      args=(drive_id, float(p["t"])), width="stretch")


playing = widgets.play_toggle()


@st.fragment(run_every=0.5 if playing else None)
def explorer():
    if playing:
        if (state.time_s or 0.0) >= ana.time_s[ana.drive_rows(state.drive)[-1]]:
            widgets.stop_playing()
        state.time_s = ana.step_time(state.drive, state.time_s, 2)  # 0.5 s per 0.5 s tick
    st.subheader("Frame", anchor=FRAME_ANCHOR)
    widgets.scroll_to(FRAME_ANCHOR)
    c1, c2 = st.columns([1, 3])
    with c1:
        drive_id = widgets.drive_picker(state, drives)
    rows = ana.drive_rows(drive_id)
    if state.time_s is None:  # default: the drive's most hazardous moment
        state.time_s = ana.hottest_time(drive_id, *ctx.threshold)
    i = ana.time_index(rows, state.time_s)
    r = rows[i]
    state.time_s = float(ana.time_s[r])
    with c2:
        widgets.time_slider(state, ana.time_s[rows[0]], ana.time_s[rows[-1]])
        failing, alarms = why.of(ana).bands(ctx.threshold, state.budget, rows)
        st.image(why.band_image(failing, alarms, cursor=i), width="stretch",
                 caption=why.band_caption(state.budget))
    b = st.columns([1, 1, 1, 1, 6])
    widgets.step_buttons(b[:4], ana)
    score = ana.hazard_score(*ctx.threshold)
    b[4].markdown(present.frame_line(
        drive_id, state.time_s, ana.outcome(r, *ctx.threshold), ana.steer_err_deg[r],
        ana.speed_err_kmh[r], ctx.threshold, None if score is None else score[r]))
    cause = why.cause_text(why.of(ana).likely_cause(ctx.threshold, state.budget, r))
    if cause:
        st.caption(present.md(cause))
    st.markdown("**What the model saw** (t − 0.75 s … t) **and what came next** (t + 1 s, t + 2 s)"
                + ("" if ana.has_video else " — this run has no video, gauges only"))
    cols = st.columns(3) + st.columns(3)  # two rows of three: big enough to read the gauges
    for col, (img, caption) in zip(cols, strip_images(drive_id, rows, i)):
        col.image(img, width="stretch", output_format="JPEG", caption=caption)
    gallery()
    st.plotly_chart(series_figure(ana, rows, state.time_s, *ctx.threshold), width="stretch",
                    config={"displaylogo": False})
    widgets.sync_url()


explorer()
