"""Save docs/contact_sheet.png: what the simulated front camera sees, hazards first.

Columns: a parked car in the lane, road works, a car cutting in (blinker lit), cross traffic at
an unsignalled junction, a pedestrian stepping out, an amber light, a lead vehicle braking hard —
each picked from simulated drives by its scene truth a few seconds before it matters. Rows: the
same scenes by day, at night, in rain, in fog and at dusk against a low sun. The white frame in
each tile marks the 270×270 centre crop the models see.

    python docs/make_contact_sheet.py [--seed 0] [--out docs/contact_sheet.png]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

COLUMNS = ("parked car", "road works", "cut-in", "cross traffic", "pedestrian", "amber light",
           "lead braking")
ROWS = (("day", dict(light=1.0)), ("night", dict(light=0.0)),
        ("rain", dict(light=0.9, rain=0.9)), ("fog", dict(light=0.85, fog=0.55)),
        ("low sun", dict(light=0.5, glare=0.85, sun_rel_rad=0.3)))
SCALE = 0.75  # tiles at 360×202


def _near(f, kind, lo, hi, test=lambda o: True) -> np.ndarray:
    """Per frame: an object of ``kind`` (passing ``test``) between lo and hi metres ahead."""
    out = np.zeros(len(f.pose), bool)
    for i, (objs, (x, y, h)) in enumerate(zip(f.objects, f.pose)):
        for o in objs:
            if o[0] == kind and test(o):
                ahead = (o[1] - x) * np.cos(h) + (o[2] - y) * np.sin(h)
                out[i] |= lo < ahead < hi
    return out


def pick_frames(frames_list) -> dict:
    """(drive, frame) for each column, chosen by the scene truth."""
    best = {}
    for d, (path, f) in enumerate(frames_list):
        t = f.table
        hz, ob, lead = t["scene_hazard"], t["scene_obstacle_m"], t["scene_lead_dist_m"]
        calm = np.abs(t["steer_deg"]) < 40
        blink = lambda o: int(o[4]) & 6  # noqa: E731
        cand = {
            "parked car": (hz == "parked") & (ob > 8) & (ob < 18) & calm,
            "road works": (hz == "roadworks") & (ob > 10) & (ob < 22) & calm,
            "cut-in": (hz == "cut_in") & calm & (_near(f, "car", 8, 22, blink)
                                                  | _near(f, "parked", 8, 22, blink)),
            "cross traffic": (hz == "cross_traffic") & _near(f, "xcar", 6, 25),
            "pedestrian": t["scene_pedestrian_on_road"] & _near(f, "ped", 7, 16, lambda o: o[4]),
            "amber light": (t["scene_signal"] == "amber") & _near(f, "signal", 15, 35) & calm,
            "lead braking": t["scene_lead_brake"] & (lead > 7) & (lead < 16) & calm,
        }
        for name, ok in cand.items():
            idx = np.flatnonzero(np.asarray(ok))
            if len(idx) and name not in best:
                best[name] = (d, int(idx[len(idx) // 2]))
    return best


def main() -> None:
    import cv2
    import networkx as nx

    from drivefail_core.world.camera import H, W, Camera
    from drivefail_core.world.driver import simulate
    from drivefail_core.world.generate import drive_rng
    from drivefail_core.world.network import load_network

    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "contact_sheet.png"))
    args = ap.parse_args()

    net = load_network()
    graph = net.graph()
    nodes = sorted(max(nx.strongly_connected_components(graph), key=len))
    sims, best = [], {}
    for i in range(16):
        sims.append(simulate(net, graph, nodes, 6.0, drive_rng(args.seed, i)))
        best = pick_frames(sims)
        if len(best) == len(COLUMNS):
            break
    cam = Camera(net)
    tw, th = int(W * SCALE), int(H * SCALE)
    label_h, gap, left = 26, 4, 70
    sheet = np.full((len(ROWS) * (th + gap) + label_h, len(COLUMNS) * (tw + gap) + left, 3), 255,
                    np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for c, name in enumerate(COLUMNS):
        cv2.putText(sheet, name, (left + c * (tw + gap) + 8, 19), font, 0.55, (30, 30, 30), 1,
                    cv2.LINE_AA)
    for r, (rname, cond) in enumerate(ROWS):
        y0 = label_h + r * (th + gap)
        cv2.putText(sheet, rname, (6, y0 + th // 2), font, 0.5, (30, 30, 30), 1, cv2.LINE_AA)
        for c, name in enumerate(COLUMNS):
            if name not in best:
                continue
            d, i = best[name]
            f = sims[d][1]
            img = cam.render(f.pose[i], f.objects[i], frame_index=i, **cond)
            cv2.rectangle(img, ((W - H) // 2, 0), ((W + H) // 2 - 1, H - 1), (255, 255, 255), 1)
            img = cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
            x0 = left + c * (tw + gap)
            sheet[y0:y0 + th, x0:x0 + tw] = img
            t = f.table
            cap = f"{t['steer_deg'][i]:+.0f} deg  {t['speed_kmh'][i]:.0f} km/h"
            for col, wd in (((0, 0, 0), 3), ((255, 255, 255), 1)):
                cv2.putText(sheet, cap, (x0 + 6, y0 + th - 8), font, 0.4, col, wd, cv2.LINE_AA)
    cv2.imwrite(args.out, sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {args.out} ({sheet.shape[1]}×{sheet.shape[0]}); scenes: {best}")


if __name__ == "__main__":
    main()
