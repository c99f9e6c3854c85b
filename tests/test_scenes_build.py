"""Towns build and compile, carry valid semantic classes, and keep town 5's areas apart."""

import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest

import scenes
from scenes import SceneConfigError, SceneError, ScenesError, SemanticClass
from scenes.layout import town_layout

CAM = scenes.CameraConfig()
AREAS = [(1, None), (2, None), (3, None), (5, "val"), (5, "test")]
REQUIRED = {"road", "roadline", "sidewalk", "building", "vegetation", "pole", "trafficsign", "vehicle", "pedestrian"}


@pytest.fixture(scope="module")
def models():
    out = {}
    for town, split in AREAS:
        sc = scenes.build_scene(town, seed=7, camera=CAM, split=split)
        out[(town, split)] = (sc, sc.compile())
    return out


def test_api_constants():
    assert scenes.TOWNS == (1, 2, 3, 5)
    assert scenes.CLASSES[13] == "sky" and scenes.SKY_CLASS == 13 and len(scenes.CLASSES) == 23
    assert scenes.CLASSES[4] == "pedestrian" and SemanticClass.PEDESTRIAN == 4 and scenes.CLASSES[22] == "terrain"
    assert set(scenes.__all__) >= {"TOWNS", "CLASSES", "SKY_CLASS", "CameraConfig", "town_split", "build_scene", "Scene", "Driver",
                                   "CAMERA_NAME", "SemanticClass", "ScenesError", "SceneError", "SceneConfigError"}
    assert all(hasattr(scenes, name) for name in scenes.__all__)


@pytest.mark.parametrize("town,split", AREAS)
def test_town_builds_and_compiles(models, town, split):
    sc, m = models[(town, split)]
    assert m.opt.timestep == 0.001
    assert 500 < m.ngeom < 6000
    assert m.nmocap >= 10
    assert sc.meta["town"] == town and sc.meta["split"] == (split or "train")
    assert m.vis.global_.offwidth >= CAM.width and m.vis.global_.offheight >= CAM.height
    assert m.vis.quality.offsamples == 0 and m.vis.headlight.active == 0
    assert m.stat.extent == pytest.approx(100.0)
    assert m.vis.map.znear * m.stat.extent == pytest.approx(0.1)
    assert m.vis.map.zfar * m.stat.extent == pytest.approx(2500.0)
    # only the sun casts shadows (drawn when the renderer's shadow flag is on)
    assert [m.light(i).name for i in range(m.nlight) if m.light_castshadow[i]] == ["sun"]
    assert any(m.tex_type == mujoco.mjtTexture.mjTEXTURE_SKYBOX)
    assert m.vis.map.fogend > m.vis.map.fogstart > 0
    if sc.weather["fog_end_m"] is None:  # no fog: it would start past the far plane if switched on
        assert m.vis.map.fogstart >= m.vis.map.zfar
    import json

    json.dumps(sc.weather)
    json.dumps(sc.meta)


@pytest.mark.parametrize("town,split", AREAS)
def test_classes_valid_and_complete(models, town, split):
    _, m = models[(town, split)]
    cls = m.geom_user[:, 0].astype(int)
    assert set(cls) <= set(scenes.CLASSES) - {SemanticClass.UNLABELED, scenes.SKY_CLASS}
    names = {scenes.CLASSES[c] for c in cls}
    assert REQUIRED <= names, REQUIRED - names
    assert names & {"fence", "wall"}
    ego = m.body("ego").id
    sub = [b for b in range(m.nbody) if b == ego or m.body_rootid[b] == ego]
    assert (cls[np.isin(m.geom_bodyid, sub)] == SemanticClass.VEHICLE).all()


@pytest.mark.parametrize("town,split", AREAS)
def test_only_ground_and_wheels_collide(models, town, split):
    _, m = models[(town, split)]
    colliding = np.nonzero((m.geom_contype != 0) | (m.geom_conaffinity != 0))[0]
    names = {m.geom(i).name for i in colliding}
    assert names == {"ground", "ego_tyre_fl", "ego_tyre_fr", "ego_tyre_rl", "ego_tyre_rr"}


def test_unknown_town_and_bad_split():
    with pytest.raises(SceneError, match="valid towns are 1, 2, 3, 5"):
        scenes.build_scene(4, seed=0, camera=CAM)
    with pytest.raises(SceneError, match="town 1 has only the 'train' split, got split='val'"):
        scenes.build_scene(1, seed=0, camera=CAM, split="val")
    with pytest.raises(SceneError, match="town 5 holds the 'val' and 'test' splits, got split='train'"):
        scenes.build_scene(5, seed=0, camera=CAM, split="train")
    with pytest.raises(SceneError):
        scenes.town_split(4, 0)


def test_scenes_errors_are_its_own_and_value_errors():
    assert issubclass(SceneError, ScenesError) and issubclass(SceneConfigError, ScenesError)
    assert issubclass(SceneError, ValueError) and issubclass(SceneConfigError, ValueError)


def test_scenes_imports_no_later_stage_and_no_mujoco_until_a_build():
    # mujoco reads MUJOCO_GL once at import: eventsim.errors imports scenes.errors before any GL is chosen
    code = ("import sys, scenes, scenes.errors; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'eventsim', 'ramnet', 'benchmark'}), 'mujoco' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[] False"


def test_town_split():
    assert [scenes.town_split(t, 3) for t in (1, 2, 3)] == ["train"] * 3
    assert scenes.town_split(5, 0) == "val" and scenes.town_split(5, 1) == "test" and scenes.town_split(5, 10) == "val"


def test_split_area():
    assert [scenes.split_area(t, None) for t in (1, 2, 3)] == [("train", "main")] * 3
    assert scenes.split_area(1, "train") == ("train", "main")
    assert scenes.split_area(5, None) == ("val", "val") and scenes.split_area(5, "test") == ("test", "test")


def _static_bbox(sc, m):
    """Bounds of the town's own static geoms (the ground and the plan come first; the far field after them)."""
    sel = np.zeros(m.ngeom, bool)
    sel[: sc.meta["geoms_static"]] = True
    sel &= (m.geom_bodyid == 0) & (m.geom_type != mujoco.mjtGeom.mjGEOM_PLANE)
    pos, r = m.geom_pos[sel], m.geom_rbound[sel]
    return np.r_[(pos[:, :2] - r[:, None]).min(0), (pos[:, :2] + r[:, None]).max(0)]


def test_town5_areas_disjoint(models):
    # each area is built alone, with its own far field around it: the streets must not overlap
    a = _static_bbox(*models[(5, "val")])
    b = _static_bbox(*models[(5, "test")])
    gap_x = max(b[0] - a[2], a[0] - b[2])
    gap_y = max(b[1] - a[3], a[1] - b[3])
    assert max(gap_x, gap_y) > 200.0


def test_town5_layout_differs_from_training_towns():
    t5 = [town_layout(5, a).nodes for a in ("val", "test")]
    for t in (1, 2, 3):
        n = town_layout(t, "main").nodes
        for nodes in t5:
            if n.shape == nodes.shape:
                assert not np.allclose(n - n.mean(0), nodes - nodes.mean(0))
    # and no static geom of town 5 coincides with one of towns 1-3
    sig = lambda m: {tuple(np.round(np.r_[m.geom_pos[i], m.geom_size[i]], 2)) for i in range(m.ngeom) if m.geom_bodyid[i] == 0 and m.geom_type[i] == 6}
    t5_sig = sig(scenes.build_scene(5, seed=1, camera=CAM, split="val").compile())
    for t in (1, 2, 3):
        assert len(t5_sig & sig(scenes.build_scene(t, seed=1, camera=CAM).compile())) < 0.01 * len(t5_sig)


def test_map_fixed_per_town_seed_changes_dynamic_content():
    a = scenes.build_scene(2, seed=1, camera=CAM)
    b = scenes.build_scene(2, seed=2, camera=CAM)
    sa, sb = a.meta["static_classes"], b.meta["static_classes"]
    assert sa == sb and a.meta["geoms_static"] == b.meta["geoms_static"]
    assert not np.allclose(a._plan.ego.xy[0], b._plan.ego.xy[0])


@pytest.mark.parametrize("w,h,hfov", [(512, 256, 90.0), (346, 260, 70.0)])
def test_camera_fovy_matches_hfov(w, h, hfov):
    cam = scenes.CameraConfig(width=w, height=h, hfov_deg=hfov)
    m = scenes.build_scene(1, seed=0, camera=cam).compile()
    c = m.camera(scenes.CAMERA_NAME)
    expect = math.degrees(2 * math.atan(math.tan(math.radians(hfov) / 2) * h / w))
    assert m.cam_fovy[c.id] == pytest.approx(expect, abs=1e-6)
    assert np.allclose(m.cam_principal[c.id], 0) if hasattr(m, "cam_principal") else True
    assert m.vis.global_.offwidth >= w and m.vis.global_.offheight >= h
    d = cam.to_dict()
    assert d["fovy_deg"] == pytest.approx(expect) and scenes.CameraConfig.from_dict(d) == cam


def test_camera_config_validation():
    with pytest.raises(SceneConfigError, match=r"CameraConfig.width must be an integer in \[8, 4096\], got 0"):
        scenes.CameraConfig(width=0)
    with pytest.raises(SceneConfigError, match=r"CameraConfig.hfov_deg must be in \[10, 170\] degrees"):
        scenes.CameraConfig(hfov_deg=200)


def test_build_is_fast():
    import time

    t0 = time.perf_counter()
    scenes.build_scene(1, seed=123, camera=CAM).compile()
    assert time.perf_counter() - t0 < 2.0
