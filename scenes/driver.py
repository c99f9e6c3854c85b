"""The ego car's controller and the world's agents: traffic, pedestrians and traffic lights.

Clocks. Physics runs at 1000 Hz; every CONTROL_EVERY-th step (100 Hz) the agents decide:
the pedestrians advance one control period seeing the cars, the traffic model
(scenes.traffic) gives every car, the ego car included, its acceleration under the same rules,
and the ego controller turns its command into steering (pure pursuit on the rear axle) and
throttle or brake, held until the next decision like a car's ECU. Traffic cars and pedestrians
move kinematically at constant speed within a period, so their pose exists at any time.

``step()`` costs little more than ``mj_step`` on the steps between decisions: nothing visual is
written there. ``sync_visuals()`` writes every mocap pose and lamp colour for ``data.time`` and
runs ``mj_kinematics``; whoever renders calls it first. Physics never reads mocap bodies or lamp
colours (their geoms take no contacts), so a run is the same with or without rendering.
"""

from dataclasses import dataclass

import mujoco
import numpy as np

from scenes.actors import CAR_HALF_LEN_M, CAR_HALF_WID_M, PED_ID_BASE, ActorClass, ActorTable, CarsView, PedsView
from scenes.classes import SemanticClass
from scenes.layout import MAP_SEEDS, Layout
from scenes.pedestrians import PedPlan, Pedestrians
from scenes.signals import Signals
from scenes.town import Plan
from scenes.traffic import DS, Route, Traffic
from scenes.vehicle import BRAKE_KV, DRIVE_TORQUE_NM, MAX_STEER_RAD, WHEEL_RADIUS_M, WHEELBASE_M, RoadRoughness

__all__ = ["Driver", "DriverPlan", "CONTROL_EVERY", "EGO_START_M"]

CONTROL_EVERY = 10  # physics steps per decision (100 Hz)
EGO_MASS = 1400.0
ROLLING_FF = 0.15  # m/s^2 of throttle feed-forward for rolling losses
HOLD_BELOW_MPS = 0.5  # below this speed a non-positive command holds the car on its brakes
# The ego car starts this far into its route's first lane: clear of the crossing at the lane's start.
EGO_START_M = 6.0


@dataclass
class DriverPlan:
    """Everything the sequence seed fixed for the driver: routes, car sizes, lights, pedestrians."""

    ego: Route
    traffic: list  # [Route]
    traffic_s0: np.ndarray  # (N,) start arc length of each traffic car
    traffic_size: np.ndarray  # (N, 3) full length, width, height of each traffic car
    extend_seed: int  # seeds the traffic routes' extensions
    signals: Signals
    stops: frozenset  # (node, road) approaches with a stop sign
    town_plan: Plan  # the map's static plan (crossing tags)
    pedestrians: PedPlan


class Driver:
    """Drives the ego car and moves everything else (see module doc)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, plan: DriverPlan, layout: Layout,
                 rng: np.random.Generator) -> None:
        if abs(model.opt.timestep - 0.001) > 1e-12:
            raise ValueError(f"model.opt.timestep must be 0.001 s, got {model.opt.timestep}")
        self.model, self.data, self.plan, self.layout = model, data, plan, layout
        self._free_q = model.jnt_qposadr[model.joint("ego_free").id]
        self._free_v = model.jnt_dofadr[model.joint("ego_free").id]
        self._steer_q = [model.jnt_qposadr[model.joint(f"steer_{n}").id] for n in ("fl", "fr")]
        act = lambda n: model.actuator(n).id
        self._a_steer = [act("steer_fl"), act("steer_fr")]
        self._a_drive = [act("drive_rl"), act("drive_rr")]
        self._a_brake = [act(f"brake_{n}") for n in ("fl", "fr", "rl", "rr")]
        self._traffic_mocap = np.array([model.body_mocapid[model.body(f"traffic_{i}").id] for i in range(len(plan.traffic))], int)
        plan.signals.bind(model)
        half = plan.traffic_size[:, :2] / 2 if len(plan.traffic) else np.zeros((0, 2))
        self._traffic = Traffic(layout, plan.signals, plan.stops, plan.traffic, plan.traffic_s0, half, plan.ego,
                               (CAR_HALF_LEN_M, CAR_HALF_WID_M), plan.extend_seed)
        self._peds = Pedestrians(plan.pedestrians, layout, plan.town_plan, plan.signals)
        self._road = RoadRoughness(model, MAP_SEEDS[layout.town])  # the map's bumps, the same in every sequence
        self._la_gain = float(rng.uniform(0.4, 0.5))  # a per-run jitter of the pure-pursuit look-ahead
        self.reset()

    # --- public API ---------------------------------------------------------------------------------
    def reset(self) -> None:
        m, d, route = self.model, self.data, self.plan.ego
        mujoco.mj_resetData(m, d)
        self._i = int(EGO_START_M / DS)
        x, y = route.xy[self._i]
        yaw = route.heading[self._i]
        d.qpos[self._free_q:self._free_q + 7] = [x, y, 0.002, np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
        self._steps = 0
        self.throttle = self.brake = self.steer_cmd = 0.0
        self._traffic.reset()
        self._peds.reset(0.0)
        mujoco.mj_forward(m, d)
        self.sync_visuals()

    def step(self) -> None:
        """One physics step; the agents decide on every CONTROL_EVERY-th.

        A decision first refreshes the kinematics (after mj_step they describe the step's start), so
        what it reads is of now whether or not sync_visuals ran in between.
        """
        if self._steps % CONTROL_EVERY == 0:
            d = self.data
            mujoco.mj_kinematics(self.model, d)
            self._control()
            self._road.apply(d)
            d.ctrl[self._a_steer] = self.steer_cmd
            d.ctrl[self._a_drive] = self.throttle
            d.ctrl[self._a_brake] = self.brake
        mujoco.mj_step(self.model, self.data)
        self._steps += 1

    def sync_visuals(self) -> None:
        """Write every mocap pose and lamp colour for ``data.time`` and update the kinematics the renderer reads."""
        m, d = self.model, self.data
        t = d.time
        if len(self._traffic_mocap):
            xy, yaw = self._traffic.traffic_poses(t)
            d.mocap_pos[self._traffic_mocap, :2] = xy
            d.mocap_pos[self._traffic_mocap, 2] = 0.0
            d.mocap_quat[self._traffic_mocap] = _yaw_quat(yaw)
        self._peds.set_mocap(m, d, t)
        if len(self.plan.signals.lamps):
            ids, rgba = self.plan.signals.lamp_rgba(t)
            m.geom_rgba[ids] = rgba
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_camlight(m, d)  # cameras and lights follow their bodies only here

    def vehicle_state(self) -> dict:
        """The chassis' state now, read from qpos/qvel (so the same whether or not kinematics ran since the step)."""
        d = self.data
        pos, quat, R = self._chassis()
        lin = d.qvel[self._free_v:self._free_v + 3].copy()
        ang = R @ d.qvel[self._free_v + 3:self._free_v + 6]
        return {
            "position": pos,
            "quat_wxyz": quat,
            "lin_vel": lin,
            "ang_vel": ang,
            "speed": float(lin @ R[:, 0]),
            "steer": float(np.mean(d.qpos[self._steer_q])),
            "throttle": float(self.throttle),
            "brake": float(self.brake),
        }

    def actors(self) -> ActorTable:
        """The traffic cars (ids 0..), then the pedestrians (ids PED_ID_BASE..); fixed for the sequence."""
        n = len(self.plan.traffic)
        ped_sizes = np.asarray(self._peds.table(), np.float32).reshape(-1, 3)
        p = len(ped_sizes)
        kind = np.r_[np.full(n, ActorClass.CAR), np.full(p, ActorClass.PEDESTRIAN)].astype(np.uint8)
        semantic = np.r_[np.full(n, SemanticClass.VEHICLE), np.full(p, SemanticClass.PEDESTRIAN)].astype(np.uint8)
        ids = np.r_[np.arange(n), PED_ID_BASE + np.arange(p)].astype(np.int32)
        car_sizes = np.asarray(self.plan.traffic_size, np.float32).reshape(-1, 3)
        return ActorTable(ids, kind, semantic, np.concatenate([car_sizes, ped_sizes]))

    def actor_poses(self) -> np.ndarray:
        """(A, 4) float32 x, y, z, yaw of every actor at ``data.time``, in :meth:`actors` order."""
        xy, yaw = self._traffic.traffic_poses(self.data.time)
        cars = np.column_stack([xy, np.zeros(len(yaw)), yaw])
        return np.concatenate([cars, np.asarray(self._peds.poses(self.data.time), float).reshape(-1, 4)]).astype(np.float32)

    def cars(self) -> CarsView:
        """Every car at ``data.time``, the ego car last."""
        return self._traffic.view(self.data.time, *self._ego_pose())

    def peds(self) -> PedsView:
        """Every pedestrian at the end of the current control period (at ``data.time`` on a decision step)."""
        return self._peds.view()

    def signal_state(self) -> dict[tuple[int, int], int]:
        """(node, road) -> GREEN/YELLOW/RED of every signalized approach at ``data.time``."""
        states = self.plan.signals.states(self.data.time)
        return {a: int(s) for a, s in zip(self.plan.signals.approaches, states)}

    def waiting_at_red(self) -> int:
        """How many cars (the ego car included) stand at a red light now."""
        return int(self._traffic.waiting_at_red().sum())

    @property
    def events(self) -> list[dict]:
        """Stop-line crossings: car (row of :meth:`cars`), ego, node, road, state (the light), granted, t."""
        return self._traffic.events

    # --- the decisions ------------------------------------------------------------------------------
    def _chassis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, quaternion (w, x, y, z) and rotation matrix of the chassis from its free joint's qpos.

        Not data.xpos/xmat: after mj_step those still describe the step's start, and sync_visuals'
        mj_kinematics refreshes them, so reading them would make a run depend on whether it renders.
        """
        q = self.data.qpos[self._free_q:self._free_q + 7]
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, q[3:7])
        return q[:3].copy(), q[3:7].copy(), R.reshape(3, 3)

    def _ego_pose(self) -> tuple[np.ndarray, float, float]:
        """(xy, yaw, speed along the heading) of the ego car now."""
        pos, _, R = self._chassis()
        v = float(self.data.qvel[self._free_v:self._free_v + 3] @ R[:, 0])
        return pos[:2], float(np.arctan2(R[1, 0], R[0, 0])), v

    def _control(self) -> None:
        d, route = self.data, self.plan.ego
        pos, yaw, v = self._ego_pose()
        fwd = np.array([np.cos(yaw), np.sin(yaw)])
        lo, hi = max(0, self._i - 10), min(len(route.xy), self._i + 80)
        self._i = lo + int(np.argmin(((route.xy[lo:hi] - pos) ** 2).sum(1)))
        h = route.heading[self._i]
        ego_s = max(0.0, self._i * DS + float((pos - route.xy[self._i]) @ np.array([np.cos(h), np.sin(h)])))
        self._traffic.advance_to(d.time)
        cars = self._traffic.view(d.time, pos, yaw, v)
        self._peds.advance(d.time, CONTROL_EVERY * self.model.opt.timestep, cars)
        a_cmd = self._traffic.control(cars, self.peds(), ego_s)
        if self._i >= len(route.xy) - 40:  # end of the route: stop and stay
            self.throttle, self.brake = 0.0, 1.0
            return
        self.steer_cmd = self._steer(pos, fwd, v)
        self.throttle, self.brake = _pedals(a_cmd, v)

    def _steer(self, pos: np.ndarray, fwd: np.ndarray, v: float) -> float:
        """Pure pursuit around the rear axle, looking ahead further at speed."""
        route = self.plan.ego
        rear = pos - fwd * WHEELBASE_M / 2
        la = float(np.clip(3.0 + self._la_gain * abs(v), 4.0, 12.0))
        j = min(len(route.xy) - 1, self._i + int((la + WHEELBASE_M / 2) / DS))
        tgt = route.xy[j] - rear
        alpha = np.arctan2(fwd[0] * tgt[1] - fwd[1] * tgt[0], fwd @ tgt)
        ld = max(np.linalg.norm(tgt), 1.0)
        return float(np.clip(np.arctan2(2 * WHEELBASE_M * np.sin(alpha), ld), -MAX_STEER_RAD, MAX_STEER_RAD))


def _pedals(a_cmd: float, v: float) -> tuple[float, float]:
    """(throttle, brake) in [0, 1] for a commanded acceleration at speed ``v``: the drive torque's and the
    brakes' (velocity-proportional) authority inverted; a stopped car with no positive command holds."""
    if a_cmd < ROLLING_FF and abs(v) < HOLD_BELOW_MPS:
        return 0.0, 1.0
    a = a_cmd + ROLLING_FF
    if a >= 0:
        a_max = 2 * DRIVE_TORQUE_NM / WHEEL_RADIUS_M / EGO_MASS
        return float(np.clip(a / a_max, 0, 1)), 0.0
    per_unit = 4 * BRAKE_KV * max(abs(v), 0.3) / (WHEEL_RADIUS_M ** 2 * EGO_MASS)
    return 0.0, float(np.clip(-a / per_unit, 0, 1))


def _yaw_quat(yaw: np.ndarray) -> np.ndarray:
    z = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), z, z, np.sin(yaw / 2)], 1)
