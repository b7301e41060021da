"""OpenCV overlays for the frame strip (the paper's Fig. 6 look), and the app's icon.

Human (blue) versus model (green) steering as a wheel gauge, speed as two bars, the hazard
confidence as a bar and the predictor's Safe/Hazardous verdict as a badge that says it is a
prediction ("predicted Hazardous", "P 0.50"): what actually happened is the page's text, never
the badge. RGB uint8 in, RGB uint8 out.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .present import HAZARD_RGB as HAZARD, HUMAN_RGB as HUMAN, SAFE_RGB as SAFE

MODEL = (30, 190, 70)     # RGB; the network's gauge (brighter than in the plots, on dark)
INK = (245, 245, 245)
SHADE = (20, 20, 20)
MIN_WIDTH = 320           # frames are upscaled to this so the text stays readable
MAX_WIDTH = 640           # and large camera frames downscaled (the strip shows several)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _text(img, text, org, scale, colour=INK, thickness=1):
    """Text with a dark drop shadow, readable on any frame."""
    cv2.putText(img, text, (org[0] + 1, org[1] + 1), FONT, scale, SHADE, thickness + 1, cv2.LINE_AA)
    cv2.putText(img, text, org, FONT, scale, colour, thickness, cv2.LINE_AA)


def _panel(img, x0, y0, x1, y1, alpha=0.55):
    """Darken a rectangle so gauges read on bright frames."""
    x0, y0 = max(0, x0), max(0, y0)
    roi = img[y0:y1, x0:x1]
    roi[:] = (roi.astype(np.float32) * (1 - alpha)).astype(np.uint8)


def hazard_colour(p: float) -> tuple[int, int, int]:
    """Green (0) → amber (0.5) → red (1)."""
    p = min(max(float(p), 0.0), 1.0)
    amber = np.array((235, 170, 20))
    a, b = (np.array(SAFE), amber) if p < 0.5 else (amber, np.array(HAZARD))
    f = p * 2 if p < 0.5 else (p - 0.5) * 2
    return tuple(int(v) for v in a + (b - a) * f)


def _wheel(img, centre, radius, steer_deg, steer_pred_deg, scale):
    """Steering wheel gauge: a ring with one spoke per driver, turned by the wheel angle as a real
    wheel turns (positive = left = anticlockwise on screen; a full turn is 360°, so the
    numbers beside the gauge tell −490° from −130°)."""
    cx, cy = centre
    cv2.circle(img, centre, radius + 3, SHADE, -1, cv2.LINE_AA)
    cv2.circle(img, centre, radius, (200, 200, 200), max(1, radius // 10), cv2.LINE_AA)
    for angle, colour in ((steer_deg, HUMAN), (steer_pred_deg, MODEL)):
        a = math.radians(float(angle))
        tip = (int(round(cx - radius * math.sin(a))), int(round(cy - radius * math.cos(a))))
        cv2.line(img, centre, tip, colour, max(2, radius // 6), cv2.LINE_AA)
    cv2.circle(img, centre, max(2, radius // 6), (200, 200, 200), -1, cv2.LINE_AA)


def _speed_bars(img, x0, y_bottom, height, speed_kmh, speed_pred_kmh, scale):
    top = max(130.0, speed_kmh, speed_pred_kmh)
    bw = max(6, int(10 * scale))
    for i, (v, colour) in enumerate(((speed_kmh, HUMAN), (speed_pred_kmh, MODEL))):
        x = x0 + i * (bw + 3)
        cv2.rectangle(img, (x, y_bottom - height), (x + bw, y_bottom), (70, 70, 70), -1)
        h = int(round(height * max(0.0, v) / top))
        cv2.rectangle(img, (x, y_bottom - h), (x + bw, y_bottom), colour, -1)


def draw_overlay(frame: np.ndarray, *, steer_deg: float, steer_pred_deg: float,
                 speed_kmh: float, speed_pred_kmh: float, p_hazard: float | None = None,
                 caption: str | None = None, highlight: bool = False) -> np.ndarray:
    """One frame with its gauges.

    ``p_hazard``: the predictor's P(Hazardous) (badge "predicted Hazardous" when ≥ 0.5, else
    "predicted Safe"); None draws no verdict. ``caption``: a line at the bottom (e.g. "t − 0.75 s"). ``highlight`` frames the
    image in white (the selected time).
    """
    img = np.ascontiguousarray(frame[..., :3], dtype=np.uint8)
    h, w = img.shape[:2]
    if w < MIN_WIDTH or w > MAX_WIDTH:
        target = MIN_WIDTH if w < MIN_WIDTH else MAX_WIDTH
        img = cv2.resize(img, (target, int(round(h * target / w))),
                         interpolation=cv2.INTER_LINEAR if w < target else cv2.INTER_AREA)
        h, w = img.shape[:2]
    else:
        img = img.copy()
    s = w / 480.0  # sizes are laid out for a 480 px wide frame
    pad = int(8 * s)
    fs = 0.5 * s

    # top: verdict badge + hazard confidence bar
    if p_hazard is not None and p_hazard == p_hazard:
        _panel(img, 0, 0, w, int(34 * s))
        hazardous = p_hazard >= 0.5
        label = "predicted " + ("Hazardous" if hazardous else "Safe")
        (tw, th), _ = cv2.getTextSize(label, FONT, fs * 1.1, max(1, int(2 * s)))
        colour = HAZARD if hazardous else SAFE
        cv2.rectangle(img, (pad - 3, pad - 3), (pad + tw + 6, pad + th + 6), colour, -1)
        cv2.putText(img, label, (pad + 2, pad + th + 1), FONT, fs * 1.1, INK,
                    max(1, int(2 * s)), cv2.LINE_AA)
        bx0, bx1 = pad + tw + int(14 * s), w - pad - int(56 * s)
        by0, by1 = pad, pad + th + 3
        cv2.rectangle(img, (bx0, by0), (bx1, by1), (90, 90, 90), -1)
        cv2.rectangle(img, (bx0, by0), (bx0 + int((bx1 - bx0) * p_hazard), by1),
                      hazard_colour(p_hazard), -1)
        mid = (bx0 + bx1) // 2
        cv2.line(img, (mid, by0 - 2), (mid, by1 + 2), INK, 1)
        _text(img, f"P {p_hazard:.2f}", (bx1 + int(2 * s), by1), fs * 0.9)

    # bottom: wheel gauge, speed bars, values
    panel_h = int(78 * s)
    _panel(img, 0, h - panel_h, w, h)
    radius = int(28 * s)
    centre = (pad + radius + 2, h - panel_h // 2)
    _wheel(img, centre, radius, steer_deg, steer_pred_deg, s)
    tx = centre[0] + radius + int(12 * s)
    _text(img, f"human {steer_deg:+.1f} deg", (tx, h - panel_h + int(28 * s)), fs, HUMAN_LIGHT)
    _text(img, f"model {steer_pred_deg:+.1f} deg", (tx, h - panel_h + int(52 * s)), fs, MODEL_LIGHT)
    bars_x = w - pad - int(130 * s)
    _speed_bars(img, bars_x, h - int(8 * s), panel_h - int(16 * s), speed_kmh, speed_pred_kmh, s)
    vx = bars_x + int(30 * s)
    _text(img, f"{speed_kmh:.0f} km/h", (vx, h - panel_h + int(28 * s)), fs, HUMAN_LIGHT)
    _text(img, f"{speed_pred_kmh:.0f} km/h", (vx, h - panel_h + int(52 * s)), fs, MODEL_LIGHT)
    if caption:
        (cw, _), _ = cv2.getTextSize(caption, FONT, fs, 1)
        _text(img, caption, ((w - cw) // 2, h - panel_h - int(8 * s)), fs)
    if highlight:
        cv2.rectangle(img, (0, 0), (w - 1, h - 1), INK, max(2, int(4 * s)))
    return img


HUMAN_LIGHT = (120, 170, 255)   # the text versions of the two colours, lighter to read on dark
MODEL_LIGHT = (110, 230, 130)


def placeholder_frame(width: int, height: int, text: str = "no video for this frame") -> np.ndarray:
    """A neutral grey frame for runs without video, so the gauges still show."""
    img = np.full((height, width, 3), 96, dtype=np.uint8)
    s = width / 480.0
    (tw, th), _ = cv2.getTextSize(text, FONT, 0.6 * s, 1)
    _text(img, text, ((width - tw) // 2, (height + th) // 2 - int(20 * s)), 0.6 * s)
    return img


def frame_with_gauges(frame: np.ndarray | None, signals: dict, *, p_hazard: float | None = None,
                      highlight: bool = False) -> np.ndarray:
    """:func:`draw_overlay` of one frame's ``signals`` (steer_deg, steer_pred_deg, speed_kmh,
    speed_pred_kmh) on its camera frame, or on a placeholder when there is no video."""
    base = frame if frame is not None else placeholder_frame(480, 270)
    return draw_overlay(base, **signals, p_hazard=p_hazard, highlight=highlight)


def app_icon(size: int = 64) -> bytes:
    """The app's favicon as PNG bytes, drawn here so that nothing is fetched: a red wheel."""
    img = np.full((size, size, 3), 255, dtype=np.uint8)
    c, r = (size // 2, size // 2), int(size * 0.4)
    cv2.circle(img, c, r, HAZARD, max(2, size // 10), cv2.LINE_AA)
    for a in (90, 210, 330):
        t = math.radians(a)
        cv2.line(img, c, (int(c[0] + r * math.cos(t)), int(c[1] - r * math.sin(t))), HAZARD,
                 max(2, size // 12), cv2.LINE_AA)
    cv2.circle(img, c, max(2, size // 9), HAZARD, -1, cv2.LINE_AA)
    return cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))[1].tobytes()
