"""Routes through the network and the human driver who follows them.

A route is a chain of shortest paths to random destinations, so it turns at intersections for
reasons the camera cannot see (where the driver is going). The driver is stepped at 20 Hz:
the desired speed comes from ``maxspeed`` and a lateral-acceleration limit on curvature (with a
braking envelope so curves and intersections are taken slowly in time), and an IDM car-following
law reacts to the obstacles ahead — a lead vehicle in stop-and-go traffic, red traffic lights and
pedestrians crossing. Steering-wheel angle follows the path curvature through a bicycle model with
preview, lag and noise. Everything is drawn from one ``numpy`` Generator, so a seed fixes it all.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .network import INTERSECTION_DEGREE, RoadNetwork

from ..constants import FPS
SIM_HZ = 20                # driver and traffic are stepped at 20 Hz, sampled at 4 Hz
DS_M = 0.5                 # path resolution
WHEELBASE_M = 2.7
STEER_RATIO = 15.0
STEER_LOCK_DEG = 540.0     # one and a half turns of the wheel each way
CAR_LENGTH_M = 4.5
CAMERA_BACK_M = 1.8        # the camera sits behind the windscreen, not at the front bumper
LEAD_NONE_M = 250.0        # scene_lead_dist_m when no vehicle is ahead (beyond camera range)
TURN_DEG = 35.0            # heading change across an intersection that counts as a turn
JUNCTION_EXIT_M = 10.0     # a junction stays "current" until the car is this far past it
LIGHTS = ("day", "dusk", "night")
WEATHERS = ("clear", "rain", "glare")


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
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


@dataclass
class RoutePath:
    """The driven line (right lane, corners rounded), sampled every DS_M metres."""

    xy: np.ndarray            # (n, 2)
    heading: np.ndarray       # (n,) rad, unwrapped
    curvature: np.ndarray     # (n,) 1/m, positive = left
    lane_offset_m: np.ndarray  # (n,) how far the driven line is right of the centreline
    half_width_m: np.ndarray  # (n,) half the carriageway width
    maxspeed_kmh: np.ndarray
    two_way: np.ndarray       # (n,) bool
    highway: np.ndarray       # (n,) str
    inter_s: np.ndarray       # (m, 2) start and end s of each intersection (cluster) on the route
    inter_turn: np.ndarray    # (m,) "left" / "straight" / "right"
    signal_s: np.ndarray      # s of the stop line of each traffic signal
    crossing_s: np.ndarray    # s of each uncontrolled pedestrian crossing

    @property
    def length_m(self) -> float:
        return (len(self.xy) - 1) * DS_M

    def index(self, s) -> np.ndarray:
        return np.clip(np.asarray(s) / DS_M, 0, len(self.xy) - 1.001)

    def pose(self, s, lateral_m=0.0):
        """xy, heading at arclength s, ``lateral_m`` to the left of the driven line."""
        f = self.index(s)
        i = f.astype(int)
        w = (f - i)[..., None]
        xy = self.xy[i] * (1 - w) + self.xy[i + 1] * w
        h = self.heading[i] * (1 - w[..., 0]) + self.heading[i + 1] * w[..., 0]
        nl = np.stack([-np.sin(h), np.cos(h)], axis=-1)
        return xy + np.asarray(lateral_m)[..., None] * nl, h


def plan_route(net: RoadNetwork, graph, nodes: list, length_m: float, rng) -> list:
    """Arc rows of a route at least ``length_m`` long: shortest paths to random destinations.

    Where two paths join the driver does not U-turn — unless the street is a dead end.
    """
    import networkx as nx

    node = nodes[rng.integers(len(nodes))]
    arcs, total, prev = [], 0.0, None
    failed = 0
    while total < length_m:
        target = nodes[rng.integers(len(nodes))]
        if np.linalg.norm(net.node_xy[target] - net.node_xy[node]) < 250:
            continue
        blocked = prev if failed < 8 else None  # no way on without turning: turn around

        def weight(a, b, d, blocked=blocked, start=node):
            return None if (a == start and b == blocked) else d["length"]

        try:
            route = nx.shortest_path(graph, node, target, weight=weight)
        except nx.NetworkXNoPath:
            failed += 1
            continue
        failed = 0
        for a, b in zip(route[:-1], route[1:]):
            d = graph[a][b]
            arcs.append(d["arc"])
            total += d["length"]
        prev, node = route[-2], route[-1]
    return arcs


def build_path(net: RoadNetwork, arcs: list, rng) -> RoutePath:
    pts, edge_of, node_at = [], [], []
    for r in arcs:
        a, b, code = net.arcs[r]
        k = code // 2
        c = net.edge_coords[k][::-1] if code % 2 else net.edge_coords[k]
        if pts:
            c = c[1:]
        node_at.append((len(pts) + (0 if not pts else -1), a))
        pts.extend(c)
        edge_of.extend([k] * len(c))
    node_at.append((len(pts) - 1, net.arcs[arcs[-1]][1]))
    raw = np.asarray(pts)
    edge_of = np.asarray(edge_of)
    seg = np.linalg.norm(np.diff(raw, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-6])
    raw_idx = np.cumsum(keep) - 1  # where each raw point went after dropping duplicates
    raw, edge_of = raw[keep], edge_of[keep]
    s_raw = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(raw, axis=0), axis=1))])

    s = np.arange(0.0, s_raw[-1], DS_M)
    c = np.stack([np.interp(s, s_raw, raw[:, 0]), np.interp(s, s_raw, raw[:, 1])], axis=1)
    k = edge_of[np.clip(np.searchsorted(s_raw, s, side="right") - 1, 0, len(raw) - 1)]
    width = net.edge_width_m[k]
    lanes = net.edge_lanes[k]
    two_way = ~net.edge_oneway[k]
    hw = width / 2
    lane_w = width / lanes
    offset = np.where(lanes >= 2, hw - lane_w / 2, np.where(two_way, hw / 2, 0.0))
    offset = _smooth(offset, 12.0 / DS_M)  # lane changes take a dozen metres
    cs = _smooth(c, 1.5 / DS_M)
    d = np.gradient(cs, axis=0)
    nl = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
    driven = _smooth(c - offset[:, None] * nl, rng.uniform(4.2, 5.5) / DS_M)  # round the corners

    # resample the driven line uniformly in its own arclength
    st = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(driven, axis=0), axis=1))])
    su = np.arange(0.0, st[-1], DS_M)
    xy = np.stack([np.interp(su, st, driven[:, 0]), np.interp(su, st, driven[:, 1])], axis=1)
    g = np.gradient(xy, axis=0)
    heading = np.unwrap(np.arctan2(g[:, 1], g[:, 0]))
    curvature = _smooth(np.gradient(heading) / DS_M, 1.0 / DS_M)
    pick = lambda a: np.interp(su, st, a)  # noqa: E731
    idx = np.clip(np.round(np.interp(su, st, np.arange(len(st)))).astype(int), 0, len(k) - 1)

    def s_of_raw(i):  # raw point index -> s on the driven line
        j = int(np.searchsorted(s, s_raw[raw_idx[i]]))
        return float(st[min(j, len(st) - 1)])

    node_s = np.array([s_of_raw(i) for i, _ in node_at])
    node_id = np.array([n for _, n in node_at])
    hdg = lambda q: float(np.interp(q, su, heading))  # noqa: E731

    # intersections along the route, nodes closer than 12 m merged into one junction
    is_inter = net.node_degree[node_id] >= INTERSECTION_DEGREE
    inter_s, inter_turn = [], []
    for q in node_s[is_inter]:
        if inter_s and q - inter_s[-1][1] < 12.0:
            inter_s[-1][1] = q
        else:
            inter_s.append([q, q])
    for a, b in inter_s:
        dh = np.degrees(hdg(b + 14.0) - hdg(a - 14.0))
        inter_turn.append("left" if dh > TURN_DEG else "right" if dh < -TURN_DEG else "straight")
    signals = []
    for q in node_s[net.node_signal[node_id]]:
        stop = q - 3.0
        if stop > 20 and (not signals or stop - signals[-1] > 60.0):  # one junction, one phase
            signals.append(stop)
    crossing = node_s[net.node_crossing[node_id]]
    return RoutePath(xy=xy, heading=heading, curvature=curvature, lane_offset_m=pick(offset),
                     half_width_m=pick(hw), maxspeed_kmh=net.edge_maxspeed_kmh[k][idx],
                     two_way=two_way[idx], highway=net.edge_highway[k][idx],
                     inter_s=np.array(inter_s).reshape(-1, 2), inter_turn=np.array(inter_turn),
                     signal_s=np.array(signals), crossing_s=crossing[crossing > 30])


# --- the simulation -----------------------------------------------------------------------------

@dataclass
class Frames:
    """What happened, at 4 Hz: signals, scene truth and what the camera must draw."""

    table: dict                       # column -> array (t, steer_deg, speed_kmh, lat, lon, scene_*)
    pose: np.ndarray                  # (n, 3) camera x, y, heading
    objects: list = field(default_factory=list)   # per frame: list of object tuples
    glare: np.ndarray = None          # (n,) 0..1
    sun_rel_rad: np.ndarray = None    # (n,) sun azimuth relative to heading
    light: np.ndarray = None          # (n,) str
    rain: np.ndarray = None           # (n,) bool


def _conditions(n_frames: int, rng):
    """Light and weather in stretches of 1.5 to 3.5 minutes."""
    light = np.empty(n_frames, dtype=object)
    weather = np.empty(n_frames, dtype=object)
    sun = np.zeros(n_frames)
    i = 0
    while i < n_frames:
        j = min(n_frames, i + int(rng.uniform(90, 210) * FPS))
        lt = LIGHTS[rng.choice(3, p=[0.45, 0.22, 0.33])]
        wt = WEATHERS[rng.choice(3, p=[0.35, 0.3, 0.35])]
        if wt == "glare" and lt == "night":
            wt = "clear"
        light[i:j], weather[i:j], sun[i:j] = lt, wt, rng.uniform(-np.pi, np.pi)
        i = j
    return light, weather, sun


class _Signal:
    def __init__(self, s, rng):
        self.s = s
        self.cycle = rng.uniform(45, 80)
        self.green = rng.uniform(0.5, 0.7) * self.cycle
        self.offset = rng.uniform(0, self.cycle)

    def state(self, t: float) -> str:
        ph = (t + self.offset) % self.cycle
        return "green" if ph < self.green else "amber" if ph < self.green + 3.0 else "red"


def simulate(net: RoadNetwork, graph, nodes: list, minutes: float, rng) -> tuple[RoutePath, Frames]:
    n_frames = max(8, int(round(minutes * 60 * FPS)))
    path = build_path(net, plan_route(net, graph, nodes, minutes * 60 * 15.0 + 600, rng), rng)
    n = len(path.xy)

    # driver personality and the desired-speed envelope along the route
    a_lat = rng.uniform(1.6, 2.4)
    a_max, b_comf = rng.uniform(1.2, 1.9), rng.uniform(1.6, 2.4)
    headway, s0 = rng.uniform(1.0, 1.6), rng.uniform(1.8, 2.8)
    factor = np.clip(rng.normal(1.0, 0.05), 0.88, 1.12) * (
        1 + 0.05 * np.sin(np.arange(n) * DS_M / rng.uniform(150, 400) + rng.uniform(0, 6.3)))
    v_lim = np.minimum(path.maxspeed_kmh / 3.6 * factor,
                       np.sqrt(a_lat / np.maximum(np.abs(path.curvature), 1e-4)))
    for (a, b), turn in zip(path.inter_s, path.inter_turn):  # caution through junctions
        if turn == "straight":
            i0, i1 = int(max(a - 8, 0) / DS_M), int(min(b + 3, path.length_m) / DS_M)
            v_lim[i0:i1 + 1] = np.minimum(v_lim[i0:i1 + 1], rng.uniform(25, 42) / 3.6)
    env = v_lim.copy()
    step = 2 * 1.4 * DS_M
    for i in range(n - 2, -1, -1):  # brake in time for what is ahead
        env[i] = min(env[i], (env[i + 1] ** 2 + step) ** 0.5)

    light, weather, sun_az = _conditions(n_frames, rng)
    cond_factor = np.where(light == "night", 0.93, 1.0) * np.where(weather == "rain", 0.9, 1.0)

    signals = [_Signal(s, rng) for s in path.signal_s]
    # pedestrians: most uncontrolled crossings, plus a few crossing mid-block
    ped_s = [s for s in path.crossing_s if rng.random() < 0.5]
    ped_s += list(rng.uniform(60, path.length_m - 50, size=int(path.length_m / 700)))
    peds = []
    for s in sorted(ped_s):
        side = rng.choice([-1.0, 1.0])
        peds.append({"s": float(s), "side": side, "speed": rng.uniform(1.1, 1.7),
                     "ttc": rng.uniform(2.5, 5.5), "y": None, "state": "wait",
                     "color": int(rng.integers(6))})
    # congestion: stop-and-go episodes with a lead vehicle (and a queue ahead of it)
    episodes, t = [], rng.uniform(5, 40)
    while t < minutes * 60:
        d = rng.uniform(25, 80)
        episodes.append((t, t + d, int(rng.integers(0, 3))))
        t += d + rng.exponential(75)
    oncoming = []  # (t_spawn, speed) of vehicles meeting us on two-way streets
    t = rng.exponential(12)
    while t < minutes * 60:
        oncoming.append((t, rng.uniform(6, 12), int(rng.integers(6))))
        t += rng.exponential(14)

    dt = 1.0 / SIM_HZ
    sub = SIM_HZ // FPS
    s_e, v = 5.0, 0.0
    steer_lag, noise = 0.0, 0.0
    lead = None
    ep_i = 0
    tgt_next, tgt_v = 0.0, 5.0
    onc_live = []
    onc_i = 0
    rec = {k: np.zeros(n_frames) for k in ("t", "s", "v", "steer", "lead_gap", "ped")}
    objects = []
    tau, preview = rng.uniform(0.2, 0.35), rng.uniform(0.2, 0.4)
    noise_phi = 0.985
    noise_sd = rng.uniform(1.2, 2.4) * np.sqrt(1 - noise_phi ** 2)
    sig_i = 0

    def idm(vel, v0, gap, v_ahead):
        free = 1 - (vel / max(v0, 0.1)) ** 4
        if gap is None:
            return a_max * free
        s_star = s0 + max(0.0, vel * headway + vel * (vel - v_ahead) / (2 * (a_max * b_comf) ** 0.5))
        return a_max * (free - (s_star / max(gap, 0.2)) ** 2)

    for step_i in range(n_frames * sub):
        t = step_i * dt
        fi = step_i // sub
        ie = min(int(s_e / DS_M), n - 1)
        # --- lead vehicle lifecycle
        while ep_i < len(episodes) and episodes[ep_i][1] < t:
            ep_i += 1
        in_ep = ep_i < len(episodes) and episodes[ep_i][0] <= t
        if lead is None and in_ep and s_e + 90 < path.length_m:
            lead = {"s": s_e + rng.uniform(45, 70), "v": max(0.0, v * 0.5), "a": 0.0,
                    "queue": episodes[ep_i][2], "color": int(rng.integers(6)), "leaving": False}
        if lead is not None:
            if not in_ep:
                lead["leaving"] = True
            if t >= tgt_next:
                tgt_next = t + rng.uniform(4, 12)
                tgt_v = rng.choice([0.0, rng.uniform(1.5, 4.5), rng.uniform(5, 11)], p=[0.2, 0.3, 0.5])
            il = min(int(lead["s"] / DS_M), n - 1)
            v0l = env[il] * 1.15 if lead["leaving"] else min(env[il], max(tgt_v, 0.1))
            gap_l = None
            for sg in signals:
                if lead["s"] < sg.s < lead["s"] + 80 and sg.state(t) != "green" \
                        and sg.s - lead["s"] > lead["v"] ** 2 / 7.0:
                    gap_l = sg.s - lead["s"]
                    break
            acc = idm(lead["v"], v0l, gap_l, 0.0)
            acc = float(np.clip(acc, -6.0, 1.6))
            lead["a"] = acc
            lead["v"] = max(0.0, lead["v"] + acc * dt)
            lead["s"] += lead["v"] * dt
            gap_now = lead["s"] - s_e
            leaving_at_junction = lead["leaving"] and gap_now > 12 and any(
                a <= lead["s"] <= b + 2 for a, b in path.inter_s)
            if gap_now > 110 or lead["s"] > path.length_m - 10 or leaving_at_junction:
                lead = None
        # --- pedestrians
        for p in peds:
            if p["state"] == "gone" or p["s"] < s_e - 10:
                if p["s"] < s_e - 10:
                    p["state"] = "gone"
                continue
            if p["s"] > s_e + 90:
                break
            hw = path.half_width_m[min(int(p["s"] / DS_M), n - 1)]
            if p["y"] is None:
                p["y"] = p["side"] * (hw + 1.3)
            if p["state"] == "wait":
                gap = p["s"] - s_e
                if gap / max(v, 1.0) < p["ttc"] and gap > v * v / 5.0 + 4.0:
                    p["state"] = "cross"
            elif p["state"] == "cross":
                p["y"] -= p["side"] * p["speed"] * dt
                if abs(p["y"]) > hw + 1.3 and np.sign(p["y"]) == -p["side"]:
                    p["state"] = "done"
        # --- what the driver reacts to: the nearest obstacle ahead
        v0 = env[ie] * cond_factor[fi]
        acc = idm(v, v0, None, 0.0)
        if lead is not None:
            acc = min(acc, idm(v, v0, lead["s"] - s_e, lead["v"]))
        while sig_i < len(signals) and signals[sig_i].s < s_e - 1:
            sig_i += 1
        if sig_i < len(signals):
            sg = signals[sig_i]
            gap = sg.s - s_e
            if gap < 90 and sg.state(t) != "green" and (gap > v * v / 7.0 or v < 1.0):
                acc = min(acc, idm(v, v0, gap, 0.0))
        for p in peds:
            if p["state"] == "cross" and s_e < p["s"] < s_e + 60:
                hw = path.half_width_m[min(int(p["s"] / DS_M), n - 1)]
                if abs(p["y"]) < hw + 0.6:
                    acc = min(acc, idm(v, v0, p["s"] - 2.5 - s_e, 0.0))
        acc = float(np.clip(acc, -7.0, a_max))
        # --- steering: curvature ahead through the bicycle model, lagged and noisy
        kappa = path.curvature[min(int((s_e + v * preview + 0.5) / DS_M), n - 1)]
        target = STEER_RATIO * np.degrees(np.arctan(WHEELBASE_M * kappa))
        if v > 0.05:  # the wheel is not turned while standing
            steer_lag += (target - steer_lag) * min(1.0, dt / tau)
        noise = noise_phi * noise + noise_sd * rng.standard_normal()

        if step_i % sub == 0:
            rec["t"][fi], rec["s"][fi], rec["v"][fi] = t, s_e, v
            rec["steer"][fi] = np.clip(steer_lag + noise, -STEER_LOCK_DEG, STEER_LOCK_DEG)
            rec["lead_gap"][fi] = (lead["s"] - s_e) if lead is not None else LEAD_NONE_M
            objs = []
            if lead is not None:
                braking = lead["a"] < -0.4 or lead["v"] < 0.3
                for q in range(lead["queue"] + 1):
                    objs.append(("car", lead["s"] + CAR_LENGTH_M / 2 + q * 9.5, 0.0, braking,
                                 (lead["color"] + 2 * q) % 6))
            visible_ped = False
            for p in peds:
                if p["state"] != "gone" and s_e - 5 < p["s"] < s_e + 80 and p["y"] is not None:
                    off = path.lane_offset_m[min(int(p["s"] / DS_M), n - 1)]
                    objs.append(("ped", p["s"], p["y"] + off, p["state"] == "cross", p["color"]))
                    hw = path.half_width_m[min(int(p["s"] / DS_M), n - 1)]
                    if p["s"] < s_e + 45 and abs(p["y"]) < hw + 1.5:
                        visible_ped = True
                elif p["s"] > s_e + 80:
                    break
            rec["ped"][fi] = visible_ped
            for sg in signals[sig_i:sig_i + 2]:
                if sg.s < s_e + 100:
                    i = min(int(sg.s / DS_M), n - 1)
                    objs.append(("signal", sg.s, -(path.half_width_m[i] - path.lane_offset_m[i]) - 0.7,
                                 sg.state(t), 0))
            for o in onc_live:
                objs.append(("oncoming", o[0], 0.0, False, o[2]))
            objects.append(objs)
        # --- oncoming traffic (scenery: it never interacts)
        while onc_i < len(oncoming) and oncoming[onc_i][0] <= t:
            _, spd, col = oncoming[onc_i]
            onc_live.append([s_e + 110.0, spd, col])
            onc_i += 1
        for o in onc_live:
            o[0] -= o[1] * dt
        onc_live = [o for o in onc_live if o[0] > s_e - 8]

        v = max(0.0, v + acc * dt)
        s_e = min(s_e + v * dt, path.length_m - 1)

    return path, _finish(net, path, rec, objects, light, weather, sun_az, rng)


def _finish(net, path, rec, objects, light, weather, sun_az, rng) -> Frames:
    n_frames = len(rec["t"])
    xy, heading = path.pose(np.maximum(rec["s"] - CAMERA_BACK_M, 0.0))
    # GPS: a few metres of slowly wandering error, as a consumer receiver in a city
    err = np.zeros((n_frames, 2))
    e = rng.normal(0, 2.0, 2)
    for i in range(n_frames):
        e = 0.97 * e + rng.normal(0, 2.0 * np.sqrt(1 - 0.97 ** 2), 2)
        err[i] = e
    lat, lon = net.to_wgs84(xy + err)
    # scene truth
    s = rec["s"]
    dist = np.full(n_frames, LEAD_NONE_M)
    turn = np.full(n_frames, "straight", dtype=object)
    if len(path.inter_s):
        j = np.searchsorted(path.inter_s[:, 1] + JUNCTION_EXIT_M, s)  # current or next junction
        has = j < len(path.inter_s)
        jj = np.minimum(j, len(path.inter_s) - 1)
        dist = np.where(has, np.maximum(path.inter_s[jj, 0] - s, 0.0), LEAD_NONE_M)
        turn = np.where(has, path.inter_turn[jj], "straight")
    idx = np.minimum((s / DS_M).astype(int), len(path.xy) - 1)
    rel = np.angle(np.exp(1j * (sun_az - heading)))
    glare = np.where(weather == "glare", np.clip(np.cos(rel), 0, 1) ** 1.5, 0.0)
    weather_seen = np.where((weather == "glare") & (glare < 0.25), "clear", weather)
    table = {
        "t": rec["t"],
        "steer_deg": rec["steer"],
        "speed_kmh": rec["v"] * 3.6,
        "lat": lat,
        "lon": lon,
        "frame": np.arange(n_frames),
        "scene_dist_to_intersection_m": dist,
        "scene_turn": turn.astype(str),
        "scene_curvature_1pm": path.curvature[idx],
        "scene_lead_dist_m": rec["lead_gap"],
        "scene_pedestrian": rec["ped"].astype(bool),
        "scene_light": light.astype(str),
        "scene_weather": weather_seen.astype(str),
        "scene_maxspeed_kmh": path.maxspeed_kmh[idx].astype(float),
        "scene_road": path.highway[idx].astype(str),
    }
    # objects in world coordinates for the camera
    world_objs = []
    for objs in objects:
        out = []
        for kind, s_o, lat_m, flag, col in objs:
            i = min(int(s_o / DS_M), len(path.xy) - 1)
            if kind == "oncoming":
                if not path.two_way[i]:
                    continue
                lat_m = 2 * path.lane_offset_m[i]
            p, h = path.pose(s_o, lat_m)
            if kind == "oncoming":
                h = h + np.pi
            out.append((kind, float(p[0]), float(p[1]), float(h), flag, col))
        world_objs.append(out)
    return Frames(table=table, pose=np.column_stack([xy, heading]), objects=world_objs,
                  glare=glare, sun_rel_rad=rel, light=light.astype(str),
                  rain=(weather == "rain"))
