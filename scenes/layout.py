"""Road networks of the towns: nodes (intersections) and roads (centre-line polylines between them).

A town's layout is fixed by a constant per-town map seed, as CARLA's maps are fixed: the sequence
seed never changes it. Town 5 is one map with two areas ("val" west, "test" east) about 2 km apart.
Coordinates are metres, x east, y north, right-hand traffic.
"""

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np

__all__ = ["Road", "Corner", "Layout", "town_layout", "MAP_SEEDS", "AREAS", "PARK_W", "SIDEWALK_INTO_JUNCTION_M"]

MAP_SEEDS = {1: 1_000_001, 2: 2_000_003, 3: 3_000_007, 5: 5_000_011}
AREAS = {1: ("main",), 2: ("main",), 3: ("main",), 5: ("val", "test")}
PARK_W = 2.4  # parking lane width, metres
SIDEWALK_INTO_JUNCTION_M = 1.0  # a road's sidewalk strips run this far past node_hw towards the node
ARC_SAG_M = 0.05  # a kerb arc is a polyline whose pieces stray at most this far from the circle


@dataclass
class Road:
    """One road between two nodes; ``pts`` is the centre line from node ``a`` to node ``b``."""

    a: int
    b: int
    pts: np.ndarray
    lanes: int  # lanes per direction
    lane_w: float
    park: bool  # a parking lane on each side, between the driving lanes and the curb
    sidewalk_w: float
    zone: str  # downtown | suburb | industrial
    level: int = 0  # 0..4, a small height offset of sidewalks so corner overlaps never z-fight
    cum: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        seg = np.linalg.norm(np.diff(self.pts, axis=0), axis=1)
        self.cum = np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def drive_hw(self) -> float:
        return self.lanes * self.lane_w

    @property
    def half_w(self) -> float:
        return self.drive_hw + (PARK_W if self.park else 0.0)

    @property
    def length(self) -> float:
        return float(self.cum[-1])

    def sample(self, s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Points (…, 2) and unit tangents (…, 2) at arc lengths ``s`` from node a."""
        s = np.clip(np.asarray(s, float), 0, self.length)
        i = np.clip(np.searchsorted(self.cum, s, side="right") - 1, 0, len(self.pts) - 2)
        d = self.pts[i + 1] - self.pts[i]
        seglen = np.maximum(self.cum[i + 1] - self.cum[i], 1e-9)
        t = ((s - self.cum[i]) / seglen)[..., None]
        return self.pts[i] + t * d, d / seglen[..., None]


@dataclass(frozen=True)
class Corner:
    """The kerb around a junction corner: between road ``road_a`` and the next road counter-clockwise around
    ``node``, ``road_b``. ``kerb`` runs from road_a's kerb ``s_a`` from the node, where road_a's sidewalk strip
    ends, round the corner (an arc clear of the cars turning right there, else the kerb lines' meeting point) to
    road_b's kerb ``s_b`` from the node; the carriageway lies on its left, the corner's sidewalk on its right."""

    node: int
    road_a: int
    road_b: int
    kerb: np.ndarray  # (K, 2)
    s_a: float
    s_b: float


def _left(u: np.ndarray) -> np.ndarray:
    return np.array([-u[1], u[0]])


def _distinct(pts: np.ndarray) -> np.ndarray:
    """A polyline without its repeated points."""
    return pts[np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-3]]


def _kerb_radius(ua: np.ndarray, la: float, ha: float, ub: np.ndarray, lb: float, hb: float, turn_from: float) -> float:
    """The radius of a convex corner's kerb arc: a car turning right from road a into road b drives its inner lanes
    (``la``, ``lb`` from the centre lines, half widths ``ha``, ``hb``) from ``turn_from`` before the node to as far
    after it, close to a circle tangent to both lanes (scenes.traffic's connectors); the kerb follows that circle,
    as far outside it as the kerbs run outside the lanes, so a turning car has the room it has on the road."""
    gap = np.arctan2(ua[0] * ub[1] - ua[1] * ub[0], ua @ ub) % (2 * np.pi)
    na, nb = _left(ua), _left(ub)
    pa, pb = np.linalg.solve(np.stack([ua, -ub], 1), -lb * nb - la * na)  # where the lanes' lines meet
    return float((turn_from - max(pa, pb)) * np.tan(gap / 2) - min(ha - la, hb - lb))


def _corner_kerb(node: np.ndarray, ua: np.ndarray, ha: float, ub: np.ndarray, hb: float, node_hw: float,
                 walk_w: float, radius: float) -> tuple[np.ndarray, float, float]:
    """The kerb of a corner between roads leaving ``node`` along ``ua`` and (next counter-clockwise) ``ub``, of half
    widths ``ha``, ``hb``, with a sidewalk ``walk_w`` wide round it and, if convex, an arc of ``radius`` (ending by
    ``node_hw``, where the roads' straight parts begin); and where it meets each road's kerb (its distance from the
    node along ua, ub): the strips' ends, SIDEWALK_INTO_JUNCTION_M inside node_hw where the arc leaves room. At an
    acute corner the strips begin further out, where the sidewalk round the corner has room beside both
    carriageways."""
    reach = node_hw - SIDEWALK_INTO_JUNCTION_M
    na, nb = _left(ua), _left(ub)
    kerb_a = lambda s: node + s * ua + ha * na
    kerb_b = lambda s: node + s * ub - hb * nb
    gap = np.arctan2(ua[0] * ub[1] - ua[1] * ub[0], ua @ ub) % (2 * np.pi)
    straight = lambda: (_distinct(np.stack([kerb_a(reach), kerb_a(0.0), kerb_b(0.0), kerb_b(reach)])), reach, reach)
    if abs(np.sin(gap)) < 1e-3:  # straight on: the kerbs continue each other, with a step where the widths differ
        return straight()
    ca, cb = np.linalg.solve(np.stack([ua, -ub], 1), -hb * nb - ha * na)  # where the kerb lines meet
    if abs(gap - np.pi) < np.pi / 6 and max(abs(ca), abs(cb)) > reach:  # nearly straight on, widths differ
        return straight()
    tan_h = np.tan(gap / 2)
    t = min(radius / tan_h, node_hw - ca, node_hw - cb) if gap < np.pi else 0.0  # the arc's tangent length
    t = max(t, 0.0, walk_w / np.tan(gap) if gap < np.pi / 2 else 0.0)
    s_a, s_b = max(reach, ca + t), max(reach, cb + t)
    radius = t * tan_h
    if radius < 0.1:  # a sharp corner
        return _distinct(np.stack([kerb_a(s_a), kerb_a(ca), kerb_b(s_b)])), s_a, s_b
    ta, tb = kerb_a(ca + t), kerb_b(cb + t)
    centre = kerb_a(ca) + (ua + ub) / np.linalg.norm(ua + ub) * radius / np.sin(gap / 2)
    a0, a1 = (float(np.arctan2(*(p - centre)[::-1])) for p in (ta, tb))
    sweep = (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
    step = 2 * np.arccos(max(1 - ARC_SAG_M / radius, -1.0))
    phi = a0 + sweep * np.linspace(0, 1, max(2, int(np.ceil(abs(sweep) / step)) + 1))
    arc = centre + radius * np.stack([np.cos(phi), np.sin(phi)], 1)
    return _distinct(np.concatenate([[kerb_a(s_a)], arc, [kerb_b(s_b)]])), s_a, s_b


def _signed_distance(xy: np.ndarray, polys: np.ndarray) -> np.ndarray:
    """Signed distance of points (K, 2) to the polygons (K, V, 2) paired with them (negative inside). A polygon
    shorter than V repeats its last vertex: those edges have no length and cross nothing."""
    a, b = polys, np.roll(polys, -1, axis=1)
    p = xy[:, None, :]
    d = b - a
    t = np.clip(((p - a) * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0.0, 1.0)
    dist = np.linalg.norm(p - (a + t[..., None] * d), axis=-1).min(1)
    up = (a[..., 1] > p[..., 1]) != (b[..., 1] > p[..., 1])
    x_cut = a[..., 0] + (p[..., 1] - a[..., 1]) * d[..., 0] / np.where(d[..., 1] == 0, 1.0, d[..., 1])
    inside = (up & (p[..., 0] < x_cut)).sum(1) % 2 == 1
    return np.where(inside, -dist, dist)


@dataclass
class Layout:
    town: int
    area: str
    nodes: np.ndarray  # (N, 2)
    roads: list[Road]
    node_roads: list[list[int]]
    node_hw: np.ndarray  # (N,) distance from a node where its roads' straight parts begin
    ground: str  # texture of the ground plane: grass or dirt
    water: tuple | None  # (xmin, ymin, xmax, ymax) of a river strip, or None

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        lo, hi = self.nodes.min(0), self.nodes.max(0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def road_distance(self, xy: np.ndarray, open_ends: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """For points (M, 2): distance to the nearest road centre line and that road's half width. With
        ``open_ends`` a road counts only for points beside it, not beyond its ends (the junctions take over there)."""
        segs_a, segs_b, hw, first, last = self._segments
        p = np.asarray(xy, float).reshape(-1, 1, 2)
        d = segs_b - segs_a
        u = ((p - segs_a) * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-9)
        t = np.clip(u, 0, 1)
        dist = np.linalg.norm(p - (segs_a + t[..., None] * d), axis=-1)
        if open_ends:
            dist[((u < 0) & first) | ((u > 1) & last)] = np.inf
        k = dist.argmin(1)
        return dist[np.arange(len(k)), k], hw[k]

    def on_road(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points (M, 2) lie on a carriageway, widened by ``margin``: within half_w of a road's centre line,
        or inside a junction's carriageway (:meth:`junction`), not on the sidewalk corners around it."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        dist, hw = self.road_distance(xy, open_ends=True)
        ok = dist <= hw + margin
        polys, reach = self._junction_polygons
        near = (np.linalg.norm(xy[:, None] - self.nodes[None], axis=-1) <= reach + margin) & ~ok[:, None]
        pi, ni = np.nonzero(near)
        ok[pi[_signed_distance(xy[pi], polys[ni]) <= margin]] = True
        return ok

    def out_dir(self, node: int, k: int) -> np.ndarray:
        """Unit direction in which road ``k`` leaves ``node`` (its end segment there: straight well past node_hw)."""
        p = self.roads[k].pts
        d = p[1] - p[0] if self.roads[k].a == node else p[-2] - p[-1]
        return d / np.linalg.norm(d)

    @cached_property
    def corners(self) -> tuple[Corner, ...]:
        """Every junction corner: per node, between each road and the next counter-clockwise (both sides of a
        two-road node), in order of node and angle."""
        out = []
        for n, ks in enumerate(self.node_roads):
            ang = [float(np.arctan2(*self.out_dir(n, k)[::-1])) for k in ks]
            order = [ks[i] for i in np.argsort(ang, kind="stable")]
            for i, ka in enumerate(order):
                kb = order[(i + 1) % len(order)]
                ra, rb = self.roads[ka], self.roads[kb]
                ua, ub = self.out_dir(n, ka), self.out_dir(n, kb)
                convex = (ua[0] * ub[1] - ua[1] * ub[0]) > 1e-3  # turning right round it: the gap is under 180 deg
                radius = _kerb_radius(ua, ra.lane_w / 2, ra.half_w, ub, rb.lane_w / 2, rb.half_w,
                                      self.node_hw[n]) if convex else 0.0
                kerb, s_a, s_b = _corner_kerb(self.nodes[n], ua, ra.half_w, ub, rb.half_w, self.node_hw[n],
                                              max(ra.sidewalk_w, rb.sidewalk_w), radius)
                out.append(Corner(n, ka, kb, kerb, s_a, s_b))
        return tuple(out)

    def walk_start(self, k: int, node: int, side: int) -> float:
        """How far from ``node`` the sidewalk strip of road ``k`` begins on ``side`` (+1 left of the road's a -> b
        direction): where the corner round that side takes over."""
        return self._walk_starts[(k, node, side)]

    @cached_property
    def _walk_starts(self) -> dict:
        out = {}
        for c in self.corners:  # a corner lies on the left of road_a and the right of road_b, looking out of the node
            out[(c.road_a, c.node, 1 if self.roads[c.road_a].a == c.node else -1)] = c.s_a
            out[(c.road_b, c.node, -1 if self.roads[c.road_b].a == c.node else 1)] = c.s_b
        return out

    def junction(self, node: int) -> np.ndarray:
        """The carriageway of a junction: a polygon (counter-clockwise) of its corners' kerbs joined across each
        road a metre past node_hw (where the roads' own strips have begun), so turning cars stay on it."""
        mouth = self.node_hw[node] + 1.0
        pts = []
        for c in (c for c in self.corners if c.node == node):
            ra, rb = self.roads[c.road_a], self.roads[c.road_b]
            ua, ub = self.out_dir(node, c.road_a), self.out_dir(node, c.road_b)
            pts += [self.nodes[node] + mouth * ua + ra.half_w * _left(ua), *c.kerb,
                    self.nodes[node] + mouth * ub - rb.half_w * _left(ub)]
        return np.asarray(pts)

    @cached_property
    def _junction_polygons(self) -> tuple[np.ndarray, np.ndarray]:
        """Every junction polygon padded to one vertex count (N, V, 2), and each one's reach from its node."""
        polys = [self.junction(n) for n in range(len(self.nodes))]
        v = max(len(p) for p in polys)
        padded = np.stack([np.concatenate([p, np.repeat(p[-1:], v - len(p), 0)]) for p in polys])
        reach = np.array([np.linalg.norm(p - q, axis=1).max() for p, q in zip(polys, self.nodes)])
        return padded, reach

    @cached_property
    def _segments(self):
        """Every centre-line segment: starts, ends, half widths, and whether it is its road's first or last."""
        a, b, hw, first, last = [], [], [], [], []
        for r in self.roads:
            m = len(r.pts) - 1
            a.append(r.pts[:-1])
            b.append(r.pts[1:])
            hw.append(np.full(m, r.half_w))
            first.append(np.arange(m) == 0)
            last.append(np.arange(m) == m - 1)
        return (np.concatenate(a)[None], np.concatenate(b)[None], np.concatenate(hw), np.concatenate(first),
                np.concatenate(last))


# --- town styles ------------------------------------------------------------------------------------

ZONE_ROADS = {  # lanes per direction, lane width, parking, sidewalk width
    "downtown": (1, 3.5, True, 4.0),
    "avenue": (2, 3.5, False, 4.5),
    "suburb": (1, 3.25, False, 2.2),
    "industrial": (1, 3.75, True, 2.5),
    "arterial": (2, 3.75, False, 3.0),
}


def _grid(nx: int, ny: int, spacing: float, origin: tuple, jitter: float, rng) -> tuple[np.ndarray, list]:
    ij = np.array([(i, j) for j in range(ny) for i in range(nx)])
    nodes = np.asarray(origin, float) + ij * spacing
    if jitter:
        inner = (ij[:, 0] > 0) & (ij[:, 0] < nx - 1) & (ij[:, 1] > 0) & (ij[:, 1] < ny - 1)
        nodes[inner] += rng.uniform(-jitter, jitter, (inner.sum(), 2))
    edges = []
    for j in range(ny):
        for i in range(nx):
            k = j * nx + i
            if i + 1 < nx:
                edges.append((k, k + 1, "h", j))
            if j + 1 < ny:
                edges.append((k, k + nx, "v", i))
    return nodes, edges


def _connected(n: int, edges: list) -> bool:
    adj = [[] for _ in range(n)]
    for a, b, *_ in edges:
        adj[a].append(b)
        adj[b].append(a)
    seen, stack = {0}, [0]
    while stack:
        for v in adj[stack.pop()]:
            if v not in seen:
                seen.add(v)
                stack.append(v)
    return len(seen) == n


def _prune(n: int, edges: list, frac: float, rng, keep=lambda e: False) -> list:
    """Remove about ``frac`` of the edges, keeping every node at degree >= 2 and the graph connected."""
    edges = list(edges)
    target = int(round(len(edges) * (1 - frac)))
    for e in [edges[i] for i in rng.permutation(len(edges))]:
        if len(edges) <= target:
            break
        if keep(e):
            continue
        deg = np.zeros(n, int)
        for a, b, *_ in edges:
            deg[a] += 1
            deg[b] += 1
        if deg[e[0]] <= 2 or deg[e[1]] <= 2:
            continue
        rest = [x for x in edges if x is not e]
        if _connected(n, rest):
            edges = rest
    return edges


def _polyline(p0: np.ndarray, p1: np.ndarray, bulge: float, n: int) -> np.ndarray:
    """A straight line, or a bow with lateral offset bulge*sin^2(pi t): tangent at both ends."""
    t = np.linspace(0, 1, n if bulge else 2)[:, None]
    d = p1 - p0
    nrm = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
    return p0 + t * d + bulge * np.sin(np.pi * t) ** 2 * nrm


def _assemble(town: int, area: str, nodes: np.ndarray, edges: list, zone_of, rng, ground: str, water=None,
              curved=lambda zone: False) -> Layout:
    roads = []
    for a, b, orient, line in edges:
        zone = zone_of(nodes[a], nodes[b], orient, line)
        lanes, lane_w, park, sw = ZONE_ROADS[zone]
        bulge = rng.uniform(-14, 14) if curved(zone) else 0.0
        pts = _polyline(nodes[a], nodes[b], bulge, 5)
        base = {"avenue": "downtown", "arterial": "industrial"}.get(zone, zone)
        roads.append(Road(a, b, pts, lanes, lane_w, park and base != "suburb", sw, base))
    node_roads = [[] for _ in range(len(nodes))]
    for k, r in enumerate(roads):
        node_roads[r.a].append(k)
        node_roads[r.b].append(k)
    node_hw = np.array([max(max(roads[k].half_w for k in ks) + 1.0, 7.5) for ks in node_roads])  # room to turn
    for k, r in enumerate(roads):  # greedy colouring: neighbours at a node get different levels
        used = {roads[j].level for n in (r.a, r.b) for j in node_roads[n] if j < k}
        r.level = next(lv for lv in range(8) if lv not in used)
    return Layout(town, area, nodes, roads, node_roads, node_hw, ground, water)


@lru_cache(maxsize=None)
def town_layout(town: int, area: str) -> Layout:
    """The fixed road network of ``town`` (``area`` "main" for towns 1-3, "val"/"test" for town 5)."""
    ss = np.random.SeedSequence([MAP_SEEDS[town], AREAS[town].index(area)])
    rng = np.random.default_rng(ss)
    if town == 1:  # dense downtown grid, two avenues
        nodes, edges = _grid(7, 7, 75.0, (0.0, 0.0), 0.0, rng)
        zone = lambda p, q, o, line: "avenue" if line in (2, 5) else "downtown"
        return _assemble(1, area, nodes, edges, zone, rng, "dirt")
    if town == 2:  # suburb: jittered, pruned grid of curved streets
        nodes, edges = _grid(6, 6, 95.0, (0.0, 0.0), 10.0, rng)
        edges = _prune(len(nodes), edges, 0.15, rng)
        return _assemble(2, area, nodes, edges, lambda *a: "suburb", rng, "grass", curved=lambda z: True)
    if town == 3:  # industrial district on a coarse grid of arterials
        nodes, edges = _grid(5, 5, 130.0, (0.0, 0.0), 4.0, rng)
        zone = lambda p, q, o, line: "arterial" if line % 2 == 0 else "industrial"
        return _assemble(3, area, nodes, edges, zone, rng, "dirt")
    if town == 5:
        if area == "val":  # downtown core in the west, suburb in the east, river east of it
            nodes, edges = _grid(6, 5, 85.0, (0.0, 0.0), 0.0, rng)
            edges = _prune(len(nodes), edges, 0.08, rng, keep=lambda e: nodes[e[0]][0] < 200 and nodes[e[1]][0] < 200)

            def zone(p, q, o, line):
                x = 0.5 * (p[0] + q[0])
                return ("avenue" if line == 2 else "downtown") if x < 200 else "suburb"

            return _assemble(5, area, nodes, edges, zone, rng, "grass", water=(560.0, -150.0, 700.0, 500.0),
                             curved=lambda z: z == "suburb")
        # test: industrial estate in the west (across the river), downtown in the east
        nodes, edges = _grid(6, 5, 100.0, (2600.0, 0.0), 0.0, rng)

        def zone(p, q, o, line):
            x = 0.5 * (p[0] + q[0])
            if x < 2800:
                return "arterial" if line % 2 == 0 else "industrial"
            return "avenue" if line == 2 else "downtown"

        return _assemble(5, area, nodes, edges, zone, rng, "dirt", water=(2300.0, -150.0, 2460.0, 550.0))
    raise KeyError(town)
