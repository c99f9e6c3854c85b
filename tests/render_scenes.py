"""Small MuJoCo scenes with known geometry, for checking the renderer against analytic answers."""

import mujoco
import numpy as np

from scenes import SemanticClass


def wall_scene(*, distance_m: float, width: int = 64, height: int = 32, hfov_deg: float = 90.0, far_m: float = 2500.0,
               wall_class: int = SemanticClass.BUILDING, extra_spheres: tuple = ()) -> tuple[mujoco.MjModel, np.ndarray]:
    """A camera at the origin looking along +x at a fronto-parallel wall ``distance_m`` away.

    The wall is a box spanning far more than the view, so every pixel sees it, unless
    ``distance_m`` is None (then only the sky and the spheres). ``extra_spheres`` holds
    (x, y, z, radius, class) tuples. Returns the model and the class of every geom.
    """
    spec = mujoco.MjSpec()
    spec.nuser_geom = 1
    spec.stat.extent = 100.0
    spec.visual.map.znear = 0.1 / 100.0
    spec.visual.map.zfar = far_m / 100.0
    spec.visual.global_.offwidth = max(width, 640)
    spec.visual.global_.offheight = max(height, 480)
    spec.visual.quality.offsamples = 0
    spec.visual.headlight.active = 1
    classes = []
    if distance_m is not None:
        half = 4.0 * distance_m
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[distance_m + 0.5, 0, 0], size=[0.5, half, half],
                                rgba=[0.8, 0.3, 0.3, 1], userdata=[wall_class])
        classes.append(wall_class)
    for x, y, z, r, cls in extra_spheres:
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=[x, y, z], size=[r, 0, 0], rgba=[0.2, 0.7, 0.2, 1],
                                userdata=[cls])
        classes.append(cls)
    fovy = 2 * np.degrees(np.arctan(np.tan(np.radians(hfov_deg) / 2) * height / width))
    cam = spec.worldbody.add_camera(name="cam", pos=[0, 0, 0], fovy=fovy)
    # Look along +x with +z up: camera x axis = world -y, camera y axis = world +z.
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    cam.alt.xyaxes = [0, -1, 0, 0, 0, 1]
    model = spec.compile()
    return model, np.array(classes, dtype=np.uint8)
