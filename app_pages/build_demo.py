"""First run / Build the demo: what the app is, building the demo run, and the way to one's own.

The build runs in a child process (drivefail_core.jobs), shared by every session of this server,
so it never freezes the app; this page only polls its progress. A shared deployment is read-only:
no build, only the words.
"""
import streamlit as st

from drivefail_app import present, widgets
from drivefail_core.jobs import last_build

root = widgets.data_root()
first_run = not widgets.has_context()
read_only = widgets.shared()

if first_run:
    st.title("drivefail: where and when a driving model fails")
    st.markdown(present.APP_ABOUT)
    st.info(f"There is no evaluated run under **{present.md(root)}/runs** yet."
            + (" This is a shared, read-only deployment: its operator adds runs." if read_only
               else ""))
    st.header("Build the demo")
else:
    st.title("Build the demo")
st.markdown(present.BUILD_ABOUT + " " + present.build_time_text(last_build(root)))
build = None if read_only else widgets.demo_build(str(root))
running = build is not None and build.snapshot()["running"]


@st.fragment(run_every=1.0 if running else None)  # poll only while a build runs
def progress_view():
    snap = build.snapshot()
    if running and not snap["running"]:  # it just finished: the new run is listed, stop polling
        st.rerun()
    if snap["running"]:
        with st.status(f"Building the demo — {present.md(snap['stage'])}", state="running",
                       expanded=True):
            st.progress(snap["fraction"], text=f"{snap['fraction']:.0%} · "
                                               f"{snap['elapsed_s'] / 60:.1f} min")
            if snap["log"]:
                st.code("\n".join(snap["log"][-8:]), language=None)
        st.button("Cancel", on_click=build.cancel)
    elif snap["returncode"] == 0:
        st.success(f"The demo run is ready ({snap['elapsed_s'] / 60:.1f} min).")
        if st.button("Open it", type="primary"):
            widgets.open_run_page("demo")
    else:
        if snap["returncode"] is not None:
            st.error(present.md("The build stopped (exit code {}): {}".format(
                snap["returncode"], (snap["log"] or ["no output"])[-1])))
            with st.expander("Log"):
                st.code("\n".join(snap["log"]), language=None)
        if st.button("Build the demo", type="primary",
                     help="Takes a while on a CPU; you can keep using the app meanwhile."):
            build.start()
            st.rerun()  # a full rerun turns the polling on


if not read_only:  # a shared deployment builds nothing
    progress_view()
st.markdown("From a terminal, the same thing:")
st.code(f"drivefail --data-root {root} demo", language="bash")
if first_run:
    with st.container(border=True):
        st.subheader("Evaluate your own drives")
        st.markdown("The formats, the dataset layout and every option: "
                    f"[{present.FORMATS_DOC}]({present.FORMATS_DOC}) in the repository.")
        st.code(present.own_drives_commands(root), language="bash")
