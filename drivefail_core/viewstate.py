"""The app's shareable view state: what a URL's query parameters say, validated.

Pure Python (the app turns it into widgets and ``st.query_params``), so that a bad or stale link
gives a clear note and the default value instead of a traceback.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

T_A_RANGE = (1.0, 30.0)     # degrees of steering-wheel angle
T_S_RANGE = (0.5, 15.0)     # km/h
STEP = 0.5
PRESETS = {"paper-5-2": (5.0, 2.0), "paper-7-3": (7.0, 3.0), "paper-10-5": (10.0, 5.0)}
ENGINES = ("pydeck", "folium")
LAYOUTS = ("toggle", "side")


def preset_label(t_a: float, t_s: float) -> str:
    return f"[{t_a:g}°, {t_s:g} km/h]"


def preset_of(t_a: float, t_s: float) -> str | None:
    """The paper preset that [t_a, t_s] equals, if any."""
    for name, (a, s) in PRESETS.items():
        if math.isclose(a, t_a) and math.isclose(s, t_s):
            return name
    return None


@dataclass
class ViewState:
    run: str | None = None
    t_a: float = 5.0
    t_s: float = 2.0
    drives: list[str] = field(default_factory=list)
    budget_pct: int = 25
    drive: str | None = None       # frame explorer
    t: float | None = None         # frame explorer time (s)
    engine: str = "pydeck"
    layout: str = "toggle"         # one map at a time: half the WebGL work of side by side

    def to_params(self) -> dict[str, str]:
        """Query parameters for this state (defaults left out, so links stay short)."""
        d = ViewState()
        out = {}
        if self.run:
            out["run"] = self.run
        if (self.t_a, self.t_s) != (d.t_a, d.t_s):
            out["ta"], out["ts"] = f"{self.t_a:g}", f"{self.t_s:g}"
        if self.drives:
            out["drives"] = ",".join(self.drives)
        if self.budget_pct != d.budget_pct:
            out["budget"] = str(self.budget_pct)
        if self.drive:
            out["drive"] = self.drive
        if self.t is not None:
            out["t"] = f"{self.t:g}"
        if self.engine != d.engine:
            out["engine"] = self.engine
        if self.layout != d.layout:
            out["layout"] = self.layout
        return out


def _number(params, key, lo, hi, notes, *, step=None, integer=False):
    raw = params.get(key)
    if raw is None or raw == "":
        return None
    try:
        v = float(raw)
    except (TypeError, ValueError):
        notes.append(f"ignored {key}={raw!r}: expected a number from {lo:g} to {hi:g}")
        return None
    if not math.isfinite(v) or v < lo or v > hi:
        notes.append(f"ignored {key}={raw!r}: expected a number from {lo:g} to {hi:g}")
        return None
    if step:
        v = round(v / step) * step
    return int(round(v)) if integer else v


def parse_params(params, *, runs: list[str], drive_ids: list[str] | None = None
                 ) -> tuple[ViewState, list[str]]:
    """A ViewState from query parameters, and one note per value that was ignored.

    ``runs``: the run ids that exist (an unknown ``run`` falls back to the first); ``drive_ids``:
    the selected run's drives, to drop unknown ones from ``drives``/``drive`` (None = unchecked).
    Unknown parameters are ignored silently (links from newer versions still open).
    """
    params = {k: (v[-1] if isinstance(v, (list, tuple)) else v) for k, v in dict(params).items()}
    notes: list[str] = []
    s = ViewState()
    run = params.get("run")
    if run:
        if run in runs:
            s.run = run
        else:
            notes.append(f"no run {run!r} under the data root"
                         + (f"; showing {runs[0]!r}" if runs else ""))
    if s.run is None and runs:
        s.run = runs[0]
    preset = params.get("preset")
    if preset:
        if preset in PRESETS:
            s.t_a, s.t_s = PRESETS[preset]
        else:
            notes.append(f"ignored preset={preset!r}: expected one of {', '.join(PRESETS)}")
    t_a = _number(params, "ta", *T_A_RANGE, notes, step=STEP)
    t_s = _number(params, "ts", *T_S_RANGE, notes, step=STEP)
    if t_a is not None:
        s.t_a = t_a
    if t_s is not None:
        s.t_s = t_s
    budget = _number(params, "budget", 0, 100, notes, integer=True)
    if budget is not None:
        s.budget_pct = budget
    drives = [d for d in (params.get("drives") or "").split(",") if d]
    if drives and drive_ids is not None:
        unknown = [d for d in drives if d not in drive_ids]
        if unknown:
            notes.append(f"ignored unknown drive(s) {', '.join(unknown[:3])} in drives=")
        drives = [d for d in drives if d in drive_ids]
    s.drives = drives
    drive = params.get("drive")
    if drive:
        if drive_ids is None or drive in drive_ids:
            s.drive = drive
        else:
            notes.append(f"ignored drive={drive!r}: not a drive of this run")
    t = _number(params, "t", 0, 1e9, notes)
    if t is not None:
        s.t = t
    for key, allowed in (("engine", ENGINES), ("layout", LAYOUTS)):
        v = params.get(key)
        if v:
            if v in allowed:
                setattr(s, key, v)
            else:
                notes.append(f"ignored {key}={v!r}: expected one of {', '.join(allowed)}")
    return s, notes
