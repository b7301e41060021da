"""Light and weather along a drive: smooth processes at 4 Hz, never abrupt switches.

Each drive passes through stretches of 1.5–3.5 minutes, each with a target light (day / dusk /
night) and weather (clear / rain / fog / a low sun); the targets are blended with a Gaussian of
about half a minute, so rain starts as a drizzle and thickens, fog rolls in, dusk falls. What the
camera draws (``camera.py``) and what the human driver perceives (``driver.py``) both come from
these intensities: ``daylight`` (1 day, 0.45 dusk, 0 night), ``rain`` and ``fog`` (0–1) and the
strength of a low sun at azimuth ``sun_az`` (glare where it is in front of the car).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..constants import FPS

LIGHTS = ("day", "dusk", "night")
LIGHT_LEVEL = {"day": 1.0, "dusk": 0.45, "night": 0.0}
WEATHERS = ("clear", "rain", "fog", "glare")
TRANSITION_S = (20.0, 35.0)  # Gaussian sigma of the blend: light changes slower than weather


def smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 (sigma in samples), edges held."""
    if sigma <= 0:
        return x
    r = int(3 * sigma) + 1
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.concatenate([np.repeat(x[:1], r, axis=0), x, np.repeat(x[-1:], r, axis=0)])
    if x.ndim == 1:
        return np.convolve(pad, k, mode="valid")
    return np.stack([np.convolve(pad[:, j], k, mode="valid") for j in range(x.shape[1])], axis=1)


def light_label(daylight: np.ndarray) -> np.ndarray:
    """``scene_light``: day above 0.7, dusk above 0.2, else night."""
    return np.where(daylight >= 0.7, "day", np.where(daylight >= 0.2, "dusk", "night"))


def visibility_m(rain, fog, daylight) -> np.ndarray:
    """How far a hazard can be made out: fog shortens it most, rain and darkness somewhat."""
    rain, fog, daylight = (np.asarray(x, float) for x in (rain, fog, daylight))
    return (35.0 + 400.0 * (1 - fog) ** 2) * (1 - 0.3 * rain) * (0.55 + 0.45 * daylight)


@dataclass
class Conditions:
    """Per frame (4 Hz): light and weather intensities, all smooth in time."""

    daylight: np.ndarray   # 1 day, 0.45 dusk, 0 night
    rain: np.ndarray       # 0..1
    fog: np.ndarray        # 0..1
    sun: np.ndarray        # 0..1 strength of a low sun (clear sky)
    sun_az: np.ndarray     # rad, world azimuth of that sun

    def glare(self, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(glare 0..1, sun azimuth relative to the heading): the sun is bright in front only."""
        rel = np.angle(np.exp(1j * (self.sun_az - heading)))
        return self.sun * np.clip(np.cos(rel), 0, 1) ** 1.5, rel

    def degraded(self, glare: np.ndarray) -> np.ndarray:
        """0..1: how much the weather and light spoil the view (the human's and the camera's)."""
        return np.clip(np.maximum.reduce([self.rain * 0.8, self.fog, glare * 0.9,
                                          (0.45 - self.daylight) / 0.45 * 0.4]), 0, 1)

    def weather_label(self, glare: np.ndarray) -> np.ndarray:
        """``scene_weather``: the strongest of rain, fog and glare above 0.25, else clear."""
        stack = np.stack([np.full_like(self.rain, 0.25), self.rain, self.fog, glare])
        return np.asarray(WEATHERS)[stack.argmax(axis=0)]


def draw_conditions(n_frames: int, rng) -> Conditions:
    light_t, rain_t, fog_t, sun_t = (np.zeros(n_frames) for _ in range(4))
    az = np.zeros((n_frames, 2))
    i = 0
    while i < n_frames:
        j = min(n_frames, i + int(rng.uniform(90, 210) * FPS))
        light = LIGHTS[rng.choice(3, p=[0.45, 0.22, 0.33])]
        weather = WEATHERS[rng.choice(4, p=[0.3, 0.27, 0.15, 0.28])]
        if weather == "glare" and light == "night":
            weather = "clear"
        a = rng.uniform(-np.pi, np.pi)
        light_t[i:j] = LIGHT_LEVEL[light]
        rain_t[i:j] = rng.uniform(0.45, 1.0) if weather == "rain" else 0.0
        fog_t[i:j] = rng.uniform(0.35, 1.0) if weather == "fog" else 0.0
        sun_t[i:j] = rng.uniform(0.6, 1.0) if weather == "glare" else 0.0
        az[i:j] = np.cos(a), np.sin(a)
        i = j
    weather_sigma, light_sigma = (s * FPS for s in TRANSITION_S)
    az = smooth(az, weather_sigma)
    daylight = np.clip(smooth(light_t, light_sigma), 0, 1)
    # a low sun needs daylight and a clear sky
    sun = np.clip(smooth(sun_t, weather_sigma), 0, 1) * np.clip(daylight / 0.45, 0, 1)
    return Conditions(daylight=daylight, rain=np.clip(smooth(rain_t, weather_sigma), 0, 1),
                      fog=np.clip(smooth(fog_t, weather_sigma), 0, 1), sun=sun,
                      sun_az=np.arctan2(az[:, 1], az[:, 0]))
