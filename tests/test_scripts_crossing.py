"""scripts/crossing_clip.py: the search's scores and the figure's captions and camera say what they claim."""

import importlib.util
from pathlib import Path

import mujoco
import numpy as np
import pytest

from scenes.actors import CarsView, PedsView
from scenes.layout import town_layout
from scenes.signals import GREEN, RED, Signals

_PATH = Path(__file__).resolve().parents[1] / "scripts" / "crossing_clip.py"
_SPEC = importlib.util.spec_from_file_location("crossing_clip", _PATH)
clip = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(clip)

L = town_layout(1, "main")
NODE = next(n for n, ks in enumerate(L.node_roads) if len(ks) == 4)  # a four-way junction of the grid


def _on(k: int, dist: float) -> np.ndarray:
    """A point on road ``k``'s approach to NODE, ``dist`` beyond the junction's mouth."""
    return L.nodes[NODE] + (L.node_hw[NODE] + dist) * L.out_dir(NODE, k)


def _cars(xy: list, speed: list) -> CarsView:
    n = len(xy)
    return CarsView(np.array(xy), np.zeros(n), np.array(speed, float), np.full(n, 2.25), np.full(n, 0.9))


def test_waiting_counts_standing_cars_on_red_approaches_only():
    red, green = L.node_roads[NODE][:2]
    states = {(NODE, k): GREEN for k in L.node_roads[NODE]} | {(NODE, red): RED}
    cars = _cars([_on(red, 3.0), _on(red, 10.0), _on(green, 3.0), _on(red, 3.0 + 20.0), _on(red, 60.0)],
                 [0.0, 0.1, 0.0, 5.0, 0.0])  # standing, standing, on green, moving, too far
    assert clip.waiting_at_red(L, NODE, cars, states) == 2


def test_crossing_counts_walkers_on_the_road_near_the_node():
    k = L.node_roads[NODE][0]
    xy = np.array([_on(k, 1.5), _on(k, 40.0), _on(k, 1.0)])
    peds = PedsView(xy, np.zeros((3, 2)), np.array([True, True, False]))
    assert clip.crossing_peds(L, NODE, peds) == 1


def test_captions_name_the_approaches_as_the_ego_car_sees_them():
    road = L.node_roads[NODE][0]
    caption = clip.light_caption(L, NODE, road, {(NODE, k): RED for k in L.node_roads[NODE]})
    assert [text.split(":")[0] for text, _ in caption] == list(clip.SIDES)
    heading = -L.out_dir(NODE, road)  # the ego car drives into the node
    for k in L.node_roads[NODE]:
        v = L.out_dir(NODE, k)  # where road k's traffic comes from
        side = clip.approach_side(L, NODE, road, k)
        cross = heading[0] * v[1] - heading[1] * v[0]
        expected = {"ego road": heading @ v < -0.7, "ahead": heading @ v > 0.7,
                    "left": cross > 0.7, "right": cross < -0.7}
        assert expected[side], (k, side)


def test_route_junctions_are_the_signalized_ends_of_the_legs():
    k = L.node_roads[NODE][0]
    r = L.roads[k]
    far = r.b if r.a == NODE else r.a
    legs = ((k, far), (k, NODE))  # into NODE, then out of it towards `far`
    assert clip.route_junctions(L, legs, {(NODE, k): GREEN}) == [(NODE, k)]


def test_light_changes_count_the_switches_between_the_frames():
    signals = Signals(((5, 1), (5, 2), (6, 3)), np.array([0, 1, 0]), np.full(3, 8.0), np.full(3, 8.0),
                      np.array([0.0, 0.0, 4.0]), ())
    assert clip.light_changes(signals, 5, np.array([0.0, 1.0])) == 0  # group 0 green, group 1 red
    assert clip.light_changes(signals, 5, np.array([0.0, 9.0, 12.0, 13.0])) == 3  # yellow, all red, then group 1 green
    times, sheet = clip.clip_times(2.0)
    assert times[0] == 0.0 and times[sheet[-1]] == pytest.approx(clip.CLIP_S) and len(sheet) == clip.SHEET_FRAMES


def test_the_top_camera_looks_at_the_aim_point_with_the_ego_road_below():
    road = L.node_roads[NODE][0]
    u = L.out_dir(NODE, road)
    pos, quat = clip.top_camera_pose(L, NODE, road)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, quat)
    R = R.reshape(3, 3)  # columns: the camera's x (right), y (up), z (back) in the world
    aim = np.r_[L.nodes[NODE] + clip.TOP_AIM_M * u, 0.0]
    to_aim = (aim - pos) / np.linalg.norm(aim - pos)
    assert to_aim @ -R[:, 2] == pytest.approx(1.0)
    assert R[2, 0] == pytest.approx(0.0, abs=1e-9)  # no roll: the horizon is level
    up_in_image = lambda p: (np.r_[p, 0.0] - pos) @ R[:, 1]
    assert up_in_image(L.nodes[NODE] + 14.0 * u) < 0 < up_in_image(L.nodes[NODE] - 14.0 * u)
