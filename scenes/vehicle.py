"""The ego car: a free-floating chassis on four wheels, front steering, rear drive, four brakes.

Vehicle frame: origin on the ground midway between the axles, x forward, y left, z up (the body
frame of the ``ego`` body). Only the wheels touch the world (sphere wheels on the ground plane).
"""

import mujoco
import numpy as np

from scenes.camera import CAMERA_NAME, CameraConfig
from scenes.classes import SemanticClass

__all__ = ["add_ego_car", "WHEELBASE_M", "WHEEL_RADIUS_M", "MAX_STEER_RAD", "EGO_BODY"]

EGO_BODY = "ego"
WHEELBASE_M = 2.7
TRACK_M = 1.6
WHEEL_RADIUS_M = 0.34
MAX_STEER_RAD = 0.6
DRIVE_TORQUE_NM = 700.0  # per rear wheel at throttle 1
BRAKE_KV = 260.0  # N m s / rad per wheel at brake 1 (damper)
HEADLIGHT_CUTOFF_DEG = 28.0


def _geom(body: mujoco.MjsBody, **kw) -> mujoco.MjsGeom:
    g = body.add_geom(**kw)
    g.userdata = [SemanticClass.VEHICLE]
    return g


def _add_headlights(car: mujoco.MjsBody, on: bool) -> None:
    """Two spot lights at the front corners, aimed down the road ahead and a little down; off unless ``on``.

    The classic renderer lights per vertex, so they show on the finely tessellated geoms ahead (cars,
    people, poles, trees) more than on the large road boxes; they cast no shadow.
    """
    for side, y in (("l", 1.0), ("r", -1.0)):
        car.add_light(name=f"headlight_{side}", type=mujoco.mjtLightType.mjLIGHT_SPOT, pos=[2.2, y * 0.65, 0.7],
                      dir=[1.0, 0.0, -0.06], cutoff=HEADLIGHT_CUTOFF_DEG, exponent=6.0, attenuation=[1.0, 0.0, 0.0015],
                      diffuse=[0.85, 0.82, 0.72], ambient=[0, 0, 0], specular=[0.3] * 3, castshadow=False, active=on)


def add_ego_car(spec: mujoco.MjSpec, camera: CameraConfig, *, headlights: bool = False) -> None:
    """Add body ``ego`` (free joint), its wheels, actuators, the camera ``CAMERA_NAME`` and the two headlights
    (``headlight_l``, ``headlight_r``: spot lights, active only when ``headlights``)."""
    box, sph, cyl = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CYLINDER
    car = spec.worldbody.add_body(name=EGO_BODY, pos=[0, 0, 0.0])
    car.add_freejoint(name="ego_free")
    paint = dict(rgba=[0.15, 0.3, 0.7, 1], contype=0, conaffinity=0)
    # chassis: 1200 kg slab low down, a light cabin; hood top 0.84 m, roof 1.52 m
    _geom(car, name="ego_chassis", type=box, size=[2.25, 0.9, 0.25], pos=[0, 0, 0.59], mass=1200, **paint)
    _geom(car, name="ego_cabin", type=box, size=[1.05, 0.82, 0.33], pos=[-0.25, 0, 1.17], mass=60, **paint)
    for name, x, y, front in (("fl", 1, 1, True), ("fr", 1, -1, True), ("rl", -1, 1, False), ("rr", -1, -1, False)):
        pos = [x * WHEELBASE_M / 2, y * TRACK_M / 2, WHEEL_RADIUS_M]
        parent = car
        if front:
            parent = car.add_body(name=f"ego_steer_{name}", pos=pos)
            parent.add_joint(name=f"steer_{name}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1], range=[-MAX_STEER_RAD, MAX_STEER_RAD],
                             limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=60, armature=0.5)
            _geom(parent, name=f"ego_knuckle_{name}", type=sph, size=[0.05, 0, 0], mass=5, contype=0, conaffinity=0, rgba=[0.2, 0.2, 0.2, 1])
            pos = [0, 0, 0]
        wheel = parent.add_body(name=f"ego_wheel_{name}", pos=pos)
        wheel.add_joint(name=f"spin_{name}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], damping=0.3, armature=0.3)
        _geom(wheel, name=f"ego_tyre_{name}", type=sph, size=[WHEEL_RADIUS_M, 0, 0], mass=20, contype=1, conaffinity=0,
              friction=[1.2, 0.01, 0.001], condim=3, rgba=[0.05, 0.05, 0.05, 1])
    for name in ("fl", "fr"):
        a = spec.add_actuator(name=f"steer_{name}", target=f"steer_{name}", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=4000.0)
        a.ctrlrange = [-MAX_STEER_RAD, MAX_STEER_RAD]
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    for name in ("rl", "rr"):
        a = spec.add_actuator(name=f"drive_{name}", target=f"spin_{name}", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_motor()
        a.gear = [DRIVE_TORQUE_NM, 0, 0, 0, 0, 0]
        a.ctrlrange = [0, 1]
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    for name in ("fl", "fr", "rl", "rr"):
        a = spec.add_actuator(name=f"brake_{name}", target=f"spin_{name}", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_damper(kv=BRAKE_KV)
        a.ctrlrange = [0, 1]
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    _add_headlights(car, headlights)
    # camera: looks along +x; MuJoCo cameras look along -z with y up
    cam = car.add_camera(name=CAMERA_NAME, pos=list(camera.mount_pos_m))
    pitch = np.radians(camera.mount_pitch_deg)
    fwd = np.array([np.cos(pitch), 0.0, np.sin(pitch)])
    up = np.array([-np.sin(pitch), 0.0, np.cos(pitch)])
    right = np.cross(fwd, up)
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    cam.alt.xyaxes = [*right, *up]
    cam.fovy = camera.fovy_deg
