"""Episodes: every failure episode to triage — drive, start, duration, worst errors, the
predictor's warning lead time or "missed", conditions, hotspot, likely cause — with the analyst's
tags and notes (saved in the run folder, exported as CSV and JSON). The picked episode is in the
URL (``ep``), so a link opens it."""
import streamlit as st

from drivefail_app import present, widgets, why
from drivefail_app.clips import clip_rows, episode_clip
from drivefail_core.export import html_report
from drivefail_core.triage import notes_json, read_notes, update_note

ctx = widgets.context()
ana, run, state = ctx.ana, ctx.run, widgets.view()
ww = why.of(ana)
read_only = widgets.shared()

st.title("Failure episodes")


def similar_frames(e) -> None:
    """"More like this": the failing frames nearest to the episode's worst frame."""
    worst = ww.worst_row(int(e["row"]), int(e["frames"]), ctx.threshold, state.budget)
    with st.expander("More like this: the most similar failing frames of other moments",
                     expanded=False):
        near = ww.similar(run, worst, ctx.threshold, state.budget)
        if near is None:
            st.info("This run has no embeddings yet: `drivefail embed RUN` stores the driving "
                    "model's per-frame encoder embeddings with it.")
            return
        st.caption(present.md(f"Cosine similarity of encoder embeddings to "
                              f"{e['drive_id']} at {ana.time_s[worst]:.2f} s (1 = the same)."))
        for col, p in zip(st.columns(6), near.itertuples()):
            imgs = widgets.video_frames(str(run.path), p.drive_id,
                                        ana.video_frames_of([p.row]) or (), run, ana)
            with col:
                if imgs is not None:
                    st.image(imgs[0], width="stretch")
                st.caption(present.md(f"{p.similarity:.3f} · {p.drive_id} at {p.t:.2f} s"))
                if st.button("Open", key=f"sim_{p.row}", width="stretch"):
                    widgets.open_frame(ana, int(p.row))


@st.fragment
def episodes() -> None:
    budget = widgets.budget_slider(state, "Alarms: the predictor's top % of frames")
    # every episode's few columns to filter and count; whole rows only for the ones shown
    table = ww.episode_list(ctx.threshold, budget)
    notes = read_notes(run.path)
    st.markdown(present.md(why.episode_sentence(table)))
    tags = sorted({t for n in notes.values() for t in n["tags"]})
    f = widgets.episode_filters(ctx.drives or ana.drive_ids, tags, why.EPISODE_FILTERS)
    shown_eps, rows = ww.listed_episodes(ctx.threshold, budget, notes, **f)
    shown = why.episode_display(rows, notes)
    st.caption(present.md(
        f"{len(shown_eps):,} of {len(table):,} episodes at {ctx.threshold.label}"
        + (f" (the first {why.EPISODE_ROWS:,} listed: filter for the others; the CSV has all)"
           if len(shown_eps) > why.EPISODE_ROWS else "")
        + ". Pick a row to tag it or open it in the explorer."))
    pick = widgets.table_pick(shown, key="ep_table", height=360)
    if pick is not None:
        state.episode = str(shown["episode"].iat[pick])
    chosen = ww.episode_rows(ctx.threshold, budget, why.find_episode(table, state.episode))
    if len(chosen):
        e = chosen.iloc[0]
        st.subheader(present.md(f"Episode {e['key']}"))
        lead = f"warned {e['lead_s']:.2f} s ahead" if e["warned"] else "missed by the predictor"
        st.markdown(present.md(
            f"{e['drive_id']}, {e['start_s']:.2f} s, {e['duration_s']:.2f} s long; worst errors "
            f"{e['worst_steer_err_deg']:.1f}° and {e['worst_speed_err_kmh']:.1f} km/h; {lead}. "
            + (f"Conditions: {e['conditions']}. " if e["conditions"] else "")
            + (f"Likely cause: {e['cause']}." if e["cause"] else "")))
        c1, c2 = st.columns(2)
        with c1:
            if st.button("Open in the explorer", icon=":material/movie:", key="ep_open"):
                widgets.open_frame(ana, int(e["row"]))
        with c2:
            rows = clip_rows(ana, int(e["row"]), int(e["frames"]))
            widgets.made_download(
                "Export as an MP4 clip (H.264)",
                lambda: episode_clip(run, ana, rows, ana.hazard_score(*ctx.threshold)),
                f"episode-{present.safe_filename(e['key'])}.mp4", "video/mp4",
                key=f"clip_{widgets.data_key(e['key'])}")
        similar_frames(e)
        edit = widgets.note_editor(e["key"], notes.get(e["key"]), tags, read_only=read_only)
        if read_only:
            st.caption("This is a shared, read-only deployment: notes cannot be changed here.")
        elif edit is not None:
            add, remove, text = edit
            update_note(run.path, e["key"], drive_id=e["drive_id"], frame=int(e["frame"]),
                        threshold=ctx.threshold, add_tags=add, remove_tags=remove, note=text)
            st.toast("Saved.")
            st.rerun()
    elif state.episode:
        st.caption(present.md(f"No episode {state.episode} at these thresholds."))
    name = present.safe_filename(run.run_id)
    c1, c2, c3 = st.columns(3)
    c1.download_button("Episodes (CSV)",
                       lambda: why.table_csv(ww.episodes(ctx.threshold, budget), run.run_id,
                                             ctx.threshold, budget),
                       file_name=f"episodes-{name}.csv", mime="text/csv", key="ep_csv")
    c2.download_button("Notes (CSV)", lambda: why.notes_csv(notes),
                       file_name=f"notes-{name}.csv", mime="text/csv", key="notes_csv")
    c3.download_button("Notes (JSON)", lambda: notes_json(notes), file_name=f"notes-{name}.json",
                       mime="application/json", key="notes_json")
    widgets.made_download("Make the HTML report (hotspots, causes, episodes, curves)",
                          lambda: html_report(run, ctx.threshold, budget).encode("utf-8"),
                          f"report-{name}.html", "text/html", key="report_html")
    widgets.sync_url()


episodes()
