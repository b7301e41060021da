"""Shared UI for every page: the sidebar (run, thresholds, drives), state kept across pages and
mirrored in the URL, and the per-run caches. UI only — every number comes from drivefail_core.
"""
from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import streamlit as st

from drivefail_core.analysis import RunAnalysis
from drivefail_core.errors import DrivefailError
from drivefail_core.runs import list_runs, open_run
from drivefail_core.viewstate import (PRESETS, STEP, T_A_RANGE, T_S_RANGE, ViewState,
                                      parse_params, preset_label, preset_of)

CUSTOM = "Custom"
PRESET_LABELS = {name: preset_label(*v) for name, v in PRESETS.items()}
# session keys that outlive the widgets showing them (Streamlit drops a widget's key on pages
# where that widget is not drawn, so each widget writes through to one of these)
STATE_KEYS = ("run", "t_a", "t_s", "drives", "budget_pct", "fx_drive", "fx_t", "engine", "layout")


def data_root() -> Path:
    return Path(os.environ.get("DRIVEFAIL_DATA_ROOT") or "data")


@dataclass
class Context:
    """What a page needs: the run, its analysis, and the current selection."""

    run: object
    ana: RunAnalysis
    t_a: float
    t_s: float
    drives: list[str]
    mask: np.ndarray | None

    @property
    def threshold_label(self) -> str:
        return preset_label(self.t_a, self.t_s)


# -- caches -------------------------------------------------------------------------------------

@st.cache_data(ttl=10, max_entries=4, show_spinner=False)
def runs_under(root: str) -> list:
    """The runs under the data root (id, ok, error), newest first."""
    return [(i.run_id, i.ok, i.error) for i in list_runs(root)]


def _stamp(path: Path) -> float:
    """Changes when a run is rewritten (atomic swap → new run.json), so caches refresh."""
    try:
        return (path / "run.json").stat().st_mtime_ns
    except OSError:
        return 0.0


@st.cache_resource(max_entries=3, show_spinner="Loading the run …")
def load_run(root: str, run_id: str, stamp: float):
    """The run and its per-run analysis (sorts done once, shared by every session)."""
    run = open_run(run_id, data_root=root)
    ana = RunAnalysis(run.frames, run.hazard_heads, source=str(run.path / "frames.parquet"))
    # sorts and map grids for the first clicks, without holding up this page
    threading.Thread(target=ana.warm, name=f"warm-{run_id}", daemon=True).start()
    return run, ana


# -- bound widgets ------------------------------------------------------------------------------

def _write_through(widget_key: str, key: str):
    def cb():
        st.session_state[key] = st.session_state[widget_key]
    return cb


def bound(widget, label: str, key: str, *, on_change=None, **kwargs):
    """A widget whose value lives in ``st.session_state[key]`` across pages."""
    wkey = "w_" + key
    st.session_state[wkey] = st.session_state[key]
    write = _write_through(wkey, key)

    def changed():
        write()
        if on_change:
            on_change()
    return widget(label, key=wkey, on_change=changed, **kwargs)


def _set_preset():
    name = st.session_state["w_preset"]
    if name in PRESETS:
        st.session_state["t_a"], st.session_state["t_s"] = PRESETS[name]


# -- state and URL ------------------------------------------------------------------------------

def _init_state(runs: list[str]) -> list[str]:
    """First run of a session: the state from the URL (validated). Returns notes to show."""
    notes: list[str] = []
    if "_init" in st.session_state:
        return notes
    vs, notes = parse_params(st.query_params.to_dict(), runs=runs)
    for k in STATE_KEYS:
        st.session_state[k] = getattr(vs, {"budget_pct": "budget_pct", "fx_drive": "drive",
                                            "fx_t": "t"}.get(k, k))
    st.session_state["_init"] = True
    st.session_state["_check_drives"] = True
    return notes


def view_state() -> ViewState:
    ss = st.session_state
    return ViewState(run=ss.get("run"), t_a=ss["t_a"], t_s=ss["t_s"], drives=list(ss["drives"]),
                     budget_pct=int(ss["budget_pct"]), drive=ss.get("fx_drive"),
                     t=ss.get("fx_t"), engine=ss["engine"], layout=ss["layout"])


def sync_url() -> None:
    """Mirror the state in the URL (only when it changed, to keep the browser history clean)."""
    want = view_state().to_params()
    if st.query_params.to_dict() != want:
        st.query_params.from_dict(want)


# -- the sidebar ----------------------------------------------------------------------------------

def sidebar() -> tuple[Context | None, str | None, list[str]]:
    """Draw the sidebar. Returns (context or None, error message or None, notes for the user)."""
    root = str(data_root())
    try:
        runs = runs_under(root)
    except DrivefailError as e:
        return None, str(e), []
    ids = [r[0] for r in runs]
    notes = _init_state(ids)
    if not runs:
        return None, None, notes
    if st.session_state["run"] not in ids:
        st.session_state["run"] = ids[0]
    broken = {r[0]: r[2] for r in runs if not r[1]}
    sb = st.sidebar
    with sb:
        bound(st.selectbox, "Run", "run", options=ids,
              format_func=lambda r: f"{r}  (broken)" if r in broken else r,
              help=f"Evaluated runs under {root}/runs (set DRIVEFAIL_DATA_ROOT to change)")
    run_id = st.session_state["run"]
    if run_id in broken:
        return None, f"Run {run_id!r} cannot be opened: {broken[run_id]}", notes
    try:
        run, ana = load_run(root, run_id, _stamp(Path(root) / "runs" / run_id))
    except DrivefailError as e:
        return None, f"Run {run_id!r} cannot be opened: {e}", notes
    if st.session_state.pop("_check_drives", False):  # drives from the URL, now checkable
        _, more = parse_params(st.query_params.to_dict(), runs=ids, drive_ids=ana.drive_ids)
        notes += [n for n in more if "drive" in n]
        st.session_state["drives"] = [d for d in st.session_state["drives"] if d in ana.drive_ids]
        if st.session_state["fx_drive"] not in ana.drive_ids:
            st.session_state["fx_drive"] = None
    with sb:
        st.subheader("Failure thresholds")
        current = preset_of(st.session_state["t_a"], st.session_state["t_s"]) or CUSTOM
        st.session_state["w_preset"] = current
        st.radio("Preset (the paper's three)", list(PRESETS) + [CUSTOM], key="w_preset",
                 format_func=lambda n: PRESET_LABELS.get(n, "Custom"), on_change=_set_preset,
                 help="A frame fails when |steering error| ≥ T_a or |speed error| ≥ T_s")
        bound(st.slider, "T_a — steering-wheel angle (°)", "t_a", min_value=T_A_RANGE[0],
              max_value=T_A_RANGE[1], step=STEP)
        bound(st.slider, "T_s — speed (km/h)", "t_s", min_value=T_S_RANGE[0],
              max_value=T_S_RANGE[1], step=STEP)
        st.subheader("Drives")
        st.session_state["drives"] = [d for d in st.session_state["drives"] if d in ana.drive_ids]
        bound(st.multiselect, "Only these drives", "drives", options=ana.drive_ids,
              placeholder=f"all {len(ana.drive_ids)} drives")
    drives = list(st.session_state["drives"])
    ctx = Context(run, ana, float(st.session_state["t_a"]), float(st.session_state["t_s"]),
                  drives, ana.drive_mask(drives))
    return ctx, None, notes


def _ensure_app_ran() -> None:
    """Run app.py first, even when a fresh server's first request is a deep link.

    Until st.navigation has run once in a process, Streamlit (1.68) takes a ``pages/`` folder
    beside the main script for the old v1 multipage layout and runs the requested page file
    on its own — no sidebar, no run. Clear that flag and rerun: the rerun goes through app.py,
    whose st.navigation resolves the same URL path.
    """
    from streamlit.runtime.pages_manager import PagesManager

    if PagesManager.uses_pages_directory:
        PagesManager.uses_pages_directory = False
        st.rerun()


def context() -> Context:
    """The context app.py made for this rerun (pages call this first)."""
    _ensure_app_ran()
    ctx = st.session_state.get("_ctx")
    if ctx is None:
        st.error("No run is selected.")
        st.stop()
    return ctx


def pct(v: float, digits: int = 0) -> str:
    return "n/a" if v is None or v != v else f"{v:.{digits}%}"


def legend(*items: tuple[str, tuple[int, int, int]]) -> None:
    spans = " &nbsp; ".join(
        f"<span style='display:inline-block;width:0.8em;height:0.8em;border-radius:50%;"
        f"background:rgb{rgb};margin-right:0.3em'></span>{text}" for text, rgb in items)
    st.markdown(spans, unsafe_allow_html=True)
