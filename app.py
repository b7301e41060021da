"""drivefail — where and when a camera-based driving model fails (Hecker, Dai, Van Gool, IV 2018).

Run with ``streamlit run app.py``. Runs are read from ``$DRIVEFAIL_DATA_ROOT`` (default ``data/``);
with none yet, the app opens on "Build the demo". UI only: every number comes from drivefail_core.
"""
import streamlit as st

from drivefail_core.overlays import app_icon  # noqa: E402

# the icon is drawn locally: a material/emoji favicon would be fetched from the internet
st.set_page_config(page_title="drivefail", page_icon=app_icon(), layout="wide")

from drivefail_core.errors import DrivefailError  # noqa: E402
from pages import _ui  # noqa: E402

PAGES = {
    "overview": st.Page("pages/overview.py", title="Overview", icon=":material/dashboard:",
                        default=True),
    "map": st.Page("pages/failure_map.py", title="Failure map", icon=":material/map:"),
    "explorer": st.Page("pages/frame_explorer.py", title="Frame explorer",
                        icon=":material/movie:"),
    "budget": st.Page("pages/budget.py", title="Manual-driving budget",
                      icon=":material/trending_up:"),
}
BUILD = st.Page("pages/build_demo.py", title="Build the demo", icon=":material/build:")

ctx, error, notes = _ui.sidebar()
st.session_state["_ctx"] = ctx
has_runs = ctx is not None or error is not None
if has_runs:
    nav = st.navigation({"Run": list(PAGES.values()), "Data": [BUILD]})
else:  # no run yet: the build page is the only one, and the default
    nav = st.navigation([st.Page("pages/build_demo.py", title="Build the demo",
                                 icon=":material/build:", default=True)])
st.session_state["_pages"] = PAGES

for note in notes:
    st.warning(f"Link: {note}", icon=":material/link_off:")
if error and nav.title != BUILD.title:
    st.error(error, icon=":material/error:")
    st.info("Pick another run in the sidebar, rebuild it (`drivefail demo --force` for the demo), "
            "or remove the folder.")
else:
    if ctx is not None:
        _ui.sync_url()  # widget callbacks already ran: the URL is right even if a page stops early
    try:
        nav.run()
    except DrivefailError as e:  # a user-fixable problem in the data: say what, never a traceback
        st.error(str(e), icon=":material/error:")
if ctx is not None or error is not None:
    _ui.sync_url()  # and again for what the page itself set (explorer defaults, a map pick)
