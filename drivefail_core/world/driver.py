"""Routes through the network and the human driver who follows them.

A route is a chain of shortest paths to random destinations, so it turns at intersections for
reasons the camera cannot see (where the driver is going). The driver is stepped at 20 Hz:
the desired speed comes from ``maxspeed`` and a lateral-acceleration limit on curvature (with a
braking envelope so curves and intersections are taken slowly in time), and an IDM car-following
law reacts to what is ahead — lead vehicles in stop-and-go traffic (braking hard now and then),
cars cutting in, cross traffic at unsignalled junctions, traffic lights (amber: go or stop),
pedestrians stepping out, parked cars and road works to steer around (``hazards.py``). The human
perceives with a reaction time, later in fog, rain, darkness and glare (``conditions.py``), and
has a style: reaction time, preferred speed and gap, smooth or abrupt steering and pedals.
Steering-wheel angle follows the curvature of the driven line (with the swerves) through a
bicycle model with preview and lag, plus lane-keeping wander; the log records it through a CAN
model (``recording.py``). Everything is drawn from one ``numpy`` Generator: a seed fixes it all.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..constants import FPS
from .conditions import Conditions, draw_conditions, light_label, smooth, visibility_m
from .hazards import (B_MAX, F_CROSS, F_CUT_IN, F_LEAD_BRAKE, F_PED, F_PED_NEAR, F_PED_ROAD, Ego,
                      Plan, Signal, plan_hazards)
from .network import INTERSECTION_DEGREE, RoadNetwork
from .recording import Sensors, record

SIM_HZ = 20                # driver and traffic are stepped at 20 Hz, sampled at 4 Hz
DS_M = 0.5                 # path resolution
WHEELBASE_M = 2.7
STEER_RATIO = 15.0
STEER_LOCK_DEG = 540.0     # one and a half turns of the wheel each way
CAR_LENGTH_M = 4.5
CAMERA_BACK_M = 1.8        # the camera sits behind the windscreen, not at the front bumper
LEAD_NONE_M = 250.0        # scene_lead_dist_m when no vehicle is ahead (beyond camera range)
OBSTACLE_NONE_M = 250.0    # scene_obstacle_m when no lane obstruction is ahead
TURN_DEG = 35.0            # heading change across an intersection that counts as a turn
JUNCTION_EXIT_M = 10.0     # a junction stays "current" until the car is this far past it
ROUTE_CHOICE_S = 3.0       # scene_route_choice starts this long (≥ 15 m) before the junction
# scene_hazard, in priority order when several are active at once
HAZARDS = ("cut_in", "lead_brake", "cross_traffic", "pedestrian", "amber", "roadworks", "parked",
           "red_light", "traffic", "bend", "weather")
BEND_1PM = 0.01            # a bend: the driven line curves more than this (radius < 100 m)
SIGNAL_STATES = ("none", "green", "amber", "red")


@dataclass
class Style:
    """How one human drives (drawn per drive)."""

    reaction_s: float       # perception-reaction time in clear daylight
    speed_factor: float     # preferred speed against the limit
    headway_s: float        # preferred time gap to the car ahead
    gap_m: float            # standstill gap
    a_max: float            # m/s², acceleration
    b_comf: float           # m/s², comfortable braking
    a_lat: float            # m/s², lateral acceleration accepted in curves
    steer_tau_s: float      # steering lag: small = abrupt
    preview_s: float        # looks this far ahead for the curvature
    pedal_tau_s: float      # pedal lag: small = abrupt
    swerve_m: float         # plans a lane shift over this many metres
    clearance_m: float      # side gap kept to parked cars and cones
    plan_m: float           # notices obstructions this far ahead (visibility permitting)
    wander_deg: float       # size of the small lane-keeping corrections of the wheel
    corrections_hz: float   # how often they come (the wheel is held still between them)
    throttle_ms2: float     # speed-keeping imprecision
    amber_go: float         # probability to go when an amber light catches them in the dilemma zone
    yield_gap_s: float      # gap accepted before crossing traffic with priority
    caution: float          # 0..1: slows for waiting pedestrians, signalling cars, side streets

    @classmethod
    def draw(cls, rng) -> "Style":
        bold, abrupt = rng.uniform(0, 1), rng.uniform(0, 1)
        return cls(reaction_s=rng.uniform(0.55, 1.3), speed_factor=np.clip(
                       rng.normal(0.96 + 0.1 * bold, 0.03), 0.88, 1.12),
                   headway_s=1.8 - 0.8 * bold, gap_m=2.9 - 1.0 * bold, a_max=1.2 + 1.0 * bold,
                   b_comf=1.6 + 1.2 * bold, a_lat=1.6 + 0.9 * bold,
                   steer_tau_s=0.42 - 0.28 * abrupt, preview_s=0.45 - 0.25 * abrupt,
                   pedal_tau_s=0.45 - 0.32 * abrupt, swerve_m=30.0 - 14.0 * abrupt,
                   clearance_m=rng.uniform(0.5, 0.9), plan_m=rng.uniform(45, 75),
                   wander_deg=rng.uniform(0.5, 1.1),
                   corrections_hz=rng.uniform(0.6, 1.2), throttle_ms2=rng.uniform(0.2, 0.45),
                   amber_go=0.2 + 0.6 * bold, yield_gap_s=3.8 - 1.6 * bold,
                   caution=float(np.clip(1 - bold + rng.normal(0, 0.2), 0, 1)))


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
    lanes: np.ndarray         # (n,) lanes of the street
    edge: np.ndarray          # (n,) network edge index
    inter_s: np.ndarray       # (m, 2) start and end s of each intersection (cluster) on the route
    inter_turn: np.ndarray    # (m,) "left" / "straight" / "right"
    inter_choice: np.ndarray  # (m,) bool: the junction offered another way on (a route choice)
    inter_signal: np.ndarray  # (m,) bool: traffic signals at or just before it
    signal_s: np.ndarray      # s of the stop line of each traffic signal
    crossing_s: np.ndarray    # s of each uncontrolled pedestrian crossing
    node_s: np.ndarray = None  # s of each route node and its network index
    node_id: np.ndarray = None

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
    span = np.ptp(net.node_xy[nodes], axis=0).max()
    min_hop = min(250.0, 0.3 * span)
    while total < length_m:
        target = nodes[rng.integers(len(nodes))]
        if np.linalg.norm(net.node_xy[target] - net.node_xy[node]) < min_hop:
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
    offset = smooth(offset, 12.0 / DS_M)  # lane changes take a dozen metres
    cs = smooth(c, 1.5 / DS_M)
    d = np.gradient(cs, axis=0)
    nl = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
    driven = smooth(c - offset[:, None] * nl, rng.uniform(4.2, 5.5) / DS_M)  # round the corners

    # resample the driven line uniformly in its own arclength
    st = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(driven, axis=0), axis=1))])
    su = np.arange(0.0, st[-1], DS_M)
    xy = np.stack([np.interp(su, st, driven[:, 0]), np.interp(su, st, driven[:, 1])], axis=1)
    g = np.gradient(xy, axis=0)
    heading = np.unwrap(np.arctan2(g[:, 1], g[:, 0]))
    curvature = smooth(np.gradient(heading) / DS_M, 1.0 / DS_M)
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
    inter_s, inter_nodes = [], []
    for q, pos in zip(node_s[is_inter], np.flatnonzero(is_inter)):
        if inter_s and q - inter_s[-1][1] < 12.0:
            inter_s[-1][1] = q
            inter_nodes[-1].append(pos)
        else:
            inter_s.append([q, q])
            inter_nodes.append([pos])
    inter_turn, inter_choice, inter_signal = [], [], []
    order = np.argsort(net.arcs[:, 0], kind="stable")
    first = np.searchsorted(net.arcs[order, 0], np.arange(len(net.node_xy) + 1))
    for (a, b), pos in zip(inter_s, inter_nodes):
        dh = np.degrees(hdg(b + 14.0) - hdg(a - 14.0))
        inter_turn.append("left" if dh > TURN_DEG else "right" if dh < -TURN_DEG else "straight")
        # another way on than the one taken (not back where the car came from): a route choice
        cluster = set(node_id[pos].tolist())
        came = int(node_id[pos[0] - 1]) if pos[0] > 0 else -1
        exits = {int(net.arcs[order[j], 1]) for n in cluster
                 for j in range(first[n], first[n + 1])} - cluster - {came}
        inter_choice.append(len(exits) >= 2)
        near = node_id[(node_s > a - 25) & (node_s < b + 5)]
        inter_signal.append(bool(net.node_signal[near].any()))
    signals = []
    for q in node_s[net.node_signal[node_id]]:
        stop = q - 3.0
        if stop > 20 and (not signals or stop - signals[-1] > 60.0):  # one junction, one phase
            signals.append(stop)
    crossing = node_s[net.node_crossing[node_id]]
    return RoutePath(xy=xy, heading=heading, curvature=curvature, lane_offset_m=pick(offset),
                     half_width_m=pick(hw), maxspeed_kmh=net.edge_maxspeed_kmh[k][idx],
                     two_way=two_way[idx], highway=net.edge_highway[k][idx], lanes=lanes[idx],
                     edge=k[idx], inter_s=np.array(inter_s).reshape(-1, 2),
                     inter_turn=np.array(inter_turn, dtype=str),
                     inter_choice=np.array(inter_choice, dtype=bool),
                     inter_signal=np.array(inter_signal, dtype=bool),
                     signal_s=np.array(signals), crossing_s=crossing[crossing > 30],
                     node_s=node_s, node_id=node_id)


# --- the simulation -----------------------------------------------------------------------------

@dataclass
class Frames:
    """What happened, at 4 Hz: signals, scene truth and what the camera must draw."""

    table: dict                       # column -> array (t, steer_deg, speed_kmh, lat, lon, scene_*)
    pose: np.ndarray                  # (n, 3) camera x, y, heading
    objects: list = field(default_factory=list)   # per frame: list of object tuples
    glare: np.ndarray = None          # (n,) 0..1
    sun_rel_rad: np.ndarray = None    # (n,) sun azimuth relative to heading
    light: np.ndarray = None          # (n,) daylight 0..1 (1 day, 0.45 dusk, 0 night)
    rain: np.ndarray = None           # (n,) 0..1
    fog: np.ndarray = None            # (n,) 0..1
    driven_edges: np.ndarray = None   # network edges the car drove on
    style: Style = None
    sensors: Sensors = None


def _envelope(v_lim: np.ndarray, b: float) -> np.ndarray:
    """Brake in time for what is ahead: v(s)² ≤ v_lim(s')² + 2 b (s' − s) for every s' ≥ s."""
    step = 2 * b * DS_M * np.arange(len(v_lim))
    return np.sqrt(np.minimum.accumulate((v_lim ** 2 + step)[::-1])[::-1] - step)


def simulate(net: RoadNetwork, graph, nodes: list, minutes: float, rng) -> tuple[RoutePath, Frames]:
    n_frames = max(8, int(round(minutes * 60 * FPS)))
    path = build_path(net, plan_route(net, graph, nodes, minutes * 60 * 15.0 + 600, rng), rng)
    n = len(path.xy)
    style, sensors = Style.draw(rng), Sensors.draw(rng)
    cond = draw_conditions(n_frames, rng)
    plan = plan_hazards(net, path, style, rng, (path.node_s, path.node_id))

    # the desired-speed envelope along the route (limits, curves, junctions taken straight on)
    factor = style.speed_factor * (
        1 + 0.05 * np.sin(np.arange(n) * DS_M / rng.uniform(150, 400) + rng.uniform(0, 6.3)))
    limit = path.maxspeed_kmh / 3.6
    ahead = int(25.0 / DS_M)  # a lower limit is obeyed from 25 m before its sign
    limit = np.min([np.concatenate([limit[j:], np.full(j, limit[-1])]) for j in range(0, ahead, 4)],
                   axis=0)
    curve = np.sqrt(style.a_lat / np.maximum(np.abs(path.curvature), 1e-4))
    v_lim = np.minimum(limit * factor, curve)
    for (a, b), turn in zip(path.inter_s, path.inter_turn):  # caution through junctions
        if turn == "straight":
            i0, i1 = int(max(a - 8, 0) / DS_M), int(min(b + 3, path.length_m) / DS_M)
            v_lim[i0:i1 + 1] = np.minimum(v_lim[i0:i1 + 1], rng.uniform(25, 42) / 3.6)
    env = _envelope(v_lim, 1.4)

    darkness = np.clip((0.45 - cond.daylight) / 0.45, 0, 1) + np.clip(0.7 - cond.daylight, 0, 1) * 0.3
    vis = visibility_m(cond.rain, cond.fog, cond.daylight)
    cond_factor = 1 - 0.07 * darkness - 0.12 * cond.rain - 0.25 * cond.fog

    signals = [Signal(s, rng) for s in path.signal_s]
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
    n_steps = n_frames * sub
    s_e, v, acc_now, throttle = 5.0, 0.0, 0.0, 0.0
    steer_lag, wander, wander_to = 0.0, 0.0, 0.0
    lead = None
    ep_i = 0
    tgt_next, tgt_v = 0.0, 5.0
    onc_live, onc_i = [], 0
    ped_i = cut_i = cross_i = ob_i = sig_i = 0
    peds, cuts, cross, obs = plan.pedestrians, plan.cut_ins, plan.cross, plan.obstructions
    active_obs = []
    steer_true, v_true = np.zeros(n_steps), np.zeros(n_steps)
    lead_seen = np.full((n_steps, 2), np.nan)  # (gap, speed) of the lead, for delayed perception
    rec = {k: np.zeros(n_frames) for k in ("t", "s", "v", "lead_gap", "dev", "dev1", "dev2",
                                           "signal_gap")}
    flags = np.zeros(n_frames, np.int64)
    signal_code = np.zeros(n_frames, np.int64)
    obj_rows = []            # (frame, kind, s, lateral, flag, colour): along the driven line
    world_objs = [[] for _ in range(n_frames)]  # cross traffic: already in world coordinates
    phi_th = np.exp(-dt / 1.5)
    throttle_sd = style.throttle_ms2 * np.sqrt(1 - phi_th ** 2)
    noise_w = np.column_stack([rng.random(n_steps), rng.standard_normal(n_steps)])
    noise_th = rng.standard_normal(n_steps)

    ego = Ego(style=style, rng=rng, dt=dt)

    def idm(vel, v0, gap, v_ahead):
        free = 1 - (vel / max(v0, 0.1)) ** 4
        if gap is None:
            return style.a_max * free
        s_star = style.gap_m + max(0.0, vel * style.headway_s + vel * (vel - v_ahead) / (
            2 * (style.a_max * style.b_comf) ** 0.5))
        return style.a_max * (free - (s_star / max(gap, 0.2)) ** 2)

    def fold(step, flags, a_cmd, v0):
        """A hazard's step folded into the flags, the commanded acceleration and the speed wanted."""
        flag, obstacle, cap = step
        if obstacle is not None:
            a_cmd = min(a_cmd, idm(ego.v, v0, *obstacle))
        return flags | flag, a_cmd, min(v0, cap)

    def shift_at(s):
        best = (0.0, 0.0, 0.0)
        for o in active_obs:
            got = o.shift(s)
            if abs(got[0]) > abs(best[0]):
                best = got
        return best

    for step_i in range(n_steps):
        t = step_i * dt
        fi = step_i // sub
        ie = min(int(s_e / DS_M), n - 1)
        h_now = path.heading[ie]
        glare_now = cond.sun[fi] * max(0.0, np.cos(cond.sun_az[fi] - h_now)) ** 1.5 \
            * (1 - max(cond.rain[fi], cond.fog[fi]))
        degraded = max(0.8 * cond.rain[fi], cond.fog[fi], 0.9 * glare_now, 0.4 * darkness[fi])
        rt = style.reaction_s * (1 + 0.5 * degraded)
        seen_m = vis[fi] * (1 - 0.5 * glare_now)
        dev, _, _ = shift_at(s_e)
        frame_flags = 0
        # --- lead vehicle lifecycle
        while ep_i < len(episodes) and episodes[ep_i][1] < t:
            ep_i += 1
        in_ep = ep_i < len(episodes) and episodes[ep_i][0] <= t
        cutting = cut_i < len(cuts) and cuts[cut_i].state in ("signal", "merge")
        if lead is None and in_ep and not cutting and s_e + 90 < path.length_m:
            lead = {"s": s_e + rng.uniform(45, 70), "v": max(0.0, v * 0.5), "a": 0.0,
                    "queue": episodes[ep_i][2], "color": int(rng.integers(6)), "leaving": False,
                    "hard_until": 0.0, "hard_dec": 0.0, "next_hard": t + rng.exponential(25),
                    "leave_t": np.inf, "cut_t": -np.inf}
        if lead is not None:
            if (not in_ep and lead["leave_t"] == np.inf) or t > lead["leave_t"]:
                lead["leaving"] = True
            if t >= tgt_next:
                tgt_next = t + rng.uniform(4, 12)
                tgt_v = rng.choice([0.0, rng.uniform(1.5, 4.5), rng.uniform(5, 11)], p=[0.2, 0.3, 0.5])
            il = min(int(lead["s"] / DS_M), n - 1)
            if t < lead["hard_until"]:
                acc = -lead["hard_dec"]
            elif not lead["leaving"] and lead["v"] > 4.0 and t >= lead["next_hard"]:
                lead["hard_until"] = t + rng.uniform(0.8, 2.2)
                lead["hard_dec"] = acc = rng.uniform(3.5, 7.0)
                acc = -acc
                lead["next_hard"] = t + rng.exponential(30)
            else:
                v0l = env[il] * 1.15 if lead["leaving"] else min(env[il], max(tgt_v, 0.1))
                gap_l = None
                for sg in signals[sig_i:sig_i + 3]:
                    if lead["s"] < sg.s < lead["s"] + 80 and sg.state(t) != "green" \
                            and sg.s - lead["s"] > lead["v"] ** 2 / 7.0:
                        gap_l = sg.s - lead["s"]
                        break
                acc = float(np.clip(idm(lead["v"], v0l, gap_l, 0.0), -6.0, 1.6))
            lead["a"] = acc
            lead["v"] = max(0.0, lead["v"] + acc * dt)
            lead["s"] += lead["v"] * dt
            gap_now = lead["s"] - s_e
            leaving_at_junction = lead["leaving"] and gap_now > 12 and any(
                a <= lead["s"] <= b + 2 for a, b in path.inter_s)
            if gap_now > 110 or lead["s"] > path.length_m - 10 or leaving_at_junction:
                lead = None
            else:
                lead_seen[step_i] = gap_now, lead["v"]
                if (t < lead["hard_until"] or lead["a"] < -3.5) and gap_now < 60:
                    frame_flags |= F_LEAD_BRAKE
        # --- what the driver reacts to: the nearest obstacle ahead, as perceived rt ago
        v0 = env[ie] * cond_factor[fi]
        a_cmd = idm(v, v0, None, 0.0)
        back = step_i - int(round(rt * SIM_HZ))
        if lead is not None:
            g_seen = lead_seen[back] if back >= 0 else (np.nan, np.nan)
            if np.isnan(g_seen[0]) and t - lead["cut_t"] < 5.0:  # cut in: already watched
                g_seen = lead_seen[step_i]
            if not np.isnan(g_seen[0]):  # what was seen, carried forward at its speed then
                gap_est = g_seen[0] + (g_seen[1] - v) * rt * (back >= 0)
                a_cmd = min(a_cmd, idm(v, v0, gap_est, g_seen[1]))
            if lead["s"] - s_e < 0.5 * style.gap_m and v > lead["v"]:  # a reflex, not a decision
                a_cmd = -B_MAX
        # --- traffic lights: amber is a decision; then what steps, pulls or drives in front
        ego.t, ego.s, ego.v, ego.dev, ego.rt, ego.seen_m = t, s_e, v, dev, rt, seen_m
        while sig_i < len(signals) and signals[sig_i].s < s_e - 1:
            sig_i += 1
        if sig_i < len(signals) and signals[sig_i].stops(ego):
            a_cmd = min(a_cmd, idm(v, v0, signals[sig_i].s - s_e, 0.0))
        while ped_i < len(peds) and peds[ped_i].s < s_e - 10:
            ped_i += 1
        steps = []
        for p in peds[ped_i:]:
            if p.s > s_e + 90:
                break
            steps.append(p.step(ego, path.half_width_m[min(int(p.s / DS_M), n - 1)]))
        for got in steps:
            frame_flags, a_cmd, v0 = fold(got, frame_flags, a_cmd, v0)
        if cut_i < len(cuts):
            c = cuts[cut_i]
            ego.v0 = v0
            frame_flags, a_cmd, v0 = fold(c.step(ego, lead is not None), frame_flags, a_cmd, v0)
            if c.state == "lead":  # pulled in: now the vehicle ahead
                lead = {"s": c.s, "v": c.v, "a": 0.0, "queue": 0, "color": c.color,
                        "leaving": False, "hard_until": 0.0, "hard_dec": 0.0,
                        "next_hard": t + rng.exponential(30),
                        "leave_t": t + rng.uniform(10, 25), "cut_t": t}
            cut_i += c.done
        if lead is not None and t - lead["cut_t"] < 3.0:
            frame_flags |= F_CUT_IN
        if cross_i < len(cross):
            frame_flags, a_cmd, v0 = fold(cross[cross_i].step(ego), frame_flags, a_cmd, v0)
            cross_i += cross[cross_i].state == "gone"
        # --- parked cars and road works: noticed late in poor visibility
        while ob_i < len(obs) and obs[ob_i].s0 - s_e < min(style.plan_m, seen_m):
            obs[ob_i].plan(s_e, v * rt, style.swerve_m, rng)
            active_obs.append(obs[ob_i])
            ob_i += 1
        for o in active_obs:
            a_lim, cap = o.react(ego)
            a_cmd, v0 = min(a_cmd, a_lim), min(v0, cap)
        active_obs = [o for o in active_obs if s_e < o.s1 + o.ramp_out + 5]
        # --- pedals, with lag, and the human's imperfect speed keeping
        a_cmd = float(np.clip(a_cmd, -B_MAX, style.a_max))
        tau = 0.1 if a_cmd < -3.5 else style.pedal_tau_s
        acc_now += (a_cmd - acc_now) * min(1.0, dt / tau)
        throttle = phi_th * throttle + throttle_sd * noise_th[step_i]
        push = throttle * min(1.0, v / 3.0) if a_cmd > -1.5 else 0.0
        # --- steering: curvature of the driven line ahead through the bicycle model, lagged
        s_pre = s_e + v * style.preview_s + 0.5
        kappa = path.curvature[min(int(s_pre / DS_M), n - 1)] + shift_at(s_pre)[2]
        target = STEER_RATIO * np.degrees(np.arctan(WHEELBASE_M * kappa))
        if v > 0.05:  # the wheel is not turned while standing
            steer_lag += (target - steer_lag) * min(1.0, dt / style.steer_tau_s)
            # lane keeping: small corrections now and then, the wheel held still in between
            if noise_w[step_i, 0] < style.corrections_hz * dt:
                wander_to = 0.6 * wander_to + style.wander_deg * (1 + 0.8 * degraded) \
                    * noise_w[step_i, 1]
            wander += (wander_to - wander) * min(1.0, dt / 0.2)
        steer_true[step_i] = steer_lag + wander
        v_true[step_i] = v

        if step_i % sub == 0:
            s_cam = max(s_e - CAMERA_BACK_M, 0.0)
            d0, d1, d2 = shift_at(s_cam)
            rec["t"][fi], rec["s"][fi], rec["v"][fi] = t, s_e, v
            rec["dev"][fi], rec["dev1"][fi], rec["dev2"][fi] = d0, d1, d2
            gaps = [LEAD_NONE_M]
            if lead is not None:
                gaps.append(lead["s"] - s_e)
                braking = lead["a"] < -0.4 or lead["v"] < 0.3
                for q in range(lead["queue"] + 1):
                    obj_rows.append((fi, "car", lead["s"] + CAR_LENGTH_M / 2 + q * 9.5, 0.0,
                                     int(braking), (lead["color"] + 2 * q) % 6))
            if cut_i < len(cuts) and cuts[cut_i].state not in ("wait", "gone", "lead"):
                c = cuts[cut_i]
                blink = c.state in ("signal", "merge") and (t % 0.8) < 0.4
                moving = c.state in ("driving", "signal", "merge") and (c.v > 0.2 or c.lane)
                obj_rows.append((fi, "car" if moving else "parked", c.s + CAR_LENGTH_M / 2, c.y,
                                 (4 if c.lane else 2) * int(blink), c.color))
                if abs(c.y - d0) < 2.0 and c.s > s_e:
                    gaps.append(c.s - s_e)
            rec["lead_gap"][fi] = min(gaps)
            for p in peds[ped_i:]:
                if p.s > s_e + 80:
                    break
                if p.s > s_e - 5 and p.y is not None:
                    off = path.lane_offset_m[min(int(p.s / DS_M), n - 1)]
                    obj_rows.append((fi, "ped", p.s, p.y + off, int(p.state == "cross"), p.color))
            for sg in signals[sig_i:sig_i + 2]:
                if sg.s < s_e + 100:
                    i = min(int(sg.s / DS_M), n - 1)
                    obj_rows.append((fi, "signal", sg.s,
                                     -(path.half_width_m[i] - path.lane_offset_m[i]) - 0.7,
                                     sg.state(t), 0))
            if sig_i < len(signals) and signals[sig_i].s - s_e < 80:
                signal_code[fi] = SIGNAL_STATES.index(signals[sig_i].state(t))
                rec["signal_gap"][fi] = signals[sig_i].s - s_e
            for o in onc_live:
                obj_rows.append((fi, "oncoming", o[0], 0.0, 0, o[2]))
            if cross_i < len(cross) and cross[cross_i].state == "drive":
                cc = cross[cross_i]
                if abs(cc.dist) < 80:
                    slowing = int(cc.v < cc.speed - 0.5)
                    world_objs[fi].append(("xcar", *cc.world(), slowing, cc.color))
            if plan.static:
                lo, hi = np.searchsorted(plan.static_s, [s_cam - 6, s_cam + 90])
                obj_rows.extend((fi, *o) for o in plan.static[lo:hi])
            flags[fi] = frame_flags
        # --- oncoming traffic (scenery: it never interacts)
        while onc_i < len(oncoming) and oncoming[onc_i][0] <= t:
            _, spd, col = oncoming[onc_i]
            onc_live.append([s_e + 110.0, spd, col])
            onc_i += 1
        # oncoming cars wait beyond a lane obstruction while the human passes it on their side
        hold = max((o.s1 + o.ramp_out for o in active_obs if o.shift_m > 0 and s_e < o.s1 + 5),
                   default=-np.inf)
        for o in onc_live:
            o[0] = o[0] - o[1] * dt if o[0] - o[1] * dt > hold or o[0] < hold - 1 else hold
        onc_live = [o for o in onc_live if o[0] > s_e - 8]

        if v <= 0.0 and a_cmd <= 0.0:
            acc_now = 0.0
        v = max(0.0, v + (acc_now + push) * dt)
        if lead is not None and lead["s"] - s_e < 0.8:  # never into the car ahead
            v = min(v, lead["v"])
        s_e = min(s_e + v * dt, path.length_m - 1)

    frames = _finish(net, path, rec, flags, signal_code, obj_rows, world_objs, cond, darkness,
                     plan, steer_true, v_true, sensors, rng)
    frames.style, frames.sensors = style, sensors
    return path, frames


def _hold(x: np.ndarray, frames: int) -> np.ndarray:
    """True from each True through the ``frames`` after it."""
    c = np.concatenate([[0], np.cumsum(x)])
    i = np.arange(len(x))
    return (c[i + 1] - c[np.maximum(i - frames, 0)]) > 0


def _finish(net, path, rec, flags, signal_code, obj_rows, world_objs, cond: Conditions, darkness,
            plan: Plan, steer_true, v_true, sensors, rng) -> Frames:
    n_frames = len(rec["t"])
    s = rec["s"]
    s_cam = np.maximum(s - CAMERA_BACK_M, 0.0)
    xy, heading = path.pose(s_cam, rec["dev"])
    heading = heading + np.arctan(rec["dev1"])
    # the log: CAN messages of the true 20 Hz signals, resampled at the frame times
    t_true = np.arange(len(steer_true)) / SIM_HZ
    steer, speed = record(t_true, np.clip(steer_true, -STEER_LOCK_DEG, STEER_LOCK_DEG),
                          v_true * 3.6, rec["t"], sensors, rng)
    # GPS: a few metres of slowly wandering error, as a consumer receiver in a city
    err = np.zeros((n_frames, 2))
    e = rng.normal(0, 2.0, 2)
    kick = rng.normal(0, 2.0 * np.sqrt(1 - 0.97 ** 2), (n_frames, 2))
    for i in range(n_frames):
        e = 0.97 * e + kick[i]
        err[i] = e
    lat, lon = net.to_wgs84(xy + err)
    # scene truth
    dist = np.full(n_frames, LEAD_NONE_M)
    turn = np.full(n_frames, "straight", dtype=object)
    choice = np.zeros(n_frames, bool)
    if len(path.inter_s):
        j = np.searchsorted(path.inter_s[:, 1] + JUNCTION_EXIT_M, s)  # current or next junction
        has = j < len(path.inter_s)
        jj = np.minimum(j, len(path.inter_s) - 1)
        dist = np.where(has, np.maximum(path.inter_s[jj, 0] - s, 0.0), LEAD_NONE_M)
        turn = np.where(has, path.inter_turn[jj], "straight")
        # a turn the camera cannot foresee: the junction offered another way on
        soon = dist <= np.maximum(15.0, ROUTE_CHOICE_S * rec["v"])
        choice = has & soon & path.inter_choice[jj] & (turn != "straight")
    idx = np.minimum((s / DS_M).astype(int), len(path.xy) - 1)
    # a bend (or a turn without a choice) here or within the next two seconds: the camera shows it
    ahead = [np.minimum(((s + k * (rec["v"] + 2.5)) / DS_M).astype(int), len(path.xy) - 1)
             for k in (0, 1, 2)]
    bend = np.max([np.abs(path.curvature[i]) for i in ahead], axis=0)
    glare, rel = cond.glare(heading)
    glare = glare * (1 - np.maximum(cond.rain, cond.fog))
    degraded = cond.degraded(glare)
    # lane obstructions: distance to the next one (0 alongside it)
    ob_s0 = np.array([o.s0 for o in plan.obstructions] + [np.inf])
    ob_s1 = np.array([o.s1 for o in plan.obstructions] + [np.inf])
    ob_kind = np.array([o.kind for o in plan.obstructions] + ["none"])
    k = np.searchsorted(ob_s1, s)
    ob_dist = np.clip(ob_s0[k] - s, 0.0, OBSTACLE_NONE_M)
    prev = np.concatenate([["none"], ob_kind])[k]  # the one just passed: still steering back
    back_in = np.abs(rec["dev"]) > 0.05
    lead_gap = rec["lead_gap"]
    active = {
        "cut_in": (flags & F_CUT_IN) > 0,
        "lead_brake": _hold((flags & F_LEAD_BRAKE) > 0, 2 * FPS),
        "cross_traffic": (flags & F_CROSS) > 0,
        "pedestrian": (flags & (F_PED_ROAD | F_PED_NEAR)) > 0,
        "amber": (signal_code == 2) & (rec["signal_gap"] > -2),
        "roadworks": ((ob_kind[k] == "roadworks") & (ob_dist < 60))
        | (back_in & (prev == "roadworks")),
        "parked": ((ob_kind[k] == "parked") & (ob_dist < 45)) | (back_in & (prev == "parked")),
        "red_light": (signal_code == 3) & (rec["signal_gap"] < 50),
        "traffic": lead_gap < 40,
        "bend": ~choice & (bend >= BEND_1PM),
        "weather": degraded >= 0.5,
    }
    hazard = np.select([active[h] for h in HAZARDS], HAZARDS, "none")
    table = {
        "t": rec["t"],
        "steer_deg": steer,
        "speed_kmh": speed,
        "lat": lat,
        "lon": lon,
        "frame": np.arange(n_frames),
        "scene_dist_to_intersection_m": dist,
        "scene_turn": turn.astype(str),
        "scene_route_choice": choice,
        "scene_curvature_1pm": path.curvature[idx] + rec["dev2"],
        "scene_lead_dist_m": lead_gap,
        "scene_pedestrian": (flags & (F_PED | F_PED_ROAD)) > 0,
        "scene_pedestrian_on_road": (flags & F_PED_ROAD) > 0,
        "scene_cut_in": active["cut_in"],
        "scene_lead_brake": (flags & F_LEAD_BRAKE) > 0,
        "scene_cross_traffic": active["cross_traffic"],
        "scene_signal": np.asarray(SIGNAL_STATES)[signal_code],
        "scene_obstacle_m": ob_dist,
        "scene_lane_shift_m": rec["dev"],
        "scene_hazard": hazard,
        "scene_light": light_label(cond.daylight),
        "scene_weather": cond.weather_label(glare),
        "scene_daylight": cond.daylight,
        "scene_rain": cond.rain,
        "scene_fog": cond.fog,
        "scene_glare": glare,
        "scene_maxspeed_kmh": path.maxspeed_kmh[idx].astype(float),
        "scene_road": path.highway[idx].astype(str),
    }
    # objects along the driven line -> world coordinates for the camera, in one go
    per_frame = [list(w) for w in world_objs]
    if obj_rows:
        fr = np.array([r[0] for r in obj_rows])
        kind = np.array([r[1] for r in obj_rows])
        s_o = np.array([r[2] for r in obj_rows], float)
        lat_m = np.array([r[3] for r in obj_rows], float)
        i_o = np.minimum((s_o / DS_M).astype(int), len(path.xy) - 1)
        onc = kind == "oncoming"
        lat_m = np.where(onc, 2 * path.lane_offset_m[i_o] + 0.3, lat_m)
        p, h = path.pose(s_o, lat_m)
        h = np.where(onc, h + np.pi, h)
        keep = ~onc | path.two_way[i_o]
        for q in np.flatnonzero(keep):
            r = obj_rows[q]
            per_frame[r[0]].append((r[1], float(p[q, 0]), float(p[q, 1]), float(h[q]), r[4], r[5]))
    driven = path.edge[: min(int(s[-1] / DS_M) + 1, len(path.edge))]
    return Frames(table=table, pose=np.column_stack([xy, heading]), objects=per_frame,
                  glare=glare, sun_rel_rad=rel, light=cond.daylight, rain=cond.rain, fog=cond.fog,
                  driven_edges=np.unique(driven))
