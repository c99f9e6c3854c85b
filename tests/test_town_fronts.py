"""Street level: every building's face towards its road carries a shop front (downtown) or doors."""

import numpy as np
import pytest

from scenes.layout import AREAS, town_layout
from scenes.textures import FACADES, kind_of
from scenes.town import FRONT_HALF_DEPTH, town_plan

MAPS = [(town, area) for town, areas in AREAS.items() for area in areas]
FRONTS = {"shopfront": "downtown", "door_house": "suburb", "door_industrial": "industrial"}


def _local(g, xy: np.ndarray) -> np.ndarray:
    """``xy`` in the frame of box ``g`` (x along its yaw)."""
    c, s = np.cos(g.yaw), np.sin(g.yaw)
    d = xy - np.array(g.pos[:2])
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])


def _fronts_of(plan, k: int) -> list:
    """The street-front geoms that follow building ``k`` in the plan (they are added right after it)."""
    out = []
    for g in plan.geoms[k + 1:]:
        if kind_of(g.mat.partition("#")[0]) not in FRONTS:
            break
        out.append(g)
    return out


@pytest.mark.parametrize("town,area", MAPS)
def test_every_building_has_a_street_front_on_its_road_side_at_ground_level(town, area):
    """One or two fronts per building (a setback top floor has none), on the facade towards the road, on the ground."""
    plan, L = town_plan(town, area), town_layout(town, area)
    buildings = [k for k, g in enumerate(plan.geoms)
                 if kind_of(g.mat.partition("#")[0]) in FACADES and abs(g.pos[2] - g.size[2]) < 1e-6]  # on the ground
    assert buildings
    nearer = []
    for k in buildings:
        b, fronts = plan.geoms[k], _fronts_of(plan, k)
        assert 1 <= len(fronts) <= 2
        for f in fronts:
            assert f.yaw == b.yaw and abs(f.pos[2] - f.size[2]) < 1e-6 and f.size[1] == FRONT_HALF_DEPTH
            assert f.size[2] <= b.size[2] + 1e-6, "taller than its building"
            x, y = _local(b, np.array(f.pos[:2]))
            assert abs(y) == pytest.approx(b.size[1] + FRONT_HALF_DEPTH), "not on the facade"
            assert abs(x) + f.size[0] <= b.size[0] + 1e-6, "wider than its face"
            front, back = np.array(f.pos[:2]), 2 * np.array(b.pos[:2]) - np.array(f.pos[:2])  # back: the opposite face
            d_front, d_back = L.road_distance(np.array([front, back]))[0]
            nearer.append(d_front < d_back)
    # A building between two roads may have its back nearer the other road; most face their own.
    assert np.mean(nearer) > 0.9, "street fronts on the faces away from the road"


def test_downtown_shop_fronts_span_the_ground_floor():
    plan = town_plan(1, "main")
    shops = [g for g in plan.geoms if g.mat.startswith("shopfront")]
    assert len(shops) > 100
    for g in shops:
        assert 2.8 < 2 * g.size[2] < 5.5
        units = int(g.mat.rpartition("|")[2].split("x")[0])
        assert abs(2 * g.size[0] / units - 6.0) < 3.0
