"""The front camera: a pinhole at 1.4 m looking along the driven line, drawn with OpenCV.

Ground layers (sidewalks, roads, markings, zebra crossings) are flat polygons from the network,
culled by distance, clipped at the near plane and filled in one ``cv2.fillPoly`` call per layer.
Everything standing up — building walls (extruded OSM footprints, split into short pieces),
vehicles (with brake lights and blinkers), pedestrians, traffic lights, parked cars, cones,
barriers and road-works signs — is a set of vertical quads, projected together with numpy and
painted far to near. Light and weather are continuous (``conditions.py``) and act on the frame:
daylight blends day, dusk and night (darkness outside the headlight cone, lamps lit), fog fades
the ground by distance row by row and every object by its depth, rain washes out contrast,
blurs and streaks in proportion to its intensity, a low sun blooms and blinds. All of it is
deterministic for a frame index.
"""
from __future__ import annotations

import numpy as np

from .network import RoadNetwork

W, H = 480, 270
F_PX = 330.0                # focal length: 72° horizontal field of view, like a dashcam
CX, CY = W / 2, 112.0       # horizon a little above the middle: more road in view
CAM_H_M = 1.4
NEAR_M, FAR_M = 0.8, 130.0
WALL_FAR_M = 95.0
GROUND_FLOOR_M = 3.6
LAMP_FAR_M = 70.0
REUSE_M = 15.0              # candidate sets are refreshed after this much travel
_SHIFT = 2                   # sub-pixel vertex precision for cv2 fills
_S = float(1 << _SHIFT)

# BGR day colours; dusk and night derive from them
GROUND = (96, 128, 118)
LAYERS = (("sidewalk", (160, 164, 166)), ("road", (82, 82, 84)),
          ("marking", (232, 234, 234)), ("zebra", (228, 230, 230)))
CAR_COLORS = np.array([[40, 40, 170], [170, 120, 40], [200, 200, 200], [40, 40, 40],
                       [60, 140, 60], [40, 150, 210]], dtype=float)
SHIRT_COLORS = np.array([[40, 40, 200], [200, 90, 30], [30, 160, 200], [160, 60, 160],
                         [50, 160, 50], [220, 220, 220]], dtype=float)
TINT = {"day": np.array([1.0, 1.0, 1.0]), "dusk": np.array([0.55, 0.66, 0.86]),
        "night": np.array([0.95, 0.95, 0.95])}
SKY = {"day": ((225, 180, 120), (240, 222, 205)), "dusk": ((120, 70, 60), (80, 150, 245)),
       "night": ((22, 12, 8), (45, 32, 26))}
HAZE = {"day": np.array([232, 218, 205.0]), "dusk": np.array([90, 140, 210.0]),
        "night": np.array([30, 25, 22.0])}


LIGHT_LEVEL = {"day": 1.0, "dusk": 0.45, "night": 0.0}
FOG_COLOR = np.array([205, 205, 200.0])  # BGR: a bright grey, dimmed with the light
CONE, WHITE, BARRIER_RED = (20, 110, 245), (235, 235, 235), (40, 40, 200)
SIGN_COLOR = (20, 170, 245)
AMBER_LAMP = (0, 165, 255)


def _mix(table: dict, level: float) -> np.ndarray:
    """A per-light value at a daylight level: night (0) → dusk (0.45) → day (1)."""
    if level >= 0.45:
        w, a, b = (level - 0.45) / 0.55, "dusk", "day"
    else:
        w, a, b = level / 0.45, "night", "dusk"
    return np.asarray(table[a], float) * (1 - w) + np.asarray(table[b], float) * w


def fog_visibility_m(fog: float) -> float:
    """Meteorological visibility the camera renders (5 % contrast left at this distance)."""
    return 35.0 + 2000.0 * (1 - fog) ** 3


def _gradient(top, bottom, rows: int) -> np.ndarray:
    w = np.linspace(0, 1, rows)[:, None]
    return (np.asarray(top, float) * (1 - w) + np.asarray(bottom, float) * w)


class Camera:
    """Renders BGR uint8 frames (H, W, 3) of a :class:`RoadNetwork` for a pose and objects."""

    def __init__(self, net: RoadNetwork, seed: int = 0):
        # flat layers grouped by vertex count, each group sorted by layer for one fill per layer
        names = [name for name, _ in LAYERS]
        by_k: dict = {}
        for name, (polys, centre, radius) in net.ground.items():
            layer = names.index(name.replace("_joint", ""))
            by_k.setdefault(polys.shape[1], []).append((layer, polys, centre, radius))
        self.groups = []
        for k, parts in sorted(by_k.items()):
            parts.sort(key=lambda p: p[0])
            self.groups.append((np.concatenate([p[1] for p in parts]),
                                np.concatenate([p[2] for p in parts]),
                                np.concatenate([p[3] for p in parts]),
                                np.concatenate([np.full(len(p[1]), p[0]) for p in parts])))
        walls = net.wall_ab
        # split walls into pieces of at most 8 m so far-to-near painting orders them right
        pieces, hts, cols = [], [], []
        length = np.linalg.norm(walls[:, 1] - walls[:, 0], axis=1)
        n_piece = np.maximum(1, np.ceil(length / 8.0)).astype(int)
        for k in np.unique(n_piece):
            sel = n_piece == k
            a, b = walls[sel, 0], walls[sel, 1]
            for j in range(k):
                pieces.append(np.stack([a + (b - a) * (j / k), a + (b - a) * ((j + 1) / k)], 1))
                hts.append(net.wall_height_m[sel])
                cols.append(net.wall_color[sel])
        ab = np.concatenate(pieces) if pieces else np.zeros((0, 2, 2))
        hgt = np.concatenate(hts) if hts else np.zeros(0)
        col = np.concatenate(cols) if cols else np.zeros((0, 3))
        # each piece twice: a darker shop-front storey, then the upper facade
        self.wall_ab = np.concatenate([ab, ab])
        self.wall_z0 = np.concatenate([np.zeros(len(ab)), np.full(len(ab), GROUND_FLOOR_M)])
        self.wall_z1 = np.concatenate([np.full(len(ab), GROUND_FLOOR_M), hgt])
        self.wall_col = np.concatenate([col * 0.55 + 10, col])
        self.lamp_xy = getattr(net, "lamp_xy", None)
        if self.lamp_xy is None:
            self.lamp_xy = np.zeros((0, 2))
        self.wall_mid = self.wall_ab.mean(axis=1)
        self._light = {}   # quantised daylight -> background, tint, haze, night mask
        self._fog = {}     # quantised fog -> per-row weights of the ground and sky
        self._rain = {}    # quantised rain -> streak layers at that intensity
        u = np.arange(W)[None, :] - CX
        v = np.arange(H)[:, None] - CY
        # night: street lighting is dim; the headlight cone lights the road ahead
        below = np.clip(v / (H - CY), 0, 1)
        # the beams reach a little above the horizon: people and cars ahead are lit, not roofs
        cone = np.exp(-(u / (60 + 300 * below)) ** 2) * np.clip((v + 25) / 70.0, 0, 1) ** 0.7
        mask = 0.27 + 0.9 * cone * (0.45 + 0.55 * below)
        self.night_dim = 1 - np.clip(mask, 0, 1)[..., None].repeat(3, 2)  # 0 lit … 1 dark
        rng = np.random.default_rng(seed + 7919)
        import cv2

        self.rain_layers = []
        for _ in range(6):
            layer = np.zeros((H, W), np.uint8)
            n = 260
            x0 = rng.uniform(-40, W, n)
            y0 = rng.uniform(-30, H, n)
            ln = rng.uniform(8, 26, n)
            for x, y, l, c in zip(x0, y0, ln, rng.uniform(40, 110, n)):
                cv2.line(layer, (int(x), int(y)), (int(x + 0.28 * l), int(y + l)), int(c), 1)
            self.rain_layers.append(cv2.cvtColor(cv2.GaussianBlur(layer, (3, 3), 0), cv2.COLOR_GRAY2BGR))
        yy, xx = np.mgrid[0:2 * H, 0:2 * W]
        r = np.hypot(xx - W, yy - H)
        bloom = 255 * (np.exp(-(r / 28.0) ** 2) + 0.55 * np.exp(-(r / 150.0) ** 2))
        self.bloom = np.clip(bloom, 0, 255)[..., None] * np.array([0.85, 0.97, 1.0])
        self._bloom_levels = {}
        self.haze_img = {"day": np.full((H, W, 3), HAZE["day"], np.uint8)}
        self.rain_gray = np.full((H, W, 3), 150, np.uint8)
        self._cand = None

    # --- light and weather, quantised and cached -------------------------------------------------

    def _light_at(self, level: float) -> dict:
        q = int(round(float(np.clip(level, 0, 1)) * 20))
        if q not in self._light:
            lv = q / 20
            top, horizon = _mix({k: v[0] for k, v in SKY.items()}, lv), \
                _mix({k: v[1] for k, v in SKY.items()}, lv)
            tint, haze = _mix(TINT, lv), _mix(HAZE, lv)
            bg = np.empty((H, W, 3), np.float64)
            hz = int(CY)
            bg[:hz] = _gradient(top, horizon, hz)[:, None, :]
            ground = np.asarray(GROUND, float) * tint
            bg[hz:] = _gradient(haze * 0.5 + ground * 0.5, ground * 0.92, H - hz)[:, None, :]
            dark = float(np.clip((0.45 - lv) / 0.45, 0, 1))
            mask = None
            if dark > 0.02:
                mask = np.clip(255 * (1 - dark * self.night_dim), 0, 255).astype(np.uint8)
            self._light[q] = {"bg": np.clip(bg, 0, 255).astype(np.uint8), "tint": tint,
                              "haze": haze, "mask": mask, "lamps_lit": lv < 0.35,
                              "night": lv < 0.2, "headlights": lv < 0.6,
                              "fog_color": FOG_COLOR * (0.25 + 0.75 * round(lv * 5) / 5),
                              "fog_key": round(lv * 5)}
        return self._light[q]

    def _fog_at(self, fog: float, light: dict):
        """(1 − weight) and weight × fog colour images for the ground and sky, at a fog level."""
        q = int(round(float(np.clip(fog, 0, 1)) * 10))
        key = (q, light["fog_key"])
        if key not in self._fog:
            vis = fog_visibility_m(q / 10)
            v = np.arange(H) - CY
            z = np.where(v > 0.5, F_PX * CAM_H_M / np.maximum(v, 0.5), 600.0)
            a = (1 - np.exp(-3 * z / vis))[:, None, None] * np.ones((1, W, 3))
            self._fog[key] = (np.round(255 * (1 - a)).astype(np.uint8),
                              np.round(a * light["fog_color"]).astype(np.uint8), vis)
        return self._fog[key]

    def _rain_at(self, rain: float, frame_index: int):
        q = int(round(float(np.clip(rain, 0, 1)) * 4))
        if q not in self._rain:
            self._rain[q] = [np.round(layer * (q / 4)).astype(np.uint8) for layer in self.rain_layers]
        layers = self._rain[q]
        return layers[frame_index % len(layers)]

    # --- geometry -------------------------------------------------------------------------------

    @staticmethod
    def _to_cam(xy: np.ndarray, pose) -> tuple[np.ndarray, np.ndarray]:
        """World xy (..., 2) -> camera (right, forward) in metres."""
        x, y, h = pose
        c, s = np.cos(h), np.sin(h)
        dx, dy = xy[..., 0] - x, xy[..., 1] - y
        return dx * s - dy * c, dx * c + dy * s

    def _ground_layers(self, img, pose, tint):
        """All flat layers: one cull and one projection per vertex count, one fill per layer."""
        import cv2

        x, y, h = pose
        c, s = np.cos(h), np.sin(h)
        fills = []
        cand = self._candidates(x, y)["ground"]
        for (polys, centre, radius, layer), idx in zip(self.groups, cand):
            dx, dy = centre[idx, 0] - x, centre[idx, 1] - y
            r = radius[idx]
            sel = idx[((dx * c + dy * s) > -r) & (dx * dx + dy * dy < (FAR_M + r) ** 2)]
            if len(sel) == 0:
                continue
            xr, zf = self._to_cam(polys[sel], pose)
            front = zf >= NEAR_M
            whole = front.all(axis=1)
            part = front.any(axis=1) & ~whole  # only these need clipping at the near plane
            for rows, project in ((whole, _project), (part, _clip_project)):
                if not rows.any():
                    continue
                uv = project(xr[rows], zf[rows])
                cuts = np.searchsorted(layer[sel[rows]], np.arange(len(LAYERS) + 1))
                for k in range(len(LAYERS)):
                    if cuts[k + 1] > cuts[k]:
                        fills.append((k, uv[cuts[k]:cuts[k + 1]]))
        for k, uv in sorted(fills, key=lambda f: f[0]):  # stable: quads before discs per layer
            color = tuple(float(q) for q in np.asarray(LAYERS[k][1]) * tint)
            cv2.fillPoly(img, list(uv), color, lineType=cv2.LINE_8, shift=_SHIFT)

    def _quads(self, ab, z0, z1, col, pose):
        """Vertical quads with base segments ab (n, 2, 2) between heights z0..z1 (n,).

        Returns (depth, polygon int32 (4, 2), colour) for the visible, front-facing ones.
        """
        xr, zf = self._to_cam(ab, pose)           # (n, 2)
        # back faces: outward normal is to the right of a->b in the world, i.e. facing the camera
        # when the camera lies to the right of the segment
        cross = (xr[:, 1] - xr[:, 0]) * (-zf[:, 0]) - (zf[:, 1] - zf[:, 0]) * (-xr[:, 0])
        keep = (cross < 0) & ((zf[:, 0] > NEAR_M) | (zf[:, 1] > NEAR_M))
        if not keep.any():
            return None
        xr, zf, z0, z1, col = xr[keep], zf[keep], z0[keep], z1[keep], col[keep]
        # clip the base segment at the near plane (vertical walls stay vertical)
        for a, b in ((0, 1), (1, 0)):
            behind = zf[:, a] < NEAR_M
            if behind.any():
                t = (NEAR_M - zf[behind, a]) / (zf[behind, b] - zf[behind, a])
                xr[behind, a] = xr[behind, a] + t * (xr[behind, b] - xr[behind, a])
                zf[behind, a] = NEAR_M
        u = CX + F_PX * xr / zf
        v_bot = CY + F_PX * (CAM_H_M - z0[:, None]) / zf
        v_top = CY + F_PX * (CAM_H_M - z1[:, None]) / zf
        poly = np.stack([np.stack([u[:, 0], v_bot[:, 0]], 1), np.stack([u[:, 1], v_bot[:, 1]], 1),
                         np.stack([u[:, 1], v_top[:, 1]], 1), np.stack([u[:, 0], v_top[:, 0]], 1)], 1)
        depth = np.hypot(xr.mean(1), zf.mean(1))
        onscreen = (poly[..., 0].max(1) > 0) & (poly[..., 0].min(1) < W) & (v_top.min(1) < H)
        return depth[onscreen], np.round(poly[onscreen] * _S).astype(np.int32), col[onscreen]

    def render(self, pose, objects=(), light="day", rain=False, glare=0.0, sun_rel_rad=0.0,
               frame_index=0, fog=0.0) -> np.ndarray:
        """A BGR frame. ``light``: "day" / "dusk" / "night" or a daylight level 0..1; ``rain``,
        ``fog`` and ``glare``: intensities 0..1 (``rain=True`` is 1)."""
        import cv2

        lt = self._light_at(LIGHT_LEVEL[light] if isinstance(light, str) else float(light))
        rain, fog = float(rain), float(fog)
        tint = lt["tint"]
        img = lt["bg"].copy()
        self._ground_layers(img, pose, tint)
        vis = None
        if fog > 0.02:
            keep, add, vis = self._fog_at(fog, lt)
            cv2.multiply(img, keep, dst=img, scale=1 / 255.0)
            cv2.add(img, add, dst=img)

        lamps, shadows = [], []
        x, y, h = pose
        cand = self._candidates(x, y)
        wi = cand["walls"]
        mid = self.wall_mid[wi]
        d2 = (mid[:, 0] - x) ** 2 + (mid[:, 1] - y) ** 2
        fwd = (mid[:, 0] - x) * np.cos(h) + (mid[:, 1] - y) * np.sin(h)
        wi = wi[(d2 < WALL_FAR_M ** 2) & (fwd > -8)]
        parts = [(self.wall_ab[wi], self.wall_z0[wi], self.wall_z1[wi], self.wall_col[wi])]
        parts.append(self._lamp_posts(pose, cand["lamps"], lamps, lt["lamps_lit"]))
        if objects:
            parts.append(_object_quads(objects, lamps, shadows, lt["headlights"]))
        if shadows:
            self._shadows(img, shadows, pose, tint)
        parts = [p for p in parts if p is not None and len(p[0])]
        got = self._quads(*(np.concatenate(q) for q in zip(*parts)), pose) if parts else None
        if got is not None and len(got[0]):
            depth, polys, cols = got
            cols = cols * tint
            a = np.clip(depth / FAR_M, 0, 1)[:, None] ** 1.3 * 0.75  # aerial perspective
            cols = cols * (1 - a) + lt["haze"] * a
            if vis is not None:
                f = (1 - np.exp(-3 * depth / vis))[:, None]
                cols = cols * (1 - f) + lt["fog_color"] * f
            cols = cols.tolist()
            for i in np.argsort(-depth, kind="stable"):
                cv2.fillConvexPoly(img, polys[i], cols[i], lineType=cv2.LINE_8, shift=_SHIFT)

        if lt["mask"] is not None:
            cv2.multiply(img, lt["mask"], dst=img, scale=1 / 255.0)
        if rain > 0.02:
            cv2.addWeighted(img, 1 - 0.32 * rain, self.rain_gray, 0.32 * rain, 0, dst=img)
            if rain > 0.3:
                img = cv2.blur(img, (3, 3))
        self._lamps(img, lamps, pose, lt["night"], vis)
        if rain > 0.1:
            cv2.add(img, self._rain_at(rain, frame_index), dst=img)
        if glare > 0.02 and abs(sun_rel_rad) < 1.3:
            self._glare(img, glare, sun_rel_rad)
        return img

    def _candidates(self, x, y) -> dict:
        """Indices of everything within reach of (x, y), reused while the car moves < REUSE_M.

        A superset: each frame still applies its exact distance and view tests to it, so the
        frames do not depend on when the set was refreshed.
        """
        c = self._cand
        if c is not None and (c["x"] - x) ** 2 + (c["y"] - y) ** 2 < REUSE_M ** 2:
            return c

        def near(points, reach):
            return np.flatnonzero((points[:, 0] - x) ** 2 + (points[:, 1] - y) ** 2
                                  < (reach + REUSE_M) ** 2)

        self._cand = {"x": x, "y": y,
                      "ground": [near(centre, FAR_M + radius.max(initial=0.0))
                                 for _, centre, radius, _ in self.groups],
                      "walls": near(self.wall_mid, WALL_FAR_M),
                      "lamps": near(self.lamp_xy, LAMP_FAR_M)}
        return self._cand

    def _lamp_posts(self, pose, idx, lamps, lit):
        """Street-lamp posts as thin camera-facing quads; their lamps glow at night."""
        x, y, h = pose
        c, s = np.cos(h), np.sin(h)
        d = self.lamp_xy[idx] - (x, y)
        fwd = d[:, 0] * c + d[:, 1] * s
        sel = (fwd > 2.0) & ((d * d).sum(axis=1) < LAMP_FAR_M ** 2) \
            & (np.abs(d[:, 0] * s - d[:, 1] * c) < fwd + 4)
        if not sel.any():
            return None
        p = self.lamp_xy[idx[sel]]
        right = np.array([s, -c]) * 0.08
        ab = np.stack([p - right, p + right], axis=1)  # faces the camera (outward to the right)
        n = len(p)
        if lit:
            for q in p:
                lamps.append((q[0], q[1], 6.0, (150, 215, 250), 0.25, True))
        return ab, np.zeros(n), np.full(n, 6.2), np.tile([95.0, 98, 100], (n, 1))

    def _shadows(self, img, shadows, pose, tint):
        import cv2

        pts = np.asarray(shadows)  # (n, 4, 2) world
        xr, zf = self._to_cam(pts, pose)
        ok = (zf > NEAR_M).all(axis=1)
        if not ok.any():
            return
        uv = np.stack([CX + F_PX * xr[ok] / zf[ok], CY + F_PX * CAM_H_M / zf[ok]], -1)
        cv2.fillPoly(img, list(np.round(uv * _S).astype(np.int32)), tuple(float(q) for q in 38 * tint),
                     lineType=cv2.LINE_8, shift=_SHIFT)

    def _lamps(self, img, lamps, pose, night: bool, vis=None):
        """Emissive points: tail/brake lights, blinkers, headlights, traffic-light lamps."""
        import cv2

        if not lamps:
            return
        arr = np.asarray([lp[:3] for lp in lamps], float)
        xr, zf = self._to_cam(arr[:, :2], pose)
        ok = zf > 1.5
        for i in np.flatnonzero(ok):
            z = zf[i]
            u = CX + F_PX * xr[i] / z
            v = CY + F_PX * (CAM_H_M - arr[i, 2]) / z
            if not (-20 < u < W + 20 and -20 < v < H + 20):
                continue
            color, size_m, glow = lamps[i][3], lamps[i][4], lamps[i][5]
            r = min(7.0, max(1.0, F_PX * size_m / z))
            if vis is not None:  # fog dims a lamp with distance and spreads its halo
                keep = float(np.exp(-3 * z / vis))
                if keep < 0.05:
                    continue
                color = tuple(c * (0.3 + 0.7 * keep) for c in color)
                glow = glow or night
            if glow or night:
                g = r * (2.4 if night else 1.8) * (1.0 if vis is None else 1.5)
                cv2.circle(img, (int(u * 4), int(v * 4)), int(g * 4),
                           tuple(0.45 * c for c in color), -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(img, (int(u * 4), int(v * 4)), int(r * 4), color, -1, cv2.LINE_AA, _SHIFT)

    def _glare(self, img, glare, rel):
        import cv2

        level = int(round(glare * 8))
        if level == 0:
            return
        if level not in self._bloom_levels:
            self._bloom_levels[level] = np.clip(self.bloom * (level / 8), 0, 255).astype(np.uint8)
        bloom = self._bloom_levels[level]
        su = int(CX + F_PX * np.tan(np.clip(rel, -1.25, 1.25)))
        sv = int(CY - 22)
        x0, y0 = W - su, H - sv
        x0 = int(np.clip(x0, 0, W))
        y0 = int(np.clip(y0, 0, H))
        cv2.addWeighted(img, 1 - 0.3 * glare, self.haze_img["day"], 0.3 * glare, 0, dst=img)
        cv2.add(img, bloom[y0:y0 + H, x0:x0 + W], dst=img)


def _project(xr: np.ndarray, zf: np.ndarray) -> np.ndarray:
    """Ground polygons (P, K) wholly in front of the near plane -> int32 pixels (P, K, 2)."""
    uv = np.stack([CX + F_PX * xr / zf, CY + F_PX * CAM_H_M / zf], axis=-1)
    return np.round(np.clip(uv, -3e4, 3e4) * _S).astype(np.int32)


def _clip_project(xr: np.ndarray, zf: np.ndarray) -> np.ndarray:
    """Clip ground polygons (P, K) at the near plane and project them: int32 (P, 2K, 2).

    Vectorised Sutherland–Hodgman against one plane: each vertex contributes itself when in
    front and the crossing point when its edge crosses the plane; unused slots repeat the
    previous point (a repeated vertex does not change a fill).
    """
    K = xr.shape[1]
    xn, zn = np.roll(xr, -1, axis=1), np.roll(zf, -1, axis=1)
    a_in, b_in = zf >= NEAR_M, zn >= NEAR_M
    t = np.where(a_in != b_in, (NEAR_M - zf) / np.where(zn == zf, 1.0, zn - zf), 0.0)
    cand_x = np.stack([xr, xr + t * (xn - xr)], axis=2).reshape(-1, 2 * K)
    cand_z = np.stack([zf, np.full_like(zf, NEAR_M)], axis=2).reshape(-1, 2 * K)
    valid = np.stack([a_in, a_in != b_in], axis=2).reshape(-1, 2 * K)
    idx = np.where(valid, np.arange(2 * K)[None, :], -1)
    idx = np.maximum.accumulate(idx, axis=1)
    first = valid.argmax(axis=1)
    idx = np.where(idx < 0, first[:, None], idx)
    rows = np.arange(len(xr))[:, None]
    px, pz = cand_x[rows, idx], cand_z[rows, idx]
    uv = np.stack([CX + F_PX * px / pz, CY + F_PX * CAM_H_M / pz], axis=-1)
    return np.round(np.clip(uv, -3e4, 3e4) * _S).astype(np.int32)


def _box(cx, cy, h, length, width):
    """Base segments (4, 2, 2) of a box footprint, counter-clockwise (outward to the right)."""
    c, s = np.cos(h), np.sin(h)
    f, l = np.array([c, s]) * length / 2, np.array([-s, c]) * width / 2
    p = np.array([cx, cy])
    a, b, c2, d = p - f - l, p + f - l, p + f + l, p - f + l
    return np.array([[a, b], [b, c2], [c2, d], [d, a]])


def _object_quads(objects, lamps: list, shadows: list, headlights: bool = False):
    """Vertical quads of every object; fills ``lamps`` and ``shadows``.

    Objects are ``(kind, x, y, heading, flag, colour)``. Vehicles (``car`` ahead, ``parked``,
    ``oncoming``, ``xcar`` crossing): flag bit 1 brakes, bit 2 / 4 left / right blinker lit.
    ``ped``: flag = crossing. ``signal``: flag = lamp lit. ``cone``, ``sign``; ``barrier``: flag =
    its width across the lane (m).
    """
    ab, z0, z1, col = [], [], [], []

    def box(cx, cy, h, length, width, lo, hi, color, shade=(0.62, 0.85, 0.55, 1.0)):
        segs = _box(cx, cy, h, length, width)  # sides: right, front, left, rear
        ab.append(segs)
        z0.append(np.full(4, lo))
        z1.append(np.full(4, hi))
        col.append(np.asarray(color, float)[None] * np.asarray(shade)[:, None])

    for kind, x, y, h, flag, ci in objects:
        c, s = np.cos(h), np.sin(h)
        fwd, left = np.array([c, s]), np.array([-s, c])
        p = np.array([x, y])
        if kind in ("car", "oncoming", "parked", "xcar"):
            body = CAR_COLORS[ci]
            box(x, y, h, 4.5, 1.8, 0.25, 0.95, body, shade=(0.7, 0.9, 0.7, 0.8))
            cab = p - 0.35 * fwd
            box(cab[0], cab[1], h, 2.4, 1.62, 0.95, 1.45, body * 0.35 + 20)
            shadows.append(_box(x, y, h, 4.8, 2.0)[:, 0])
            flag = int(flag)
            if kind != "oncoming":  # rear lamps; brighter and glowing when braking
                braking = bool(flag & 1)
                lit = braking or (headlights and kind != "parked")
                for side in (-0.7, 0.7):
                    q = p - 2.26 * fwd + side * left
                    lamps.append((q[0], q[1], 0.8, (40, 40, 255) if braking else
                                  (30, 30, 150) if lit else (30, 30, 90), 0.11 if braking else 0.08,
                                  braking))
            if kind in ("oncoming", "xcar"):  # headlights
                for side in (-0.65, 0.65):
                    q = p + 2.26 * fwd + side * left
                    lamps.append((q[0], q[1], 0.7, (200, 240, 250), 0.09, False))
            for bit, side in ((2, 0.8), (4, -0.8)):  # blinkers, front and rear corners
                if flag & bit:
                    for end in (-2.2, 2.2):
                        q = p + end * fwd + side * left
                        lamps.append((q[0], q[1], 0.75, AMBER_LAMP, 0.1, True))
        elif kind == "ped":
            # y is across the street; walking across it, so the body faces sideways
            box(x, y, h, 0.32, 0.3, 0.0, 0.85, (60, 50, 45))
            box(x, y, h, 0.38, 0.46, 0.85, 1.5, SHIRT_COLORS[ci])
            box(x, y, h, 0.22, 0.22, 1.5, 1.76, (120, 150, 190))
        elif kind == "signal":
            box(x, y, h, 0.14, 0.14, 0.0, 3.2, (70, 70, 70))
            front = p - 0.12 * fwd
            box(front[0], front[1], h, 0.12, 0.36, 2.2, 3.15, (25, 25, 25))
            q = p - 0.2 * fwd
            z = {"red": 2.95, "amber": 2.68, "green": 2.4}[flag]
            color = {"red": (40, 40, 255), "amber": (30, 190, 255), "green": (130, 255, 60)}[flag]
            lamps.append((q[0], q[1], z, color, 0.1, True))
        elif kind == "cone":
            box(x, y, h, 0.36, 0.36, 0.0, 0.3, CONE)
            box(x, y, h, 0.28, 0.28, 0.3, 0.45, WHITE)
            box(x, y, h, 0.2, 0.2, 0.45, 0.72, CONE)
        elif kind == "barrier":
            width = float(flag)
            k = max(2, int(round(width / 0.45)))
            for j in range(k):  # red and white stripes across the lane
                q = p + left * width * ((j + 0.5) / k - 0.5)
                box(q[0], q[1], h, 0.12, width / k, 0.55, 0.95, BARRIER_RED if j % 2 else WHITE)
            for side in (-0.5, 0.5):
                q = p + left * width * side * 0.9
                box(q[0], q[1], h, 0.1, 0.1, 0.0, 0.55, (60, 60, 60))
            q = p + left * width * 0.45
            lamps.append((q[0], q[1], 1.1, AMBER_LAMP, 0.1, True))
        elif kind == "sign":
            box(x, y, h, 0.08, 0.08, 0.0, 1.5, (120, 120, 120))
            box(x, y, h, 0.06, 0.75, 1.5, 2.2, SIGN_COLOR)
    return (np.concatenate(ab), np.concatenate(z0), np.concatenate(z1), np.concatenate(col))
