"""Save docs/noise_floor.png: the recording's noise floor, the simulated world against a real log.

Histograms of the 4 Hz changes of steering-wheel angle and of speed on straight stretches
(``world.recording.straight_changes``: |steer| < 5°, faster than 15 km/h; for the simulation also
no junction within 30 m, no scene hazard, a straight driven line), for the real comma2k19 segment
in shared/fixtures and for the demo-size simulation (6 drives × 10 min, seed 0, signals only).
Drawn with OpenCV (no plotting library needed); prints the standard deviations.

    python docs/make_noise_floor.py [--out docs/noise_floor.png]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FIXTURE = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "comma2k19"
REAL, SIM = (170, 120, 40), (30, 120, 240)  # BGR: blue bars (real), orange steps (simulated)
PW, PH, ML, MB, MT = 470, 300, 56, 46, 40  # panel size and margins


def _panel(img, x0, title, unit, real, sim, span):
    import cv2

    step = span / 20
    bins = (np.arange(-20, 22) - 0.5) * step  # 41 bins, one centred on 0
    hr = np.histogram(np.clip(real, -span, span), bins, density=True)[0]
    hs = np.histogram(np.clip(sim, -span, span), bins, density=True)[0]
    top = max(hr.max(), hs.max()) * 1.1
    w, h = PW - ML - 12, PH - MB - MT
    X = lambda v: int(x0 + ML + (v + span) / (2 * span) * w)  # noqa: E731
    Y = lambda d: int(MT + h - d / top * h)  # noqa: E731
    for i, d in enumerate(hr):
        cv2.rectangle(img, (X(bins[i]) + 1, Y(d)), (X(bins[i + 1]) - 1, Y(0)), REAL, -1)
    pts = []
    for i, d in enumerate(hs):
        pts += [(X(bins[i]), Y(d)), (X(bins[i + 1]), Y(d))]
    cv2.polylines(img, [np.array(pts, np.int32)], False, SIM, 2, cv2.LINE_AA)
    cv2.line(img, (X(-span), Y(0)), (X(span), Y(0)), (60, 60, 60), 1)
    cv2.line(img, (X(-span), Y(0)), (X(-span), MT), (60, 60, 60), 1)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for v in np.linspace(-span, span, 5):
        cv2.line(img, (X(v), Y(0)), (X(v), Y(0) + 4), (60, 60, 60), 1)
        cv2.putText(img, f"{v:+.1f}" if v else "0", (X(v) - 14, Y(0) + 18), font, 0.42, (40, 40, 40),
                    1, cv2.LINE_AA)
    cv2.putText(img, f"change per 0.25 s ({unit})", (x0 + ML + w // 2 - 90, PH - 8), font, 0.45,
                (40, 40, 40), 1, cv2.LINE_AA)
    cv2.putText(img, title, (x0 + ML, 24), font, 0.6, (20, 20, 20), 1, cv2.LINE_AA)
    for j, (name, col, x) in enumerate((("comma2k19 (real)", REAL, real), ("simulated", SIM, sim))):
        y = MT + 14 + 18 * j
        cv2.rectangle(img, (x0 + PW - 190, y - 9), (x0 + PW - 176, y + 1), col, -1)
        cv2.putText(img, f"{name}: std {x.std():.2f}", (x0 + PW - 170, y), font, 0.42, (30, 30, 30),
                    1, cv2.LINE_AA)


def main() -> None:
    import cv2

    from drivefail_core import load_drive
    from drivefail_core.world.generate import simulate_dataset
    from drivefail_core.world.recording import straight_changes

    ap = argparse.ArgumentParser(description="noise floor: the demo world (seed 0), a real log")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "noise_floor.png"))
    out = ap.parse_args().out

    (folder,) = sorted(FIXTURE.glob("Example_1/*/40"))
    real_a, real_s = straight_changes(load_drive(folder).signals)
    tables, _ = simulate_dataset(6, 10.0, seed=0)
    got = [straight_changes(t) for t in tables.values()]
    sim_a, sim_s = (np.concatenate([g[k] for g in got]) for k in (0, 1))
    img = np.full((PH, 2 * PW, 3), 255, np.uint8)
    _panel(img, 0, "steering-wheel angle", "deg", real_a, sim_a, 2.0)
    _panel(img, PW, "speed", "km/h", real_s, sim_s, 2.0)
    cv2.imwrite(out, img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {out}")
    print(f"steering: real std {real_a.std():.3f}° (n={len(real_a)}), simulated {sim_a.std():.3f}° "
          f"(n={len(sim_a)}), ratio {sim_a.std() / real_a.std():.2f}")
    print(f"speed:    real std {real_s.std():.3f} km/h, simulated {sim_s.std():.3f} km/h, "
          f"ratio {sim_s.std() / real_s.std():.2f}")


if __name__ == "__main__":
    main()
