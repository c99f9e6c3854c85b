"""Road networks of the towns: nodes (intersections) and roads (centre-line polylines between them).

A town's layout is fixed by a constant per-town map seed, as CARLA's maps are fixed: the sequence
seed never changes it. Town 5 is one map with two areas ("val" west, "test" east) about 2 km apart.
Coordinates are metres, x east, y north, right-hand traffic.
"""

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np

__all__ = ["Road", "Layout", "town_layout", "MAP_SEEDS", "AREAS"]

MAP_SEEDS = {1: 1_000_001, 2: 2_000_003, 3: 3_000_007, 5: 5_000_011}
AREAS = {1: ("main",), 2: ("main",), 3: ("main",), 5: ("val", "test")}
PARK_W = 2.4  # parking lane width, metres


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

    def road_distance(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For points (M, 2): distance to the nearest road centre line and that road's half width."""
        segs_a, segs_b, hw = self._segments
        p = np.asarray(xy, float).reshape(-1, 1, 2)
        d = segs_b - segs_a
        t = np.clip(((p - segs_a) * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-9), 0, 1)
        dist = np.linalg.norm(p - (segs_a + t[..., None] * d), axis=-1)
        k = dist.argmin(1)
        return dist[np.arange(len(k)), k], hw[k]

    def on_road(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points (M, 2) lie on a carriageway (or an intersection), widened by ``margin``."""
        dist, hw = self.road_distance(xy)
        ok = dist <= hw + margin
        dn = np.linalg.norm(np.asarray(xy, float).reshape(-1, 1, 2) - self.nodes[None], axis=-1)
        return ok | (dn <= (self.node_hw + margin)[None]).any(1)

    @cached_property
    def _segments(self):
        a, b, hw = [], [], []
        for r in self.roads:
            a.append(r.pts[:-1])
            b.append(r.pts[1:])
            hw.append(np.full(len(r.pts) - 1, r.half_w))
        return np.concatenate(a)[None], np.concatenate(b)[None], np.concatenate(hw)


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
