"""Routes through the road graph and the traffic model every car obeys, the ego car included.

Routes. A car keeps to the inner lane of its direction (the only one on one-lane roads), which
leaves every turn a radius the ego car's steering can follow; at a junction it turns with
probability :data:`P_TURN`. Its speed limit per point is the speed drawn for its road type per
leg (scenes.config.ROAD_SPEEDS_MPS), capped by curvature and braked into in time. Traffic routes
are extended from the traffic stream before a car reaches their end.

Rules, decided at the control rate (100 Hz):

* Car following by IDM against the nearest obstacle in the car's corridor (its half width +
  :data:`CORRIDOR_M`) along its own path: other cars (the ego car too), pedestrians (stopped
  obstacles, counted in front of the car only; one walking on a crossing widens the corridor by
  :data:`CROSSING_LOOKOUT_M` while the car can still stop short of it), and the stop line
  as a stationary virtual obstacle while the car may not pass it.
* Junctions of three or more roads: a car needs a grant to pass its stop line (front
  :data:`LINE_BEFORE_M` before its connector). Grants go first come (from the request distance
  v^2/2b + :data:`REQUEST_MARGIN_M`), only on green, after a full stop of
  :data:`STOP_SIGN_S` at a stop sign, when no granted car's connector path comes within
  :data:`CONFLICT_M` of its own, and when the exit lane has room; a grant ends when the car's rear
  clears the connector, or before the line when the light turns red (or yellow and it can stop).
* Traffic cars move kinematically at constant speed over a control period and never advance into
  an obstacle they see; the ego car gets its commanded acceleration and its physics follows it.
"""

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from scenes.actors import CarsView, PedsView, PED_RADIUS_M
from scenes.config import ROAD_SPEEDS_MPS
from scenes.layout import Layout, town_layout
from scenes.signals import GREEN, RED, YELLOW, Signals

__all__ = ["Route", "make_route", "extend_route", "Traffic", "DS", "P_TURN", "LINE_BEFORE_M", "road_kind"]

DS = 0.5  # route resolution, metres
A_LAT = 2.5  # lateral acceleration limit in curves, m/s^2
DECEL = 2.0  # planned braking into curves, m/s^2
P_TURN = 0.65
# IDM
A_MAX, B_COMF, T_GAP, S0, DELTA = 1.5, 2.5, 1.2, 2.0, 4
B_HARD = 8.0
CORRIDOR_M = 0.4
CROSSING_LOOKOUT_M = 2.5
PED_STANDOFF_M = 1.0  # cars stop this much further from a pedestrian than from a car: room to walk past the bumper
SCAN_M = 45  # how far ahead (m) each car looks, at 1 m steps
LINE_BEFORE_M = 4.0
LINE_STOP_M = 1.0  # cars stop this far before the stop line
REQUEST_MARGIN_M = 15.0
CONFLICT_M = 2.6
STOP_SIGN_S = 1.0
SLOW_MPS = 3.0  # an exit lane has no room while a car slower than this is in the first car length of it
EXTEND_AHEAD_M = 250.0  # extend a traffic route when its end is this close
EXTEND_BY_M = 600.0


def road_kind(L: Layout, k: int) -> str:
    """The speed class of road ``k``: its zone, "arterial"/"avenue" for two lanes each way."""
    r = L.roads[k]
    if r.lanes > 1:
        return {"industrial": "arterial", "downtown": "avenue"}.get(r.zone, r.zone)
    return r.zone


@dataclass(frozen=True)
class Route:
    """A lane-following path resampled every DS metres, with its junctions and speed limits.

    ``legs`` are the (road, from-node) pairs it drives; ``node_s`` and ``exit_s`` the arc lengths
    where each connector between two legs starts and ends; ``vmax`` the speed limit per point;
    ``cruise`` the speed drawn per leg.
    """

    xy: np.ndarray
    heading: np.ndarray
    legs: tuple
    node_s: np.ndarray
    exit_s: np.ndarray
    cruise: np.ndarray
    vmax: np.ndarray = field(repr=False)

    @property
    def length(self) -> float:
        return (len(self.xy) - 1) * DS


def _lane(L: Layout, road_idx: int, frm: int, offset: float) -> np.ndarray:
    r = L.roads[road_idx]
    s0, s1 = L.node_hw[r.a], r.length - L.node_hw[r.b]
    s = np.linspace(s0, s1, max(2, int((s1 - s0) / 3.0) + 1))
    p, t = r.sample(s)
    if frm != r.a:
        p, t = p[::-1], -t[::-1]
    right = np.stack([t[:, 1], -t[:, 0]], 1)
    return p + right * offset


def _leg_lane(L: Layout, leg: tuple[int, int]) -> np.ndarray:
    """The lane a leg drives (read-only; cached, the layouts are fixed)."""
    return _lane_of(L.town, L.area, int(leg[0]), int(leg[1]))


@lru_cache(maxsize=None)
def _lane_of(town: int, area: str, road: int, frm: int) -> np.ndarray:
    L = town_layout(town, area)
    lane = _lane(L, road, frm, 0.5 * L.roads[road].lane_w)
    lane.flags.writeable = False
    return lane


@lru_cache(maxsize=None)
def _lane_length(town: int, area: str, road: int, frm: int) -> float:
    return float(np.linalg.norm(np.diff(_lane_of(town, area, road, frm), axis=0), axis=1).sum())


def _connector(p0, d0, p1, d1, n=14) -> np.ndarray:
    """A cubic Bezier from p0 (heading d0) to p1 (heading d1), close to a circular arc for turns."""
    k = np.linalg.norm(p1 - p0) / 3.0
    A = np.array([d0, -d1]).T
    if abs(np.linalg.det(A)) > 1e-2:
        a, b = np.linalg.solve(A, p1 - p0)
        if 0 < a < 40 and 0 < b < 40:
            k = 0.55 * min(a, b)
    c0, c1 = p0 + k * d0, p1 - k * d1
    t = np.linspace(0, 1, n)[1:-1, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c0 + 3 * (1 - t) * t ** 2 * c1 + t ** 3 * p1


@lru_cache(maxsize=None)
def _turn_path(town: int, area: str, road_a: int, frm_a: int, road_b: int, frm_b: int) -> np.ndarray:
    """The connector from the end of one leg's lane to the start of the next's (cached, read-only)."""
    a, b = _lane_of(town, area, road_a, frm_a), _lane_of(town, area, road_b, frm_b)
    conn = _connector(a[-1], _unit(a[-1] - a[-2]), b[0], _unit(b[1] - b[0]))
    conn.flags.writeable = False
    return conn


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


def _walk(L: Layout, rng: np.random.Generator, legs: list, length_m: float, first_turns: int = 0) -> list:
    """``legs`` continued through the graph (no U-turns but at dead ends) by at least ``length_m`` of lane."""
    legs, total = list(legs), 0.0
    while total < length_m:
        to, options, turns = _next_legs(L.town, L.area, *legs[-1])
        if turns and (len(legs) <= first_turns or rng.random() < P_TURN):
            options = turns
        legs.append((options[rng.integers(len(options))], to))
        total += _lane_length(L.town, L.area, *legs[-1])
    return legs


@lru_cache(maxsize=None)
def _next_legs(town: int, area: str, road: int, frm: int) -> tuple[int, tuple, tuple]:
    """Where a leg ends, the roads a car may take on from there (no U-turns but at dead ends) and which of them turn."""
    L = town_layout(town, area)
    r = L.roads[road]
    to = r.b if frm == r.a else r.a
    lane = _lane_of(town, area, road, frm)
    d_in = _unit(lane[-1] - lane[-2])
    options = tuple(k for k in L.node_roads[to] if k != road) or (road,)

    def d_out(k):
        q = L.roads[k]
        t = q.sample(0.0)[1] if q.a == to else -q.sample(q.length)[1]
        return float(t @ d_in)

    return to, options, tuple(k for k in options if d_out(k) < 0.7)


def _leg_speeds(L: Layout, legs: list, rng: np.random.Generator) -> np.ndarray:
    """A cruise speed per leg, uniform in its road kind's range."""
    return np.array([rng.uniform(*ROAD_SPEEDS_MPS[road_kind(L, k)]) for k, _ in legs])


def _route(L: Layout, legs: list, cruise: np.ndarray) -> Route:
    """The path of ``legs`` resampled every DS, with its connectors and speed limits."""
    pieces, starts, ends, n = [], [], [], 0
    for j, leg in enumerate(legs):
        seg = _leg_lane(L, leg)
        if j:
            conn = _turn_path(L.town, L.area, *legs[j - 1], *leg)
            starts.append(n - 1)
            pieces.append(conn)
            n += len(conn)
            ends.append(n)
        pieces.append(seg)
        n += len(seg)
    pts = np.concatenate(pieces)
    seg_len = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    s = np.arange(0.0, cum[-1], DS)
    xy = np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], 1)
    d = np.gradient(xy, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    node_s, exit_s = cum[np.asarray(starts, int)], cum[np.asarray(ends, int)]
    return Route(xy, heading, tuple(legs), node_s, exit_s, cruise, _speed_limit(heading, node_s, cruise))


def _speed_limit(heading: np.ndarray, node_s: np.ndarray, cruise: np.ndarray) -> np.ndarray:
    """Max speed at every route point: its leg's cruise speed, the curvature limit, braking ahead at DECEL."""
    k = len(heading)
    leg = np.searchsorted(node_s, np.arange(k) * DS, side="right")
    v = cruise[np.clip(leg, 0, len(cruise) - 1)].astype(float)
    w = int(3.0 / DS)
    dh = np.abs(np.gradient(heading)) / DS
    kappa = np.lib.stride_tricks.sliding_window_view(np.pad(dh, w, mode="edge"), 2 * w + 1).max(1)
    v = np.minimum(v, np.sqrt(A_LAT / np.maximum(kappa, 1e-4)))
    s = np.arange(k) * DS  # v_i = min over j >= i of sqrt(v_j^2 + 2 DECEL (s_j - s_i)): a reversed running minimum
    reach = np.minimum.accumulate((v * v + 2 * DECEL * s)[::-1])[::-1]
    return np.sqrt(np.maximum(reach - 2 * DECEL * s, 0.0))


def make_route(L: Layout, rng: np.random.Generator, length_m: float, first_turns: int = 0) -> Route:
    """A random walk from a random lane start, at least ``length_m`` long; turns at the first ``first_turns``
    junctions where it can. Draws the walk, then one cruise speed per leg."""
    ri = int(rng.integers(len(L.roads)))
    frm = L.roads[ri].a if rng.random() < 0.5 else L.roads[ri].b
    legs = [(ri, frm)]
    legs = _walk(L, rng, legs, length_m - _lane_length(L.town, L.area, ri, frm), first_turns)
    return _route(L, legs, _leg_speeds(L, legs, rng))


def extend_route(L: Layout, route: Route, rng: np.random.Generator, length_m: float) -> Route:
    """``route`` walked on by ``length_m``; its points so far are unchanged."""
    legs = _walk(L, rng, list(route.legs), length_m)
    cruise = np.concatenate([route.cruise, _leg_speeds(L, legs[len(route.legs):], rng)])
    return _route(L, legs, cruise)


# --- the traffic model ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Junction:
    """One junction on a car's route: where its front must stop and where its rear clears the connector."""

    node: int
    road_in: int
    road_out: int
    line_s: float
    exit_s: float
    approach: int  # signal approach index, -1 without a light
    stop_sign: bool


def _junctions(L: Layout, route: Route, signals: Signals, stops: frozenset) -> list[_Junction]:
    """The controlled junctions (three or more roads) a route passes, in order."""
    out = []
    for j, (road_in, frm) in enumerate(route.legs[:-1]):
        r = L.roads[road_in]
        node = r.b if frm == r.a else r.a
        if len(L.node_roads[node]) < 3:
            continue
        out.append(_Junction(node, road_in, route.legs[j + 1][0], float(route.node_s[j] - LINE_BEFORE_M),
                             float(route.exit_s[j]), signals.index(node, road_in), (node, road_in) in stops))
    return out


def _idm(v: np.ndarray, v0: np.ndarray, gap: np.ndarray, v_lead: np.ndarray) -> np.ndarray:
    """IDM acceleration towards an obstacle ``gap`` metres ahead moving at ``v_lead`` (gap inf: free road)."""
    s_star = S0 + np.maximum(0.0, v * T_GAP + v * (v - v_lead) / (2 * np.sqrt(A_MAX * B_COMF)))
    free = 1.0 - (v / np.maximum(v0, 0.1)) ** DELTA
    return A_MAX * (free - (s_star / np.maximum(gap, 0.1)) ** 2)


class Traffic:
    """The cars of one sequence under the rules of the module docstring; the ego car is the last car.

    Traffic cars carry their state (arc length ``s``, speed ``v``) from one control time to the
    next; the ego car's comes from its physics at every :meth:`control`.
    """

    def __init__(self, layout: Layout, signals: Signals, stops: frozenset, routes: list[Route], start_s: np.ndarray,
                 half: np.ndarray, ego: Route, ego_half: tuple[float, float], extend_seed: int) -> None:
        self.layout, self.signals, self.stops = layout, signals, stops
        self._init = (list(routes), np.asarray(start_s, float), ego)
        self.half = np.concatenate([np.asarray(half, float).reshape(-1, 2), [ego_half]])
        self._extend_seed = int(extend_seed)
        self._conflicts: dict = {}
        self._paths: dict = {}
        self.reset()

    @property
    def n(self) -> int:
        """Number of traffic cars (the ego car is row n)."""
        return len(self.half) - 1

    def reset(self) -> None:
        routes, start_s, ego = self._init
        self._rng = np.random.default_rng(self._extend_seed)
        self.routes = routes + [ego]
        self.s = np.concatenate([start_s, [0.0]])
        self.v = np.zeros(len(self.routes))
        self.t = 0.0
        self._junc = [_junctions(self.layout, r, self.signals, self.stops) for r in self.routes]
        self._jk = np.zeros(len(self.routes), int)
        self.granted = np.zeros(len(self.routes), bool)
        self._request_t = np.full(len(self.routes), np.inf)
        self._stopped_since = np.full(len(self.routes), np.nan)
        self._served = np.zeros(len(self.routes), bool)
        self.events: list[dict] = []
        self._pack()
        self._load_junctions(np.arange(len(self.routes)))
        self._front_prev = self.s + self.half[:, 0]
        self._light = self._lights(0.0)

    # --- state as arrays --------------------------------------------------------------------------
    def _pack(self) -> None:
        """Pad every route into (cars, K) arrays for vectorised lookups."""
        k = max(len(r.xy) for r in self.routes)
        n = len(self.routes)
        self._xy, self._hd, self._vmax = np.zeros((n, k, 2)), np.zeros((n, k)), np.zeros((n, k))
        self._klen = np.array([len(r.xy) for r in self.routes])
        for i, r in enumerate(self.routes):
            m = len(r.xy)
            self._xy[i, :m], self._xy[i, m:] = r.xy, r.xy[-1]
            self._hd[i, :m], self._hd[i, m:] = r.heading, r.heading[-1]
            self._vmax[i, :m], self._vmax[i, m:] = r.vmax, 0.0
        step = int(round(1.0 / DS))  # the scan's 1 m grid: every step-th route point
        self._xy1, self._hd1 = np.ascontiguousarray(self._xy[:, ::step]), np.ascontiguousarray(self._hd[:, ::step])

    def _load_junctions(self, cars: np.ndarray) -> None:
        """Copy each of ``cars``' current junction into the per-car arrays (none left: a line at infinity)."""
        if not hasattr(self, "_jline"):
            n = len(self.routes)
            self._jline, self._jexit = np.full(n, np.inf), np.full(n, np.inf)
            self._jnode, self._jappr = np.full(n, -1), np.full(n, -1)
            self._jstop = np.zeros(n, bool)
        for i in cars:
            js, k = self._junc[i], self._jk[i]
            if k < len(js):
                j = js[k]
                self._jline[i], self._jexit[i], self._jnode[i], self._jappr[i], self._jstop[i] = \
                    j.line_s, j.exit_s, j.node, j.approach, j.stop_sign
            else:
                self._jline[i], self._jexit[i], self._jnode[i], self._jappr[i], self._jstop[i] = np.inf, np.inf, -1, -1, False

    def _at(self, s: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Route position, heading and speed limit of cars ``rows`` (all) at arc lengths ``s`` (rows,) or (rows, M)."""
        rows = np.arange(len(self.routes)) if rows is None else rows
        r = rows.reshape((-1,) + (1,) * (np.ndim(s) - 1))
        f = np.clip(s / DS, 0, self._klen[r] - 1.001)
        i0 = f.astype(int)
        w = f - i0
        xy = (1 - w)[..., None] * self._xy[r, i0] + w[..., None] * self._xy[r, i0 + 1]
        hd = (1 - w) * self._hd[r, i0] + w * self._hd[r, i0 + 1]
        return xy, hd, self._vmax[r, i0]

    def traffic_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(xy (n, 2), yaw (n,)) of the traffic cars at time ``t`` in the current control period."""
        rows = np.arange(self.n)
        xy, hd, _ = self._at(self.s[:-1] + self.v[:-1] * (t - self.t), rows)
        return xy, hd

    def view(self, t: float, ego_xy: np.ndarray, ego_yaw: float, ego_v: float) -> CarsView:
        """Every car at time ``t`` (in the current control period), the ego car (from its physics) last."""
        xy, hd = self.traffic_poses(t)
        return CarsView(np.concatenate([xy, [ego_xy]]), np.concatenate([hd, [ego_yaw]]), np.concatenate([self.v[:-1], [ego_v]]),
                        self.half[:, 0].copy(), self.half[:, 1].copy())

    # --- one control step ----------------------------------------------------------------------------
    def advance_to(self, t: float) -> None:
        """Move the traffic cars to time ``t`` at their speeds of the last control period."""
        self.s[:-1] += self.v[:-1] * (t - self.t)
        self.t = t

    def control(self, cars: CarsView, peds: PedsView, ego_s: float) -> float:
        """Decide every car's acceleration for the period starting at ``self.t``; return the ego car's (m/s^2).

        ``cars`` is :meth:`view` at this time, ``ego_s`` the ego car's arc length along its route.
        """
        t = self.t
        self.s[-1], self.v[-1] = ego_s, cars.speed[-1]
        self._extend()
        s, v = self.s, self.v
        front = s + self.half[:, 0]
        self._clear_junctions(s)
        light = self._light = self._lights(t)
        self._record_crossings(front, light, t)
        dist = self._jline - front
        before = dist > 0.0
        stoppable = dist >= v * v / (2 * B_COMF) - 0.5
        must_stop = (light == RED) | ((light == YELLOW) & stoppable)
        self.granted &= ~(before & must_stop)
        self._stop_signs(v, dist, t)
        self._grant(cars, v, dist, light, t)
        v0 = self._vmax[np.arange(len(s)), np.minimum((s / DS).astype(int), self._klen - 1)]
        gap, v_lead = self._scan(cars, peds)
        acc = _idm(v, v0, gap, v_lead)
        line = before & (must_stop | ~self.granted)
        acc_line = _idm(v, v0, dist + S0 - LINE_STOP_M, np.zeros_like(v))
        acc = np.where(line, np.minimum(acc, acc_line), acc)
        acc = np.clip(acc, -B_HARD, A_MAX)
        dt = 0.01
        v_new = np.maximum(0.0, v + acc * dt)
        v_new = np.minimum(v_new, np.maximum(0.0, (gap - 0.5) / dt))  # never advance into what is seen
        v_new = np.where(line, np.minimum(v_new, np.maximum(0.0, (dist - 0.05) / dt)), v_new)
        self.v[:-1] = v_new[:-1]
        return float(acc[-1])

    def waiting_at_red(self) -> np.ndarray:
        """(cars,) bool: standing (below 0.1 m/s) within 3 m before the stop line of a red light."""
        dist = self._jline - (self.s + self.half[:, 0])
        return (self._light == RED) & (dist > 0.0) & (dist < 3.0) & (self.v < 0.1)

    def _extend(self) -> None:
        """Walk on every traffic route that ends within EXTEND_AHEAD_M of its car (traffic stream, car order)."""
        short = [i for i in range(self.n) if self.routes[i].length - self.s[i] < EXTEND_AHEAD_M]
        for i in short:
            self.routes[i] = extend_route(self.layout, self.routes[i], self._rng, EXTEND_BY_M)
            self._junc[i] = _junctions(self.layout, self.routes[i], self.signals, self.stops)
        if short:
            self._pack()

    def _record_crossings(self, front: np.ndarray, light: np.ndarray, t: float) -> None:
        """Append an event for every car whose front passed its stop line since the last decision."""
        for i in np.flatnonzero((self._front_prev < self._jline) & (front >= self._jline)):
            self.events.append({"car": int(i), "ego": bool(i == self.n), "node": int(self._jnode[i]),
                                "road": int(self._junc[i][self._jk[i]].road_in), "state": int(light[i]),
                                "granted": bool(self.granted[i]), "t": float(t)})
        self._front_prev = front.copy()

    def _clear_junctions(self, s: np.ndarray) -> None:
        """Move on to the next junction once a car's rear clears the connector (its grant ends)."""
        done = np.flatnonzero(s - self.half[:, 0] > self._jexit + 0.5)
        if len(done):
            self._jk[done] += 1
            self.granted[done] = False
            self._request_t[done] = np.inf
            self._served[done] = False
            self._stopped_since[done] = np.nan
            self._load_junctions(done)

    def _lights(self, t: float) -> np.ndarray:
        """Per car, the light of its next junction (GREEN where it has none)."""
        if not len(self.signals.approaches):
            return np.full(len(self.routes), GREEN)
        return np.where(self._jappr >= 0, self.signals.states(t)[np.maximum(self._jappr, 0)], GREEN)

    def _stop_signs(self, v: np.ndarray, dist: np.ndarray, t: float) -> None:
        """A car at a stop sign is served once it has stood at the line for STOP_SIGN_S."""
        at_line = self._jstop & (dist < LINE_STOP_M + 2.0) & (dist > -0.5) & (v < 0.2)
        self._stopped_since = np.where(at_line, np.where(np.isnan(self._stopped_since), t, self._stopped_since), np.nan)
        self._served |= at_line & (t - self._stopped_since >= STOP_SIGN_S - 1e-9)

    def _grant(self, cars: CarsView, v: np.ndarray, dist: np.ndarray, light: np.ndarray, t: float) -> None:
        """Grant the junction to the requesting cars that may go, first come first served."""
        near = (dist > 0.0) & (dist < v * v / (2 * B_COMF) + REQUEST_MARGIN_M) & (self._jnode >= 0)
        self._request_t = np.where(near & np.isinf(self._request_t), t, self._request_t)
        want = near & ~self.granted & (light == GREEN) & (~self._jstop | self._served)
        for i in sorted(np.flatnonzero(want), key=lambda i: (self._request_t[i], i)):
            holders = np.flatnonzero(self.granted & (self._jnode == self._jnode[i]))
            if all(not self._conflict(i, h) for h in holders) and self._exit_room(i, cars):
                self.granted[i] = True

    def _movement(self, i: int) -> tuple:
        j = self._junc[i][self._jk[i]]
        key = (j.node, j.road_in, j.road_out)
        if key not in self._paths:
            r = self.routes[i]
            a, b = int((j.line_s - self.half[i, 0]) / DS), int((j.exit_s + self.half[i, 0]) / DS) + 1
            self._paths[key] = r.xy[max(a, 0):b]
        return key

    def _conflict(self, i: int, h: int) -> bool:
        """Whether the connector paths of cars i and h at their junction come within CONFLICT_M (same approach: no)."""
        a, b = self._movement(i), self._movement(h)
        if a[1] == b[1]:
            return False
        key = (a, b) if a <= b else (b, a)
        if key not in self._conflicts:
            p, q = self._paths[a], self._paths[b]
            self._conflicts[key] = bool((((p[:, None] - q[None]) ** 2).sum(-1) < CONFLICT_M ** 2).any())
        return self._conflicts[key]

    def _exit_room(self, i: int, cars: CarsView) -> bool:
        """Whether the first car length past car i's connector is free of slow cars."""
        length = 2 * self.half[i, 0] + S0
        pts, _, _ = self._at(self._jexit[i] + np.arange(0.0, length + 1.0, 1.0)[None], np.array([i]))
        others = np.flatnonzero((np.arange(len(cars.xy)) != i) & (cars.speed < SLOW_MPS))
        if not len(others):
            return True
        d = _box_distance(pts[0][None], cars.xy[others], cars.heading[others], cars.half[others])
        return bool((d >= self.half[i, 1] + CORRIDOR_M).all())

    def _scan(self, cars: CarsView, peds: PedsView) -> tuple[np.ndarray, np.ndarray]:
        """Per car: gap (m, front to the nearest obstacle in its corridor ahead; inf if none) and that obstacle's speed.

        Each car looks along its own path at the route's whole metres from just behind its centre; an obstacle
        counts from the first point inside the corridor, one metre back (so the gap is never overestimated).
        Only pairs closer than the scan's reach are tested.
        """
        n = len(cars.xy)
        gap, v_lead = np.full(n, np.inf), np.zeros(n)
        half = cars.half
        reach = SCAN_M + half[:, 0] + 3.0
        d_cc = np.hypot(*(cars.xy[:, None] - cars.xy[None]).transpose(2, 0, 1))
        np.fill_diagonal(d_cc, np.inf)
        ci, cj = np.nonzero(d_cc < reach[:, None] + half[None, :, 0])
        pi, pj = np.nonzero(np.hypot(*(cars.xy[:, None] - peds.xy[None]).transpose(2, 0, 1)) < reach[:, None])
        if not len(ci) and not len(pi):
            return gap, v_lead
        k0 = np.floor(self.s).astype(int)
        idx = np.minimum(k0[:, None] + np.arange(SCAN_M)[None], self._xy1.shape[1] - 1)
        ahead = (k0 - self.s)[:, None] + np.arange(SCAN_M)[None] - 1.0 - half[:, :1]  # (n, H) gap if the hit is there
        if len(ci):
            pts = self._xy1[ci[:, None], idx[ci]]
            inside = _box_distance(pts, cars.xy[cj], cars.heading[cj], half[cj]) < (half[ci, 1] + CORRIDOR_M)[:, None]
            along = cars.speed[cj][:, None] * np.cos(cars.heading[cj][:, None] - self._hd1[ci[:, None], idx[ci]])
            _nearest(gap, v_lead, ci, inside, ahead[ci], along)
        if len(pi):
            pts = self._xy1[pi[:, None], idx[pi]]
            walking = peds.on_road & ((peds.vel ** 2).sum(1) > 0.04)
            narrow = half[pi, 1] + CORRIDOR_M + PED_RADIUS_M
            d2 = ((pts - peds.xy[pj][:, None]) ** 2).sum(-1)
            stop_at = ahead[pi] - PED_STANDOFF_M
            # in the corridor in front of the car (one beside it waits for it to pass); a walker on a crossing
            # further out only while the car can still stop short of it (else it clears the crossing)
            inside = (d2 < (narrow ** 2)[:, None]) & (ahead[pi] > -1.5)
            inside |= (d2 < ((narrow + CROSSING_LOOKOUT_M) ** 2)[:, None]) & walking[pj][:, None] & (stop_at > 0.5)
            _nearest(gap, v_lead, pi, inside, stop_at, np.zeros(inside.shape))
        return gap, v_lead


def _nearest(gap: np.ndarray, v_lead: np.ndarray, car: np.ndarray, inside: np.ndarray, ahead: np.ndarray,
             speed_along: np.ndarray) -> None:
    """Fold pair hits (pairs, H) into each car's nearest obstacle (in place): its gap and speed along the path."""
    hit = inside.any(1)
    if not hit.any():
        return
    car, inside, ahead, speed_along = car[hit], inside[hit], ahead[hit], speed_along[hit]
    k = inside.argmax(1)
    rows = np.arange(len(k))
    g, vl = ahead[rows, k], np.maximum(0.0, speed_along[rows, k])
    order = np.lexsort((g, car))  # per car its nearest first
    first = np.r_[True, car[order][1:] != car[order][:-1]]
    c, g, vl = car[order][first], g[order][first], vl[order][first]
    closer = g < gap[c]
    gap[c[closer]], v_lead[c[closer]] = g[closer], vl[closer]


def _box_distance(pts: np.ndarray, xy: np.ndarray, yaw: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Distance from points pts (B, H, 2) to oriented box b (xy (B, 2), yaw (B,), half (B, 2)) -> (B, H);
    pts (1, H, 2) broadcast against every box."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    rel = pts - xy[:, None]
    lx = rel[..., 0] * c + rel[..., 1] * s
    ly = -rel[..., 0] * s + rel[..., 1] * c
    ex = np.maximum(np.abs(lx) - half[:, 0:1], 0.0)
    ey = np.maximum(np.abs(ly) - half[:, 1:2], 0.0)
    return np.hypot(ex, ey)
