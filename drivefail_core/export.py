"""``drivefail report RUN --html FILE``: one self-contained HTML report for people who do not run
the app — the run, the paper's tables, a map of failures and hotspots, the reduction curves, the
top hotspots, conditions and episodes.

Self-contained: images are PNG data URIs drawn here with OpenCV, the curves inline SVG, the
style one inline ``<style>``; no script, no external fetch. Every text from the run (drive ids,
run.json values, cell ids, conditions, notes) goes through :func:`html.escape`.
"""
from __future__ import annotations

import base64
import datetime as _dt
import html
import math
from pathlib import Path

import numpy as np
import pandas as pd

from .atomic import write_text
from .causes import cause_sentence, cause_table, condition_columns
from .constants import ALARM_BUDGET, PAPER_THRESHOLDS, Threshold
from .failures import FailureFrames
from .hotspots import hotspot_table, road_cells
from .paper import format_report
from .triage import episode_table, read_notes

__all__ = ["html_report", "write_html_report", "map_png"]

CURVE_METHODS = (("learned", "#dc2323"), ("mc_dropout", "#e68c14"),
                 ("regular_interval", "#286ee6"), ("oracle", "#1ea046"))
STYLE = """body{font:14px/1.45 system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:.6em 0 1.4em}td,th{border:1px solid #ccc;padding:3px 7px;
text-align:right}th{background:#f3f3f3}td.t,th.t{text-align:left}pre{background:#f7f7f7;
padding:.8em;overflow-x:auto}img{max-width:100%;border:1px solid #ddd}.note{color:#666}"""


def _e(v) -> str:
    return html.escape(str(v), quote=True)


def _png_uri(img_bgr: np.ndarray) -> str:
    import cv2

    ok, buf = cv2.imencode(".png", img_bgr)
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def map_png(frames: pd.DataFrame, g: np.ndarray, cells=None, top_cells=(), size=(900, 600)) -> np.ndarray:
    """A BGR image of the run's GPS: every frame grey, failing frames red, the ``top_cells``
    outlined and numbered 1, 2, … (None when the run has no GPS)."""
    import cv2

    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    lat = frames["lat"].to_numpy(np.float64) if "lat" in frames else np.full(len(frames), np.nan)
    lon = frames["lon"].to_numpy(np.float64) if "lon" in frames else np.full(len(frames), np.nan)
    ok = np.isfinite(lat) & np.isfinite(lon)
    if not ok.any():
        return None
    k = math.cos(math.radians(float(np.mean(lat[ok]))))
    x0, x1 = lon[ok].min() * k, lon[ok].max() * k
    y0, y1 = lat[ok].min(), lat[ok].max()
    scale = 0.92 * min(w / max(x1 - x0, 1e-9), h / max(y1 - y0, 1e-9))
    ox, oy = (w - (x1 - x0) * scale) / 2, (h - (y1 - y0) * scale) / 2

    def px(la, lo):
        return (np.round(ox + (lo * k - x0) * scale).astype(int),
                np.round(h - oy - (la - y0) * scale).astype(int))
    xs, ys = px(lat[ok], lon[ok])
    for x, y in zip(xs, ys):
        cv2.circle(img, (int(x), int(y)), 1, (170, 170, 170), -1)
    bad = ok & np.asarray(g, bool)
    xs, ys = px(lat[bad], lon[bad])
    for x, y in zip(xs, ys):
        cv2.circle(img, (int(x), int(y)), 2, (35, 35, 220), -1)
    if cells is not None:
        index = {c: i for i, c in enumerate(cells.ids)}
        for n, cell in enumerate(top_cells, 1):
            poly = np.array(cells.boundary(index[cell]))
            cx, cy = px(poly[:, 1], poly[:, 0])
            pts = np.column_stack([cx, cy]).astype(np.int32)
            cv2.polylines(img, [pts], True, (20, 20, 20), 2, cv2.LINE_AA)
            cv2.putText(img, str(n), (int(cx.max()) + 3, int(cy.min()) + 10),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.5, (20, 20, 20), 1, cv2.LINE_AA)
    return img


def _curves_svg(entry: dict, budgets, width=520, height=320) -> str:
    """The reduction curves of one metrics.json threshold entry as inline SVG."""
    pad = 40
    b = np.asarray(budgets, float)

    def xy(bi, r):
        return pad + bi * (width - 2 * pad), height - pad - r * (height - 2 * pad)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
             f'role="img"><rect width="100%" height="100%" fill="white"/>',
             f'<line x1="{pad}" y1="{height - pad}" x2="{width - pad}" y2="{height - pad}" stroke="#888"/>',
             f'<line x1="{pad}" y1="{pad}" x2="{pad}" y2="{height - pad}" stroke="#888"/>']
    for t in (0, 0.5, 1):
        x, _ = xy(t, 0)
        _, y = xy(0, t)
        parts += [f'<text x="{x:.0f}" y="{height - pad + 14}" font-size="11" text-anchor="middle">{t:.0%}</text>',
                  f'<text x="{pad - 4}" y="{y + 4:.0f}" font-size="11" text-anchor="end">{t:.0%}</text>']
    for i, (name, colour) in enumerate(CURVE_METHODS):
        r = entry.get("reduction", {}).get(name)
        if r is None:
            continue
        pts = " ".join(f"{x:.1f},{y:.1f}" for x, y in (xy(bi, float(ri)) for bi, ri in zip(b, r)))
        parts += [f'<polyline fill="none" stroke="{colour}" stroke-width="2" points="{pts}"/>',
                  f'<text x="{pad + 8}" y="{pad + 14 * (i + 1)}" font-size="11" fill="{colour}">{_e(name)}</text>']
    parts.append(f'<text x="{width / 2:.0f}" y="{height - 6}" font-size="11" text-anchor="middle">'
                 'manual driving (share of frames)</text></svg>')
    return "".join(parts)


def _table(df: pd.DataFrame, text_cols=()) -> str:
    head = "".join(f'<th class="{"t" if c in text_cols else ""}">{_e(c)}</th>' for c in df.columns)
    rows = []
    for r in df.itertuples(index=False):
        rows.append("<tr>" + "".join(f'<td class="{"t" if c in text_cols else ""}">{_e(v)}</td>'
                                     for c, v in zip(df.columns, r)) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(rows)}</table>"


def _iv(v, lo, hi) -> str:
    if v != v:
        return "n/a"
    return f"{v:.1%}" if lo != lo else f"{v:.1%} [{lo:.1%}, {hi:.1%}]"


def html_report(run, threshold=PAPER_THRESHOLDS[0], budget: float = ALARM_BUDGET,
                n_top: int = 10, n_episodes: int = 25) -> str:
    """The report of an opened run (``open_run``) at ``threshold`` and alarm ``budget``."""
    th = Threshold._make(threshold)
    frames = run.frames
    ff = FailureFrames.of_run(run, th, budget)
    cells = road_cells(frames["lat"], frames["lon"]) if "lat" in frames else None
    conditions = condition_columns(frames)
    causes = cause_table(ff, conditions, reductions=n_top, intervals=n_top)
    hot = hotspot_table(ff, cells) if cells is not None and len(cells.ids) else None
    eps = episode_table(ff, conditions, cells)
    notes = read_notes(run.path)
    out = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'>"
           f"<title>drivefail report: {_e(run.run_id)}</title><style>{STYLE}</style></head><body>",
           f"<h1>drivefail report: run {_e(run.run_id)}</h1>",
           f"<p class='note'>Written {_e(_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds'))}"
           f" from {_e(run.path)}; thresholds {_e(th.label)}, hazard head {_e(ff.column or 'none')},"
           f" alarms: the top {budget:.0%} of frames.</p>",
           "<h2>The paper's tables</h2>", f"<pre>{_e(format_report(run))}</pre>"]
    entry = next((e for e in run.metrics.get("thresholds", [])
                  if th.isclose(e.get("t_a", -1), e.get("t_s", -1))), None)
    if entry is not None:
        out += [f"<h2>Failure reduction at {_e(th.label)}</h2>",
                _curves_svg(entry, run.metrics["budgets"])]
    base = causes.attrs["base_rate"]
    out += [f"<h2>Where: hotspots</h2><p>Base rate {base:.1%} of {ff.n:,} frames. "
            "Wilson 95 % intervals; a pass is one drive's stay in a cell.</p>"]
    if hot is not None:
        top = hot.head(n_top)
        img = map_png(frames, ff.g, cells, list(top["cell"]))
        out.append(f"<img alt='map of failures and the top hotspots' src='{_png_uri(img)}'>")
        out.append(_table(pd.DataFrame({
            "#": range(1, len(top) + 1), "cell": top["cell"], "failing frames": top["failing_frames"],
            "frames": top["frames"], "failure rate": [_iv(*v) for v in zip(top.failure_rate, top.rate_lo, top.rate_hi)],
            "lift": top["lift"].round(2), "passes": top["passes"], "failing passes": top["failing_passes"],
            "onsets warned": [f"{w}/{o}" for w, o in zip(top.warned, top.onsets)]}), ("cell",)))
    else:
        out.append("<p>This run has no GPS.</p>")
    topc = causes.head(n_top)
    out += ["<h2>Why: conditions</h2>", f"<p>{_e(cause_sentence(causes))}</p>",
            _table(pd.DataFrame({
                "attribute": topc["attribute"], "value": topc["value"], "frames": topc["frames"],
                "failure rate": [_iv(*v) for v in zip(topc.failure_rate, topc.rate_lo, topc.rate_hi)],
                "lift": topc["lift"].round(2),
                "onset recall": [_iv(*v) for v in zip(topc.onset_recall, topc.recall_lo, topc.recall_hi)],
                "failures removed": [_iv(*v) for v in zip(topc.reduction, topc.reduction_lo,
                                                          topc.reduction_hi)]}),
                ("attribute", "value"))]
    worst = eps.assign(_w=np.maximum(eps["worst_steer_err_deg"] / th.t_a_deg,
                                     eps["worst_speed_err_kmh"] / th.t_s_kmh) * eps["frames"])
    worst = worst.sort_values("_w", ascending=False, kind="stable")
    tagged = worst["key"].isin([k for k, n in notes.items() if n["tags"] or n["note"].strip()])
    worst = worst[tagged | (np.arange(len(worst)) < n_episodes)]
    out += [f"<h2>Episodes</h2><p>{len(eps):,} failure episodes, {int(eps['warned'].sum()):,} "
            f"warned up to 2 s ahead. The {n_episodes} largest (error ÷ threshold × length) and "
            f"every one with a tag or note ({int(tagged.sum())}):</p>",
            _table(pd.DataFrame({
                "episode": worst["key"], "drive": worst["drive_id"], "start (s)": worst["start_s"].round(2),
                "duration (s)": worst["duration_s"], "worst steering (°)": worst["worst_steer_err_deg"].round(1),
                "worst speed (km/h)": worst["worst_speed_err_kmh"].round(1),
                "warning": [f"{v:.2f} s ahead" if w else "missed" for w, v in zip(worst.warned, worst.lead_s)],
                "conditions": worst["conditions"],
                "tags": ["; ".join(notes.get(k, {}).get("tags", [])) for k in worst["key"]],
                "note": [notes.get(k, {}).get("note", "") for k in worst["key"]]}),
                ("episode", "drive", "warning", "conditions", "tags", "note"))]
    out.append("</body></html>")
    return "\n".join(out)


def write_html_report(run, path, **kwargs) -> Path:
    """Write :func:`html_report` to ``path`` atomically."""
    return write_text(Path(path), html_report(run, **kwargs))
