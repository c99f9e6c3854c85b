"""The tags of the static plan that the driver, the signals and the pedestrians find their geoms by."""

import numpy as np
import pytest

from scenes.layout import AREAS, town_layout
from scenes.textures import TEXTURES
from scenes.town import SIGNAL_MATERIAL, SIGNAL_OFF, material_spec, signalized, stop_controlled, town_plan

MAPS = [(town, area) for town, areas in AREAS.items() for area in areas]


def _tags(town: int, area: str) -> dict:
    return {g.tag: g for g in town_plan(town, area).geoms if g.tag}


def _approaches(L, pred) -> set:
    """(node, road) of every road end at a node that ``pred`` picks."""
    return {(n, k) for n in range(len(L.nodes)) if pred(L, n) for k in L.node_roads[n]}


@pytest.mark.parametrize("town,area", MAPS)
def test_tags_are_unique(town, area):
    tags = [g.tag for g in town_plan(town, area).geoms if g.tag]
    assert tags and len(tags) == len(set(tags))


@pytest.mark.parametrize("town,area", MAPS)
def test_every_signalized_approach_has_a_head_of_three_lamps_facing_arriving_traffic(town, area):
    L, tags = town_layout(town, area), _tags(town, area)
    heads = {(int(t.split("/")[1]), int(t.split("/")[2])) for t in tags if t.startswith("signal/")}
    assert heads == _approaches(L, signalized)
    for node, road in heads:
        red, yellow, green = (tags[f"signal/{node}/{road}/{c}"] for c in ("red", "yellow", "green"))
        assert red.pos[2] > yellow.pos[2] > green.pos[2] > 3.0
        for lamp in (red, yellow, green):
            assert lamp.mat == SIGNAL_MATERIAL and lamp.rgba == SIGNAL_OFF
            facing = np.array([np.cos(lamp.yaw), np.sin(lamp.yaw)])
            to_node = L.nodes[node] - np.array(lamp.pos[:2])
            assert facing @ to_node < 0, "the lamp faces the junction, not the traffic arriving at it"
    if heads:
        assert any(signalized(L, n) for n in range(len(L.nodes)))


@pytest.mark.parametrize("town,area", MAPS)
def test_stop_signs_on_every_approach_of_a_suburban_junction(town, area):
    L, tags = town_layout(town, area), _tags(town, area)
    stops = {(int(t.split("/")[1]), int(t.split("/")[2])) for t in tags if t.startswith("stop/")}
    assert stops == _approaches(L, stop_controlled)
    assert all(tags[f"stop/{n}/{k}"].mat == "sign_stop" for n, k in stops)
    assert sum(g.mat == "sign_stop" for g in town_plan(town, area).geoms) == len(stops), "a stop sign where no rule is"


@pytest.mark.parametrize("town,area", MAPS)
def test_crossings_at_downtown_road_ends_and_signalized_approaches(town, area):
    L, tags = town_layout(town, area), _tags(town, area)
    want = _approaches(L, signalized) | {(n, k) for k, r in enumerate(L.roads) if r.zone == "downtown" for n in (r.a, r.b)}
    got = {(int(t.split("/")[1]), int(t.split("/")[2])): g for t, g in tags.items() if t.startswith("crossing/")}
    assert set(got) == want
    for (node, road), g in got.items():
        r = L.roads[road]
        assert g.size[0] == pytest.approx(r.drive_hw)
        assert np.linalg.norm(np.array(g.pos[:2]) - L.nodes[node]) == pytest.approx(L.node_hw[node] + 1.6, abs=0.5)


def test_signal_material_glows_at_its_rgba():
    tex, _, _, _, emission = material_spec(SIGNAL_MATERIAL)
    assert emission == 1.0 and tex in TEXTURES
