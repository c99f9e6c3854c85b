"""Pedestrians: a sidewalk network, walkers that keep right, follow, cross by the rules, and swing their limbs.

The network is a pure function of a town's layout and plan. Each road side carries a walk line at
a fixed offset from the road's own centre line (so it follows the road's curves; where the offset
line would fold back on the inner side of a sharp bend, the loop is cut off), cut where a crossing
meets it; corner links follow each junction corner's kerb (``Layout.corners``) from one road's walk
line to the next road's, where the sidewalk geoms cover the way; crossing links run curb to curb at
each tagged zebra (``crossing/{node}/{road}`` in the plan). Every link is resampled every <= STEP_M
metres and held in flat arrays, so the positions of all pedestrians are a few vectorised look-ups.

Behaviour (decided at the 100 Hz control rate, kinematic in between): a walker keeps right of its
link (a lateral lane offset), follows the one ahead with a gap of at least FOLLOW_GAP_M between
footprints, and at a link end chooses to continue, turn a corner, cross (crossing links only) or
turn back. Crossing: a walker waits at the curb until ``signals.walk_time_left`` covers its crossing
time plus CROSS_MARGIN_S and no car could reach the crossing in that time unless it can stop before
it at CAR_DECEL (gap acceptance; the cars then see the pedestrian as an obstacle). A move that would
bring two footprints closer than 2 * PED_RADIUS_M (or a walker into a car) is undone, so footprints
never overlap; a walker blocked for BLOCKED_TURN_S turns back. Some pedestrians stand by the
building side of a sidewalk; some walk in groups of 2-3 (side by side where the sidewalk is wide,
else in file), who take the leader's choices.

Bodies: ``ped_{i}`` (torso and head) and ``ped_{i}_{lleg|rleg|larm|rarm}``, each a mocap body; a limb
body sits at its hip or shoulder and pitches about it on a walking cycle whose frequency is speed
over stride length and whose amplitude grows with speed (standing: still legs, a slight arm sway).

Randomness: :func:`plan_pedestrians` draws everything from the generator it is given, including a
seed for the choices made while walking (:meth:`Pedestrians.reset` restarts that stream), so a run
is a pure function of the plan.
"""

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from scenes.actors import PED_RADIUS_M, CarsView, PedsView, box_disc_overlaps
from scenes.classes import SemanticClass
from scenes.layout import Layout, town_layout
from scenes.town import ROAD_Z, SIDEWALK_Z, G, Plan, tagged, town_plan

__all__ = ["Network", "PedPlan", "Pedestrians", "build_network", "sidewalk_network", "plan_pedestrians",
           "add_pedestrian_bodies", "crossing_rects", "in_rects", "limb_angles", "limb_poses", "LIMBS", "SIDEWALK", "CORNER",
           "CROSSING"]

SIDEWALK, CORNER, CROSSING = 0, 1, 2  # link kinds
STEP_M = 0.25  # link resolution
CURB_M = 0.24  # the curb strip at the sidewalk's road edge
FURNITURE_CLEAR_M = 0.7  # walk band ends this far inside the sidewalk's outer edge (street lights, trees)
LANE_M = 0.5  # keep-right offset from a link's centre where the sidewalk is wide enough
PAIR_M = 0.7  # lateral spacing of two walking side by side
FILE_M = 0.95  # centre spacing of a group walking in file
CROSSING_HALF_M = 1.5  # the zebra's half width along the road
ATTACH_SHIFT_M = 0.6  # a crossing link may run this far off the zebra's centre line (its lanes stay on the zebra)
ATTACH_GAP_M = 0.25  # least walk line between a corner's end and a crossing's attach point
MAX_TURN_RAD = math.radians(120)  # a corner path turning sharper than this at a point folds back
CORNER_JOIN_M = 0.5  # corner links join the walk lines this far out from where they meet them
CORNER_REACH_M = 4.0  # ... which may move out this far where the walk lines cross before their strips begin
FOLLOW_GAP_M = 0.8  # gap between footprints kept to a stranger ahead
GROUP_GAP_M = 0.35  # ... and to one's own group
CLEAR_M = 0.03  # the least gap between two footprints after any move
HEADWAY_S = 0.6
ACCEL = 1.5  # m/s^2 speeding up (slowing is immediate)
CROSS_MARGIN_S = 2.0
CAR_DECEL = 3.0
CAR_CLEAR_M = 0.3  # a car this close to a crossing keeps pedestrians off it
CAR_GAP_M = 0.3  # the least gap a walker on a crossing keeps to a car's footprint
RECHECK_S = 0.1  # a walker waiting at the curb looks again this often
BLOCKED_TURN_S = 3.0
GIVE_UP_WAIT_S = 45.0
STAND_FRACTION = 0.2
STAND_EDGE_M = 0.32  # a standing pedestrian's centre from the sidewalk's outer edge
LIMBS = ("lleg", "rleg", "larm", "rarm")
LEG_AMP_RAD = 0.45  # at WALK_REF speed and above
ARM_RATIO = 0.6
WALK_REF = 1.3
AMP_TAU_S = 0.3  # the swing amplitude follows the speed with this time constant
IDLE_ARM_RAD, IDLE_HZ = 0.04, 0.25
# Body geometry for a scale-1 person (1.72 m): hip and shoulder pivots (height, half spacing), limb capsules.
HIP_Z, HIP_Y, SHOULDER_Z, SHOULDER_Y = 0.88, 0.1, 1.38, 0.22
LEG_R, LEG_HALF, ARM_R, ARM_HALF = 0.075, 0.36, 0.05, 0.26
HEIGHT_M = 1.72


# --- the network ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Network:
    """Links of the sidewalk graph in flat arrays; link k's points are pts[start[k]:start[k] + npts[k]]."""

    pts: np.ndarray  # (M, 2)
    nrm: np.ndarray  # (M, 2) unit left normal of the link's direction at each point
    start: np.ndarray  # (L,) int
    npts: np.ndarray  # (L,) int
    step: np.ndarray  # (L,) metres between points
    length: np.ndarray  # (L,)
    kind: np.ndarray  # (L,) SIDEWALK | CORNER | CROSSING
    v0: np.ndarray  # (L,) vertex at s = 0
    v1: np.ndarray  # (L,) vertex at s = length
    lane: np.ndarray  # (L,) keep-right offset
    wide: np.ndarray  # (L,) bool: room for two side by side
    stand: np.ndarray  # (L,) signed offset along the left normal of a standing spot (sidewalk links; 0 else)
    cross: np.ndarray  # (L,) index into the crossing arrays, -1 for other links
    adj: tuple  # per vertex: ((link, dir), ...) leaving it, dir +1 from s = 0, -1 from s = length
    cross_node: np.ndarray  # (C,) int
    cross_road: np.ndarray  # (C,) int
    cross_rect: np.ndarray  # (C, 5) centre x, y, yaw (across the road), half across (curb to curb), half along
    cross_wait: np.ndarray  # (C,) distance from either end where walkers wait at the curb
    cross_span: np.ndarray  # (C, 2) the link's arc range on the carriageway (footprint touching it)
    z: np.ndarray  # (L,) height of the walking surface: the sidewalk top (a crossing's: at its ends)
    road: np.ndarray  # (L,) the road a sidewalk or crossing link runs beside or across, -1 for corners


def _smooth_tangent(road, s: np.ndarray) -> np.ndarray:
    """Unit tangents of the road at ``s``, from points a metre either side, so offset lines bend smoothly."""
    d = road.sample(s + 1.0)[0] - road.sample(s - 1.0)[0]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _walk_offset(road) -> tuple[float, float, float]:
    """(offset of the walk line from the centre line, keep-right lane, half width of the walk band)."""
    lo, hi = road.half_w + CURB_M + 0.05, road.half_w + road.sidewalk_w - FURNITURE_CLEAR_M
    half = 0.5 * (hi - lo)
    return 0.5 * (lo + hi), float(np.clip(half - PED_RADIUS_M, 0.2, LANE_M)), half


def _walk_line(road, side: int, s0: float, s1: float) -> np.ndarray:
    """Points of the walk line on ``side`` (+1 left of a->b) from arc length s0 to s1 (either order)."""
    n = max(2, int(math.ceil(abs(s1 - s0) / STEP_M)) + 1)
    s = np.linspace(s0, s1, n)
    t = _smooth_tangent(road, s)
    return road.sample(s)[0] + side * _walk_offset(road)[0] * np.stack([-t[:, 1], t[:, 0]], 1)


def _cross2(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _turns(poly: np.ndarray) -> np.ndarray:
    """Heading change (rad, unsigned) at each inner point of a polyline."""
    d = np.diff(poly, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.abs((np.diff(h) + np.pi) % (2 * np.pi) - np.pi)


def _max_turn(poly: np.ndarray) -> float:
    return float(_turns(poly).max(initial=0.0))


def _untangle(poly: np.ndarray) -> np.ndarray:
    """The polyline with its loops cut off: an offset line folds back on the inner side of a bend sharper than its
    offset, and a walker on the fold would turn round twice. From the first segment that crosses a later one, the
    points up to the last segment it crosses are replaced by the crossing point. A polyline turning by less than
    pi in all cannot cross itself (a loop turns by 2 pi, at most pi of it at the crossing), so most skip the test."""
    poly = poly[np.r_[True, np.linalg.norm(np.diff(poly, axis=0), axis=1) > 1e-9]]
    while len(poly) > 3:
        if _turns(poly).sum() < np.pi - 1e-6:
            break
        a, e = poly[:-1], np.diff(poly, axis=0)
        s1 = _cross2(e[:, None], a[None] - a[:, None])  # (i, j): segment j's ends seen from segment i
        s2 = _cross2(e[:, None], a[None] + e[None] - a[:, None])
        hit = (s1 * s2 < 0) & (s1.T * s2.T < 0) & np.triu(np.ones(s1.shape, bool), 2)
        if not hit.any():
            break
        i = int(np.flatnonzero(hit.any(1))[0])
        j = int(np.flatnonzero(hit[i])[-1])
        x = a[j] + e[j] * (s1[i, j] / (s1[i, j] - s2[i, j]))
        poly = np.concatenate([poly[:i + 1], x[None], poly[j + 1:]])
    return poly


def _resample(poly: np.ndarray) -> np.ndarray:
    """A polyline, its loops cut off (:func:`_untangle`), resampled at even steps of at most STEP_M."""
    poly = _untangle(poly)
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(math.ceil(cum[-1] / STEP_M)) + 1)
    s = np.linspace(0.0, cum[-1], n)
    return np.stack([np.interp(s, cum, poly[:, 0]), np.interp(s, cum, poly[:, 1])], 1)


def _rects(plan: Plan, cls: int) -> np.ndarray:
    """(R, 5) centre x, y, yaw, half sizes of the plan's boxes of class ``cls`` (sidewalks and curbs)."""
    g = [(x.pos[0], x.pos[1], x.yaw, x.size[0], x.size[1]) for x in plan.geoms if x.kind == "box" and x.cls == cls
         and x.pos[2] > SIDEWALK_Z / 4]
    return np.asarray(g, float).reshape(-1, 5)


def in_rects(rects: np.ndarray, xy: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Whether each point (M, 2) lies in any oriented rectangle (R, 5) grown by ``tol``."""
    out = np.zeros(len(xy), bool)
    c, s = np.cos(rects[:, 2]), np.sin(rects[:, 2])
    for i in range(0, len(xy), 2048):
        d = xy[i:i + 2048, None, :] - rects[None, :, :2]
        u = np.abs(d[..., 0] * c + d[..., 1] * s)
        v = np.abs(-d[..., 0] * s + d[..., 1] * c)
        out[i:i + 2048] = ((u <= rects[:, 3] + tol) & (v <= rects[:, 4] + tol)).any(1)
    return out


def crossing_rects(layout: Layout, plan: Plan) -> list[tuple[int, int, np.ndarray]]:
    """Per tagged crossing: (node, road, (5,) rect) with the rect's yaw across the road, spanning curb to curb."""
    return [(node, road, np.array([g.pos[0], g.pos[1], g.yaw, layout.roads[road].half_w, CROSSING_HALF_M]))
            for g, node, road, _ in tagged(plan, "crossing")]


class _Builder:
    """Collects links and vertices."""

    def __init__(self) -> None:
        self.links: list[dict] = []
        self.n_vertices = 0

    def vertex(self) -> int:
        self.n_vertices += 1
        return self.n_vertices - 1

    def add(self, poly: np.ndarray, kind: int, v0: int, v1: int, lane: float, wide: bool, z: float, stand: float = 0.0,
            cross: int = -1, road: int = -1) -> None:
        self.links.append(dict(pts=_resample(poly), kind=kind, v0=v0, v1=v1, lane=lane, wide=wide, z=z, stand=stand,
                               cross=cross, road=road))


def _sidewalk_z(*roads) -> float:
    """Top of the sidewalk of a road (scenes.town lifts each road's by its ``level``), or of the corner piece
    joining two roads' sidewalks (above both)."""
    lv = 0.004 * max(r.level for r in roads)
    return SIDEWALK_Z + lv + (0.002 if len(roads) > 1 else 0.0)


def _arc(road, node: int, t: float) -> float:
    """Road arc length (from node a) of the point ``t`` metres from ``node``."""
    return t if node == road.a else road.length - t


def _offset_kerb(kerb: np.ndarray, d0: float, d1: float) -> np.ndarray:
    """The kerb polyline moved to its right by ``d0`` at its start to ``d1`` at its end (in proportion to the length
    run): each segment moved along its own normal, so an inner bend crosses itself (cut off by :func:`_untangle`)
    and an outer one is bridged by a chord."""
    e = np.diff(kerb, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(e, axis=1))])
    d = d0 + (d1 - d0) * cum / cum[-1]
    right = np.stack([e[:, 1], -e[:, 0]], 1) / np.linalg.norm(e, axis=1, keepdims=True)
    return np.stack([kerb[:-1] + right * d[:-1, None], kerb[1:] + right * d[1:, None]], 1).reshape(-1, 2)


def _corner_path(L: Layout, c, ea: tuple, eb: tuple) -> tuple[np.ndarray, float, float]:
    """A corner link's path and its distances from the node at either end: its kerb moved out to the walk lines'
    distance from their kerbs (:func:`_offset_kerb`), joined to the walk lines CORNER_JOIN_M beyond where the
    strips begin. Where the walk lines already cross before that (a tight corner, wide sidewalks), the loop of
    walk line, corner and walk line is cut off (:func:`_untangle`) and the ends move out to the crossing; where
    the offset folds back without a loop (a tight kerb arc moved out by more than its radius), the spike's tip goes."""
    ra, rb = L.roads[c.road_a], L.roads[c.road_b]
    at = lambda r, e, t: _walk_line(r, e[1], _arc(r, c.node, t), _arc(r, c.node, t))[0]
    path = _offset_kerb(c.kerb, _walk_offset(ra)[0] - ra.half_w, _walk_offset(rb)[0] - rb.half_w)
    far_a, far_b = c.s_a + CORNER_REACH_M, c.s_b + CORNER_REACH_M
    chain = _untangle(np.concatenate([[at(ra, ea, far_a)], [at(ra, ea, c.s_a)], path[1:-1], [at(rb, eb, c.s_b)],
                                      [at(rb, eb, far_b)]]))
    while len(chain) > 3 and _max_turn(chain) > MAX_TURN_RAD:  # spikes left where the offset folded without a loop
        chain = _untangle(np.delete(chain, 1 + int(np.argmax(_turns(chain))), axis=0))
    ta = far_a - float(np.linalg.norm(chain[1] - chain[0])) + CORNER_JOIN_M
    tb = far_b - float(np.linalg.norm(chain[-2] - chain[-1])) + CORNER_JOIN_M
    return np.concatenate([[at(ra, ea, ta)], chain[1:-1], [at(rb, eb, tb)]]), ta, tb


def _corners(L: Layout, walk_ok, crossing_s: dict) -> tuple[dict, list, dict]:
    """Corner links round every junction corner (:attr:`Layout.corners`, paths by :func:`_corner_path`):
    {(road, side, node): arc end} for the walk lines they meet, the links (polyline, (road, side, node) of each
    end), and {(road, node): distance from the node} of each crossing's attach point, moved out by up to
    ATTACH_SHIFT_M where a corner ends close to it. A corner is kept only if ``walk_ok`` accepts its path and a
    crossing beside it can still attach."""
    ends, corners, attach = {}, [], dict(crossing_s)
    for c in L.corners:
        ra, rb = L.roads[c.road_a], L.roads[c.road_b]
        ea = (c.road_a, 1 if ra.a == c.node else -1, c.node)
        eb = (c.road_b, -1 if rb.a == c.node else 1, c.node)
        if ea in ends or eb in ends or max(c.s_a / ra.length, c.s_b / rb.length) > 0.4:
            continue
        poly, ta, tb = _corner_path(L, c, ea, eb)
        if max(ta / ra.length, tb / rb.length) > 0.45 or any(
                crossing_s.get((k, c.node), np.inf) + ATTACH_SHIFT_M < t + ATTACH_GAP_M
                for k, t in ((c.road_a, ta), (c.road_b, tb))):
            continue
        if _max_turn(_resample(poly)) > MAX_TURN_RAD or not walk_ok(poly, min(_walk_offset(ra)[1], _walk_offset(rb)[1])):
            continue
        ends[ea], ends[eb] = _arc(ra, c.node, ta), _arc(rb, c.node, tb)
        corners.append((poly, ea, eb))
        for k, t in ((c.road_a, ta), (c.road_b, tb)):
            if (k, c.node) in attach:
                attach[(k, c.node)] = max(attach[(k, c.node)], t + ATTACH_GAP_M)
    return ends, corners, attach


def _dead_end(L: Layout, k: int, node: int, side: int) -> float:
    """Distance from ``node`` where a walk line without a corner link ends: inside the junction's footprint, but
    not before road ``k``'s sidewalk strip on ``side`` begins (the corner pieces beyond it follow the kerb)."""
    return max(L.node_hw[node] - 0.7, L.walk_start(k, node, side))


def build_network(L: Layout, plan: Plan) -> Network:
    """The sidewalk network of a town (see the module docstring)."""
    walks = _rects(plan, SemanticClass.SIDEWALK)
    xings = crossing_rects(L, plan)
    xrects = np.array([x[2] for x in xings]).reshape(-1, 5)

    def walk_ok(poly: np.ndarray, lane: float) -> bool:
        pts = _resample(poly)
        d = np.gradient(pts, axis=0)
        nrm = np.stack([-d[:, 1], d[:, 0]], 1) / np.linalg.norm(d, axis=1, keepdims=True)
        lanes = np.concatenate([pts + nrm * lane, pts - nrm * lane])
        return bool(in_rects(walks, pts).all() and not L.on_road(lanes, PED_RADIUS_M + 0.02).any())

    crossing_s = {}
    for node, k, rect in xings:
        r = L.roads[k]
        s = np.linspace(0, r.length, int(r.length / 0.05) + 1)
        crossing_s[(k, node)] = _arc(r, node, float(s[np.argmin(np.linalg.norm(r.sample(s)[0] - rect[:2], axis=1))]))
    ends, corners, attach = _corners(L, walk_ok, crossing_s)
    b = _Builder()
    vert = {}  # (road, side, arc length rounded) -> vertex
    for k, r in enumerate(L.roads):
        w, lane, half = _walk_offset(r)
        sa = tuple(ends.get((k, side, r.a), _dead_end(L, k, r.a, side)) for side in (1, -1))
        sb = tuple(ends.get((k, side, r.b), r.length - _dead_end(L, k, r.b, side)) for side in (1, -1))
        cuts = sorted(_arc(r, node, t) for (kk, node), t in attach.items() if kk == k)
        stand = r.sidewalk_w - STAND_EDGE_M + r.half_w - w
        for j, side in enumerate((1, -1)):
            marks = [sa[j]] + [c for c in cuts if sa[j] + 0.2 < c < sb[j] - 0.2] + [sb[j]]
            vs = [vert[key] if key in vert else vert.setdefault(key, b.vertex()) for key in
                  ((k, side, round(m, 3)) for m in marks)]
            wide = half >= LANE_M + PAIR_M + PED_RADIUS_M
            for i in range(len(marks) - 1):
                b.add(_walk_line(r, side, marks[i], marks[i + 1]), SIDEWALK, vs[i], vs[i + 1], lane, wide, _sidewalk_z(r),
                      side * stand, road=k)
    for poly, ea, eb in corners:
        va, vb = (vert[(e[0], e[1], round(ends[e], 3))] for e in (ea, eb))
        lane = min(_walk_offset(L.roads[ea[0]])[1], _walk_offset(L.roads[eb[0]])[1])
        b.add(poly, CORNER, va, vb, lane, False, _sidewalk_z(L.roads[ea[0]], L.roads[eb[0]]))
    waits, spans = [], []
    for c, (node, k, rect) in enumerate(xings):
        r = L.roads[k]
        w = _walk_offset(r)[0]
        s = _arc(r, node, attach[(k, node)])
        key = (k, 1, round(s, 3)), (k, -1, round(s, 3))
        if key[0] not in vert or key[1] not in vert:
            waits.append(0.0)
            spans.append((0.0, 0.0))
            continue
        # from the attach points on the walk lines to the zebra's centre line at the curbs, then along it, so the
        # keep-right lanes (and a pair side by side) stay on the zebra whatever the attach points' shift
        p = r.sample(s)[0]
        t = _smooth_tangent(r, np.array([s]))[0]
        n = np.array([-t[1], t[0]])
        nz = np.array([math.cos(rect[2]), math.sin(rect[2])])
        curb = r.half_w + CURB_M
        poly = np.stack([p + n * w, rect[:2] + nz * curb, rect[:2] - nz * curb, p - n * w])
        b.add(poly, CROSSING, vert[key[0]], vert[key[1]], LANE_M, False, _sidewalk_z(r), cross=c, road=k)
        kink = float(np.linalg.norm(poly[1] - poly[0]))
        waits.append(max(0.0, kink - PED_RADIUS_M - 0.05))
        spans.append((kink + CURB_M - PED_RADIUS_M, kink + CURB_M + 2 * r.half_w + PED_RADIUS_M))
    links = b.links
    npts = np.array([len(x["pts"]) for x in links], int)
    start = np.concatenate([[0], np.cumsum(npts)[:-1]]).astype(int)
    pts = np.concatenate([x["pts"] for x in links])
    nrm = []
    for x in links:
        d = np.gradient(x["pts"], axis=0)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        nrm.append(np.stack([-d[:, 1], d[:, 0]], 1))
    length = np.array([np.linalg.norm(np.diff(x["pts"], axis=0), axis=1).sum() for x in links])
    col = lambda key, dt: np.array([x[key] for x in links], dt)
    adj = [[] for _ in range(b.n_vertices)]
    for k, x in enumerate(links):
        adj[x["v0"]].append((k, 1))
        adj[x["v1"]].append((k, -1))
    return Network(pts, np.concatenate(nrm), start, npts, length / (npts - 1), length, col("kind", int), col("v0", int),
                   col("v1", int), col("lane", float), col("wide", bool), col("stand", float), col("cross", int),
                   tuple(tuple(a) for a in adj), np.array([x[0] for x in xings], int).reshape(-1),
                   np.array([x[1] for x in xings], int).reshape(-1), xrects, np.array(waits), np.array(spans).reshape(-1, 2),
                   col("z", float), col("road", int))


@lru_cache(maxsize=None)
def sidewalk_network(town: int, area: str) -> Network:
    """The (cached) network of a town map area."""
    return build_network(town_layout(town, area), town_plan(town, area))


def _network(layout: Layout, plan: Plan) -> Network:
    """The network of (layout, plan): the cached one for a town's own plan, else built."""
    if plan is town_plan(layout.town, layout.area):
        return sidewalk_network(layout.town, layout.area)
    return build_network(layout, plan)


# --- the plan drawn at build time ----------------------------------------------------------------------------

@dataclass(frozen=True)
class PedPlan:
    """Who walks where: drawn by :func:`plan_pedestrians`, fixed for a sequence."""

    link: np.ndarray  # (P,) int start link
    s: np.ndarray  # (P,) start arc length on it
    direction: np.ndarray  # (P,) +1 / -1
    speed: np.ndarray  # (P,) preferred walking speed, m/s (0 standing)
    lane: np.ndarray  # (P,) extra lateral offset to the right of the link's lane (side by side pairs)
    leader: np.ndarray  # (P,) int, the group member this one follows, -1 for none
    file_gap: np.ndarray  # (P,) centre spacing behind the leader (0: side by side)
    standing: np.ndarray  # (P,) bool
    stand_xy: np.ndarray  # (P, 2)
    stand_yaw: np.ndarray  # (P,)
    scale: np.ndarray  # (P,) body size relative to HEIGHT_M
    stride: np.ndarray  # (P,) metres per walking cycle
    phase: np.ndarray  # (P,) initial cycle phase, rad
    seed: int  # the stream of choices made while walking

    def __len__(self) -> int:
        return len(self.link)


def _pos(net: Network, link: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points and left normals at arc lengths ``s`` of links ``link`` (vectorised)."""
    u = np.clip(s, 0.0, net.length[link]) / net.step[link]
    i = np.minimum(u.astype(int), net.npts[link] - 2)
    f = (u - i)[:, None]
    j = net.start[link] + i
    return net.pts[j] * (1 - f) + net.pts[j + 1] * f, net.nrm[j] * (1 - f) + net.nrm[j + 1] * f


def _complex(xy: np.ndarray) -> np.ndarray:
    """(M,) x + iy of points (M, 2): one complex difference gives every pair's offset."""
    return np.ascontiguousarray(xy).view(np.complex128)[:, 0]


def _place(net: Network, link: int, s: float, d: int, lat: float) -> np.ndarray:
    p, n = _pos(net, np.array([link]), np.array([s]))
    return p[0] - d * (net.lane[link] + lat) * n[0]


def _free(xy: np.ndarray, taken: list, gap: float) -> bool:
    return all(np.hypot(*(xy - q)) >= 2 * PED_RADIUS_M + gap for q in taken)


def _clear_of(xy: np.ndarray, obstacles: np.ndarray, r: float) -> bool:
    return not len(obstacles) or bool((np.linalg.norm(obstacles[:, :2] - xy, axis=1) > obstacles[:, 2] + r).all())


def _obstacles(plan: Plan) -> np.ndarray:
    """(K, 3) x, y, radius of what stands on the ground: poles, trees, planters, signs (standing spots avoid them)."""
    keep = {SemanticClass.POLE, SemanticClass.VEGETATION, SemanticClass.STATIC, SemanticClass.TRAFFICSIGN,
            SemanticClass.FENCE, SemanticClass.TRAFFICLIGHT}
    out = [(g.pos[0], g.pos[1], max(g.size[0], g.size[1]) if g.kind == "box" else g.size[0])
           for g in plan.geoms if g.cls in keep and g.pos[2] - (g.size[2] if g.kind == "box" else g.size[1]) < 2.0]
    return np.asarray(out, float).reshape(-1, 3)


def plan_pedestrians(layout: Layout, plan: Plan, n: int, rng: np.random.Generator) -> PedPlan:
    """``n`` pedestrians: about STAND_FRACTION standing by the building side, the rest walking alone or in
    groups of 2-3, all on sidewalk links, footprints apart."""
    net = _network(layout, plan)
    side = np.flatnonzero((net.kind == SIDEWALK) & (net.length > 4.0))
    weight = net.length[side] / net.length[side].sum()
    obstacles = _obstacles(plan)
    rows, taken = [], []
    n_stand = int(round(STAND_FRACTION * n))
    for _ in range(200 * n):
        if len(rows) >= n_stand:
            break
        k = int(side[rng.choice(len(side), p=weight)])
        s = float(rng.uniform(1.0, net.length[k] - 1.0))
        p, nl = _pos(net, np.array([k]), np.array([s]))
        xy = p[0] + net.stand[k] * nl[0]
        if _free(xy, taken, 0.4) and _clear_of(xy, obstacles, PED_RADIUS_M + 0.15):
            out = np.sign(net.stand[k]) * nl[0]  # towards the building side
            face = math.atan2(-out[1], -out[0])  # facing the road
            rows.append(dict(link=k, s=s, d=1, speed=0.0, lane=0.0, leader=-1, gap=0.0, standing=True, xy=xy,
                             yaw=face + float(rng.uniform(-0.6, 0.6))))
            taken.append(xy)
    for _ in range(200 * n):
        if len(rows) >= n:
            break
        size = min(int(rng.choice([1, 2, 3], p=[0.6, 0.3, 0.1])), n - len(rows))
        k = int(side[rng.choice(len(side), p=weight)])
        d = 1 if rng.random() < 0.5 else -1
        speed = float(rng.uniform(1.0, 1.6)) if size == 1 else float(rng.uniform(0.9, 1.3))
        pair = size == 2 and net.wide[k]
        spots = [(0.0, 0.0), (0.0, PAIR_M)] if pair else [(j * FILE_M, 0.0) for j in range(size)]
        s0 = float(rng.uniform(1.0, net.length[k] - 1.0))
        if not all(1.0 <= s0 - d * back <= net.length[k] - 1.0 for back, _ in spots):
            continue
        xys = [_place(net, k, s0 - d * back, d, lat) for back, lat in spots]
        if not all(_free(q, taken, FOLLOW_GAP_M) for q in xys):
            continue
        first = len(rows)
        for j, ((back, lat), q) in enumerate(zip(spots, xys)):
            rows.append(dict(link=k, s=s0 - d * back, d=d, speed=speed * (1.0 + 0.04 * j), lane=lat,
                             leader=first + j - 1 if j and not pair else (first if j else -1),
                             gap=FILE_M if j and not pair else 0.0, standing=False, xy=q, yaw=0.0))
            taken.append(q)
    P = len(rows)
    col = lambda key, dt: np.array([r[key] for r in rows], dt)
    return PedPlan(col("link", int), col("s", float), col("d", int), col("speed", float), col("lane", float),
                   col("leader", int), col("gap", float), col("standing", bool), col("xy", float).reshape(P, 2),
                   col("yaw", float), rng.uniform(0.9, 1.08, P), rng.uniform(1.25, 1.5, P), rng.uniform(0, 2 * np.pi, P),
                   int(rng.integers(1 << 31)))


# --- bodies ------------------------------------------------------------------------------------------------------

def _limb_pivots(scale: np.ndarray) -> np.ndarray:
    """(P, 4, 3) hip and shoulder pivots in the root frame (x forward, y left), order LIMBS."""
    one = np.array([[0, HIP_Y, HIP_Z], [0, -HIP_Y, HIP_Z], [0, SHOULDER_Y, SHOULDER_Z], [0, -SHOULDER_Y, SHOULDER_Z]])
    return scale[:, None, None] * one[None]


def add_pedestrian_bodies(spec, pedplan: PedPlan, add_geom, rng: np.random.Generator) -> None:
    """A mocap root (torso, head) and four mocap limbs per pedestrian, all of class PEDESTRIAN, parked below ground.

    ``add_geom(body, g, pos)`` adds geom ``g`` (a :class:`scenes.town.G`) to ``body`` at body-frame ``pos``
    (the builder's own adder with its materials). ``rng`` draws the clothes and skin.
    """
    cls = SemanticClass.PEDESTRIAN
    for i, sc in enumerate(pedplan.scale):
        sc = float(sc)
        shirt = (*rng.uniform(0.15, 1.0, 3), 1.0)
        trousers = (*rng.uniform(0.1, 0.6, 3), 1.0)
        skin = (*np.array([0.95, 0.75, 0.6]) * rng.uniform(0.45, 1.0), 1.0)
        root = spec.worldbody.add_body(name=f"ped_{i}", mocap=True, pos=[0, 0, -50])
        add_geom(root, G("capsule", (0.16 * sc, 0.2 * sc, 0), (0, 0, 0), 0.0, "person", shirt, cls), [0, 0, 1.16 * sc])
        add_geom(root, G("sphere", (0.11 * sc, 0, 0), (0, 0, 0), 0.0, "person", skin, cls), [0, 0, 1.61 * sc])
        for part in LIMBS:
            body = spec.worldbody.add_body(name=f"ped_{i}_{part}", mocap=True, pos=[0, 0, -50])
            leg = part.endswith("leg")
            r, half = (LEG_R, LEG_HALF) if leg else (ARM_R, ARM_HALF)
            add_geom(body, G("capsule", (r * sc, half * sc, 0), (0, 0, 0), 0.0, "person", trousers if leg else shirt, cls),
                     [0, 0, -(half + r) * sc])


# --- the simulation ------------------------------------------------------------------------------------------------

WALK, WAIT, STAND = 0, 1, 2


class Pedestrians:
    """The pedestrians of one sequence, advanced at the control rate (see the module docstring).

    After ``reset(t)`` the state describes time t; after ``advance(t, dt, cars)`` time t + dt, and
    :meth:`set_mocap` interpolates the poses linearly over that last period. ``crossing_starts``
    records (t, pedestrian, node, road) each time one steps off the curb.
    """

    def __init__(self, pedplan: PedPlan, layout: Layout, plan: Plan, signals) -> None:
        self.p, self.layout, self.signals = pedplan, layout, signals
        self.net = _network(layout, plan)
        self.n = len(pedplan)
        self._pivots = _limb_pivots(pedplan.scale)
        self._followers = np.flatnonzero(pedplan.leader >= 0)
        ids = np.arange(self.n)
        group = (pedplan.leader[:, None] == ids[None]) | (pedplan.leader[None] == ids[:, None])
        self._keep = 2 * PED_RADIUS_M + np.where(group, GROUP_GAP_M, FOLLOW_GAP_M)  # (i, j) centre distance i keeps behind j
        self._pn = np.hstack([self.net.pts, self.net.nrm])  # points and normals, gathered together
        self._walking = ~pedplan.standing  # standing is for good
        self._stand = np.flatnonzero(pedplan.standing)
        self._mocap_model = None
        self.reset()

    # --- state ------------------------------------------------------------------------------------------------
    def reset(self, t: float = 0.0) -> None:
        p = self.p
        self.rng = np.random.default_rng(p.seed)
        self.link, self.s, self.d = p.link.copy(), p.s.copy(), p.direction.copy()
        self.mode = np.where(p.standing, STAND, WALK)
        self.v = np.zeros(self.n)
        self.amp = np.zeros(self.n)
        self.phase = p.phase.copy()
        self.committed = np.zeros(self.n, bool)
        self.blocked = np.zeros(self.n)
        self.waited = np.zeros(self.n)
        self.next_check = np.zeros(self.n)
        self.blend = np.zeros((self.n, 2))
        self.memory: list[dict[int, tuple[int, int]]] = [{} for _ in range(self.n)]
        self.crossing_starts: list[tuple[float, int, int, int]] = []
        self._relink()
        xy, yaw = self._pose()
        self.t0, self.dt = float(t), 0.0
        self.xy0 = self.xy1 = xy
        self.yaw0 = self.yaw1 = yaw
        self.phase0 = self.phase1 = self.phase.copy()
        self.amp0 = self.amp1 = self.amp.copy()
        self.z0 = self.z1 = self._ground()
        self.vel = np.zeros((self.n, 2))

    def _relink(self) -> None:
        """Gather the per-link constants of each walker's link (they change only when a link does)."""
        net, k = self.net, self.link
        self._len, self._step, self._start = net.length[k], net.step[k], net.start[k]
        self._last = net.npts[k] - 2
        self._lane = net.lane[k] + self.p.lane
        self._kind = net.kind[k]
        self._z = net.z[k]

    def _on_carriageway(self, inset: float) -> np.ndarray:
        """Walkers on a crossing link whose arc length lies in its carriageway span shrunk by ``inset`` at both ends
        (the span is where the footprint touches the carriageway)."""
        on = (self._kind == CROSSING) & self._walking
        if on.any():
            span = self.net.cross_span[np.maximum(self.net.cross[self.link], 0)]
            on &= (self.s > span[:, 0] + inset) & (self.s < span[:, 1] - inset)
        return on

    def _ground(self) -> np.ndarray:
        """Height of the surface under each walker's feet: the road's top where its centre is over a crossing's
        carriageway, else its link's sidewalk top."""
        return np.where(self._on_carriageway(PED_RADIUS_M), ROAD_Z, self._z)

    def _blend_horizon(self) -> np.ndarray:
        """Walking distance over which each walker's blend decays by 1/e; on the sidewalk end of a crossing link the
        distance left to the carriageway, so that a blend decaying over it (linearly) is gone before the road
        and the keep-right lanes alone keep the walker on the zebra."""
        h = np.ones(self.n)
        on = np.flatnonzero(self._kind == CROSSING)
        if len(on):
            net, k = self.net, self.link[on]
            c, fwd = net.cross[k], self.d[on] > 0
            u = np.where(fwd, self.s[on], net.length[k] - self.s[on])
            left = np.where(fwd, net.cross_span[c, 0], net.length[k] - net.cross_span[c, 1]) - u
            h[on] = np.where((left > 0) & (left < 1.0), left, 1.0)
        return h

    def _pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and yaws of the current state (standing ones at their spots): :func:`_pos` on the cached links."""
        u = np.clip(self.s, 0.0, self._len) / self._step
        i = np.minimum(u.astype(int), self._last)
        f = (u - i)[:, None]
        j = self._start + i
        pn = self._pn[j] * (1 - f) + self._pn[j + 1] * f
        nl = pn[:, 2:]
        xy = pn[:, :2] - (self.d * self._lane)[:, None] * nl + self.blend
        yaw = np.arctan2(-nl[:, 0] * self.d, nl[:, 1] * self.d)
        st = self._stand
        xy[st], yaw[st] = self.p.stand_xy[st], self.p.stand_yaw[st]
        return xy, yaw

    def view(self) -> PedsView:
        """Every pedestrian at the end of the last period; ``on_road``: its footprint touches a crossing's carriageway."""
        return PedsView(self.xy1.copy(), self.vel.copy(), self._on_carriageway(0.0))

    def _at(self, t: float) -> tuple[float, np.ndarray, np.ndarray]:
        """(fraction of the last period at ``t``, clamped to it; xy; yaw) by linear interpolation over the period."""
        f = min(1.0, max(0.0, (t - self.t0) / self.dt)) if self.dt > 0 else 1.0
        dyaw = (self.yaw1 - self.yaw0 + np.pi) % (2 * np.pi) - np.pi
        return f, self.xy0 + f * (self.xy1 - self.xy0), self.yaw0 + f * dyaw

    def poses(self, t: float) -> np.ndarray:
        """(P, 4) x, y, z, yaw of each root at time ``t`` (within the last period, as :meth:`set_mocap` places the
        bodies); z is the walking surface under the feet (sidewalk top, or the road's on a crossing)."""
        f, xy, yaw = self._at(t)
        return np.column_stack([xy, self.z0 + f * (self.z1 - self.z0), yaw])

    def table(self) -> np.ndarray:
        """(P, 3) float32 box sizes: footprint diameter (length, width) and height."""
        d = 2 * PED_RADIUS_M
        return np.column_stack([np.full(self.n, d), np.full(self.n, d), HEIGHT_M * self.p.scale]).astype(np.float32)

    # --- one control period ------------------------------------------------------------------------------------
    def advance(self, t: float, dt: float, cars: CarsView) -> None:
        net, p = self.net, self.p
        saved = (self.link.copy(), self.s.copy(), self.d.copy(), self.mode.copy(), self.committed.copy(), self.blend.copy())
        xy_old = self.xy1
        walking = self._walking
        v_cmd = np.where(walking, self._speed_limit(xy_old), 0.0)
        self.v = np.minimum(v_cmd, self.v + ACCEL * dt)
        starts = self._hold_at_curb(t, cars)
        ds = self.v * dt
        self.blend *= np.maximum(0.0, 1.0 - ds / self._blend_horizon())[:, None]
        self.s = self.s + self.d * ds
        self._link_ends()
        xy, yaw = self._pose()
        moved = self._undo_collisions(xy, xy_old, cars, saved)
        self.crossing_starts += [(float(t), i, node, road) for i, node, road in starts if moved[i]]
        if (~moved).any():
            xy[~moved] = xy_old[~moved]
            yaw[~moved] = self.yaw1[~moved]
            self.v[~moved] = 0.0
        stuck = walking & (self.mode != WAIT) & (v_cmd > 0.05) & (self.v < 0.05)
        self.blocked = np.where(stuck, self.blocked + dt, 0.0)
        self._turn_back_blocked(xy)
        target = LEG_AMP_RAD * np.minimum(1.0, self.v / WALK_REF)
        self.amp = self.amp + (target - self.amp) * min(1.0, dt / AMP_TAU_S)
        self.phase = self.phase + 2 * np.pi * self.v / p.stride * dt
        self.t0, self.dt = float(t), float(dt)
        self.xy0, self.xy1 = self.xy1, xy
        self.yaw0, self.yaw1 = self.yaw1, yaw
        self.phase0, self.phase1 = self.phase1, self.phase.copy()
        self.amp0, self.amp1 = self.amp1, self.amp.copy()
        self.z0, self.z1 = self.z1, self._ground()
        self.vel = (self.xy1 - self.xy0) / dt

    def _speed_limit(self, xy: np.ndarray) -> np.ndarray:
        """Preferred speed, limited by the one ahead (a stranger: FOLLOW_GAP_M; one's leader: its formation)."""
        p = self.p
        z = _complex(xy)
        rel = (z[None, :] - z[:, None]) * (np.cos(self.yaw1) - 1j * np.sin(self.yaw1))[:, None]  # (i, j): j seen from i
        ahead = rel.real
        cone = (ahead > 0.05) & (np.abs(rel.imag) < 2 * PED_RADIUS_M + 0.1)
        room = np.maximum(0.0, np.where(cone, ahead - self._keep, np.inf).min(1)) / HEADWAY_S
        v = np.minimum(p.speed, room)
        lead, j = self._followers, p.leader[self._followers]
        if len(lead):  # keep formation: catch up or fall back towards the leader's spot
            same = (self.link[lead] == self.link[j]) & (self.d[lead] == self.d[j])
            err = (self.s[j] - self.s[lead]) * self.d[lead] - p.file_gap[lead]
            want = np.where(same, np.clip(p.speed[j] + 0.8 * err, 0.0, 1.25 * p.speed[j]), p.speed[j])
            v[lead] = np.minimum(room[lead], want)
        return v

    def _hold_at_curb(self, t: float, cars: CarsView) -> list[tuple[int, int, int]]:
        """Walkers on the near half of a crossing link, not yet committed, stop at the curb until the crossing rule
        lets them go; returns (pedestrian, node, road) of those who go now."""
        net = self.net
        on = (self._kind == CROSSING) & ~self.committed & self._walking
        starts = []
        if not on.any():
            return starts
        for i in np.flatnonzero(on):
            k, c = self.link[i], net.cross[self.link[i]]
            u = self.s[i] if self.d[i] > 0 else net.length[k] - self.s[i]
            if u + self.v[i] * 0.01 < net.cross_wait[c] or u > 0.5 * net.length[k]:
                continue
            if self.mode[i] == WAIT and t < self.next_check[i]:
                self.v[i] = 0.0
                continue
            self.next_check[i] = t + RECHECK_S
            if self._may_cross(i, k, c, t, cars):
                self.committed[i] = True
                self.mode[i] = WALK
                starts.append((int(i), int(net.cross_node[c]), int(net.cross_road[c])))
            else:
                self.mode[i] = WAIT
                self.v[i] = 0.0
                self.waited[i] += RECHECK_S
                self.s[i] = net.cross_wait[c] if self.d[i] > 0 else net.length[k] - net.cross_wait[c]
        return starts

    def _may_cross(self, i: int, k: int, c: int, t: float, cars: CarsView) -> bool:
        """Walk time covers the crossing plus CROSS_MARGIN_S, and every car is either out of reach in that time
        or able to stop before the crossing at CAR_DECEL."""
        net = self.net
        need = (net.length[k] - 2 * net.cross_wait[c]) / max(self.p.speed[i], 0.5) + CROSS_MARGIN_S
        if self.signals.walk_time_left(int(net.cross_node[c]), int(net.cross_road[c]), t) < need:
            return False
        if not len(cars.xy):
            return True
        cx, cy, yaw, ha, hl = net.cross_rect[c]
        ca, sa = math.cos(yaw), math.sin(yaw)
        d = cars.xy - (cx, cy)
        u, w = d[:, 0] * ca + d[:, 1] * sa, -d[:, 0] * sa + d[:, 1] * ca
        out = np.hypot(np.maximum(np.abs(u) - ha, 0.0), np.maximum(np.abs(w) - hl, 0.0))
        front = out - cars.half_len  # gap from the car's front (at worst) to the crossing
        toward = -(d[:, 0] * np.cos(cars.heading) + d[:, 1] * np.sin(cars.heading)) / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-6)
        v_ap = cars.speed * toward
        reach = (v_ap > 0.1) & (v_ap * need >= front)
        stop = cars.speed ** 2 / (2 * CAR_DECEL) < front - 1.0
        return not ((front < CAR_CLEAR_M) | (reach & ~stop)).any()

    def _link_ends(self) -> None:
        """Walkers past either end of their link move on to the link they choose there."""
        net = self.net
        over = np.flatnonzero(self._walking & ((self.s < 0) | (self.s > self._len)))
        if not len(over):
            return
        for i in over:
            k, d = int(self.link[i]), int(self.d[i])
            rest = (self.s[i] - net.length[k]) if d > 0 else -self.s[i]
            v = int(net.v1[k] if d > 0 else net.v0[k])
            before = self._pose_of(i)
            nk, nd = self._choose(i, v, k, d)
            if nk == k and nd == -d:
                self.s[i] = net.length[k] if d > 0 else 0.0
            else:
                self.s[i] = rest if nd > 0 else net.length[nk] - rest
            self.link[i], self.d[i] = nk, nd
            self.committed[i] = False
            self.waited[i] = 0.0
            self.mode[i] = WALK
            self.blend[i] = 0.0
            self.blend[i] = before - self._pose_of(i)
            if self.p.leader[i] < 0:
                self.memory[i][v] = (nk, nd)
        self._relink()

    def _pose_of(self, i: int) -> np.ndarray:
        net, k = self.net, np.array([self.link[i]])
        c, nl = _pos(net, k, np.array([self.s[i]]))
        return c[0] - self.d[i] * (net.lane[k[0]] + self.p.lane[i]) * nl[0] + self.blend[i]

    def _choose(self, i: int, v: int, k: int, d: int) -> tuple[int, int]:
        """The next (link, direction) at vertex ``v``: the leader's choice if it was here, else a draw
        (continue or turn a corner 1, cross 0.6, turn back 0.08)."""
        lead = self.p.leader[i]
        while lead >= 0 and self.p.leader[lead] >= 0:
            lead = self.p.leader[lead]
        if lead >= 0 and v in self.memory[lead]:
            return self.memory[lead][v]
        options = [(kk, dd) for kk, dd in self.net.adj[v] if kk != k]
        weights = [0.6 if self.net.kind[kk] == CROSSING else 1.0 for kk, _ in options]
        options.append((k, -d))
        weights.append(0.08 if len(options) > 1 else 1.0)
        cum = np.cumsum(weights)
        return options[int(np.searchsorted(cum, self.rng.random() * cum[-1], side="right"))]

    def _undo_collisions(self, xy: np.ndarray, xy_old: np.ndarray, cars: CarsView, saved: tuple) -> np.ndarray:
        """Undo the moves that would bring footprints within CLEAR_M of each other or a walker on a crossing into
        a car; returns which pedestrians kept their move (the old state is overlap-free, so this terminates)."""
        moved = np.ones(self.n, bool)
        cur = xy.copy()
        road = np.flatnonzero(self._kind == CROSSING)
        if len(road) and len(cars.xy):
            d = cars.xy[:, None] - cur[None, road]
            cc, pp = np.nonzero((d ** 2).sum(-1) < (cars.half_len[:, None] + 1.0) ** 2)
            if len(cc):
                hit = box_disc_overlaps(cars.xy[cc], cars.heading[cc], cars.half[cc], cur[road[pp]], PED_RADIUS_M + CAR_GAP_M)
                moved[road[pp[hit]]] = False
                cur[~moved] = xy_old[~moved]
        thr = (2 * PED_RADIUS_M + CLEAR_M) ** 2
        for _ in range(self.n + 1):
            rel = _complex(cur)
            rel = rel[None, :] - rel[:, None]
            d2 = rel.real ** 2 + rel.imag ** 2
            np.fill_diagonal(d2, np.inf)
            undo = (d2 < thr).any(1) & moved
            if not undo.any():
                break
            moved &= ~undo
            cur[undo] = xy_old[undo]
        if not moved.all():
            back = ~moved
            for arr, old in zip((self.link, self.s, self.d, self.mode, self.committed, self.blend), saved):
                arr[back] = old[back]
            self._relink()
        return moved

    def _turn_back_blocked(self, xy: np.ndarray) -> None:
        """Walkers blocked for BLOCKED_TURN_S (or waiting at a curb for GIVE_UP_WAIT_S) turn round. One blocked on
        a crossing (by a car stopped across it) walks back to the curb it came from, still committed, so it
        does not stop in the road; if that way is blocked too it turns again."""
        turn = ((self.blocked > BLOCKED_TURN_S) | (self.waited > GIVE_UP_WAIT_S)) & self._walking
        if not turn.any():
            return
        for i in np.flatnonzero(turn):
            before = xy[i]
            self.d[i] = -self.d[i]
            self.mode[i] = WALK
            self.blocked[i] = self.waited[i] = 0.0
            self.blend[i] = 0.0
            self.blend[i] = before - self._pose_of(i)

    # --- bodies ---------------------------------------------------------------------------------------------------
    def set_mocap(self, model, data, t: float) -> None:
        """Write every root and limb pose for time ``t`` (within the last period) into ``data.mocap_*``."""
        if self._mocap_model is not model:
            body = lambda name: model.body(name).id
            ids = [[model.body_mocapid[body(f"ped_{i}")]] + [model.body_mocapid[body(f"ped_{i}_{q}")] for q in LIMBS]
                   for i in range(self.n)]
            self._mocap = np.asarray(ids, int).reshape(self.n, 5)
            self._mocap_model = model
        f, xy, yaw = self._at(t)
        ph = self.phase0 + f * (self.phase1 - self.phase0)
        amp = self.amp0 + f * (self.amp1 - self.amp0)
        pos, quat = limb_poses(xy, self.z0 + f * (self.z1 - self.z0), yaw, ph, amp, self._pivots, t)
        data.mocap_pos[self._mocap] = pos
        data.mocap_quat[self._mocap] = quat


def limb_angles(phase: np.ndarray, amp: np.ndarray, t: float) -> np.ndarray:
    """(P, 4) pitch of each limb (order LIMBS): legs in antiphase, arms against their leg; an idle arm sway."""
    sw = amp * np.sin(phase)
    idle = IDLE_ARM_RAD * np.sin(2 * np.pi * IDLE_HZ * t + phase) * (amp < 0.05)
    return np.column_stack([sw, -sw, -ARM_RATIO * sw + idle, ARM_RATIO * sw - idle])


def limb_poses(xy: np.ndarray, ground: np.ndarray, yaw: np.ndarray, phase: np.ndarray, amp: np.ndarray, pivots: np.ndarray,
               t: float) -> tuple[np.ndarray, np.ndarray]:
    """(P, 5, 3) positions and (P, 5, 4) quaternions of root and limbs: the root on the ``ground`` (plus a slight
    bob while walking), yaw about z, then each limb's pitch about y."""
    n = len(xy)
    c, s = np.cos(yaw), np.sin(yaw)
    pos = np.empty((n, 5, 3))
    pos[:, 0, :2], pos[:, 0, 2] = xy, ground + 0.015 * np.abs(np.sin(phase)) * (amp > 0.05)
    pos[:, 1:, 0] = xy[:, :1] + c[:, None] * pivots[..., 0] - s[:, None] * pivots[..., 1]
    pos[:, 1:, 1] = xy[:, 1:] + s[:, None] * pivots[..., 0] + c[:, None] * pivots[..., 1]
    pos[:, 1:, 2] = pivots[..., 2] + pos[:, :1, 2]
    half = np.empty((n, 5))
    half[:, 0], half[:, 1:] = 0.0, 0.5 * limb_angles(phase, amp, t)
    cz, sz = np.cos(yaw / 2)[:, None], np.sin(yaw / 2)[:, None]
    cp, sp = np.cos(half), np.sin(half)
    quat = np.stack([cz * cp, -sz * sp, cz * sp, sz * cp], -1)
    return pos, quat
