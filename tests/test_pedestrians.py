"""Pedestrians alone (scenes.pedestrians) against the town geometry, the lights and a set of fake cars.

Checked against the layout and the plan's own geoms, not against the network's construction: every
link point lies on a sidewalk box or a tagged crossing, sidewalk walk lines stay inside the sidewalk
band of the road's curved centre line; 50 seeds x 10 s per town at the 100 Hz control rate: no two
footprints overlap, nobody is on the carriageway outside a crossing, nobody steps off the curb
against the walk signal or in front of a car that could not stop; limbs swing while walking only.
"""

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from scenes.actors import PED_RADIUS_M, CarsView
from scenes.classes import SemanticClass
from scenes.config import N_PEDS
from scenes.layout import town_layout
from scenes.pedestrians import CORNER, CROSSING, SIDEWALK, Pedestrians, add_pedestrian_bodies, plan_pedestrians, sidewalk_network
from scenes.signals import draw_signals
from scenes.town import ROAD_Z, SIDEWALK_Z, town_plan

AREAS = [(1, "main"), (2, "main"), (3, "main"), (5, "val"), (5, "test")]
SEEDS = {"main": 50, "val": 25, "test": 25}  # 50 per town
STEPS = 1000  # 10 s at 100 Hz
DT = 0.01
N_CARS = 10
CAR_SPEED = 8.0


def _boxes(plan, cls: int) -> np.ndarray:
    """(R, 5) x, y, yaw, half length, half width of the plan's boxes of class ``cls`` above the road."""
    rows = [(g.pos[0], g.pos[1], g.yaw, g.size[0], g.size[1]) for g in plan.geoms if g.kind == "box" and g.cls == cls
            and g.pos[2] > 0.05]
    return np.asarray(rows, float).reshape(-1, 5)


def _zebras(layout, plan) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Tagged crossings: (node, road) and (C, 5) rectangles spanning curb to curb (the road's half width)."""
    keys, rects = [], []
    for g in plan.geoms:
        if g.tag.startswith("crossing/"):
            node, road = (int(x) for x in g.tag.split("/")[1:])
            keys.append((node, road))
            rects.append((g.pos[0], g.pos[1], g.yaw, layout.roads[road].half_w, g.size[1]))
    return keys, np.asarray(rects, float).reshape(-1, 5)


def _inside(rects: np.ndarray, xy: np.ndarray, tol: float) -> np.ndarray:
    out = np.zeros(len(xy), bool)
    c, s = np.cos(rects[:, 2]), np.sin(rects[:, 2])
    for i in range(0, len(xy), 1024):
        d = xy[i:i + 1024, None] - rects[None, :, :2]
        u, v = d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c
        out[i:i + 1024] = ((np.abs(u) <= rects[:, 3] + tol) & (np.abs(v) <= rects[:, 4] + tol)).any(1)
    return out


@pytest.mark.parametrize("town,area", AREAS)
def test_links_lie_on_sidewalks_and_crossings(town, area):
    L, plan = town_layout(town, area), town_plan(town, area)
    net = sidewalk_network(town, area)
    walks = _boxes(plan, SemanticClass.SIDEWALK)
    keys, zebras = _zebras(L, plan)
    ok = _inside(walks, net.pts, 0.05) | (_inside(zebras, net.pts, 0.05) if len(zebras) else False)
    assert ok.all(), f"{(~ok).sum()} of {len(ok)} link points off every sidewalk and crossing, e.g. {net.pts[~ok][:3]}"
    # walk lines follow their own road's (curved) centre line: inside its sidewalk band all along
    for k in np.flatnonzero(net.kind == SIDEWALK):
        r = L.roads[net.road[k]]
        centre = r.sample(np.linspace(0.0, r.length, int(r.length / 0.05) + 1))[0]
        p = net.pts[net.start[k]:net.start[k] + net.npts[k]]
        dist = np.sqrt(((p[:, None] - centre[None]) ** 2).sum(-1).min(1))
        assert ((dist > r.half_w + 0.2) & (dist < r.half_w + r.sidewalk_w)).all(), f"link {k} leaves road {net.road[k]}'s sidewalk"
    assert len(net.cross_node) == len(keys) and (net.kind == CROSSING).sum() == len(keys)
    assert net.length[net.kind == SIDEWALK].sum() > 0.9 * 2 * sum(r.length - L.node_hw[r.a] - L.node_hw[r.b] for r in L.roads)


def _segments_cross(p: np.ndarray) -> bool:
    """Whether any two non-adjacent segments of the polyline ``p`` cross."""
    a, e = p[:-1], np.diff(p, axis=0)
    cross = lambda u, v: u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    s1, s2 = cross(e[:, None], a[None] - a[:, None]), cross(e[:, None], a[None] + e[None] - a[:, None])
    return bool(((s1 * s2 < 0) & (s1.T * s2.T < 0) & np.triu(np.ones(s1.shape, bool), 2)).any())


@pytest.mark.parametrize("town,area", AREAS)
def test_links_never_fold_back(town, area):
    """Offset lines loop on the inner side of sharp bends: no link crosses itself or turns by more than 120 degrees
    between samples (a walker there would turn round twice); corners join every junction's neighbouring sidewalks."""
    L, net = town_layout(town, area), sidewalk_network(town, area)
    for k in range(len(net.start)):
        p = net.pts[net.start[k]:net.start[k] + net.npts[k]]
        h = np.arctan2(*np.diff(p, axis=0).T[::-1])
        turn = np.abs((np.diff(h) + np.pi) % (2 * np.pi) - np.pi)
        assert turn.max(initial=0.0) < math.radians(120) and not _segments_cross(p), f"link {k} folds"
    assert (net.kind == CORNER).sum() >= 0.95 * len(L.corners)


def _fake_cars(L, plan, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Paths (N, K, 2) and headings (N, K) of cars driving the right lane of random roads (back and forth, every
    0.5 m), start offsets, and a few parked cars (x, y, yaw) from the plan's slots."""
    paths, heads = [], []
    for k in rng.integers(len(L.roads), size=N_CARS):
        r = L.roads[k]
        s = np.arange(0.0, r.length, 0.5)
        p, t = r.sample(s)
        right = np.stack([t[:, 1], -t[:, 0]], 1) * 0.5 * r.lane_w
        fwd, back = p + right, (p - right)[::-1]
        paths.append(np.concatenate([fwd, back]))
        heads.append(np.concatenate([np.arctan2(t[:, 1], t[:, 0]), np.arctan2(-t[::-1, 1], -t[::-1, 0])]))
    k = min(len(a) for a in paths)
    parked = plan.parking[rng.permutation(len(plan.parking))[:6]] if len(plan.parking) else np.zeros((0, 3))
    return np.stack([a[:k] for a in paths]), np.stack([h[:k] for h in heads]), parked


def _cars_at(paths, heads, parked, start, t: float) -> CarsView:
    i = (start + int(t * CAR_SPEED / 0.5)) % paths.shape[1]
    n = np.arange(len(paths))
    xy = np.concatenate([paths[n, i], parked[:, :2]])
    heading = np.concatenate([heads[n, i], parked[:, 2]])
    speed = np.concatenate([np.full(len(paths), CAR_SPEED), np.zeros(len(parked))])
    m = len(xy)
    return CarsView(xy, heading, speed, np.full(m, 2.25), np.full(m, 0.9))


def _could_not_stop(cars: CarsView, rect: np.ndarray) -> bool:
    """Whether a car heads for the crossing so fast that it could not stop before it at 3 m/s^2."""
    cx, cy, yaw, ha, hl = rect
    d = cars.xy - (cx, cy)
    u, w = d[:, 0] * math.cos(yaw) + d[:, 1] * math.sin(yaw), -d[:, 0] * math.sin(yaw) + d[:, 1] * math.cos(yaw)
    gap = np.hypot(np.maximum(np.abs(u) - ha, 0), np.maximum(np.abs(w) - hl, 0)) - cars.half_len
    toward = -(d[:, 0] * np.cos(cars.heading) + d[:, 1] * np.sin(cars.heading)) > 0
    return bool((toward & (cars.speed > 0.1) & (cars.speed ** 2 / 6.0 > gap) & (gap < 20 * cars.speed)).any())


@pytest.mark.parametrize("town,area", AREAS)
def test_walkers_keep_apart_off_the_road_and_by_the_rules(town, area):
    L, plan = town_layout(town, area), town_plan(town, area)
    keys, zebras = _zebras(L, plan)
    index = {k: i for i, k in enumerate(keys)}
    walked, starts, on_crossings = [], 0, 0
    for seed in range(SEEDS[area]):
        rng = np.random.default_rng([seed, town])
        signals = draw_signals(L, plan, rng)
        peds = Pedestrians(plan_pedestrians(L, plan, N_PEDS[town], rng), L, plan, signals)
        paths, heads, parked = _fake_cars(L, plan, rng)
        start = rng.integers(paths.shape[1], size=len(paths))
        xy0, seen = peds.view().xy.copy(), 0
        for k in range(STEPS):
            t = k * DT
            cars = _cars_at(paths, heads, parked, start, t)
            peds.advance(t, DT, cars)
            view = peds.view()
            d2 = ((view.xy[:, None] - view.xy[None]) ** 2).sum(-1) + np.eye(len(view.xy)) * 99
            assert d2.min() > (2 * PED_RADIUS_M) ** 2, f"seed {seed} t {t:.2f}: footprints overlap"
            for t0, i, node, road in peds.crossing_starts[seen:]:
                assert signals.walk_time_left(node, road, t0) > 2.0, f"seed {seed}: ped {i} crossed against the light"
                assert not _could_not_stop(cars, zebras[index[(node, road)]]), f"seed {seed}: ped {i} stepped out in front of a car"
            seen = len(peds.crossing_starts)
            if k % 5 == 0:
                off = L.on_road(view.xy, PED_RADIUS_M)  # the footprint touches the carriageway ...
                if off.any() and len(zebras):
                    off[off] = ~_inside(zebras, view.xy[off], PED_RADIUS_M)  # ... outside every crossing
                assert not off.any(), f"seed {seed} t {t:.2f}: pedestrians {np.flatnonzero(off)} on the carriageway"
                on_crossings += int(view.on_road.sum())
        walked.append(np.linalg.norm(peds.view().xy - xy0, axis=1))
        starts += seen
    walked = np.concatenate(walked)
    assert np.median(walked) > 3.0 and (walked < 1e-6).mean() > 0.1  # most walk, some stand
    if len(zebras) and town != 2:
        assert starts > 0 and on_crossings > 0


def _limb_world(pedplan):
    spec = mujoco.MjSpec()

    def add(body, g, pos):
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE if g.kind == "capsule" else mujoco.mjtGeom.mjGEOM_SPHERE,
                      size=list(g.size), pos=list(pos), contype=0, conaffinity=0)

    add_pedestrian_bodies(spec, pedplan, add, np.random.default_rng(0))
    model = spec.compile()
    return model, mujoco.MjData(model)


def test_limbs_swing_while_walking_and_rest_when_standing():
    L, plan = town_layout(1, "main"), town_plan(1, "main")
    pedplan = plan_pedestrians(L, plan, 12, np.random.default_rng(4))
    peds = Pedestrians(pedplan, L, plan, draw_signals(L, plan, np.random.default_rng(4)))
    model, data = _limb_world(pedplan)
    leg = np.array([model.body(f"ped_{i}_lleg").id for i in range(len(pedplan))])
    cars = CarsView(*(np.zeros((0, 2)),) + tuple(np.zeros(0) for _ in range(4)))
    tilt, speed = [], []
    for k in range(300):
        peds.advance(k * DT, DT, cars)
        peds.set_mocap(model, data, k * DT + 0.004)
        mujoco.mj_kinematics(model, data)
        tilt.append(np.degrees(np.arccos(np.clip(data.xmat[leg, 8], -1, 1))))  # the leg's axis from vertical
        speed.append(np.linalg.norm(peds.view().vel, axis=1))
    tilt, speed = np.array(tilt)[100:], np.array(speed)[100:]
    walking = speed.min(0) > 0.8
    assert walking.any() and pedplan.standing.any()
    assert (tilt.max(0)[walking] > 15.0).all()
    assert (tilt.max(0)[pedplan.standing] < 0.5).all()
    # the legs sit on the ground: a walking person's hip is its scaled hip height above its root
    root = np.array([model.body(f"ped_{i}").id for i in range(len(pedplan))])
    hip = data.xpos[leg, 2] - data.xpos[root, 2]
    assert np.allclose(hip, 0.88 * pedplan.scale, atol=1e-6)


def test_a_run_is_a_pure_function_of_the_plan():
    L, plan = town_layout(5, "val"), town_plan(5, "val")
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(7)
        peds = Pedestrians(plan_pedestrians(L, plan, N_PEDS[5], rng), L, plan, draw_signals(L, plan, rng))
        cars = CarsView(*(np.zeros((0, 2)),) + tuple(np.zeros(0) for _ in range(4)))
        for k in range(400):
            peds.advance(k * DT, DT, cars)
        runs.append(peds.poses(400 * DT))
        peds.reset()
        for k in range(400):
            peds.advance(k * DT, DT, cars)
        runs.append(peds.poses(400 * DT))
    assert all(np.array_equal(runs[0], r) for r in runs[1:])


def test_groups_walk_together_and_standers_stay():
    L, plan = town_layout(1, "main"), town_plan(1, "main")
    pedplan = plan_pedestrians(L, plan, N_PEDS[1], np.random.default_rng(11))
    peds = Pedestrians(pedplan, L, plan, draw_signals(L, plan, np.random.default_rng(11)))
    cars = CarsView(*(np.zeros((0, 2)),) + tuple(np.zeros(0) for _ in range(4)))
    followers = np.flatnonzero(pedplan.leader >= 0)
    assert len(followers) and pedplan.standing.sum() == round(0.2 * N_PEDS[1])
    for k in range(1000):
        peds.advance(k * DT, DT, cars)
    xy = peds.view().xy
    apart = np.linalg.norm(xy[followers] - xy[pedplan.leader[followers]], axis=1)
    assert np.median(apart) < 1.5
    assert np.array_equal(xy[pedplan.standing], pedplan.stand_xy[pedplan.standing])


class _AlwaysWalk:
    """Signals that always show the walk sign for a minute ahead."""

    def walk_time_left(self, node: int, road: int, t: float) -> float:
        return 60.0


def _one_at_a_crossing(town: int, area: str):
    """One walker on the first crossing link, at its curb, heading across; the network and the crossing's rect."""
    L, plan = town_layout(town, area), town_plan(town, area)
    net = sidewalk_network(town, area)
    k = int(np.flatnonzero(net.kind == CROSSING)[0])
    c = net.cross[k]
    solo = plan_pedestrians(L, plan, 1, np.random.default_rng(0))
    solo = replace(solo, link=np.array([k]), s=np.array([net.cross_wait[c] - 0.3]), direction=np.array([1]),
                   standing=np.array([False]), speed=np.array([1.3]))
    return L, plan, net, c, Pedestrians(solo, L, plan, _AlwaysWalk())


def test_a_walker_blocked_on_a_crossing_returns_to_the_sidewalk():
    L, plan, net, c, peds = _one_at_a_crossing(1, "main")
    none = CarsView(*(np.zeros((0, 2)),) + tuple(np.zeros(0) for _ in range(4)))
    walks = _boxes(plan, SemanticClass.SIDEWALK)
    k = 0
    while not peds.view().on_road[0]:  # free road: it commits and steps off the curb ...
        peds.advance(k * DT, DT, none)
        k += 1
        assert k < 500, "the walker never stepped onto the crossing"
    cx, cy, yaw = net.cross_rect[c, :3]  # ... then a car stops across the zebra 1.5 m ahead of it
    across = np.array([math.cos(yaw), math.sin(yaw)])
    ahead = -np.sign((peds.view().xy[0] - (cx, cy)) @ across) * across
    car = peds.view().xy[0] + ahead * (0.9 + PED_RADIUS_M + 1.5)
    parked = CarsView(car[None], np.array([yaw + math.pi / 2]), np.zeros(1), np.full(1, 2.25), np.full(1, 0.9))
    back = None
    for j in range(k, k + int(10.0 / DT)):
        peds.advance(j * DT, DT, parked)
        xy = peds.view().xy
        assert abs((xy[0] - car) @ across) > 0.9 + PED_RADIUS_M  # never through the car
        if not L.on_road(xy, PED_RADIUS_M)[0] and _inside(walks, xy, 0.0)[0]:
            back = j
            break
    assert back is not None, "the walker stayed on the road behind the stopped car for 10 s"


def test_the_ground_is_the_road_on_a_crossing_and_the_sidewalk_elsewhere():
    L, plan, net, c, peds = _one_at_a_crossing(1, "main")
    none = CarsView(*(np.zeros((0, 2)),) + tuple(np.zeros(0) for _ in range(4)))
    cx, cy, yaw, half_across, _ = net.cross_rect[c]
    road_tops, walk_tops = 0, 0
    for k in range(800):
        peds.advance(k * DT, DT, none)
        x, y, z, _ = peds.poses(k * DT)[0]
        across = abs((x - cx) * math.cos(yaw) + (y - cy) * math.sin(yaw))
        if across < half_across - 0.05:  # the centre is over the crossing's carriageway
            assert z == ROAD_Z
            road_tops += 1
        elif across > half_across + 0.05:
            assert SIDEWALK_Z <= z < SIDEWALK_Z + 0.02
            walk_tops += 1
    assert road_tops > 50 and walk_tops > 50
