"""Sidewalks against the geometry: the band beside every road and round every junction corner is covered by
SIDEWALK boxes and lies off the carriageway; the carriageway (Layout.on_road) holds every junction centre and
every turning path cars drive; no parked car stands on a zebra's walkway."""

import numpy as np
import pytest

from scenes.actors import box_overlaps
from scenes.classes import SemanticClass
from scenes.layout import AREAS, town_layout
from scenes.town import ZEBRA_HALF_M, parked_cars, town_plan
from scenes.traffic import make_route

MAPS = [(town, area) for town, areas in AREAS.items() for area in areas]
STEP_M = 0.25


def _boxes(plan, cls: int) -> np.ndarray:
    """(R, 5) x, y, yaw, half length, half width of the plan's boxes of class ``cls`` above the road."""
    rows = [(g.pos[0], g.pos[1], g.yaw, g.size[0], g.size[1]) for g in plan.geoms if g.kind == "box" and g.cls == cls
            and g.pos[2] > 0.05]
    return np.asarray(rows, float).reshape(-1, 5)


def _inside(rects: np.ndarray, xy: np.ndarray) -> np.ndarray:
    out = np.zeros(len(xy), bool)
    c, s = np.cos(rects[:, 2]), np.sin(rects[:, 2])
    for i in range(0, len(xy), 1024):
        d = xy[i:i + 1024, None] - rects[None, :, :2]
        u, v = d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c
        out[i:i + 1024] = ((np.abs(u) <= rects[:, 3] + 1e-6) & (np.abs(v) <= rects[:, 4] + 1e-6)).any(1)
    return out


def _offset_line(pts: np.ndarray, y: float) -> np.ndarray:
    """Points every STEP_M along the polyline ``pts`` offset by ``y`` to its left, its pieces joined at their mitres
    (the offset of a polyline: each piece's parallel at distance ``y``, cut where the neighbours' meet)."""
    t = np.diff(pts, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    n = np.stack([-t[:, 1], t[:, 0]], 1)
    mid = n[:-1] + n[1:]
    mitre = np.concatenate([n[:1], mid / (1 + (n[:-1] * n[1:]).sum(1, keepdims=True)), n[-1:]])
    off = pts + y * mitre
    out = []
    for a, b in zip(off[:-1], off[1:]):
        f = np.linspace(0, 1, max(2, int(np.ceil(np.linalg.norm(b - a) / STEP_M)) + 1))[:, None]
        out.append(a + f * (b - a))
    return np.concatenate(out)


def _fractions(width: float) -> np.ndarray:
    """Lateral offsets across a band of ``width``, a few centimetres inside either edge."""
    return np.array([0.03, 0.25 * width, 0.5 * width, 0.75 * width, width - 0.03])


@pytest.mark.parametrize("town,area", MAPS)
def test_sidewalk_band_of_every_road_is_covered(town, area):
    """Along each road between its junction ends (node_hw, or where a corner's kerb arc ends if later), at offsets
    across its sidewalk band on both sides (the band follows the curved centre line, bends included), every point
    lies on a SIDEWALK box."""
    L, plan = town_layout(town, area), town_plan(town, area)
    walks = _boxes(plan, SemanticClass.SIDEWALK)
    for k, r in enumerate(L.roads):
        for side in (-1, 1):
            s0 = max(L.node_hw[r.a], L.walk_start(k, r.a, side))
            s1 = r.length - max(L.node_hw[r.b], L.walk_start(k, r.b, side))
            cuts = np.r_[s0, r.cum[(r.cum > s0) & (r.cum < s1)], s1]
            centre = r.sample(cuts)[0]
            pts = np.concatenate([_offset_line(centre, side * (r.half_w + d)) for d in _fractions(r.sidewalk_w)])
            ok = _inside(walks, pts)
            assert ok.all(), f"road {k} side {side}: {(~ok).sum()} of {len(ok)} band points bare, e.g. {pts[~ok][:3]}"


@pytest.mark.parametrize("town,area", MAPS)
def test_junction_corners_are_sidewalk_off_the_road(town, area):
    """Beyond the kerb of every junction corner (suburb corners, the straight side of a T, obtuse corners
    too), across the width of the sidewalks it joins, the ground is sidewalk and not carriageway."""
    L, plan = town_layout(town, area), town_plan(town, area)
    walks = _boxes(plan, SemanticClass.SIDEWALK)
    assert len(L.corners) == sum(len(ks) for ks in L.node_roads)
    for c in (c for c in L.corners if len(c.kerb) > 1):  # a one-point kerb: the two roads' strips meet there
        w = min(L.roads[c.road_a].sidewalk_w, L.roads[c.road_b].sidewalk_w)
        pts = np.concatenate([_offset_line(c.kerb, -d) for d in _fractions(w)])
        dist, half_w = L.road_distance(pts)
        pts = pts[dist > half_w + 0.01]  # beside the corner, not across a carriageway (an acute corner is narrow)
        on_walk, on_road = _inside(walks, pts), L.on_road(pts)
        assert on_walk.all(), f"corner {c.node}/{c.road_a}-{c.road_b}: {(~on_walk).sum()} bare, e.g. {pts[~on_walk][:3]}"
        assert not on_road.any(), f"corner {c.node}/{c.road_a}-{c.road_b}: {on_road.sum()} points counted as road"


@pytest.mark.parametrize("town,area", MAPS)
def test_carriageway_holds_junction_centres_and_turning_paths(town, area):
    """Every node is carriageway, and so is every point of the routes cars drive (lanes and the connectors
    through the junctions, left and right turns), half a metre inside its edge, as the ego car test asks."""
    L = town_layout(town, area)
    assert L.on_road(L.nodes, -0.5).all()
    for seed in range(8):
        route = make_route(L, np.random.default_rng([seed, town]), 1500.0, first_turns=6)
        ok = L.on_road(route.xy, -0.5)
        assert ok.all(), f"seed {seed}: {(~ok).sum()} route points off the carriageway, e.g. {route.xy[~ok][:3]}"


@pytest.mark.parametrize("town,area", MAPS)
def test_parked_cars_stay_off_crossings(town, area):
    """With every slot taken, no parked car's body overlaps a zebra's walkway (curb to curb, its width along)."""
    L, plan = town_layout(town, area), town_plan(town, area)
    cars = [g for g in parked_cars(plan, np.random.default_rng(0), 1.0, max_cars=len(plan.parking))
            if g.kind == "box" and g.pos[2] < 1.0]  # the body box of each car
    assert len(cars) == len(plan.parking)
    zebras = [(g, L.roads[int(g.tag.split("/")[2])]) for g in plan.geoms if g.tag.startswith("crossing/")]
    xy = np.array([g.pos[:2] for g in cars]).reshape(-1, 2)
    yaw = np.array([g.yaw for g in cars])
    half = np.array([g.size[:2] for g in cars]).reshape(-1, 2)
    for z, r in zebras:
        near = np.flatnonzero(np.linalg.norm(xy - z.pos[:2], axis=1) < r.half_w + 6.0)
        m = len(near)
        hit = box_overlaps(xy[near], yaw[near], half[near], np.repeat([z.pos[:2]], m, 0), np.full(m, z.yaw),
                           np.repeat([[r.half_w, ZEBRA_HALF_M]], m, 0))
        assert not hit.any(), f"{z.tag}: parked cars {near[hit]} stand on the walkway"
