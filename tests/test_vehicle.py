"""The sprung ego car on a bare ground plane: it settles at rest, dives under braking, rolls out of turns, rides the road.

A tiny world (the ground plane and scenes.vehicle.add_ego_car, with the builder's physics options)
driven through the actuators directly: no town, fast.
"""

import math

import mujoco
import numpy as np
import pytest

from scenes.camera import CAMERA_NAME, CameraConfig
from scenes.vehicle import BRAKE_KV, CORNERS, EGO_BODY, WHEEL_RADIUS_M, RoadRoughness, add_ego_car

CONTROL_EVERY = 10  # the driver's 100 Hz
FIRM_BRAKING = 4.0  # m/s^2
HARD_BRAKING = 8.0  # the traffic model's hard braking limit
TURN_SPEED = 30 / 3.6  # m/s
TURN_RADIUS_M = 28.0  # 2.5 m/s^2 at 30 km/h, the driver's lateral limit


class Car:
    """The ego car alone on the ground plane, with a speed, a braking and a yaw-rate controller."""

    def __init__(self) -> None:
        spec = mujoco.MjSpec()
        spec.compiler.degree = False  # as the builder: ranges in radians
        spec.nuser_geom = 1
        spec.option.timestep = 0.001
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.worldbody.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], friction=[1.0, 0.005, 0.0001])
        add_ego_car(spec, CameraConfig())
        self.m = spec.compile()
        self.d = mujoco.MjData(self.m)
        mujoco.mj_forward(self.m, self.d)  # contacts and poses before the first step
        self.body = self.m.body(EGO_BODY).id
        self.cam = self.m.camera(CAMERA_NAME).id
        self.mass = float(self.m.body_subtreemass[self.body])
        act = lambda n: self.m.actuator(n).id  # noqa: E731
        self.steer = [act("steer_fl"), act("steer_fr")]
        self.drive = [act("drive_rl"), act("drive_rr")]
        self.brake = [act(f"brake_{c}") for c in CORNERS]
        self.road: RoadRoughness | None = None
        self.steer_cmd = 0.0

    @property
    def speed(self) -> float:
        return float(self.d.qvel[:3] @ self.d.xmat[self.body].reshape(3, 3)[:, 0])

    def angles_deg(self) -> tuple[float, float]:
        """Nose-down pitch and left-side-up roll of the chassis, degrees."""
        R = self.d.xmat[self.body].reshape(3, 3)
        return math.degrees(-math.asin(R[2, 0])), math.degrees(math.asin(R[2, 1]))

    def run(self, seconds: float, *, speed: float | None = None, decel: float | None = None, brake: float = 0.0,
            yaw_rate: float | None = None) -> np.ndarray:
        """Drive for ``seconds``: hold ``speed`` (throttle), or brake at ``decel`` m/s^2 (the driver's brake law), or
        hold ``brake``; steer for ``yaw_rate``. Rows at 100 Hz: t, speed, pitch, roll, yaw rate, contacts, camera pitch."""
        rows = []
        for i in range(int(round(seconds / self.m.opt.timestep))):
            if i % CONTROL_EVERY == 0:
                v = self.speed
                throttle = 0.0 if speed is None else float(np.clip(0.5 * (speed - v) + 0.05, 0, 1))
                if decel is not None:
                    brake = float(np.clip(decel * WHEEL_RADIUS_M ** 2 * self.mass / (4 * BRAKE_KV * max(v, 0.3)), 0, 1))
                if yaw_rate is not None:
                    self.steer_cmd = float(np.clip(self.steer_cmd + 0.02 * (yaw_rate - self.d.qvel[5]), -0.6, 0.6))
                self.d.ctrl[self.drive], self.d.ctrl[self.brake], self.d.ctrl[self.steer] = throttle, brake, self.steer_cmd
                if self.road is not None:
                    self.road.apply(self.d)
                back = self.d.cam_xmat[self.cam].reshape(3, 3)[:, 2]  # a MuJoCo camera looks along its -z
                rows.append((self.d.time, v, *self.angles_deg(), self.d.qvel[5], self.d.ncon, math.degrees(math.asin(back[2]))))
            mujoco.mj_step(self.m, self.d)
        return np.array(rows)


def test_settles_at_rest_without_drift():
    car = Car()
    rows = car.run(4.0, brake=1.0)
    late = rows[rows[:, 0] > 2.0]
    pitch, roll = late[:, 2], late[:, 3]
    assert np.abs(pitch).max() < 0.05 and np.abs(roll).max() < 0.05, "chassis not level at rest"
    z0 = car.d.xpos[car.body][2]
    assert abs(z0) < 0.004, "chassis not at its design height (origin on the ground)"
    xy0 = car.d.xpos[car.body][:2].copy()
    car.run(2.0, brake=1.0)
    assert np.linalg.norm(car.d.xpos[car.body][:2] - xy0) < 1e-3 and abs(car.d.xpos[car.body][2] - z0) < 1e-4, "drifts at rest"
    assert (rows[:, 5] == 4).all(), "a tyre left the ground"


@pytest.mark.parametrize("decel", [FIRM_BRAKING, HARD_BRAKING])
def test_nose_dives_under_braking_and_the_camera_with_it(decel):
    car = Car()
    car.run(8.0, speed=10.0)
    assert abs(car.speed - 10.0) < 0.3
    level_pitch = car.angles_deg()[0]
    rows = car.run(4.0, decel=decel)
    t, v = rows[:, 0], rows[:, 1]
    braking = v > 1.0
    assert 0.85 * decel < np.median(-np.gradient(v, t)[braking]) < 1.05 * decel
    dive = rows[braking, 2] - level_pitch
    assert dive.max() >= 0.5, f"nose dive {dive.max():.2f} deg under {decel} m/s^2"
    assert dive.max() < decel, "implausibly soft: more than 1 degree per m/s^2"
    np.testing.assert_allclose(rows[:, 6], rows[:, 2], atol=1e-6)  # the camera (on the chassis) pitches with it
    assert (rows[:, 5] == 4).all(), "a tyre left the ground"
    assert abs(car.speed) < 0.05, "did not stop"


def test_rolls_towards_the_outside_of_a_30_kmh_turn():
    car = Car()
    car.run(5.0, speed=TURN_SPEED)
    for sign in (1.0, -1.0):  # left turn, then right
        rows = car.run(10.0, speed=TURN_SPEED, yaw_rate=sign * TURN_SPEED / TURN_RADIUS_M)
        steady = rows[rows[:, 0] > rows[0, 0] + 6.0]
        assert abs(steady[:, 1].mean() - TURN_SPEED) < 0.3
        lateral = steady[:, 1].mean() * steady[:, 4].mean()
        assert abs(lateral - sign * TURN_SPEED ** 2 / TURN_RADIUS_M) < 0.3
        outward = sign * steady[:, 3].mean()  # a left turn rolls the chassis to the right: left side up
        assert 0.5 <= outward < 4.0, f"roll {outward:.2f} deg outwards at {lateral:.2f} m/s^2"
        assert (rows[:, 5] == 4).all(), "a tyre left the ground"


def test_road_roughness_is_seeded_and_a_few_millimetres():
    car = Car()
    road = RoadRoughness(car.m, seed=7)
    s = np.linspace(0, 4000, 40001)
    for angle in (0.0, 1.0, 2.5):  # straight lines across the town
        xy = np.stack([s * math.cos(angle), s * math.sin(angle)], 1)
        h = road.height(xy)
        assert 0.0015 < h.std() < 0.004 and np.abs(h).max() < 0.015
    np.testing.assert_array_equal(road.height(xy), RoadRoughness(car.m, seed=7).height(xy))
    assert not np.allclose(road.height(xy), RoadRoughness(car.m, seed=8).height(xy))
    assert 0.002 < road.rms_m < 0.003


def test_the_chassis_rides_the_bumps_under_it():
    """Standing on the road, the chassis above each wheel sits higher by the road's height there, less the
    twist a rigid chassis on four equal springs cannot follow (the warp fl - fr - rl + rr, shared out evenly)."""
    car, flat = Car(), Car()
    car.road = RoadRoughness(car.m, seed=3)
    car.run(4.0, brake=1.0)
    flat.run(4.0, brake=1.0)
    wheels = [car.m.jnt_bodyid[car.m.joint(f"susp_{c}").id] for c in CORNERS]
    local = car.m.body_pos[wheels]  # the chassis points above the wheels, in the chassis frame

    def heights(c: Car) -> np.ndarray:
        return (local @ c.d.xmat[c.body].reshape(3, 3).T + c.d.xpos[c.body])[:, 2]

    h = car.road.height(car.d.xpos[wheels, :2])
    warp = np.array([1.0, -1.0, -1.0, 1.0]) / 2
    expected = h - (warp @ h) * warp
    assert np.abs(h).max() > 1e-3, "pick a seed with bumps under the car"
    np.testing.assert_allclose(heights(car) - heights(flat), expected, atol=0.15 * np.abs(h).max())


def test_stable_over_rough_road_at_speed():
    car = Car()
    car.road = RoadRoughness(car.m, seed=1)
    car.run(6.0, speed=15.0)
    rows = car.run(6.0, speed=15.0, yaw_rate=0.1)
    assert np.isfinite(rows).all() and (rows[:, 5] == 4).all()
    pitch_rate = np.gradient(rows[:, 2], rows[:, 0])
    assert 0.05 < pitch_rate.std() < 5.0, "the road should shake the chassis a little (deg/s), not violently"
    assert np.abs(rows[:, 2]).max() < 1.0 and np.abs(rows[:, 3]).max() < 2.0


@pytest.mark.parametrize("front", [True, False])
def test_springs_carry_the_sprung_mass_at_the_design_height(front):
    car = Car()
    m = car.m
    j = m.joint(f"susp_{'fl' if front else 'rl'}").id
    k, ref = m.jnt_stiffness[j], m.qpos_spring[m.jnt_qposadr[j]]
    bounce_hz = math.sqrt(k / (-k * ref / 9.81)) / (2 * math.pi)  # sprung corner mass = preload / g
    assert 1.3 <= bounce_hz <= 1.6
    damping_ratio = m.dof_damping[m.jnt_dofadr[j]] / (2 * math.sqrt(k * -k * ref / 9.81))
    assert 0.25 <= damping_ratio <= 0.35
    preload = -k * ref * 4  # the four springs hold the chassis: all but the unsprung mass
    sprung = car.mass - sum(m.body_subtreemass[m.body(f"ego_{'steer' if c[0] == 'f' else 'wheel'}_{c}").id] for c in CORNERS)
    assert preload / 9.81 == pytest.approx(sprung, rel=0.02)
