"""One home for the numbers every module shares: the sample rate, the horizon, the window
length, the paper's thresholds and the hazard-head grid, and the :class:`Threshold` value type.

Definitions are in ``docs/design.md``; import from here, never restate a value.
"""
from __future__ import annotations

from typing import NamedTuple

FPS = 4                                # f: every drive is resampled to this rate (Hz)
FRAME_S = 1.0 / FPS                    # one sample period (s)
K = 4                                  # frames (and past signal samples) per model window
FIRST_T = K                            # first row of a drive with k past samples (eq. 1)
HORIZON_S = 2.0                        # failures are predicted this far ahead
HORIZON = int(round(HORIZON_S * FPS))  # m: the horizon in frames (8)
METRICS_HORIZONS_S = (1, 2, 3)         # warning metrics are reported at these horizons (s)
# Score columns of frames.parquet beside a paper head's column c (docs/run-store.md)
SIGNALS_PREFIX = "signals_"  # the signals-only predictor's column of head c: signals_ + c
NOW_PREFIX = "now_"  # a "now" head's column (a failure at t itself): now_ + c, signals_now_ + c
ONSET_PREFIX = "onset_"  # an "onset" head's (a fresh onset at t): onset_ + c, signals_onset_ + c
# the learned scores of a paper threshold: method name, prefix of its column to the head's
LEARNED_COLUMNS = (("learned", ""), ("signals_only", SIGNALS_PREFIX), ("learned_now", NOW_PREFIX),
                   ("signals_only_now", SIGNALS_PREFIX + NOW_PREFIX),
                   ("learned_onset", ONSET_PREFIX),
                   ("signals_only_onset", SIGNALS_PREFIX + ONSET_PREFIX))
ENSEMBLE_COLUMN = "ensemble_score"  # a deep ensemble's disagreement, when one was trained


class Threshold(NamedTuple):
    """A failure threshold [T_a °, T_s km/h]: a frame fails when |A − Â| ≥ T_a or |S − Ŝ| ≥ T_s.

    A tuple, so ``t_a, t_s = th`` and ``th == (5.0, 2.0)`` keep working.
    """

    t_a_deg: float
    t_s_kmh: float

    @classmethod
    def of(cls, t_a_deg, t_s_kmh) -> "Threshold":
        return cls(float(t_a_deg), float(t_s_kmh))

    @property
    def label(self) -> str:
        """``[5°, 2 km/h]`` — the one way a threshold is written for people."""
        return f"[{self.t_a_deg:g}°, {self.t_s_kmh:g} km/h]"

    @property
    def column(self) -> str:
        """``hazard_ta5_ts2`` — the run store's column of this threshold's hazard head."""
        return f"hazard_ta{self.t_a_deg:g}_ts{self.t_s_kmh:g}".replace(".", "p")

    def isclose(self, t_a_deg, t_s_kmh) -> bool:
        return (abs(self.t_a_deg - float(t_a_deg)) <= 1e-9 * max(1.0, abs(self.t_a_deg))
                and abs(self.t_s_kmh - float(t_s_kmh)) <= 1e-9 * max(1.0, abs(self.t_s_kmh)))


# The paper's three thresholds (Fig. 3, Table 2), tightest to loosest.
PAPER_THRESHOLDS = (Threshold(5.0, 2.0), Threshold(7.0, 3.0), Threshold(10.0, 5.0))
# The grid head's thresholds: log-ish spacing over the app's sliders.
GRID_T_A_DEG = (2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 15.0, 20.0)
GRID_T_S_KMH = (1.0, 2.0, 3.0, 4.0, 5.0, 7.0, 10.0)

# Hotspots (drivefail_core.hotspots): road cells are H3 hexagons of this resolution (~66 m edge)
# when the h3 package is installed, else squares of HOTSPOT_GRID_M metres.
HOTSPOT_H3_RES = 10
HOTSPOT_GRID_M = 100.0
ALARM_BUDGET = 0.25     # the "warned" columns of hotspots, causes and episodes: top-25 % alarms
WILSON_Z = 1.959963984540054  # the normal quantile of a 95 % two-sided interval

# The run store's frames dataset (docs/run-store.md): whole drives per file, files of at most
# this many rows (a longer drive gets a file of its own), row groups of at most this many rows.
FRAME_PART_ROWS = 1_000_000
FRAME_ROW_GROUP_ROWS = 65_536
