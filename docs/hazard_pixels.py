"""How large is a hazard in the model's input two seconds before the failure it causes?

For every fresh onset of a run's Dataset 3 (``frames.parquet``; the driving model's failures,
per paper threshold) whose frame names a hazard with a distance in the scene truth — an
obstruction (``parked``, ``roadworks``: ``scene_obstacle_m``) or a vehicle ahead
(``lead_brake``, ``traffic``, ``cut_in``: ``scene_lead_dist_m``) — the distance at the frame
2 s (8 frames) earlier, what the 64-px input the ``cpu`` preset feeds the model shows of it
there (pinhole: ``world/camera.py``'s focal length of 330 px at 480 × 270, the centre square
of 270 px resized to 72 and cropped to 64, so 88 px; the objects' sizes as drawn there) and
what a 128-px input would. Median [quartiles] per kind. Markdown.

    python docs/hazard_pixels.py RUN_FOLDER       # e.g. DATA_ROOT/runs/demo
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivefail_core import failure_flags  # noqa: E402
from drivefail_core.constants import HORIZON, PAPER_THRESHOLDS  # noqa: E402
from drivefail_core.events import fresh_onsets  # noqa: E402
from drivefail_core.world.camera import F_PX, H  # noqa: E402

F64 = F_PX * 72 / H  # the focal length in the 64-px input: 88 px
# what the camera draws (world/camera.py), width × height in metres
OBJECTS = {"parked": ("parked car", 1.8, 1.45, "scene_obstacle_m"),
           "roadworks": ("cone", 0.36, 0.72, "scene_obstacle_m"),
           "lead_brake": ("car ahead", 1.8, 1.45, "scene_lead_dist_m"),
           "traffic": ("car ahead", 1.8, 1.45, "scene_lead_dist_m"),
           "cut_in": ("car ahead", 1.8, 1.45, "scene_lead_dist_m")}
LAMP_M = 0.11  # a braking rear lamp's radius


def q(x: np.ndarray, fmt: str = "{:.1f}") -> str:
    if len(x) == 0:
        return "—"
    a, b, c = np.percentile(x, [25, 50, 75])
    return f"{fmt.format(b)} [{fmt.format(a)}–{fmt.format(c)}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    a = ap.parse_args()
    f = pd.read_parquet(Path(a.run) / "frames").reset_index(drop=True)
    drive = pd.factorize(f["drive_id"])[0]
    # the row 2 s before, in the same drive and 8 frames earlier
    before = np.arange(len(f)) - HORIZON
    ok = (before >= 0) & (drive == drive[np.maximum(before, 0)]) & \
        (f["frame"].to_numpy() - f["frame"].to_numpy()[np.maximum(before, 0)] == HORIZON)
    print(f"Fresh onsets of Dataset 3 ({f['drive_id'].nunique()} drives) by hazard, 2 s before "
          f"the onset: distance, speed, and the object's width × height in pixels at the 64-px "
          f"input (focal {F64:.0f} px) and at 128 px; a braking lamp's radius at 64 px is "
          f"{F64 * LAMP_M:.1f} px × (1 m / distance). Median [quartiles]\n")
    print("| threshold | hazard (object) | onsets | distance 2 s before (m) | speed (km/h) | "
          "width × height at 64 px | at 128 px | at 64 px with ≥ 4 px width |")
    print("|---|---|---|---|---|---|---|---|")
    for th in PAPER_THRESHOLDS:
        g = failure_flags(f["steer_deg"], f["steer_pred_deg"], f["speed_kmh"],
                          f["speed_pred_kmh"], th.t_a_deg, th.t_s_kmh)
        on = fresh_onsets(np.asarray(g), drive) & ok
        for kind, (obj, w, h, col) in OBJECTS.items():
            rows = np.flatnonzero(on & (f["scene_hazard"] == kind).to_numpy())
            d = f[col].to_numpy()[rows - HORIZON]
            d = d[(d > 0.5) & (d < 250)]
            v = f["speed_kmh"].to_numpy()[rows - HORIZON]
            wp, hp = F64 * w / np.maximum(d, 0.5), F64 * h / np.maximum(d, 0.5)
            print(f"| {th.label} | {kind} ({obj}) | {len(rows)} ({len(d)} with a distance) | "
                  f"{q(d)} | {q(v)} | {q(wp)} × {q(hp)} | {q(2 * wp)} × {q(2 * hp)} | "
                  f"{100 * (wp >= 4).mean() if len(d) else 0:.0f} % |")


if __name__ == "__main__":
    main()
