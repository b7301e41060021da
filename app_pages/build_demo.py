"""Build the demo: generate the embedded dataset, train both models, evaluate → run `demo`.

The build runs in a child process (drivefail_core.jobs), shared by every session of this server,
so it never freezes the app; this page only polls its progress.
"""
import streamlit as st

from drivefail_app import widgets

root = widgets.data_root()

st.title("Build the demo")
if not widgets.has_context():
    st.info(f"There is no evaluated run under **{root}/runs** yet.")
st.markdown(
    "The demo simulates drives on real OpenStreetMap streets with a rendered camera, trains the "
    "driving model and the failure predictor on a laptop CPU, and evaluates both — everything "
    "offline, nothing downloaded. It writes the run `demo`.")
st.markdown("From a terminal, the same thing:")
st.code(f"drivefail --data-root {root} demo", language="bash")

build = widgets.demo_build(str(root))
running = build.snapshot()["running"]


@st.fragment(run_every=1.0 if running else None)  # poll only while a build runs
def progress_view():
    snap = build.snapshot()
    if running and not snap["running"]:  # it just finished: refresh the runs, stop polling
        widgets.runs_under.clear()
        st.rerun()
    if snap["running"]:
        with st.status(f"Building the demo — {snap['stage']}", state="running", expanded=True):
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
            st.error("The build stopped (exit code {}): {}".format(
                snap["returncode"], (snap["log"] or ["no output"])[-1]))
            with st.expander("Log"):
                st.code("\n".join(snap["log"]), language=None)
        if st.button("Build the demo", type="primary",
                     help="Takes a while on a CPU; you can keep using the app meanwhile."):
            build.start()
            st.rerun()  # a full rerun turns the polling on


progress_view()
