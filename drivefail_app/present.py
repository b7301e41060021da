"""How the app shows things: colours per category, labels, tooltip text, sentences, tables, CSVs.

Numbers come in (from :mod:`.analysis`, :mod:`.mapgrid`, ``metrics.json``, ``drivefail_core.paper``),
text and display tables go out. Every threshold is written by ``Threshold.label``.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from drivefail_core import paper
from drivefail_core.constants import FPS, HORIZON, Threshold
from drivefail_core.metrics import HANDOVER_METHODS, safety_gain

from .mapgrid import HAZARDOUS, HUMAN_DRIVEN, SAFE, MapLayer

# -- colours ----------------------------------------------------------------------------------------
SAFE_RGB = (30, 160, 70)
HAZARD_RGB = (220, 35, 35)
HUMAN_RGB = (40, 110, 230)
MC_RGB = (230, 140, 20)
GREY_RGB = (120, 120, 120)
MODEL_PLOT_RGB = (30, 170, 60)   # the network's signal in the explorer's plots
ROAD_RGBA = (140, 140, 140, 170)
CATEGORY_LABELS = {SAFE: "Safe", HUMAN_DRIVEN: "Human-driven", HAZARDOUS: "Hazardous"}


def palette(show_handover: bool) -> dict[int, tuple[int, int, int]]:
    """Colour per map category; handed-over frames are Safe (green) unless shown apart (blue)."""
    return {SAFE: SAFE_RGB, HUMAN_DRIVEN: HUMAN_RGB if show_handover else SAFE_RGB,
            HAZARDOUS: HAZARD_RGB}


def legend_items(show_handover: bool) -> list[tuple[str, tuple[int, int, int]]]:
    items = [("Safe", SAFE_RGB), ("Hazardous", HAZARD_RGB)]
    if show_handover:
        items.append(("Human-driven (handed over)", HUMAN_RGB))
    return items


def legend_html(items) -> str:
    return " &nbsp; ".join(
        f"<span style='display:inline-block;width:0.8em;height:0.8em;border-radius:50%;"
        f"background:rgb{rgb};margin-right:0.3em'></span>{text}" for text, rgb in items)


def css(rgb, alpha: float | None = None) -> str:
    """``rgb(220,35,35)``, or ``rgba(220,35,35,0.35)`` with ``alpha``."""
    body = ",".join(str(int(v)) for v in rgb[:3])
    return f"rgb({body})" if alpha is None else f"rgba({body},{alpha:g})"


def hex_colour(rgb) -> str:
    return "#%02x%02x%02x" % tuple(rgb[:3])


# -- handover methods -----------------------------------------------------------------------------
METHOD_LABELS = {
    "learned": "Failure prediction (learned)",
    "mc_dropout": "MC dropout uncertainty",
    "regular_interval": "Regular intervals",
    "random": "Random",
    "oracle": "Oracle (upper bound)",
}
CURVE_STYLE = {  # plotly line per method
    "learned": dict(color=css(HAZARD_RGB), width=3),
    "mc_dropout": dict(color=css(MC_RGB), width=2),
    "regular_interval": dict(color=css(HUMAN_RGB), width=2, dash="dash"),
    "random": dict(color=css(GREY_RGB), width=1.5, dash="dot"),
    "oracle": dict(color=css(SAFE_RGB), width=1.5, dash="dashdot"),
}


def pct(v, digits: int = 0) -> str:
    return "n/a" if v is None or v != v else f"{v:.{digits}%}"


def num(v, digits: int = 2) -> str:
    return "n/a" if v is None or v != v else f"{v:.{digits}f}"


def gain(v: float) -> str:
    """A safety gain as the paper writes it: +34.9 %, ∞ when no failure is left."""
    return "n/a" if v != v else ("∞" if np.isinf(v) else f"{v:+.1%}")


# -- hazard heads ---------------------------------------------------------------------------------
def describe_choice(choice) -> str:
    """Which head answers the thresholds, as a phrase (an analysis.HazardChoice)."""
    if choice.column is None:
        return "this run has no hazard head"
    if choice.exact:
        return f"hazard head trained for {choice.threshold.label}"
    return f"no head for these thresholds: using the nearest head, trained for {choice.threshold.label}"


def head_label(choice) -> str:
    """The overview's "Predictor head" cell: own, none, or the nearest head's threshold."""
    if choice.exact:
        return "own"
    return "none" if choice.column is None else f"nearest {choice.threshold.label}"


# -- maps -----------------------------------------------------------------------------------------
TOOLTIP_FIELDS = ("verdict", "drive", "t", "se", "ve", "p")
TOOLTIP_HTML = ("<b>{verdict}</b> · {drive} · t = {t} s<br/>steer error {se}° · speed error "
                "{ve} km/h<br/>P(hazardous) {p}")
CELL_TOOLTIP_HTML = "<br/>{n_frames} frame(s) here, {n_hazardous} hazardous"


def tooltip_html(aggregated: bool) -> str:
    """deck.gl's tooltip template (the browser fills in each point's fields)."""
    return TOOLTIP_HTML + (CELL_TOOLTIP_HTML if aggregated else "")


def verdicts(category) -> np.ndarray:
    """The verdict word per point, from its category."""
    words = np.array([CATEGORY_LABELS[c] for c in (SAFE, HUMAN_DRIVEN, HAZARDOUS)], dtype=object)
    return words[np.asarray(category, dtype=np.int64)]


def tooltips(layer: MapLayer) -> np.ndarray:
    """The tooltip text per point, for engines without templates (folium)."""
    pts = layer.points
    p = pts["p"].astype("float64").map(lambda v: "n/a" if v != v else f"{v:.2f}")
    text = (pd.Series(verdicts(pts["category"]), index=pts.index) + " · "
            + pts["drive"].astype(str) + " · t = " + pts["t"].map("{:.2f} s".format)
            + "<br>steer error " + pts["se"].map("{:.1f}°".format)
            + " · speed error " + pts["ve"].map("{:.1f} km/h".format) + "<br>P(hazardous) " + p)
    if layer.aggregated:
        text = (pts["n_frames"].map("{:,} frames".format) + ", "
                + pts["n_hazardous"].map("{:,} hazardous".format) + "<br>shown: " + text)
    return text.to_numpy(dtype=object)


def layer_note(layer: MapLayer) -> str:
    """The caption under a map: what was drawn, and what was left off."""
    parts = []
    if layer.aggregated:
        parts.append(
            f"{layer.n_frames:,} frames drawn as {len(layer.points):,} cells of {layer.cell_m:g} m; "
            f"a cell is red when any of its frames is hazardous "
            f"({layer.n_hazardous:,} hazardous frames, none hidden)")
    else:
        parts.append(f"all {layer.n_frames:,} frames drawn ({layer.n_hazardous:,} hazardous)")
    if layer.n_handed_over:
        parts.append(f"{layer.n_handed_over:,} frames handed to the human driver")
    if layer.n_no_gps:
        parts.append(f"{layer.n_no_gps:,} frames without GPS not on the map")
    return "; ".join(parts) + "."


def map_titles(threshold: Threshold, budget: float) -> dict[str, str]:
    return {"a": f"(a) Driving model at {threshold.label}",
            "b": f"(b) With failure prediction at {budget:.0%} manual driving"}


def map_sentence(at: dict, budget: float) -> str | None:
    """What the map's (b) shows, read off the curves at ``budget``; None without a predictor."""
    learned = at.get("learned")
    if learned is None or learned != learned:
        return None
    return (f"At **{budget:.0%}** manual driving the failure predictor removes "
            f"**{learned:.0%}** of the hazardous frames "
            f"(regular intervals: {at['regular_interval']:.0%}). "
            "Click a point to open that frame in the frame explorer.")


# -- budget page ----------------------------------------------------------------------------------
def reading_sentence(curves_row: dict, budget: float) -> str:
    """One sentence that reads the curves at ``budget``, e.g. "With 25 % manual driving the
    predictor removes 61 % of failures; regular intervals remove 25 %"."""
    if all(curves_row.get(k, np.nan) != curves_row.get(k, np.nan) for k in HANDOVER_METHODS):
        return "There are no failures at these thresholds, so there is nothing to remove."
    head = f"With {budget:.0%} manual driving"
    parts = []
    if "learned" in curves_row:
        parts.append(f"{head} the failure predictor removes {pct(curves_row['learned'])} of failures")
    else:
        parts.append(f"{head} (this run has no failure predictor)")
    if "mc_dropout" in curves_row:
        parts.append(f"MC-dropout uncertainty removes {pct(curves_row['mc_dropout'])}")
    parts.append(f"regular intervals remove {pct(curves_row['regular_interval'])}")
    text = "; ".join(parts)
    if "learned" in curves_row:
        g = float(safety_gain(curves_row["learned"], curves_row["regular_interval"]))
        if g == g and np.isfinite(g):
            text += f" — a safety gain of {g:+.1%} over regular intervals"
    return text + "."


def budget_caption(threshold: Threshold, choice, n_selected: int) -> str:
    return (f"Thresholds {threshold.label} · {describe_choice(choice)}"
            + (f" · {n_selected} drives selected" if n_selected else ""))


def curves_csv(curves: pd.DataFrame, threshold: Threshold, run_id: str) -> bytes:
    """The reduction curves as CSV (one row per budget), with the thresholds and run in columns."""
    out = curves.copy()
    out.insert(0, "t_s_kmh", float(threshold.t_s_kmh))
    out.insert(0, "t_a_deg", float(threshold.t_a_deg))
    out.insert(0, "run_id", run_id)
    return out.to_csv(index=False, float_format="%.6g").encode()


def curves_filename(threshold: Threshold, run_id: str) -> str:
    return f"{run_id}_reduction_ta{threshold.t_a_deg:g}_ts{threshold.t_s_kmh:g}.csv"


def gain_csv(table: pd.DataFrame) -> bytes:
    return table.to_csv(float_format="%.6g").encode()


def paper_gain_table(thresholds, index) -> pd.DataFrame:
    """The paper's Table 2 for ``thresholds``, on the index of this run's gain table."""
    return pd.DataFrame({th.label: paper.PAPER_GAIN[tuple(th)] for th in thresholds}, index=index)


def warning_table(metrics: dict, threshold: Threshold) -> pd.DataFrame | None:
    """Precision / recall / F1 (and AUROC/AUPRC) per horizon from metrics.json, or None."""
    for th in metrics.get("thresholds", []) if metrics else []:
        if threshold.isclose(th.get("t_a", -1), th.get("t_s", -1)):
            w = th.get("warning")
            if not w:
                return None
            rows = []
            for horizon, vals in sorted(w.items(), key=lambda kv: float(kv[0])):
                rows.append({"horizon": f"{float(horizon):g} s", **{k: vals.get(k) for k in
                             ("precision", "recall", "f1", "auroc", "auprc") if k in vals}})
            return pd.DataFrame(rows).set_index("horizon")
    return None


# -- overview -------------------------------------------------------------------------------------
def run_caption(meta: dict, n_selected: int, n_drives: int) -> str:
    return (f"Source: **{meta.get('source', '?')}** · created {str(meta.get('created', '?'))[:19]} · "
            f"drivefail {meta.get('drivefail_version', '?')}"
            + (f" · showing {n_selected} of {n_drives} drives" if n_selected else ""))


def mae_table(m: dict) -> pd.DataFrame:
    """This run's MAE beside the paper's Table 1 (N.A. where the paper has no figure)."""
    base = paper.PAPER_MAE_BASELINES["CNN+LSTM"]
    rows = [
        ("Steering-wheel angle (°)", m["steer_deg"], paper.PAPER_MAE["steer_deg"], base["steer_deg"]),
        ("Speed (m/s)", m["speed_ms"], paper.PAPER_MAE["speed_ms"], base["speed_ms"]),
        ("Speed (km/h)", m["speed_kmh"], paper.PAPER_MAE["speed_ms"] * 3.6,
         None if base["speed_ms"] is None else base["speed_ms"] * 3.6),
    ]
    return pd.DataFrame([[num(v) for v in r[1:]] for r in rows], index=[r[0] for r in rows],
                        columns=["This run", "Paper: our model", "Paper: CNN+LSTM"])


def failure_rate_table(ana, thresholds, current: Threshold, mask=None) -> pd.DataFrame:
    """Failures and failure rate per threshold (``current`` added when it is not among them)."""
    thresholds = list(thresholds) + ([] if current in thresholds else [current])
    rows = [{"Threshold [T_a, T_s]": th.label + ("  ← current" if th == current else ""),
             "Failures": ana.n_failures(*th, mask),
             "Failure rate": ana.failure_rate(*th, mask),
             "Predictor head": head_label(ana.hazard_choice(*th))} for th in thresholds]
    return pd.DataFrame(rows).set_index("Threshold [T_a, T_s]")


def model_line(cfg: dict) -> str:
    """e.g. "RCNet · resnet18 encoder · preset cpu · 8 epochs · cpu" from run.json's config."""
    drv = cfg.get("driving") if isinstance(cfg.get("driving"), dict) else {}
    parts = []
    if drv.get("encoder"):
        parts += ["RCNet", f"{drv['encoder']} encoder"]
    if cfg.get("preset"):
        parts.append(f"preset {cfg['preset']}")
    if drv.get("epochs"):
        parts.append(f"{drv['epochs']} epochs")
    if cfg.get("device"):
        parts.append(str(cfg["device"]))
    return " · ".join(parts) or str(cfg.get("model") or cfg.get("generator") or "?")


def run_facts(meta: dict, heads: list[dict]) -> pd.DataFrame:
    """Which data, model and settings made the run (from run.json), as a two-column table."""
    cfg = meta.get("config") or {}
    splits = meta.get("splits") or {}
    n_grid = sum(h.get("kind") == "grid" for h in heads)
    facts = {
        "Data": meta.get("source", "?"),
        "Splits (drives)": " · ".join(f"Dataset {k}: {len(v)}"
                                      for k, v in sorted(splits.items())) or "?",
        "Model": model_line(cfg),
        "Frame rate / horizon": f"{meta.get('fps', FPS)} Hz · m = {meta.get('horizon', HORIZON)} frames",
        "MC-dropout passes": meta.get("mc_passes", "?"),
        "Hazard heads": ", ".join(Threshold.of(h["t_a"], h["t_s"]).label for h in heads
                                  if h.get("kind", "paper") == "paper")
                        + (f" + {n_grid} grid heads" if n_grid else ""),
    }
    return pd.DataFrame({"": list(facts), " ": [str(v) for v in facts.values()]}).set_index("")


# -- frame explorer -------------------------------------------------------------------------------
def strip_caption(offset: int) -> str:
    """Caption of a strip frame ``offset`` frames from now: t (now), t − 0.75 s, t + 1 s."""
    if offset == 0:
        return "**t (now)**"
    return f"t − {-offset / FPS:.2f} s" if offset < 0 else f"t + {offset / FPS:g} s"


def frame_line(drive_id: str, time_s: float, failed: bool, steer_err_deg: float,
               speed_err_kmh: float, threshold: Threshold, p_hazard: float | None) -> str:
    """The explorer's line on the current frame: actual verdict, errors, predictor's P."""
    return (f"**{drive_id}** at **{time_s:.2f} s** — actual: "
            + (":red[**Hazardous**]" if failed else ":green[**Safe**]")
            + f" (errors {steer_err_deg:.1f}°, {speed_err_kmh:.1f} km/h at {threshold.label})"
            + ("" if p_hazard is None else f" · predictor P(hazardous) = **{p_hazard:.2f}**"))


def gallery_caption(pick) -> str:
    """Caption of one Fig. 6 gallery frame (a row of ``RunAnalysis.gallery``)."""
    return (f"**{pick['verdict']}, {pick['confidence']} confidence** · {pick['drive_id']} at "
            f"{pick['t']:.2f} s · P = {pick['p_hazard']:.2f} · actually "
            + ("failed" if pick["failed"] else "safe"))
