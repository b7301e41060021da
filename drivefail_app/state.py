"""The app's view state: one dataclass, one name per field, for the session and the URL alike.

Every page reads and writes the same :class:`ViewState` (the session keeps one); its fields are
mirrored in the URL under the query parameter named in each field's metadata (``t_a`` ↔ ``ta``),
so a view is a link. :func:`parse_params` validates a link: a bad or stale value gives a note and
the default instead of a traceback. Pure Python: :mod:`.widgets` turns it into widgets.

Also here, as pure functions the tests call directly: what the deployment allows
(:class:`Deployment`: shared read-only mode, Streamlit's own OIDC login) and the containment of
names that come from links or data (:func:`run_folder`, :func:`inside`).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields
from pathlib import Path

from drivefail_core.constants import PAPER_THRESHOLDS, Threshold

T_A_RANGE = (1.0, 30.0)     # degrees of steering-wheel angle
T_S_RANGE = (0.5, 15.0)     # km/h
STEP = 0.5
PRESETS = {f"paper-{th.t_a_deg:g}-{th.t_s_kmh:g}": th for th in PAPER_THRESHOLDS}
CUSTOM = "custom"           # the preset choice "free sliders", kept even on a paper threshold
ENGINES = ("pydeck", "folium")
LAYOUTS = ("toggle", "side")
BUDGET_RANGE = (0, 100)     # % of frames handed to the human
MAX_BOOKMARK_CHARS = 200    # a cell or episode id in a link


def _field(param: str, default=None, **kwargs):
    return field(default=default, metadata={"param": param}, **kwargs)


@dataclass
class ViewState:
    """What the user looks at. Field names are the session's and the code's; ``param`` the URL's."""

    run: str | None = _field("run")
    t_a: float = _field("ta", PAPER_THRESHOLDS[0].t_a_deg)   # steering threshold (°)
    t_s: float = _field("ts", PAPER_THRESHOLDS[0].t_s_kmh)   # speed threshold (km/h)
    preset: str | None = _field("preset")     # CUSTOM when chosen explicitly, else derived
    drives: list[str] = field(default_factory=list, metadata={"param": "drives"})
    budget_pct: int = _field("budget", 25)
    drive: str | None = _field("drive")        # frame explorer: the drive
    time_s: float | None = _field("t")         # frame explorer: time in the drive (s)
    engine: str = _field("engine", ENGINES[0])
    layout: str = _field("layout", LAYOUTS[0])  # one map at a time: half the WebGL work of "side"
    cell: str | None = _field("cell")          # hotspots: the road cell picked (a bookmark)
    episode: str | None = _field("ep")         # episodes: the episode picked (a bookmark)
    other: str | None = _field("vs")           # run comparison: the second run (B)

    @property
    def threshold(self) -> Threshold:
        return Threshold.of(self.t_a, self.t_s)

    @property
    def budget(self) -> float:
        """The manual-driving budget as a fraction."""
        return self.budget_pct / 100

    @property
    def preset_choice(self) -> str:
        """What the preset picker shows: Custom when chosen, else the paper preset the
        thresholds equal (Custom when they equal none)."""
        if self.preset == CUSTOM:
            return CUSTOM
        return preset_of(self.t_a, self.t_s) or CUSTOM

    def set_preset(self, name: str) -> None:
        """A paper preset sets both thresholds; Custom keeps them and stays chosen."""
        if name in PRESETS:
            self.t_a, self.t_s = PRESETS[name]
            self.preset = None
        elif name == CUSTOM:
            self.preset = CUSTOM

    def to_params(self) -> dict[str, str]:
        """Query parameters for this state (defaults left out, so links stay short; the two
        thresholds go together)."""
        default = ViewState()
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("t_a", "t_s"):
                if self.threshold == default.threshold:
                    continue
            elif value in (None, "", []) or value == getattr(default, f.name):
                continue
            out[f.metadata["param"]] = _text(value)
        return out


PRESET_CHOICES = (*PRESETS, CUSTOM)


PARAM = {f.name: f.metadata["param"] for f in fields(ViewState)}


def preset_of(t_a: float, t_s: float) -> str | None:
    """The paper preset that [t_a, t_s] equals, if any."""
    return next((name for name, th in PRESETS.items() if th.isclose(t_a, t_s)), None)


def _text(value) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list):
        return ",".join(value)
    return str(value)


def _number(params, key, lo, hi, notes, *, step=None, integer=False):
    raw = params.get(PARAM[key])
    if raw is None or raw == "":
        return None
    try:
        v = float(raw)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v) or v < lo or v > hi:
        notes.append(f"ignored {PARAM[key]}={raw!r}: expected a number from {lo:g} to {hi:g}")
        return None
    if step:
        v = round(v / step) * step
    return int(round(v)) if integer else v


def parse_params(params, *, runs: list[str], drive_ids: list[str] | None = None
                 ) -> tuple[ViewState, list[str]]:
    """A ViewState from query parameters, and one note per value that was ignored.

    ``runs``: the run ids that exist (an unknown ``run`` falls back to the first); ``drive_ids``:
    the selected run's drives, to drop unknown ones from ``drives``/``drive`` (None = unchecked).
    ``preset`` (input only) sets both thresholds; ``ta``/``ts`` win. Unknown parameters are
    ignored silently (links from newer versions still open).
    """
    params = {k: (v[-1] if isinstance(v, (list, tuple)) else v) for k, v in dict(params).items()}
    notes: list[str] = []
    s = ViewState()
    run = params.get(PARAM["run"])
    if run:
        if run in runs:
            s.run = run
        else:
            notes.append(f"no run {run!r} under the data root"
                         + (f"; showing {runs[0]!r}" if runs else ""))
    if s.run is None and runs:
        s.run = runs[0]
    preset = params.get(PARAM["preset"])
    if preset:
        if preset in PRESET_CHOICES:
            s.set_preset(preset)
        else:
            notes.append(f"ignored preset={preset!r}: expected one of {', '.join(PRESET_CHOICES)}")
    for key, (lo, hi) in (("t_a", T_A_RANGE), ("t_s", T_S_RANGE)):
        v = _number(params, key, lo, hi, notes, step=STEP)
        if v is not None:
            setattr(s, key, v)
    budget = _number(params, "budget_pct", *BUDGET_RANGE, notes, integer=True)
    if budget is not None:
        s.budget_pct = budget
    drives = [d for d in (params.get(PARAM["drives"]) or "").split(",") if d]
    if drives and drive_ids is not None:
        unknown = [d for d in drives if d not in drive_ids]
        if unknown:
            notes.append(f"ignored unknown drive(s) {', '.join(unknown[:3])} in {PARAM['drives']}=")
        drives = [d for d in drives if d in drive_ids]
    s.drives = drives
    drive = params.get(PARAM["drive"])
    if drive:
        if drive_ids is None or drive in drive_ids:
            s.drive = drive
        else:
            notes.append(f"ignored {PARAM['drive']}={drive!r}: not a drive of this run")
    s.time_s = _number(params, "time_s", 0, 1e9, notes)
    other = params.get(PARAM["other"])
    if other:
        if other in runs:
            s.other = other
        else:
            notes.append(f"ignored {PARAM['other']}={other!r}: no such run under the data root")
    for key in ("cell", "episode"):  # bookmarks: any short text; an unknown one is just not found
        v = params.get(PARAM[key])
        if v:
            if len(v) <= MAX_BOOKMARK_CHARS and v.isprintable():
                setattr(s, key, v)
            else:
                notes.append(f"ignored {PARAM[key]}=: expected at most {MAX_BOOKMARK_CHARS} "
                             "printable characters")
    for key, allowed in (("engine", ENGINES), ("layout", LAYOUTS)):
        v = params.get(PARAM[key])
        if v:
            if v in allowed:
                setattr(s, key, v)
            else:
                notes.append(f"ignored {PARAM[key]}={v!r}: expected one of {', '.join(allowed)}")
    return s, notes


# -- names from links and data: contained under the data root -----------------------------------

def inside(base, relative) -> Path | None:
    """``base / relative`` when it stays inside ``base`` (links resolved), else None.

    For names that come from a link or from a run's own files (a run id, a video path in
    ``frames.parquet``): ``..``, absolute paths and links out of ``base`` give None."""
    rel = str(relative)
    if not rel or "\x00" in rel or os.path.isabs(rel):
        return None
    root = Path(base).resolve()
    path = (root / rel).resolve()
    return path if path == root or root in path.parents else None


def run_folder(data_root, run_id) -> Path | None:
    """The folder of run ``run_id``: a direct child of ``<data root>/runs`` (no separators, no
    hidden or ``..`` names, no link out of it), else None."""
    rid = str(run_id or "")
    if not rid or rid.startswith(".") or "/" in rid or "\\" in rid or os.sep in rid:
        return None
    runs = Path(data_root) / "runs"
    path = inside(runs, rid)
    return path if path is not None and path.parent == runs.resolve() else None


# -- the deployment: local (default) or shared, and Streamlit's own login -------------------------

TRUE = ("1", "true", "yes", "on")


@dataclass(frozen=True)
class Deployment:
    """What this server allows. ``shared``: runs are read-only (no build page, nothing written);
    ``auth``: ``[auth]`` is configured in ``.streamlit/secrets.toml`` (Streamlit's ``st.login``,
    OIDC) and every page needs a logged-in user; ``providers``: the ``st.login`` argument per
    configured provider (None = the unnamed ``[auth]`` provider)."""

    shared: bool = False
    auth: bool = False
    providers: tuple = ()

    @classmethod
    def of(cls, env, secrets) -> "Deployment":
        """From the environment (``DRIVEFAIL_SHARED=1``) and the secrets (``[drivefail]
        shared = true``, ``[auth]``)."""
        app = secrets.get("drivefail") if isinstance(secrets.get("drivefail"), dict) else {}
        flag = app.get("shared", False)
        shared = (str(env.get("DRIVEFAIL_SHARED", "")).strip().lower() in TRUE
                  or flag is True or str(flag).strip().lower() in TRUE)
        auth = secrets.get("auth")
        if not isinstance(auth, dict) or not auth:
            return cls(shared=shared)
        named = tuple(k for k, v in auth.items() if isinstance(v, dict))
        providers = ((None,) if "client_id" in auth or not named else ()) + named
        return cls(shared=shared, auth=True, providers=providers)

    def access(self, logged_in: bool, can_login: bool = True) -> str:
        """``"open"``: show the app; ``"login"``: show the login button(s) and stop;
        ``"unavailable"``: login is configured but cannot run here (Authlib missing) — stop."""
        if not self.auth or logged_in:
            return "open"
        return "login" if can_login else "unavailable"
