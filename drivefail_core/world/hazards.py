"""Hazards along a route: planned before the drive, played out by the driver loop (``driver.py``).

Every hazard is something the camera shows seconds before the human reacts to it:

- ``parked``: one to three cars parked into the lane; the human steers around them (a cosine
  lane shift) and slows. ``roadworks``: a sign, then a taper of cones and a barrier closing part
  of the lane for 15–45 m; the human shifts left and slows to 15–30 km/h. Both are noticed at
  the human's planning distance or the visibility, whichever is shorter: in fog, at night or
  against the sun the shift starts later and is more abrupt, the braking harder.
- ``pedestrian``: people waiting at the kerb (at crossings and mid-block); some step out when the
  car is 1.6–5 s away, some only step to the kerb's edge and stay.
- ``cut_in``: a car parked at the kerb or driving in the lane to the left signals and pulls in
  front of the car, then becomes the vehicle ahead.
- ``cross_traffic``: at unsignalled junctions a car comes along a side street. From the right it
  has priority (the Finnish rule) and the human yields; from the left it yields, or, rarely,
  does not.

Lead vehicles braking hard and amber lights are played out in the driver loop itself.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CAR_HALF_W = 0.9
PARKED_CLEAR_M = 1.05   # a parked car's centre from the kerb
B_MAX = 7.0             # the hardest braking, m/s²
# per-frame flag bits a hazard reports to the scene truth
F_PED, F_PED_ROAD, F_PED_NEAR, F_CUT_IN, F_LEAD_BRAKE, F_CROSS = 1, 2, 4, 8, 16, 32
NONE = (0, None, np.inf)  # a hazard's step: (flags, obstacle (gap, speed) or None, speed cap)


@dataclass
class Ego:
    """What a hazard knows of the human's car at this step (updated in place by the driver)."""

    style: object
    rng: object
    dt: float
    t: float = 0.0
    s: float = 0.0            # front bumper along the driven line
    v: float = 0.0
    dev: float = 0.0          # lateral shift around an obstruction
    rt: float = 1.0           # reaction time now (longer in poor visibility)
    seen_m: float = 400.0     # how far the human can make things out now
    v0: float = 0.0           # the speed the human wants now (before this hazard)


def _ramp(u: float) -> tuple[float, float, float]:
    """Cosine step 0 → 1 over u in [0, 1]: value and derivatives (per unit u)."""
    if u <= 0:
        return 0.0, 0.0, 0.0
    if u >= 1:
        return 1.0, 0.0, 0.0
    c, s = np.cos(np.pi * u), np.sin(np.pi * u)
    return 0.5 * (1 - c), 0.5 * np.pi * s, 0.5 * np.pi ** 2 * c


@dataclass
class Obstruction:
    """Something standing in the lane between ``s0`` and ``s1`` (driven-line metres)."""

    kind: str                 # "parked" | "roadworks"
    s0: float
    s1: float
    shift_m: float            # how far left of the lane line the human must pass (0: room enough)
    v_cap: float              # m/s while passing
    lead_in_m: float          # the shift must be complete this far before s0
    objects: list             # static things to draw: (kind, s, lateral_m, flag, colour)
    ramp_start: float | None = None   # set by the driver when noticed
    ramp_in: float = 0.0
    ramp_out: float = 0.0

    @property
    def s_full(self) -> float:
        return self.s0 - self.lead_in_m

    def plan(self, s_now: float, reaction_m: float, ramp_m: float, rng) -> None:
        """Noticed at ``s_now``: start the shift as planned, or as soon as one can."""
        start = max(s_now + reaction_m, self.s_full - ramp_m)
        self.ramp_start = start
        self.ramp_in = max(10.0, self.s_full - start)
        self.ramp_out = self.ramp_in * rng.uniform(1.0, 1.4)

    def react(self, ego: Ego) -> tuple[float, float]:
        """(acceleration limit, speed cap): brake to v_cap by its start, hold it alongside."""
        gap = self.s0 - 3.0 - ego.s
        if ego.s >= self.s1:
            return np.inf, np.inf
        if gap <= 0:
            return np.inf, self.v_cap
        b_req = (ego.v * ego.v - self.v_cap ** 2) / (2 * max(gap, 1.0))
        return (-1.05 * b_req if b_req > 0.2 else np.inf), np.inf

    def shift(self, s: float) -> tuple[float, float, float]:
        """The lateral shift at s and its first and second derivative along s."""
        if self.ramp_start is None or self.shift_m <= 0:
            return 0.0, 0.0, 0.0
        f, f1, f2 = _ramp((s - self.ramp_start) / self.ramp_in)
        g, g1, g2 = _ramp((s - self.s1 - 1.0) / self.ramp_out)
        a, b = 1.0 / self.ramp_in, 1.0 / self.ramp_out
        g, g1, g2 = 1 - g, -g1 * b, -g2 * b * b
        f1, f2 = f1 * a, f2 * a * a
        d = self.shift_m
        return d * f * g, d * (f1 * g + f * g1), d * (f2 * g + 2 * f1 * g1 + f * g2)


@dataclass
class Pedestrian:
    s: float
    side: float               # +1 left kerb, −1 right kerb
    speed: float
    will_cross: bool
    ttc: float                # steps out when the car is this many seconds away
    zebra: bool
    color: int
    y: float | None = None    # across the street from the centreline, m (positive = left)
    state: str = "wait"       # wait → cross → done; or wait → edge (stepped to the kerb, stays)
    t_go: float = np.inf

    def step(self, ego: Ego, hw: float):
        """Steps out (or only to the kerb's edge) when the car is ``ttc`` away; crosses."""
        if self.y is None:
            self.y = self.side * (hw + 1.3)
        gap, v = self.s - ego.s, ego.v
        if self.state == "wait" and gap / max(v, 1.0) < self.ttc:
            if self.will_cross and gap > v * v / (2 * 6.5) + 3.0:
                self.state, self.t_go = "cross", ego.t
            elif not self.will_cross:
                self.state = "edge"
        if self.state == "cross":
            self.y -= self.side * self.speed * ego.dt
            if abs(self.y) > hw + 1.3 and np.sign(self.y) == -self.side:
                self.state = "done"
        elif self.state == "edge":
            self.y += (self.side * (hw + 0.35) - self.y) * min(1.0, 2 * ego.dt)
        on_road = abs(self.y) < hw + 0.6
        flags, waiting = 0, self.state in ("wait", "edge")
        if 0 < gap < 45 and abs(self.y) < hw + 1.5:
            flags = F_PED_ROAD if (self.state == "cross" and on_road) else F_PED
            if gap < 30 and waiting and v > 2.0:
                flags |= F_PED_NEAR
        if self.state == "cross" and on_road and 0 < gap < 60 and ego.t >= self.t_go + ego.rt \
                and gap < ego.seen_m:
            return flags, (gap - 2.5, 0.0), np.inf
        if self.zebra and waiting and 0 < gap < 30 and gap < ego.seen_m:  # the law: yield
            return flags, None, 4.5 + 4.0 * (1 - ego.style.caution)
        return flags, None, np.inf


@dataclass
class CutIn:
    s: float                  # its rear bumper along the driven line
    lane: bool                # from the lane to the left (True) or from the kerb (False)
    go_s: float               # pulls in when the car is this many seconds behind it
    blink_s: float            # signals this long before
    merge_s: float            # takes this long to move over
    color: int
    y: float = 0.0            # lateral from the lane line, m (positive = left)
    y0: float = 0.0
    v: float = 0.0
    state: str = "wait"       # wait → parked/driving → signal → merge → lead; or gone
    t_merge: float = np.inf

    @property
    def done(self) -> bool:
        return self.state in ("lead", "gone")

    def step(self, ego: Ego, lead_ahead: bool):
        """Shows up, signals, pulls in; ``state`` becomes "lead" once in the lane."""
        t, v, rng = ego.t, ego.v, ego.rng
        gap = self.s - ego.s
        if self.state == "wait" and gap < 80:
            if lead_ahead:  # no room in front of the car: it stays where it is
                self.state = "gone" if self.lane else "parked_only"
            elif self.lane:
                self.state, self.s = "driving", ego.s + rng.uniform(30, 45)
                self.v, self.t_merge = max(v * rng.uniform(0.65, 0.9), 3.0), t
            else:
                self.state = "parked"
            gap = self.s - ego.s
        if self.state in ("parked", "driving"):
            if gap < max(6.0, v * (self.go_s + self.blink_s)) or \
                    (self.lane and t - self.t_merge > 8.0):
                self.state, self.t_merge = "signal", t + self.blink_s
        if self.state == "signal" and t >= self.t_merge:
            self.state = "merge"
        obstacle = None
        if self.state == "merge":
            u = min(1.0, (t - self.t_merge) / self.merge_s)
            self.y = self.y0 * (1 - u * u * (3 - 2 * u))
            if not self.lane:
                self.v = min(self.v + 2.2 * ego.dt, 9.0)
            if u >= 1.0 and not lead_ahead:
                self.state = "lead"
            elif gap < 1.0:
                self.state = "gone"
            elif abs(self.y - ego.dev) < 2.0 and t >= self.t_merge + ego.rt:
                obstacle = (gap, self.v)
        if self.state in ("driving", "signal", "merge"):
            self.s += self.v * ego.dt
        flags, cap = 0, np.inf
        if self.state in ("signal", "merge") and gap < 50:
            flags = F_CUT_IN
            if t >= self.t_merge - self.blink_s + ego.rt:  # the blinker seen: ease off
                cap = ego.v0 * (1 - 0.3 * ego.style.caution)
        if not self.done and gap < -8 and self.state != "merge":
            self.state = "gone"
        return flags, obstacle, cap


@dataclass
class CrossCar:
    s_node: float             # where its street crosses the route
    node_xy: np.ndarray
    out_dir: np.ndarray       # unit vector from the junction along its street
    lane_off: float           # how far right of its street's centreline it drives
    from_right: bool          # has priority over the human (Finland: priority to the right)
    rude: bool                # from the left but does not yield
    speed: float
    delay_s: float            # arrives this much after the human would
    color: int
    dist: float = 0.0         # to the junction along its street, m (negative once past)
    v: float = 0.0
    state: str = "wait"       # wait → drive (→ stop → drive) → gone

    def step(self, ego: Ego):
        """Drives along its street; yields (from the left) or has priority (from the right)."""
        to_node = self.s_node - ego.s
        if self.state == "wait" and to_node < 65:
            eta = to_node / max(ego.v, 4.0)
            self.dist = float(np.clip(self.speed * (eta + self.delay_s), 12, 75))
            self.v, self.state = self.speed, "drive"
        if self.state != "drive":
            if self.state == "wait" and to_node < -5:
                self.state = "gone"
            return NONE
        yields = not self.from_right and not self.rude
        if yields and self.dist > 6.5 and -3 < to_node < 45:  # stops at its line for the car
            self.v = max(0.0, self.v - self.v * self.v / (2 * max(self.dist - 7.0, 0.5)) * ego.dt)
        elif self.v < self.speed:
            self.v = min(self.speed, self.v + 2.0 * ego.dt)
        self.dist -= self.v * ego.dt
        if self.dist < -45 or to_node < -15:
            self.state = "gone"
        visible = (to_node < 35 or self.dist < 25) and self.dist < ego.seen_m
        flags = F_CROSS if visible and self.dist > -8 and -5 < to_node < 50 else 0
        if visible and not yields and self.dist > -6 and to_node > 7.5:
            t_c = self.dist / max(self.v, 0.5)
            t_us = (to_node + 6) / max(ego.v, 1.5)
            if t_c < t_us + ego.style.yield_gap_s and self.dist < self.v * (ego.rt + 6.0):
                return flags, (to_node - 7.0, 0.0), np.inf
        elif visible and yields and self.dist > 0:  # it should stop, but slow down to be sure
            return flags, None, 5.0 + 4.0 * (1 - ego.style.caution)
        return flags, None, np.inf

    def world(self) -> tuple[float, float, float]:
        u = -self.out_dir
        right = np.array([u[1], -u[0]])
        p = self.node_xy + self.out_dir * self.dist + right * self.lane_off
        return float(p[0]), float(p[1]), float(np.arctan2(u[1], u[0]))


class Signal:
    """A traffic light at a stop line; the human decides at amber whether to stop or go."""

    def __init__(self, s, rng):
        self.s = s
        self.cycle = rng.uniform(45, 80)
        self.green = rng.uniform(0.5, 0.7) * self.cycle
        self.offset = rng.uniform(0, self.cycle)
        self.decision = None  # the human's, for this amber/red phase: "stop" or "go"

    def state(self, t: float) -> str:
        ph = (t + self.offset) % self.cycle
        return "green" if ph < self.green else "amber" if ph < self.green + 3.0 else "red"

    def stops(self, ego: Ego) -> bool:
        """Whether the human stops at it: decided once per phase, as seen a reaction time ago."""
        gap, v, style = self.s - ego.s, ego.v, ego.style
        seen = self.state(ego.t - ego.rt)
        if seen == "green" or gap > 100:
            self.decision = None
        elif self.decision is None:
            comfortable = v * v / (2 * style.b_comf) + 2.0
            possible = v * v / (2 * B_MAX) + 1.0
            if seen == "amber":  # in the dilemma zone it is the human's temper
                go = gap < possible or (gap < comfortable and ego.rng.random() < style.amber_go)
            else:
                go = gap < possible and v > 1.0
            self.decision = "go" if go else "stop"
        return self.decision == "stop"


@dataclass
class Plan:
    obstructions: list = field(default_factory=list)
    pedestrians: list = field(default_factory=list)
    cut_ins: list = field(default_factory=list)
    cross: list = field(default_factory=list)
    static_s: np.ndarray = None      # static objects to draw, sorted by s
    static: list = None


class _Room:
    """Free stretches of the route: away from junctions, signals, crossings and other hazards."""

    def __init__(self, path):
        blocked = [(0.0, 40.0), (path.length_m - 120.0, np.inf)]
        blocked += [(a - 15.0, b + 12.0) for a, b in path.inter_s]
        blocked += [(q - 12.0, q + 6.0) for q in path.signal_s]
        blocked += [(q - 10.0, q + 8.0) for q in path.crossing_s]
        self.blocked = sorted(blocked)

    def place(self, s: float, need: float) -> float | None:
        """The first s' ≥ s with [s', s' + need] free (then taken), or None."""
        for a, b in self.blocked:
            if b <= s:
                continue
            if a >= s + need:
                break
            s = b
        if not np.isfinite(s):
            return None
        self.take(s, s + need)
        return s

    def take(self, a: float, b: float) -> None:
        self.blocked = sorted(self.blocked + [(a, b)])


def _geometry(path, s: float):
    i = min(int(s / 0.5), len(path.xy) - 1)
    hw, off = float(path.half_width_m[i]), float(path.lane_offset_m[i])
    return hw, off, -(hw - off), int(path.lanes[i])


def _max_shift(hw, off) -> float:
    return min(3.0, hw + off - CAR_HALF_W - 0.4)


def plan_hazards(net, path, style, rng, node_at_s=None) -> Plan:
    """Where the route's hazards are: drawn from ``rng`` before the drive starts."""
    plan = Plan()
    room = _Room(path)
    # --- parked cars and road works, every ~250 m and ~800 m of free kerb
    for kind, spacing, need in (("roadworks", 800.0, 100.0), ("parked", 250.0, 45.0)):
        s = rng.exponential(spacing / 2)
        while s < path.length_m:
            s = room.place(s, need)
            if s is None:
                break
            start, s = s, s + need + rng.exponential(spacing)
            s0 = start + (45.0 if kind == "roadworks" else 20.0)  # room for the sign, the taper
            hw, off, kerb, _ = _geometry(path, s0)
            if hw < 2.4:
                continue
            clear = style.clearance_m
            objs = []
            if kind == "parked":
                n = int(rng.choice([1, 1, 2, 3]))
                lat = kerb + PARKED_CLEAR_M + rng.uniform(0.0, 0.7)
                for j in range(n):
                    objs.append(("parked", s0 + j * rng.uniform(5.4, 6.6) + 2.25, lat, 0,
                                 int(rng.integers(6))))
                s1 = objs[-1][1] + 2.25
                need_m = lat + CAR_HALF_W + clear + CAR_HALF_W
                v_cap = rng.uniform(4.5, 7.5)
                lead_in = 2.0
            else:
                length = rng.uniform(15, 45)
                width = rng.uniform(1.2, 2.6)
                y_cone = kerb + width
                s1 = s0 + length
                for q in np.arange(s0 - 8.0, s0, 2.0):  # the taper
                    objs.append(("cone", q, kerb + 0.3 + (width - 0.3) * (q - s0 + 8.0) / 8.0, 0, 0))
                for q in np.arange(s0, s1 + 0.1, 3.0):
                    objs.append(("cone", q, y_cone, 0, 0))
                objs.append(("barrier", s0 + 0.6, kerb + 0.2 + (width - 0.3) / 2, width - 0.3, 0))
                objs.append(("barrier", s1, kerb + 0.2 + (width - 0.3) / 2, width - 0.3, 0))
                objs.append(("sign", s0 - rng.uniform(25, 40), kerb - 0.8, 0, 0))
                need_m = y_cone + clear + CAR_HALF_W
                v_cap = rng.uniform(4.2, 8.3)
                lead_in = 9.0
            shift = min(max(need_m, 0.0), _max_shift(hw, off))
            plan.obstructions.append(Obstruction(kind, s0, s1, shift if shift > 0.25 else 0.0,
                                                 v_cap, lead_in, objs))
    plan.obstructions.sort(key=lambda o: o.s0)
    # --- pedestrians: at half the uncontrolled crossings, and some mid-block
    ped_s = [(s, True) for s in path.crossing_s if rng.random() < 0.55]
    ped_s += [(s, False) for s in rng.uniform(60, path.length_m - 50, size=int(path.length_m / 400))]
    for s, zebra in sorted(ped_s):
        if any(o.s0 - 15 < s < o.s1 + 10 for o in plan.obstructions):
            continue
        plan.pedestrians.append(Pedestrian(
            s=float(s), side=float(rng.choice([-1.0, 1.0])), speed=rng.uniform(1.1, 1.7),
            will_cross=bool(rng.random() < (0.65 if zebra else 0.5)), ttc=rng.uniform(1.6, 5.0),
            zebra=zebra, color=int(rng.integers(6))))
        room.take(s - 5.0, s + 5.0)
    # --- cut-ins, every ~300 m of free kerb
    s = rng.exponential(150.0)
    while s < path.length_m:
        s = room.place(s, 50.0)
        if s is None:
            break
        at, s = s + 40.0, s + 50.0 + rng.exponential(300.0)
        hw, off, kerb, lanes = _geometry(path, at)
        i = min(int(at / 0.5), len(path.xy) - 1)
        lane_ok = (not path.two_way[i] and lanes >= 2) or lanes >= 4
        lane = bool(lane_ok and rng.random() < 0.6)
        c = CutIn(s=float(at), lane=lane,
                  go_s=rng.uniform(1.0, 2.2) if lane else rng.uniform(1.3, 2.6),
                  blink_s=rng.uniform(1.5, 3.0), merge_s=rng.uniform(1.8, 3.0),
                  color=int(rng.integers(6)))
        c.y0 = c.y = 2 * hw / lanes if lane else kerb - 1.1  # the next lane, or a parking bay
        plan.cut_ins.append(c)
    # --- cross traffic at unsignalled junctions
    if node_at_s is not None:
        plan.cross = _plan_cross(net, path, node_at_s, rng)
    # static objects, for the camera
    static = [o for ob in plan.obstructions for o in ob.objects]
    static.sort(key=lambda o: o[1])
    plan.static = static
    plan.static_s = np.array([o[1] for o in static])
    return plan


def _plan_cross(net, path, node_at_s, rng) -> list:
    """A car on a side street at ~70 % of the unsignalled junctions."""
    node_s, node_id = node_at_s
    out = []
    for (a, b), signal in zip(path.inter_s, path.inter_signal):
        if signal or a < 60 or b > path.length_m - 120 or rng.random() > 0.7:
            continue
        here = node_id[(node_s >= a - 0.5) & (node_s <= b + 0.5)]
        route_nodes = set(node_id[(node_s >= a - 40) & (node_s <= b + 40)].tolist())
        n0 = int(here[0])
        h = float(np.interp(a, np.arange(len(path.heading)) * 0.5, path.heading))
        fwd = np.array([np.cos(h), np.sin(h)])
        arms = []
        for k in np.flatnonzero((net.edge_u == n0) | (net.edge_v == n0)):
            other = net.edge_v[k] if net.edge_u[k] == n0 else net.edge_u[k]
            if other in route_nodes:
                continue
            incoming = (not net.edge_oneway[k]) or net.edge_v[k] == n0
            if not incoming:
                continue
            c = net.edge_coords[k] if net.edge_u[k] == n0 else net.edge_coords[k][::-1]
            far = c[min(len(c) - 1, 3)] - c[0]
            if np.linalg.norm(far) < 8.0:
                continue
            d = far / np.linalg.norm(far)
            if abs(fwd[0] * d[1] - fwd[1] * d[0]) < 0.6:  # not a crossing street
                continue
            arms.append((k, d))
        if not arms:
            continue
        k, d = arms[int(rng.integers(len(arms)))]
        from_right = (fwd[0] * d[1] - fwd[1] * d[0]) < 0
        out.append(CrossCar(s_node=float(a + (b - a) / 2), node_xy=net.node_xy[n0].copy(),
                            out_dir=d, lane_off=min(1.6, net.edge_width_m[k] / 4 + 0.2),
                            from_right=bool(from_right),
                            rude=bool(not from_right and rng.random() < 0.2),
                            speed=rng.uniform(5.0, 9.0), delay_s=rng.uniform(-2.0, 2.5),
                            color=int(rng.integers(6))))
    return out
