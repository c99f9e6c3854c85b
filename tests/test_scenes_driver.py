"""The ego car follows its route on every town: on the road, upright, varying speed, stops, turns; deterministic.
Mocap bodies and lamps move only when sync_visuals() is called; a run is the same with or without it."""

import mujoco
import numpy as np
import pytest

import scenes
from scenes.driver import EGO_START_M
from scenes.pedestrians import LIMBS
from scenes.traffic import DS

CAM = scenes.CameraConfig()
AREAS = [(1, None), (2, None), (3, None), (5, "val"), (5, "test")]
SECONDS = 32.0


def _drive(town, split, seed, seconds, every=100, sync=False, visual=True):
    sc = scenes.build_scene(town, seed=seed, camera=CAM, split=split, visual=visual)
    m = sc.compile()
    d = mujoco.MjData(m)
    drv = sc.make_driver(m, d, np.random.default_rng(seed))
    rows = []
    for i in range(int(round(seconds / m.opt.timestep))):
        drv.step()
        if sync and i % 2 == 0:
            drv.sync_visuals()
        if i % every == 0:
            st = drv.vehicle_state()
            rows.append(np.r_[d.time, st["position"], st["quat_wxyz"], st["lin_vel"], st["ang_vel"], st["speed"], st["steer"],
                              st["throttle"], st["brake"]])
    return sc, m, d, drv, np.array(rows)


@pytest.fixture(scope="module", params=AREAS, ids=lambda a: f"town{a[0]}{a[1] or ''}")
def run(request):
    town, split = request.param
    return _drive(town, split, seed=11, seconds=SECONDS)


def test_vehicle_state_shapes(run):
    _, _, _, drv, _ = run
    st = drv.vehicle_state()
    for k, n in (("position", 3), ("quat_wxyz", 4), ("lin_vel", 3), ("ang_vel", 3)):
        assert st[k].shape == (n,) and st[k].dtype == np.float64
    for k in ("speed", "steer", "throttle", "brake"):
        assert isinstance(st[k], float)
    assert 0 <= st["throttle"] <= 1 and 0 <= st["brake"] <= 1


def test_stays_on_road_and_upright(run):
    sc, m, d, drv, rows = run
    pos, quat = rows[:, 1:4], rows[:, 4:8]
    assert sc._layout.on_road(pos[:, :2], margin=-0.5).all(), "ego car left the carriageway"
    # distance to the planned lane stays small
    route = sc._plan.ego.xy
    err = np.sqrt(((pos[:, None, :2] - route[None]) ** 2).sum(-1)).min(1)
    assert err.max() < 1.3
    w, x, y, z = quat.T
    up_z = 1 - 2 * (x * x + y * y)  # z component of the body's z axis
    assert up_z.min() > 0.98, "ego car tilted or flipped"
    assert np.abs(pos[:, 2]).max() < 0.05
    assert np.isfinite(rows).all()


def test_varied_speed_stops_and_turns(run):
    _, _, _, _, rows = run
    t, speed, steer, yaw_rate = rows[:, 0], rows[:, 14], rows[:, 15], rows[:, 13]
    assert speed.max() > 7.0, "never got up to speed"
    assert speed.min() > -0.3, "drove backwards"
    moving_then_stopped = (speed < 0.05) & (t > 3.0)
    assert moving_then_stopped.any(), "no stop"
    assert np.abs(steer).max() > 0.15 or np.abs(yaw_rate).max() > 0.3, "no turn"
    heading_change = np.abs(np.cumsum(yaw_rate) * 0.1).max()
    assert heading_change > np.radians(60), "no turn"
    assert rows[:, 16].max() > 0.5 and rows[:, 17].max() > 0.5  # throttle and brake both used


def test_traffic_and_pedestrians_move_when_synced(run):
    sc, m, d, drv, _ = run
    assert m.nmocap == sc.meta["n_traffic"] + (1 + len(LIMBS)) * sc.meta["n_pedestrians"]
    drv.sync_visuals()
    assert (np.abs(d.mocap_pos[:, 2]) < 3.0).all()  # all placed in the world (not parked at z=-50)
    before = d.mocap_pos.copy()
    for _ in range(2000):
        drv.step()
    assert np.array_equal(d.mocap_pos, before), "step() wrote mocap poses (only sync_visuals may)"
    drv.sync_visuals()
    moved = np.linalg.norm(d.mocap_pos - before, axis=1) > 0.2
    n_cars = sc.meta["n_traffic"]
    assert moved[:n_cars].mean() >= 0.3 and moved[n_cars:].mean() >= 0.3


def test_reset_restores_start(run):
    sc, m, d, drv, rows = run
    drv.reset()
    assert d.time == 0.0
    assert np.allclose(drv.vehicle_state()["position"][:2], sc._plan.ego.xy[int(EGO_START_M / DS)])


def test_physics_step_cost():
    import time

    sc = scenes.build_scene(1, seed=3, camera=CAM)
    m = sc.compile()
    d = mujoco.MjData(m)
    drv = sc.make_driver(m, d, np.random.default_rng(3))
    for _ in range(500):
        drv.step()
    t0 = time.perf_counter()
    for _ in range(2000):
        mujoco.mj_step(m, d)
    assert (time.perf_counter() - t0) / 2000 < 400e-6  # typically ~50 us; loose for a shared machine


def test_deterministic_and_independent_of_rendering():
    a = _drive(2, None, seed=5, seconds=6.0, every=50)[4]
    b = _drive(2, None, seed=5, seconds=6.0, every=50, sync=True)[4]
    c = _drive(2, None, seed=6, seconds=6.0, every=50)[4]
    assert np.array_equal(a, b)
    assert not np.allclose(a[:, 1:4], c[:, 1:4])


def test_physics_only_world_drives_the_same():
    """build_scene(visual=False) leaves out only what nobody drives through: the same run, bit for bit."""
    full = _drive(3, None, seed=7, seconds=4.0, every=50)[4]
    bare = _drive(3, None, seed=7, seconds=4.0, every=50, visual=False)[4]
    assert np.array_equal(full, bare)


def test_static_poses_computed_once_and_the_drive_unchanged():
    """The sleeping body of scenes.builder._static_poses_once spares each step the static geoms' poses
    and changes nothing else: the same drive, bit for bit, as with every geom placed at every step."""
    sc = scenes.build_scene(3, seed=7, camera=CAM)
    once = sc.compile()
    every_step = sc.compile()
    every_step.opt.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    visual_only = np.flatnonzero((once.geom_bodyid == 0) & (once.geom_contype == 0) & (once.geom_conaffinity == 0))
    assert len(visual_only) > 1000
    runs = []
    for m in (once, every_step):
        d = mujoco.MjData(m)
        drv = sc.make_driver(m, d, np.random.default_rng(7))
        drv.reset()
        placed = d.geom_xpos[visual_only].copy()
        d.geom_xpos[visual_only] = np.nan  # a step that places them again overwrites the NaNs
        for i in range(2000):
            drv.step()
            if i % 2 == 0:
                drv.sync_visuals()
        # the sleeping body's own coordinate comes last; it falls where sleeping is off
        runs.append((d.qpos[:-1].copy(), d.qvel[:-1].copy(), d.geom_xpos[once.geom_bodyid != 0].copy(), d.geom_xpos[visual_only], placed))
    (q, v, moving, kept, placed), (q2, v2, moving2, replaced, _) = runs
    assert np.array_equal(q, q2) and np.array_equal(v, v2) and np.array_equal(moving, moving2)
    assert np.all(np.isnan(kept))
    np.testing.assert_array_equal(replaced, placed)
