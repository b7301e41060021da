"""Streamlit glue for every page: widgets that return the user's choice, the shared view state,
the per-run caches and the URL mirror. The one module of the app that imports
Streamlit; the numbers and words come from the others.

The session holds one :class:`~.state.ViewState` (``view()``); each widget here is drawn from it
and writes its value back through its ``on_change`` (Streamlit drops a widget's own key on pages
where that widget is not drawn, so the view state outlives it).
"""
from __future__ import annotations

import importlib.util
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import streamlit as st

from drivefail_core.constants import FPS, FRAME_S, Threshold
from drivefail_core.errors import DrivefailError, NotFoundError
from drivefail_core.jobs import DemoBuild
from drivefail_core.runs import METRICS, RUN_JSON, default_data_root, list_runs, open_run

from . import PAGE_FILES
from .analysis import RunAnalysis
from .memo import DRAWING
from .present import legend_html, md
from .state import (BUDGET_RANGE, ENGINES, LAYOUTS, PRESET_CHOICES, PRESETS, STEP,
                    T_A_RANGE, T_S_RANGE, Deployment, ViewState, inside, parse_params, run_folder)

_VIEW, _CTX, _CHECK_DRIVES = "view", "_ctx", "_check_drives"   # session keys of this module
_SCROLL = "_scroll_to"
WARM_AFTER_S = 30.0  # a run's warm-up waits for the page that opened it, at most this long
WARM_GRACE_S = 3.0   # … then for the browser to draw it (deck.gl in software: 2–3 s of a core)


def data_root() -> Path:
    return default_data_root()


@dataclass
class Context:
    """What a page needs: the run, its analysis, and the current selection."""

    run: object
    ana: RunAnalysis
    threshold: Threshold
    drives: list[str]
    mask: np.ndarray | None


# -- caches -------------------------------------------------------------------------------------

def runs_under(root: str) -> list:
    """The runs under the data root (folder name = run id, ok, error, created), newest first.
    A run is its folder: a copy under a new name is listed, and opened, as itself. Listed again
    only when a run folder appears, goes or is rewritten (opening every run's run.json and
    metrics.json and its footers took 60–80 ms at 10M frames, every 10 s of reruns)."""
    return _runs_under(root, _runs_stamp(root))


def _runs_stamp(root: str) -> tuple:
    """The run folders and their run.json / metrics.json times: what :func:`runs_under` shows."""
    runs = Path(root) / "runs"
    try:
        names = sorted(p.name for p in runs.iterdir())
    except OSError:
        return ()
    return tuple((n, _stamp(runs / n), _stamp(runs / n, METRICS)) for n in names)


@st.cache_data(max_entries=4, show_spinner=False)
def _runs_under(root: str, stamp: tuple) -> list:
    return [(i.path.name, i.ok, i.error, i.created) for i in list_runs(root)]


def _stamp(path: Path, name: str = RUN_JSON) -> float:
    """Changes when a run is rewritten (atomic swap → new run.json), so caches refresh."""
    try:
        return (path / name).stat().st_mtime_ns
    except OSError:
        return 0.0


@st.cache_resource(max_entries=3, show_spinner="Loading the run …")
def load_run(root: str, run_id: str, stamp: float):
    """The run and its per-run analysis (sorts done once, shared by every session). Only a
    folder directly under ``<root>/runs`` opens (:func:`.state.run_folder`)."""
    if run_folder(root, run_id) is None:
        raise NotFoundError(f"run {run_id!r}: not a run folder under {Path(root) / 'runs'}")
    run = open_run(run_id, data_root=root)
    # only the columns a view needs, when it needs them; a shared deployment writes nothing
    ana = RunAnalysis.from_run(run, keep_derived=not shared())
    # sorts and map grids for the first clicks, without holding up this page
    threading.Thread(target=_warm, args=(ana,), name=f"warm-{run_id}", daemon=True).start()
    return run, ana


def _warm(ana) -> None:
    # once the page that opened the run is drawn, and step by step while no page script runs:
    # at 10M frames the warm-up is ~10 s of CPU, and beside the first page it took half of both
    # cores from that page's script. Not at the lowest priority: a page that needs a value the
    # warm-up is making would wait for it behind the browser
    DRAWING.wait_quiet(WARM_AFTER_S)
    # a browser on this machine is drawing the page it was just sent (the demo's laptop, these
    # benches): its first paint gets the cores; a few seconds' delay to a background job
    time.sleep(WARM_GRACE_S)
    DRAWING.wait_quiet(WARM_AFTER_S)
    ana.warm(pause=DRAWING.wait_quiet)


@st.cache_data(max_entries=64, show_spinner=False)
def video_frames(run_key: str, drive_id: str, video_rows: tuple, _run,
                 _ana) -> np.ndarray | None:
    """Decoded RGB frames of one drive (None when the drive has no video, or when its video
    path in frames.parquet leads outside the run folder)."""
    video = _ana.video_of(drive_id)
    if video is None or inside(_run.path, video) is None:
        return None
    try:
        return _run.read_frames(drive_id, list(video_rows))
    except NotFoundError:  # no video: the explorer shows the signals alone
        return None         # (a damaged video raises BadDataError: the page says so)


@st.cache_data(max_entries=4, show_spinner=False)
def roads_json(run_key: str, _ana) -> str:
    """The run's road outlines as the pydeck map's JSON, once per run."""
    from .maps import roads_json

    return roads_json(_ana.map.road_paths())


@st.cache_resource(max_entries=2)
def demo_build(root: str) -> DemoBuild:
    """One build per data root for the whole server (a second click joins the running one)."""
    return DemoBuild(root)


# -- the view state -----------------------------------------------------------------------------

def view() -> ViewState:
    """This session's view state (made from the URL by :func:`sidebar` on its first run)."""
    return st.session_state[_VIEW]


def bound(widget, label: str, field: str, *, on_change=None, **kwargs):
    """A widget showing ``view().<field>`` that writes the user's change back to it."""
    key = "w_" + field
    st.session_state[key] = getattr(view(), field)

    def changed():
        setattr(view(), field, st.session_state[key])
        if on_change:
            on_change()
    return widget(label, key=key, on_change=changed, **kwargs)


POLL_S = 1.0  # how often a page waiting on the background looks whether it is done


def rerun_when(ready: Callable[[], bool]) -> None:
    """Rerun the page as soon as ``ready()`` (asked every :data:`POLL_S` by a fragment that
    draws nothing), so that what the background made replaces the "working out" lines."""
    @st.fragment(run_every=POLL_S)
    def poll():
        if ready():
            st.rerun()
    poll()


def sync_url() -> None:
    """Mirror the state in the URL (only when it changed, to keep the browser history clean)."""
    if _VIEW not in st.session_state:  # the data root could not be listed: no state yet
        return
    want = view().to_params()
    if st.query_params.to_dict() != want:
        st.query_params.from_dict(want)


def set_frame(drive_id: str, time_s: float) -> None:
    v = view()
    v.drive, v.time_s = drive_id, float(time_s)


def open_frame(ana: RunAnalysis, row: int) -> None:
    """Open one frame (a row of ``ana.frames``) in the frame explorer."""
    set_frame(ana.drive_ids[ana.drive_codes[row]], ana.time_s[row])
    st.switch_page(PAGE_FILES["explorer"])


def scroll_here(anchor: str) -> None:
    """Ask the next run that draws ``anchor`` to scroll it into view (:func:`scroll_to`)."""
    st.session_state[_SCROLL] = anchor


def scroll_to(anchor: str) -> None:
    """Scroll the page to the element with id ``anchor`` if :func:`scroll_here` asked for it.
    The script is a constant (an element id the app chose, a counter): no data in it."""
    if st.session_state.get(_SCROLL) != anchor:
        return
    del st.session_state[_SCROLL]
    n = st.session_state["_scrolls"] = st.session_state.get("_scrolls", 0) + 1
    if not anchor.replace("-", "").isalnum():
        raise ValueError(f"anchor {anchor!r}: expected letters, digits and '-'")
    st.html(f"<script>/* {int(n)} */ setTimeout(() => {{ const e = "
            f"window.parent.document.getElementById('{anchor}') || "
            f"document.getElementById('{anchor}'); if (e) e.scrollIntoView("
            "{behavior: 'instant', block: 'start'}); }, 150);</script>",
            unsafe_allow_javascript=True)


def open_run_page(run_id: str) -> None:
    if _VIEW in st.session_state:
        view().run = run_id
    st.switch_page(PAGE_FILES["overview"])


def new_pick(key: str, value) -> bool:
    """True once per new click on a chart (a chart keeps reporting its last pick)."""
    if st.session_state.get(f"_picked_{key}") == value:
        return False
    st.session_state[f"_picked_{key}"] = value
    return True


# -- widgets ------------------------------------------------------------------------------------

def run_picker(state: ViewState, runs: list, root: str) -> str:
    """The run, by folder (``runs_under``): copies of one run are two entries, each its own."""
    ids = [r[0] for r in runs]
    info = {r[0]: r for r in runs}
    if state.run not in ids:
        state.run = ids[0]

    def label(r):
        _, ok, _, created = info[r]
        return f"{r}  (broken)" if not ok else f"{r}  · {str(created or '?')[:16].replace('T', ' ')}"
    bound(st.selectbox, "Run", "run", options=ids, format_func=label,
          help=md(f"Evaluated runs under {root}/runs (set DRIVEFAIL_DATA_ROOT to change)"))
    st.caption("Folder: " + md(f"runs/{state.run}"))  # a run is its folder: say which
    return state.run


def threshold_picker(state: ViewState) -> Threshold:
    """The paper's presets or free sliders; returns the thresholds. Choosing Custom keeps
    Custom even when the sliders sit on a paper threshold (``ViewState.preset``)."""
    st.subheader("Failure thresholds")
    st.session_state["w_preset"] = state.preset_choice
    st.radio("Preset (the paper's three)", list(PRESET_CHOICES), key="w_preset",
             format_func=lambda n: PRESETS[n].label if n in PRESETS else "Custom",
             on_change=lambda: view().set_preset(st.session_state["w_preset"]),
             help="A frame fails when |steering error| ≥ T_a or |speed error| ≥ T_s")
    bound(st.slider, "T_a — steering-wheel angle (°)", "t_a", min_value=T_A_RANGE[0],
          max_value=T_A_RANGE[1], step=STEP)
    bound(st.slider, "T_s — speed (km/h)", "t_s", min_value=T_S_RANGE[0],
          max_value=T_S_RANGE[1], step=STEP)
    return state.threshold


def drive_filter(state: ViewState, drive_ids: list[str]) -> list[str]:
    """The drives to show (empty: all)."""
    st.subheader("Drives")
    state.drives = [d for d in state.drives if d in drive_ids]
    bound(st.multiselect, "Only these drives", "drives", options=drive_ids,
          placeholder=f"all {len(drive_ids)} drives")
    return list(state.drives)


def budget_slider(state: ViewState, label: str) -> float:
    """Manual driving in %; returns the budget as a fraction."""
    bound(st.slider, label, "budget_pct", min_value=BUDGET_RANGE[0], max_value=BUDGET_RANGE[1],
          step=1, format="%d %%")
    return state.budget


def engine_picker(state: ViewState) -> str:
    bound(st.radio, "Map engine", "engine", options=list(ENGINES), horizontal=True,
          help="pydeck: WebGL, fast for very large runs. folium: Leaflet, canvas-drawn.")
    return state.engine


def layout_picker(state: ViewState) -> str:
    bound(st.radio, "Layout", "layout", options=list(LAYOUTS), horizontal=True,
          format_func={"side": "Side by side", "toggle": "One map, toggle"}.get)
    return state.layout


def drive_picker(state: ViewState, drives: list[str]) -> str:
    """The explorer's drive (a new drive starts at its most hazardous moment)."""
    bound(st.selectbox, "Drive", "drive", options=drives,
          on_change=lambda: setattr(view(), "time_s", None))
    return state.drive


def time_slider(state: ViewState, first_s: float, last_s: float) -> float:
    bound(st.slider, "Time in drive (s)", "time_s", min_value=float(first_s),
          max_value=float(last_s), step=FRAME_S, format="%.2f s")
    return state.time_s


def step_buttons(cols, ana: RunAnalysis) -> None:
    """−1 s, −¼ s, +¼ s, +1 s in the first four of ``cols``."""
    def step(delta_rows: int):
        v = view()
        v.time_s = ana.step_time(v.drive, v.time_s, delta_rows)
    for col, (label, icon, delta) in zip(cols, (
            ("−1 s", "fast_rewind", -FPS), ("−¼ s", "chevron_left", -1),
            ("+¼ s", "chevron_right", 1), ("+1 s", "fast_forward", FPS))):
        col.button(label, icon=f":material/{icon}:", on_click=step, args=(delta,),
                   width="stretch")


def play_toggle() -> bool:
    """Real-time play; turned off by :func:`stop_playing` at the end of the drive."""
    if st.session_state.pop("_play_end", False):
        st.session_state["fx_play"] = False
    return st.toggle("Play (real time)", key="fx_play",
                     help=f"Steps through the drive at {FPS} frames per second of drive per second")


def stop_playing() -> None:
    st.session_state["_play_end"] = True
    st.rerun()  # a full rerun turns the toggle (and the timer) off


def legend(items) -> None:
    st.markdown(legend_html(items), unsafe_allow_html=True)


# -- the sidebar and the page context -----------------------------------------------------------

def _init_state(runs: list[str]) -> list[str]:
    """First run of a session: the view state from the URL (validated). Returns notes to show."""
    if _VIEW in st.session_state:
        return []
    st.session_state[_VIEW], notes = parse_params(st.query_params.to_dict(), runs=runs)
    st.session_state[_CHECK_DRIVES] = True
    return notes


def sidebar() -> tuple[Context | None, str | None, list[str]]:
    """Draw the sidebar. Returns (context or None, error message or None, notes for the user)."""
    root = str(data_root())
    st.session_state[_CTX] = None
    try:
        runs = runs_under(root)
    except DrivefailError as e:
        return None, str(e), []
    ids = [r[0] for r in runs]
    notes = _init_state(ids)
    if not runs:
        return None, None, notes
    state = view()
    broken = {r[0]: r[2] for r in runs if not r[1]}
    with st.sidebar:
        run_id = run_picker(state, runs, root)
    if run_id in broken:
        return None, f"Run {run_id!r} cannot be opened: {broken[run_id]}", notes
    try:
        run, ana = load_run(root, run_id, _stamp(Path(root) / "runs" / run_id))
    except DrivefailError as e:
        return None, f"Run {run_id!r} cannot be opened: {e}", notes
    if st.session_state.pop(_CHECK_DRIVES, False):  # drives from the URL, now checkable
        _, more = parse_params(st.query_params.to_dict(), runs=ids, drive_ids=ana.drive_ids)
        notes += [n for n in more if "drive" in n]
        if state.drive not in ana.drive_ids:
            state.drive = None
    with st.sidebar:
        threshold = threshold_picker(state)
        drives = drive_filter(state, ana.drive_ids)
    ctx = Context(run, ana, threshold, drives, ana.drive_mask(drives))
    st.session_state[_CTX] = ctx
    return ctx, None, notes


def has_context() -> bool:
    return st.session_state.get(_CTX) is not None


def context() -> Context:
    """The context app.py made for this rerun (pages call this first)."""
    ctx = st.session_state.get(_CTX)
    if ctx is None:
        st.error("No run is selected.")
        st.stop()
    return ctx


# -- the deployment: shared read-only mode, Streamlit's own login --------------------------------

def _secrets() -> dict:
    """``.streamlit/secrets.toml`` as a dict ({} without one)."""
    try:
        return st.secrets.to_dict() if st.secrets.load_if_toml_exists() else {}
    except Exception:  # an unreadable secrets file: Streamlit logs it; treat as none
        return {}


def deployment() -> Deployment:
    return Deployment.of(os.environ, _secrets())


def shared() -> bool:
    """True in a shared deployment: runs are read-only, no build page, nothing written."""
    return deployment().shared


def login_gate(dep: Deployment) -> None:
    """With ``[auth]`` configured, stop here for a user who is not logged in (a login button
    per provider, Streamlit's ``st.login``); a logged-in user gets a log-out in the sidebar."""
    user = st.user.to_dict()
    access = dep.access(bool(user.get("is_logged_in")),
                        can_login=importlib.util.find_spec("authlib") is not None)
    if access == "open":
        if dep.auth:
            with st.sidebar:
                who = user.get("email") or user.get("name") or "logged in"
                st.caption(f"Signed in as {md(who)}")
                st.button("Log out", on_click=st.logout, key="logout")
        return
    st.title("drivefail")
    if access == "unavailable":
        st.error("This deployment asks for a login ([auth] in .streamlit/secrets.toml), but "
                 "Streamlit's login needs Authlib: `pip install \"streamlit[auth]\"`.")
        st.stop()
    st.info("This drivefail deployment is for signed-in users.")
    for provider in dep.providers:
        if st.button("Log in" if provider is None else f"Log in with {md(provider)}",
                     type="primary", key=f"login_{provider or ''}"):
            st.login() if provider is None else st.login(provider)
    st.stop()


# -- why and where: hotspots, causes, episodes (issue 12) ----------------------------------------

def table_pick(df, key: str, **kwargs) -> int | None:
    """``df`` as a dataframe the user picks one row of; returns that row's position, or None.
    Text cells show as text (st.dataframe never renders Markdown or HTML)."""
    event = st.dataframe(df, key=key, on_select="rerun", selection_mode="single-row",
                         hide_index=True, width="stretch", **kwargs)
    rows = event.selection.rows if event is not None else []
    return int(rows[0]) if rows else None


def deck_pick(deck, key: str, layer: str, height: int = 480) -> dict | None:
    """A pydeck map the user clicks objects of; returns the clicked object of ``layer``."""
    event = st.pydeck_chart(deck, key=key, on_select="rerun", selection_mode="single-object",
                            height=height)
    objs = (event.selection.get("objects") or {}).get(layer) if event is not None else None
    return objs[0] if objs else None


def choice(label: str, options, key: str, *, horizontal: bool = False, **kwargs):
    """A radio (``horizontal``) or select box of ``options``; returns the choice."""
    if horizontal:
        return st.radio(label, list(options), key=key, horizontal=True, **kwargs)
    return st.selectbox(label, list(options), key=key, **kwargs)


def episode_filters(drive_ids: list[str], tags: list[str], which_options) -> dict:
    """The episode list's filters: drives, which episodes, minimum duration, a tag."""
    c1, c2, c3, c4 = st.columns([2, 2, 1.4, 1.6])
    with c1:
        drives = st.multiselect("Drives", drive_ids, key="ep_drives", placeholder="all drives")
    with c2:
        which = st.radio("Episodes", list(which_options), key="ep_which", horizontal=True)
    with c3:
        min_s = st.number_input("At least (s)", min_value=0.0, max_value=600.0, step=0.25,
                                key="ep_min_s")
    with c4:
        tag = st.selectbox("With tag", [""] + sorted(tags), key="ep_tag",
                           format_func=lambda t: t or "any")
    return {"drives": drives, "which": which, "min_duration_s": float(min_s), "tag": tag}


def note_editor(key: str, note: dict | None, known_tags: list[str], *, read_only: bool):
    """Tags and a note for episode ``key``. Returns ``(add, remove, text)`` when saved, else
    None. Only the tags this user added or removed are applied (the store merges them with
    what another session saved meanwhile)."""
    current = list((note or {}).get("tags", []))
    text = (note or {}).get("note", "")
    suffix = data_key(key)
    with st.form(f"note_{suffix}", border=True):
        tags = st.multiselect("Tags", sorted(set(known_tags) | set(current)), default=current,
                              accept_new_options=True, disabled=read_only,
                              help="Type a new tag and press Enter")
        new_text = st.text_area("Note", value=text, max_chars=4000, disabled=read_only)
        saved = st.form_submit_button("Save", type="primary", disabled=read_only)
    if not saved:
        return None
    add = [t for t in tags if t not in current]
    remove = [t for t in current if t not in tags]
    return add, remove, new_text


def data_key(text: str) -> str:
    """A widget key from data text (drive ids may hold anything)."""
    import hashlib

    return hashlib.sha1(str(text).encode()).hexdigest()[:12]



def made_download(label: str, make, file_name: str, mime: str, key: str) -> None:
    """A button that makes a file (``make()`` → bytes, e.g. an MP4 clip) on demand, then a
    download button for it (kept for this session and ``key``)."""
    store = f"_made_{key}"
    if st.button(label, key=f"make_{key}"):
        with st.spinner("Encoding …"):
            st.session_state[store] = make()
    data = st.session_state.get(store)
    if data is not None:
        st.download_button(f"Download {file_name}", data, file_name=file_name, mime=mime,
                           key=f"dl_{key}", type="primary")


def other_run(state: ViewState, current: str):
    """The run comparison's second run (B), picked among the other runs; returns it opened
    (``(run, analysis)``) or None when there is no other run that opens."""
    root = str(data_root())
    ids = [r[0] for r in runs_under(root) if r[1] and r[0] != current]
    if not ids:
        return None
    if state.other not in ids:
        state.other = ids[0]
    bound(st.selectbox, "Compare with (B)", "other", options=ids)
    try:
        return load_run(root, state.other, _stamp(Path(root) / "runs" / state.other))
    except DrivefailError as e:
        st.error(md(f"Run {state.other!r} cannot be opened: {e}"))
        return None
