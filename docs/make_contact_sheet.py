"""Save docs/contact_sheet.png: what the simulated front camera sees.

Columns: straight road, sharp corner, approaching an intersection, lead vehicle braking,
pedestrian crossing — picked from simulated drives by their scene truth. Rows: the same five
scenes by day, at night and in rain (and a fourth row at dusk with a low sun). The white frame
in each tile marks the 270×270 centre crop the models see.

    python docs/make_contact_sheet.py [--seed 0] [--out docs/contact_sheet.png]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

COLUMNS = ("straight", "corner", "intersection", "lead vehicle", "pedestrian")
ROWS = (("day", dict(light="day")), ("night", dict(light="night")),
        ("rain", dict(light="day", rain=True)), ("dusk, low sun", dict(light="dusk", glare=0.8)))


def pick_frames(frames_list) -> dict:
    """(drive, frame) for each column, chosen by the scene truth."""
    best = {}
    for d, (path, f) in enumerate(frames_list):
        t = f.table
        curv, dist = np.abs(t["scene_curvature_1pm"]), t["scene_dist_to_intersection_m"]
        lead, ped, v = t["scene_lead_dist_m"], t["scene_pedestrian"], t["speed_kmh"]
        has_signal = np.array([any(o[0] == "signal" for o in objs) for objs in f.objects])
        has_car = np.array([any(o[0] in ("car", "oncoming") for o in objs) for objs in f.objects])
        has_ped = np.array([any(o[0] == "ped" and o[4] for o in objs) for objs in f.objects])
        cand = {
            "straight": (curv < 0.004) & (dist > 45) & ~has_car & ~has_ped & (v > 20) & ~has_signal,
            "corner": (np.abs(t["steer_deg"]) > 200) & ~has_car & ~has_ped,
            "intersection": (dist > 9) & (dist < 16) & (t["scene_turn"] != "straight")
            & ~has_car & ~has_ped,
            "lead vehicle": (lead > 7) & (lead < 13) & (v > 2),
            "pedestrian": ped & has_ped & ~has_car,
        }
        for name, ok in cand.items():
            idx = np.flatnonzero(ok)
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
    for i in range(12):
        sims.append(simulate(net, graph, nodes, 6.0, drive_rng(args.seed, i)))
        best = pick_frames(sims)
        if len(best) == len(COLUMNS):
            break
    cam = Camera(net)
    label_h, gap = 26, 4
    sheet = np.full((len(ROWS) * (H + gap) + label_h, len(COLUMNS) * (W + gap) + 90, 3), 255,
                    np.uint8)
    for c, name in enumerate(COLUMNS):
        x0 = 90 + c * (W + gap)
        cv2.putText(sheet, name, (x0 + 8, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.62, (30, 30, 30), 1,
                    cv2.LINE_AA)
    for r, (rname, cond) in enumerate(ROWS):
        y0 = label_h + r * (H + gap)
        cv2.putText(sheet, rname.split(",")[0], (6, y0 + H // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                    (30, 30, 30), 1, cv2.LINE_AA)
        for c, name in enumerate(COLUMNS):
            if name not in best:
                continue
            d, i = best[name]
            f = sims[d][1]
            kw = dict(cond)
            if "glare" in kw:  # put the low sun a little off the direction of travel
                kw["sun_rel_rad"] = 0.35
            img = cam.render(f.pose[i], f.objects[i], frame_index=i, **kw)
            x0 = 90 + c * (W + gap)
            # the models' view: the 270x270 centre crop
            cv2.rectangle(img, ((W - H) // 2, 0), ((W + H) // 2 - 1, H - 1), (255, 255, 255), 1)
            sheet[y0:y0 + H, x0:x0 + W] = img
            t = f.table
            cap = f"{t['steer_deg'][i]:+.0f} deg  {t['speed_kmh'][i]:.0f} km/h"
            cv2.putText(sheet, cap, (x0 + 6, y0 + H - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                        (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(sheet, cap, (x0 + 6, y0 + H - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                        (255, 255, 255), 1, cv2.LINE_AA)
    cv2.imwrite(args.out, sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {args.out} ({sheet.shape[1]}×{sheet.shape[0]}); scenes: {best}")


if __name__ == "__main__":
    main()
