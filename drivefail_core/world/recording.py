"""What the car's logger records: the human's true steering and speed as a CAN bus delivers them.

The driver model runs at 20 Hz. A real log is not that signal: the steering-angle sensor and the
wheel-speed sensors report on the CAN bus at 50–100 Hz with a little latency, each message carries
a quantised value (0.1° steering, 0.01 km/h speed, as in comma2k19's Toyota logs), the sensor adds
its own jitter, and the logger stamps each message with a few milliseconds of scheduling jitter.
The 4 Hz table is then resampled from those messages, linearly, as the loaders resample any log.
All of it is vectorised numpy, drawn from the drive's Generator.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Sensors:
    """One car's logging set-up (drawn per drive)."""

    can_hz: float          # message rate
    stamp_jitter_s: float  # std of the logger's time stamps
    steer_latency_s: float
    speed_latency_s: float
    steer_noise_deg: float  # sensor jitter per message
    speed_noise_kmh: float
    steer_step_deg: float = 0.1   # CAN quantisation
    speed_step_kmh: float = 0.01

    @classmethod
    def draw(cls, rng) -> "Sensors":
        return cls(can_hz=float(rng.choice([50.0, 80.0, 100.0])),
                   stamp_jitter_s=rng.uniform(0.002, 0.005),
                   steer_latency_s=rng.uniform(0.02, 0.08), speed_latency_s=rng.uniform(0.05, 0.2),
                   steer_noise_deg=rng.uniform(0.0, 0.03), speed_noise_kmh=rng.uniform(0.04, 0.1))


def record(t_true: np.ndarray, steer_deg: np.ndarray, speed_kmh: np.ndarray, frame_t: np.ndarray,
           sensors: Sensors, rng) -> tuple[np.ndarray, np.ndarray]:
    """Steering and speed at ``frame_t`` as logged: CAN messages resampled linearly to 4 Hz."""
    end = frame_t[-1] + 0.1
    t_msg = np.arange(-0.1, end, 1.0 / sensors.can_hz)
    t_msg = np.sort(t_msg + rng.normal(0.0, sensors.stamp_jitter_s, len(t_msg)))
    t_msg += np.arange(len(t_msg)) * 1e-9  # strictly increasing, as a logger's clock
    steer = np.interp(t_msg - sensors.steer_latency_s, t_true, steer_deg)
    speed = np.interp(t_msg - sensors.speed_latency_s, t_true, speed_kmh)
    steer = steer + rng.normal(0.0, sensors.steer_noise_deg, len(t_msg))
    moving = speed > 0.3  # wheel-speed sensors read a clean 0 at a standstill
    speed = np.maximum(speed + rng.normal(0.0, sensors.speed_noise_kmh, len(t_msg)) * moving, 0)
    steer = np.round(steer / sensors.steer_step_deg) * sensors.steer_step_deg
    speed = np.round(speed / sensors.speed_step_kmh) * sensors.speed_step_kmh
    return np.interp(frame_t, t_msg, steer), np.interp(frame_t, t_msg, speed)


def straight_changes(table) -> tuple[np.ndarray, np.ndarray]:
    """The noise floor of a log: 4 Hz changes of steering (°) and speed (km/h) on straights.

    A change counts where both samples are straight driving: |steer| < 5°, faster than 15 km/h,
    and — where the scene is known (``scene_*`` of a simulated drive) — no junction within 30 m,
    no scene hazard and a driven line curving less than 0.002 1/m. ``table`` is a drive's 4 Hz
    signals (a DataFrame or a dict of columns).
    """
    a = np.asarray(table["steer_deg"], float)
    v = np.asarray(table["speed_kmh"], float)
    ok = (np.abs(a) < 5.0) & (v > 15.0)
    if "scene_dist_to_intersection_m" in table:
        ok &= np.asarray(table["scene_dist_to_intersection_m"]) > 30.0
    if "scene_hazard" in table:
        ok &= np.asarray(table["scene_hazard"]) == "none"
    if "scene_curvature_1pm" in table:
        ok &= np.abs(np.asarray(table["scene_curvature_1pm"])) < 0.002
    both = ok[1:] & ok[:-1]
    return np.diff(a)[both], np.diff(v)[both]
