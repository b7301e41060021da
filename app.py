"""drivefail — where and when a camera-based driving model fails (Hecker, Dai, Van Gool, IV 2018).

Run with ``streamlit run serve.py`` (or ``streamlit run app.py``: the same app, its imports made
by the first page instead of at start-up). Runs are read from ``$DRIVEFAIL_DATA_ROOT`` (default
``data/``); with none yet, the app opens on a first-run page that builds the demo. ``DRIVEFAIL_SHARED=1`` (or
``[drivefail] shared = true`` in ``.streamlit/secrets.toml``) makes it a shared, read-only
deployment; an ``[auth]`` section there turns on Streamlit's own login (docs/app.md). UI only: the
pages are in ``app_pages/``, their numbers and words in ``drivefail_app``.
"""
import streamlit as st

from drivefail_app.allocator import keep_freed_memory
from drivefail_app.overlays import app_icon

keep_freed_memory()  # a fresh 80 MB array costs ~100 ms on a VM that took freed memory back

# the icon is drawn locally: a material/emoji favicon would be fetched from the internet
st.set_page_config(page_title="drivefail", page_icon=app_icon(), layout="wide")

from drivefail_app import widgets  # noqa: E402
from drivefail_app import PAGE_FILES  # noqa: E402
from drivefail_app.memo import DRAWING  # noqa: E402
from drivefail_app.present import md  # noqa: E402
from drivefail_core.errors import DrivefailError  # noqa: E402

RUN_PAGES = [
    st.Page(PAGE_FILES["overview"], title="Overview", icon=":material/dashboard:", default=True),
    st.Page(PAGE_FILES["map"], title="Failure map", icon=":material/map:"),
    st.Page(PAGE_FILES["explorer"], title="Frame explorer", icon=":material/movie:"),
    st.Page(PAGE_FILES["budget"], title="Manual-driving budget", icon=":material/trending_up:"),
]
WHY_PAGES = [  # why and where (issue 12)
    st.Page(PAGE_FILES["hotspots"], title="Hotspots", icon=":material/location_on:"),
    st.Page(PAGE_FILES["causes"], title="Failure causes", icon=":material/psychology:"),
    st.Page(PAGE_FILES["episodes"], title="Episodes", icon=":material/list:"),
    st.Page(PAGE_FILES["compare"], title="Compare runs", icon=":material/compare_arrows:"),
]
BUILD_TITLE = "Build the demo"


def draw() -> None:
    """The sidebar, the navigation and the page picked."""
    deployment = widgets.deployment()
    widgets.login_gate(deployment)  # with [auth] configured: a login button, and nothing else

    ctx, error, notes = widgets.sidebar()
    has_runs = ctx is not None or error is not None
    build = st.Page(PAGE_FILES["build"], title="Start here" if deployment.shared else BUILD_TITLE,
                    icon=":material/build:",
                    default=not has_runs)  # no run yet: the first-run page
    if has_runs:  # a shared deployment has no build page once it has runs
        pages = {"Run": RUN_PAGES, "Why and where": WHY_PAGES}
        nav = st.navigation(pages if deployment.shared else {**pages, "Data": [build]})
    else:
        nav = st.navigation([build])

    for note in notes:  # query values are the sender's text: shown as text, never as Markdown
        st.warning(f"Link: {md(note)}", icon=":material/link_off:")
    if error and nav.title != build.title:
        st.error(md(error), icon=":material/error:")
        st.info("Pick another run in the sidebar, rebuild it (`drivefail demo --force` for the "
                "demo), or remove the folder.")
    else:
        if ctx is not None:
            # widget callbacks already ran: the URL is right even if a page stops early
            widgets.sync_url()
        try:
            nav.run()
        except DrivefailError as e:  # a user-fixable problem in the data: say what, not a traceback
            st.error(md(e), icon=":material/error:")
    if has_runs:
        widgets.sync_url()  # and again for what the page itself set (explorer defaults, a map pick)


# every session's whole script, the sidebar (which opens a run) included: a run's warm-up and
# the background's slow values start once it is drawn
with DRAWING:
    draw()
