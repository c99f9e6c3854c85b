"""The ego camera renders a town and never sees the ego car (skipped without off-screen GL)."""

import numpy as np
import pytest

from eventsim.errors import GLUnavailableError
from eventsim.gl import check_gl

try:
    check_gl()
    GL_OK = True
except GLUnavailableError:
    GL_OK = False

pytestmark = pytest.mark.skipif(not GL_OK, reason="no off-screen OpenGL")


@pytest.mark.parametrize("town,split", [(1, None), (2, None), (5, "test")])
def test_ego_camera_does_not_see_ego_car(town, split):
    import mujoco

    import scenes

    cam = scenes.CameraConfig()
    sc = scenes.build_scene(town, seed=4, camera=cam, split=split)
    m = sc.compile()
    d = mujoco.MjData(m)
    drv = sc.make_driver(m, d, np.random.default_rng(4))
    ego = m.body("ego").id
    ego_geoms = np.nonzero(np.isin(m.geom_bodyid, [b for b in range(m.nbody) if m.body_rootid[b] == ego]))[0]
    cls_of = m.geom_user[:, 0].astype(int)
    seen = set()
    with mujoco.Renderer(m, cam.height, cam.width) as r:
        r.enable_segmentation_rendering()
        for k in range(4):
            for _ in range(1500):
                drv.step()
            r.update_scene(d, camera=scenes.CAMERA_NAME)
            seg = r.render()
            ids = seg[..., 0][seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM]
            assert not np.isin(ids, ego_geoms).any(), "ego car visible"
            assert seg.shape == (cam.height, cam.width, 2)
            seen |= set(cls_of[np.unique(ids)])
            sky = (seg[..., 0] == -1).mean()
            assert 0.02 < sky < 0.7
        r.disable_segmentation_rendering()
        r.scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = 1
        r.update_scene(d, camera=scenes.CAMERA_NAME)
        rgb = r.render()
    assert {scenes.SemanticClass.ROAD, scenes.SemanticClass.SIDEWALK}.issubset(seen)
    gray = rgb.mean(-1)
    gy, gx = np.abs(np.diff(gray, axis=0)).mean(), np.abs(np.diff(gray, axis=1)).mean()
    assert gx + gy > 2.0, "image has too little texture"
