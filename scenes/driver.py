"""Routes through the road graph, the ego car's controller, and kinematic traffic and pedestrians.

``Driver.step`` advances exactly one physics step: controller -> actuators (the controller runs at
100 Hz and holds its commands in between, like a car's ECU), kinematic traffic/pedestrian mocap
update for the new time, ``mj_step``. Steering is pure pursuit on the rear axle; speed follows a
profile along the route: per-road cruise speeds (5-15 m/s), curvature limits, braking before turns,
and stops at some intersections.
"""

from dataclasses import dataclass

import mujoco
import numpy as np

from scenes.layout import Layout
from scenes.vehicle import BRAKE_KV, DRIVE_TORQUE_NM, EGO_BODY, MAX_STEER_RAD, WHEEL_RADIUS_M, WHEELBASE_M

__all__ = ["Route", "make_route", "Driver", "DriverPlan"]

DS = 0.5  # route resolution, metres
A_LAT = 2.5  # lateral acceleration limit, m/s^2
DECEL = 2.0  # planned braking, m/s^2
CONTROL_EVERY = 10  # physics steps per controller update (100 Hz)
EGO_MASS = 1400.0


@dataclass
class Route:
    """A lane-following path, resampled every DS metres: points (K, 2), headings (K,), and where nodes are."""

    xy: np.ndarray
    heading: np.ndarray
    node_s: np.ndarray  # arc length at which the path reaches each intersection (start of a connector)
    cruise: np.ndarray  # (K,) cruise speed of the road each point belongs to (filled by the planner)

    @property
    def length(self) -> float:
        return (len(self.xy) - 1) * DS


def _resample(pts: np.ndarray, marks: list) -> tuple[np.ndarray, np.ndarray, list]:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-6])
    pts = pts[keep]
    idx_map = np.cumsum(keep) - 1
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    s = np.arange(0.0, cum[-1], DS)
    xy = np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], 1)
    d = np.gradient(xy, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return xy, heading, [cum[idx_map[m]] for m in marks]


def _lane(L: Layout, road_idx: int, frm: int, offset: float) -> np.ndarray:
    r = L.roads[road_idx]
    s0, s1 = L.node_hw[r.a], r.length - L.node_hw[r.b]
    s = np.linspace(s0, s1, max(2, int((s1 - s0) / 3.0) + 1))
    p, t = r.sample(s)
    if frm != r.a:
        p, t = p[::-1], -t[::-1]
    right = np.stack([t[:, 1], -t[:, 0]], 1)
    return p + right * offset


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


def make_route(L: Layout, rng: np.random.Generator, length_m: float, start=None, first_turns: int = 0) -> tuple[Route, list]:
    """A random walk (no U-turns) through the road graph, at least ``length_m`` long.

    Cars keep to the inner lane of their direction (the only one on one-lane roads), which leaves
    every turn a radius the ego car's steering can follow without touching a curb. At each
    intersection the walk turns with probability 0.5 (always at the first ``first_turns`` ones).
    ``start`` = (road index, from-node) or None to draw one. Returns the route and the list of
    (road index, from-node) legs it drives.
    """
    if start is None:
        ri = int(rng.integers(len(L.roads)))
        frm = L.roads[ri].a if rng.random() < 0.5 else L.roads[ri].b
    else:
        ri, frm = start
    legs, pieces, marks, total = [], [], [], 0.0
    while True:
        r = L.roads[ri]
        off = 0.5 * r.lane_w
        seg = _lane(L, ri, frm, off)
        if pieces:
            prev = pieces[-1]
            d0 = prev[-1] - prev[-2]
            d1 = seg[1] - seg[0]
            conn = _connector(prev[-1], d0 / np.linalg.norm(d0), seg[0], d1 / np.linalg.norm(d1))
            marks.append(sum(len(p) for p in pieces) - 1)
            pieces.append(conn)
        pieces.append(seg)
        legs.append((ri, frm))
        total += np.linalg.norm(np.diff(seg, axis=0), axis=1).sum()
        if total >= length_m:
            break
        to = r.b if frm == r.a else r.a
        options = [k for k in L.node_roads[to] if k != ri] or [ri]
        d_in = seg[-1] - seg[-2]
        d_in /= np.linalg.norm(d_in)

        def d_out(k):
            q = L.roads[k]
            t = q.sample(0.0)[1] if q.a == to else -q.sample(q.length)[1]
            return float(t @ d_in)

        turns = [k for k in options if d_out(k) < 0.7]
        if turns and (len(legs) <= first_turns or rng.random() < 0.5):
            options = turns
        ri, frm = int(options[rng.integers(len(options))]), to
    pts = np.concatenate(pieces)
    xy, heading, node_s = _resample(pts, marks)
    return Route(xy, heading, np.asarray(node_s), np.zeros(len(xy))), legs


def speed_profile(route: Route, cruise_per_leg: np.ndarray, v_max: float = 15.0) -> np.ndarray:
    """Max speed at every route point: cruise speed of its road, curvature limit, braking ahead."""
    k = len(route.xy)
    leg = np.searchsorted(route.node_s, np.arange(k) * DS, side="right")
    v = cruise_per_leg[np.clip(leg, 0, len(cruise_per_leg) - 1)].astype(float)
    dh = np.abs(np.gradient(route.heading)) / DS
    w = int(3.0 / DS)
    kappa = np.array([dh[max(0, i - w):i + w + 1].max() for i in range(k)])
    v = np.minimum(v, np.sqrt(A_LAT / np.maximum(kappa, 1e-4)))
    v = np.minimum(v, v_max)
    for i in range(k - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * DECEL * DS))
    return v


@dataclass
class DriverPlan:
    """Everything the sequence seed fixed: ego route, stops, traffic routes, pedestrians."""

    ego: Route
    ego_profile: np.ndarray
    stops: np.ndarray  # (S,) route arc lengths of stop points
    dwell_s: np.ndarray  # (S,) seconds stopped
    traffic: list  # [(Route, profile, s0)]
    peds: np.ndarray  # (P, 7): x0, y0, x1, y1, speed, phase, lateral offset


class Driver:
    """Drives the ego car along its route and animates traffic and pedestrians (see module doc)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, plan: DriverPlan, layout: Layout,
                 rng: np.random.Generator) -> None:
        if abs(model.opt.timestep - 0.001) > 1e-12:
            raise ValueError(f"model.opt.timestep must be 0.001 s, got {model.opt.timestep}")
        self.model, self.data, self.plan, self.layout = model, data, plan, layout
        self._body = model.body(EGO_BODY).id
        self._free_q = model.jnt_qposadr[model.joint("ego_free").id]
        self._free_v = model.jnt_dofadr[model.joint("ego_free").id]
        self._steer_q = [model.jnt_qposadr[model.joint(f"steer_{n}").id] for n in ("fl", "fr")]
        act = lambda n: model.actuator(n).id
        self._a_steer = [act("steer_fl"), act("steer_fr")]
        self._a_drive = [act("drive_rl"), act("drive_rr")]
        self._a_brake = [act(f"brake_{n}") for n in ("fl", "fr", "rl", "rr")]
        self._traffic_mocap = [model.body_mocapid[model.body(f"traffic_{i}").id] for i in range(len(plan.traffic))]
        self._ped_mocap = np.array([model.body_mocapid[model.body(f"ped_{i}").id] for i in range(len(plan.peds))], int)
        self._traffic_mocap = np.array(self._traffic_mocap, int)
        # traffic routes padded to one array (N, K): positions, headings, speed profiles
        n = len(plan.traffic)
        k = max((len(r.xy) for r, _, _ in plan.traffic), default=2)
        self._txy, self._thd, self._tprof = np.zeros((n, k, 2)), np.zeros((n, k)), np.zeros((n, k))
        self._tlen = np.array([len(r.xy) for r, _, _ in plan.traffic], int)
        for j, (r, prof, _) in enumerate(plan.traffic):
            m = len(r.xy)
            self._txy[j, :m], self._txy[j, m:] = r.xy, r.xy[-1]
            self._thd[j, :m], self._thd[j, m:] = r.heading, r.heading[-1]
            self._tprof[j, :m], self._tprof[j, m:] = prof, 0.0
        P = plan.peds
        seg = np.linalg.norm(P[:, 2:4] - P[:, 0:2], axis=1)
        self._ped_invlen = 1.0 / np.maximum(seg, 1e-6)
        dirv = (P[:, 2:4] - P[:, 0:2]) * self._ped_invlen[:, None]
        self._ped_nrm = np.stack([-dirv[:, 1], dirv[:, 0]], 1)
        self._ped_yaw = np.arctan2(dirv[:, 1], dirv[:, 0])
        # a per-run jitter of the controller's gains and look-ahead, drawn once
        self._la_gain = float(rng.uniform(0.4, 0.5))
        self.reset()

    # --- public API ---------------------------------------------------------------------------------
    def reset(self) -> None:
        m, d, p = self.model, self.data, self.plan
        mujoco.mj_resetData(m, d)
        x, y = p.ego.xy[0]
        yaw = p.ego.heading[0]
        d.qpos[self._free_q:self._free_q + 7] = [x, y, 0.002, np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
        self._i = 0  # route index of the car
        self._stop_k = 0
        self._dwell_until = None
        self._steps = 0
        self.throttle = self.brake = self.steer_cmd = 0.0
        self._ts = np.array([t[2] for t in p.traffic], float)
        self._tv = np.zeros(len(p.traffic))
        self._tyield = np.zeros(len(p.traffic), bool)
        self._ttarget = np.zeros(len(p.traffic))
        self._set_mocap(0.0)
        mujoco.mj_forward(m, d)

    def step(self) -> None:
        if self._steps % CONTROL_EVERY == 0:
            self._control()
        d = self.data
        d.ctrl[self._a_steer] = self.steer_cmd
        d.ctrl[self._a_drive] = self.throttle
        d.ctrl[self._a_brake] = self.brake
        self._advance_traffic(self.model.opt.timestep)
        self._set_mocap(d.time + self.model.opt.timestep)
        mujoco.mj_step(self.model, d)
        self._steps += 1

    def vehicle_state(self) -> dict:
        d = self.data
        lin = d.qvel[self._free_v:self._free_v + 3].copy()
        R = d.xmat[self._body].reshape(3, 3)
        ang = R @ d.qvel[self._free_v + 3:self._free_v + 6]
        return {
            "position": d.xpos[self._body].copy(),
            "quat_wxyz": d.xquat[self._body].copy(),
            "lin_vel": lin,
            "ang_vel": ang,
            "speed": float(lin @ R[:, 0]),
            "steer": float(np.mean(d.qpos[self._steer_q])),
            "throttle": float(self.throttle),
            "brake": float(self.brake),
        }

    @property
    def route_progress_m(self) -> float:
        """Arc length along the ego route of the car's current route point."""
        return self._i * DS

    # --- ego controller -----------------------------------------------------------------------------
    def _control(self) -> None:
        d, p = self.data, self.plan
        R = d.xmat[self._body].reshape(3, 3)
        fwd = R[:2, 0] / max(np.linalg.norm(R[:2, 0]), 1e-9)
        pos = d.xpos[self._body][:2]
        v = float(d.qvel[self._free_v:self._free_v + 3] @ R[:, 0])
        route = p.ego
        lo, hi = max(0, self._i - 10), min(len(route.xy), self._i + 80)
        self._i = lo + int(np.argmin(((route.xy[lo:hi] - pos) ** 2).sum(1)))
        if self._i >= len(route.xy) - 40:  # end of the route: stop and stay
            self.throttle, self.brake = 0.0, 1.0
            return
        # steering: pure pursuit around the rear axle
        rear = pos - fwd * WHEELBASE_M / 2
        la = float(np.clip(3.0 + self._la_gain * abs(v), 4.0, 12.0))
        j = min(len(route.xy) - 1, self._i + int((la + WHEELBASE_M / 2) / DS))
        tgt = route.xy[j] - rear
        alpha = np.arctan2(fwd[0] * tgt[1] - fwd[1] * tgt[0], fwd @ tgt)
        ld = max(np.linalg.norm(tgt), 1.0)
        self.steer_cmd = float(np.clip(np.arctan2(2 * WHEELBASE_M * np.sin(alpha), ld), -MAX_STEER_RAD, MAX_STEER_RAD))
        # speed
        s = self._i * DS
        ahead = int(max(2.0, abs(v) * 0.5) / DS)
        v_ref = float(p.ego_profile[self._i:self._i + ahead + 1].min())
        t = d.time
        if self._stop_k < len(p.stops):
            s_stop = p.stops[self._stop_k]
            if self._dwell_until is not None:
                if t >= self._dwell_until:
                    self._stop_k += 1
                    self._dwell_until = None
                else:
                    v_ref = 0.0
            elif s_stop - s < 2.0 and abs(v) < 0.3:
                self._dwell_until = t + float(p.dwell_s[self._stop_k])
                v_ref = 0.0
            else:
                v_ref = min(v_ref, np.sqrt(2 * DECEL * max(0.0, s_stop - s - 1.0)))
                if s > s_stop + 5.0:  # passed it (should not happen); do not brake forever
                    self._stop_k += 1
        v_ref = min(v_ref, self._follow_limit(pos, fwd))
        a_cmd = 1.2 * (v_ref - v) + 0.15  # small feed-forward for rolling losses
        if v_ref < 0.05 and abs(v) < 0.5:
            self.throttle, self.brake = 0.0, 1.0
        elif a_cmd >= 0:
            a_max = 2 * DRIVE_TORQUE_NM / WHEEL_RADIUS_M / EGO_MASS
            self.throttle, self.brake = float(np.clip(a_cmd / a_max, 0, 1)), 0.0
        else:
            per_unit = 4 * BRAKE_KV * max(abs(v), 0.3) / (WHEEL_RADIUS_M ** 2 * EGO_MASS)
            self.throttle, self.brake = 0.0, float(np.clip(-a_cmd / per_unit, 0, 1))

    def _follow_limit(self, pos, fwd) -> float:
        """Speed that keeps a gap to traffic ahead driving the same way (adaptive cruise)."""
        if not len(self._ts):
            return np.inf
        xy, hd = self._traffic_pose()
        rel = xy - pos
        ahead = rel @ fwd
        lat = np.abs(rel[:, 0] * fwd[1] - rel[:, 1] * fwd[0])
        same = np.cos(hd - np.arctan2(fwd[1], fwd[0])) > 0.7
        m = (ahead > 0) & (ahead < 35) & (lat < 1.8) & same
        if not m.any():
            return np.inf
        gap = ahead[m].min() - 9.0
        return max(0.0, gap / 1.5)

    # --- traffic and pedestrians --------------------------------------------------------------------
    def _traffic_pose(self):
        if not len(self._ts):
            return np.zeros((0, 2)), np.zeros(0)
        i = np.minimum(self._ts / DS, self._tlen - 1.001)
        i0 = i.astype(int)
        f = i - i0
        n = np.arange(len(i0))
        xy = (1 - f)[:, None] * self._txy[n, i0] + f[:, None] * self._txy[n, i0 + 1]
        hd = (1 - f) * self._thd[n, i0] + f * self._thd[n, i0 + 1]
        return xy, hd

    def _advance_traffic(self, dt: float) -> None:
        if not len(self._ts):
            return
        if self._steps % CONTROL_EVERY == 0:  # who has to wait (for the ego car, or a car in front)
            xy, hd = self._traffic_pose()
            fw = np.stack([np.cos(hd), np.sin(hd)], 1)
            ego = self.data.xpos[self._body][:2]
            others = np.concatenate([xy, ego[None]])
            rel = others[None] - xy[:, None]  # (N, N+1, 2)
            ahead = (rel * fw[:, None]).sum(-1)
            lat = np.abs(rel[..., 0] * fw[:, None, 1] - rel[..., 1] * fw[:, None, 0])
            n = len(xy)
            prio = np.ones((n, n + 1), bool)
            prio[:, :n] = np.arange(n)[None] < np.arange(n)[:, None]  # crossing: lower index goes first
            same = np.ones((n, n + 1), bool)
            same[:, :n] = np.cos(hd[None] - hd[:, None]) > 0.7
            block = (ahead > 0) & (ahead < 10.0) & (lat < 2.2) & (same | prio)
            block[np.arange(n), np.arange(n)] = False
            self._tyield = block.any(1)
            i = np.minimum((self._ts / DS).astype(int), self._tlen - 1)
            self._ttarget = np.where(self._tyield, 0.0, self._tprof[np.arange(n), i])
        v = self._tv
        v = np.where(self._ttarget >= v, np.minimum(self._ttarget, v + 2.0 * dt), np.maximum(self._ttarget, v - 5.0 * dt))
        self._tv = v
        self._ts = np.minimum(self._ts + v * dt, (self._tlen - 1) * DS - 1.0)

    def _set_mocap(self, t: float) -> None:
        d = self.data
        if len(self._ts):
            xy, hd = self._traffic_pose()
            d.mocap_pos[self._traffic_mocap, :2] = xy
            d.mocap_pos[self._traffic_mocap, 2] = 0.0
            d.mocap_quat[self._traffic_mocap] = np.stack([np.cos(hd / 2), 0 * hd, 0 * hd, np.sin(hd / 2)], 1)
        P = self.plan.peds
        if len(P):
            a, b = P[:, 0:2], P[:, 2:4]
            u = (P[:, 5] + P[:, 4] * t * self._ped_invlen) % 2.0
            forward = u < 1.0
            f = np.where(forward, u, 2.0 - u)[:, None]
            off = np.where(forward, P[:, 6], -P[:, 6])[:, None]
            xy = a + f * (b - a) + self._ped_nrm * off
            yaw = self._ped_yaw + np.where(forward, 0.0, np.pi)
            d.mocap_pos[self._ped_mocap, :2] = xy
            d.mocap_pos[self._ped_mocap, 2] = 0.15 + 0.03 * np.abs(np.sin(2 * np.pi * 1.8 * t + P[:, 5] * 7))
            d.mocap_quat[self._ped_mocap] = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], 1)
