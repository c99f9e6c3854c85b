"""Static town content: a plan of geoms (roads, lines, sidewalks, curbs, buildings, props) per map.

The plan is a pure function of (town, area), computed once per process and cached; adding it to an
MjSpec is a loop over plain records. Parked cars depend on the sequence seed and are drawn from the
plan's parking slots by :func:`parked_cars`.
"""

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from scenes.layout import AREAS, MAP_SEEDS, PARK_W, Layout, town_layout

__all__ = ["G", "Plan", "town_plan", "parked_cars", "car_geoms", "material_spec"]

ROAD_Z = 0.02  # top of the carriageway
SIDEWALK_Z = 0.15
BUILDING, FENCE, POLE, ROADLINE, ROAD, SIDEWALK, VEGETATION, VEHICLE, WALL = 1, 2, 5, 6, 7, 8, 9, 10, 11
TRAFFICSIGN, GROUND, GUARDRAIL, TRAFFICLIGHT, STATIC, WATER, TERRAIN = 12, 14, 17, 18, 19, 21, 22


@dataclass(frozen=True)
class G:
    """One geom: kind box|cylinder|sphere|ellipsoid|capsule, MuJoCo half sizes, world pose (yaw, roll)."""

    kind: str
    size: tuple
    pos: tuple
    yaw: float
    mat: str
    rgba: tuple
    cls: int
    roll: float = 0.0


@dataclass(frozen=True)
class Plan:
    geoms: tuple
    parking: np.ndarray  # (P, 3) x, y, yaw of parking slots
    sidewalks: tuple  # ((p0, p1), ...) pedestrian walking segments, 2-vectors, on sidewalks
    bbox: tuple  # xmin, ymin, xmax, ymax of all static geometry


def material_spec(mat: str) -> tuple[str, bool, tuple, float]:
    """Material name -> (texture, texuniform, texrepeat, emission). Names: 'tex' or 'tex|u x v'."""
    from scenes.textures import TEXTURES

    tex, _, rep = mat.partition("|")
    uniform = TEXTURES[tex][1]
    if rep:
        u, v = rep.split("x")
        texrepeat = (float(u), float(v))
    else:
        texrepeat = {"asphalt": (0.5, 0.5), "sidewalk": (1.0, 1.0), "grass": (0.2, 0.2), "dirt": (0.2, 0.2),
                     "water": (0.1, 0.1), "concrete": (0.5, 0.5), "roof": (0.5, 0.5)}.get(tex, (1.0, 1.0))
    emission = 0.6 if tex == "trafficlight" else 0.0
    return tex, uniform, texrepeat, emission


def _rgba(rng, base, var=0.08) -> tuple:
    c = np.clip(np.asarray(base, float) + rng.uniform(-var, var, 3), 0, 1)
    return (float(c[0]), float(c[1]), float(c[2]), 1.0)


class _Occupancy:
    """A 0.5 m grid of taken ground, so buildings never overlap roads, sidewalks or each other."""

    RES = 0.5

    def __init__(self, bounds, margin=150.0):
        self.x0, self.y0 = bounds[0] - margin, bounds[1] - margin
        w = int((bounds[2] - bounds[0] + 2 * margin) / self.RES) + 1
        h = int((bounds[3] - bounds[1] + 2 * margin) / self.RES) + 1
        self.grid = np.zeros((h, w), np.uint8)

    def _px(self, xy):
        return np.round((np.asarray(xy) - (self.x0, self.y0)) / self.RES).astype(np.int32)

    def stamp_line(self, pts, width):
        cv2.polylines(self.grid, [self._px(pts)], False, 1, max(1, int(width / self.RES)))

    def stamp_poly(self, poly):
        cv2.fillPoly(self.grid, [self._px(poly)], 1)

    def free(self, poly) -> bool:
        px = self._px(poly)
        lo, hi = px.min(0), px.max(0) + 1
        if (lo < 0).any() or hi[0] >= self.grid.shape[1] or hi[1] >= self.grid.shape[0]:
            return False
        mask = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), np.uint8)
        cv2.fillPoly(mask, [px - lo], 1)
        return not (mask & self.grid[lo[1]:hi[1], lo[0]:hi[0]]).any()


def _rect(c, t, hl, hw):
    n = np.array([-t[1], t[0]])
    return np.array([c + t * hl + n * hw, c - t * hl + n * hw, c - t * hl - n * hw, c + t * hl - n * hw])


def _yaw(t) -> float:
    return float(np.arctan2(t[1], t[0]))


def _strip(road, s0, s1, offset, half_w, z_top, thick, mat, rgba, cls, out, overlap=0.0, alt=0.0):
    """Boxes covering the band [offset - half_w, offset + half_w] beside the centre line over [s0, s1]."""
    cuts = [s0] + [c for c in road.cum[1:-1] if s0 < c < s1] + [s1]
    for k in range(len(cuts) - 1):
        a, b = cuts[k], cuts[k + 1]
        if b - a < 0.2:
            continue
        p, t = road.sample(0.5 * (a + b))
        n = np.array([-t[1], t[0]])
        c = p + n * offset
        zt = z_top + (alt if k % 2 else 0.0)
        out.append(G("box", (0.5 * (b - a) + overlap, half_w, thick / 2), (float(c[0]), float(c[1]), zt - thick / 2),
                     _yaw(t), mat, rgba, cls))


# --- per-zone content ----------------------------------------------------------------------------------

FACADE_STYLES = {"downtown": ("facade_brick", "facade_office", "facade_concrete"), "suburb": ("facade_house",),
                 "industrial": ("facade_industrial", "facade_concrete")}
BUILDING_COLOURS = {
    "downtown": [(0.95, 0.9, 0.85), (0.85, 0.8, 0.75), (0.75, 0.78, 0.85), (0.95, 0.85, 0.7), (0.7, 0.7, 0.72), (0.9, 0.75, 0.7)],
    "suburb": [(1.0, 0.95, 0.85), (0.85, 0.9, 1.0), (0.95, 0.85, 0.85), (0.9, 1.0, 0.85), (1.0, 1.0, 1.0), (0.95, 0.9, 0.7)],
    "industrial": [(0.8, 0.82, 0.85), (0.75, 0.8, 0.75), (0.9, 0.85, 0.75), (0.7, 0.75, 0.85), (0.85, 0.7, 0.65)],
}
SIGNS = ("sign_stop", "sign_limit", "sign_yield", "sign_arrow")


def _building(rng, zone, c, t, w, d, h, out):
    style = FACADE_STYLES[zone][rng.integers(len(FACADE_STYLES[zone]))]
    floor = {"downtown": 3.5, "suburb": 3.0, "industrial": 6.0}[zone]
    bay = {"facade_office": 3.0, "facade_brick": 3.5, "facade_concrete": 4.0, "facade_house": 4.0, "facade_industrial": 6.0}[style]
    nu, nv = max(1, round(0.5 * (w + d) / bay)), max(1, round(h / floor))
    colour = _rgba(rng, BUILDING_COLOURS[zone][rng.integers(len(BUILDING_COLOURS[zone]))], 0.05)
    out.append(G("box", (w / 2, d / 2, h / 2), (float(c[0]), float(c[1]), h / 2), _yaw(t), f"{style}|{nu}x{nv}", colour, BUILDING))
    if zone == "suburb":  # gable roof: a box rolled 45 degrees about the ridge
        r = (d / 2 + 0.4) / np.sqrt(2)
        roof = _rgba(rng, [(0.55, 0.25, 0.2), (0.3, 0.3, 0.33), (0.45, 0.35, 0.3)][rng.integers(3)], 0.04)
        out.append(G("box", (w / 2 + 0.3, r, r), (float(c[0]), float(c[1]), h), _yaw(t), "roof", roof, BUILDING, np.pi / 4))
    elif zone == "downtown" and h > 30 and rng.random() < 0.5:  # setback top floors
        h2 = rng.uniform(6, 20)
        out.append(G("box", (w * 0.35, d * 0.35, h2 / 2), (float(c[0]), float(c[1]), h + h2 / 2), _yaw(t),
                     f"{style}|{max(1, nu // 2)}x{max(1, round(h2 / floor))}", colour, BUILDING))
    elif zone == "industrial" and rng.random() < 0.4:  # rooftop unit / chimney
        out.append(G("cylinder", (0.6, 4.0, 0), (float(c[0]), float(c[1]), h + 4.0), 0.0, "metal", (0.6, 0.55, 0.5, 1), STATIC))


def _tree(rng, x, y, out, scale=1.0):
    h = rng.uniform(3.0, 5.0) * scale
    out.append(G("cylinder", (0.18 * scale, h / 2, 0), (x, y, h / 2), 0.0, "bark", (1, 1, 1, 1), VEGETATION))
    green = _rgba(rng, (0.8, 1.0, 0.8), 0.15)
    if rng.random() < 0.3:  # conifer
        r = rng.uniform(1.2, 1.8) * scale
        out.append(G("ellipsoid", (r, r, 2.6 * r), (x, y, h + 1.6 * r), float(rng.uniform(0, 3)), "foliage", green, VEGETATION))
    else:
        r = rng.uniform(1.8, 3.0) * scale
        out.append(G("ellipsoid", (r, r * rng.uniform(0.85, 1.1), 0.8 * r), (x, y, h + 0.5 * r), float(rng.uniform(0, 3)), "foliage", green, VEGETATION))


def _streetlight(x, y, yaw_to_road, out):
    out.append(G("cylinder", (0.1, 3.6, 0), (x, y, 3.6), 0.0, "metal", (0.45, 0.47, 0.5, 1), POLE))
    dx, dy = np.cos(yaw_to_road), np.sin(yaw_to_road)
    out.append(G("box", (0.9, 0.12, 0.08), (x + 0.9 * dx, y + 0.9 * dy, 7.1), float(yaw_to_road), "metal", (0.4, 0.42, 0.45, 1), POLE))


def _sign(rng, x, y, face_yaw, out, kind=None):
    kind = kind or SIGNS[rng.integers(len(SIGNS))]
    out.append(G("cylinder", (0.05, 1.3, 0), (x, y, 1.3), 0.0, "metal", (0.6, 0.6, 0.62, 1), POLE))
    out.append(G("box", (0.03, 0.4, 0.4), (x, y, 2.45), float(face_yaw), kind, (1, 1, 1, 1), TRAFFICSIGN))


def _trafficlight(x, y, face_yaw, out):
    out.append(G("cylinder", (0.09, 2.0, 0), (x, y, 2.0), 0.0, "metal", (0.25, 0.27, 0.3, 1), POLE))
    out.append(G("box", (0.15, 0.2, 0.55), (x, y, 4.5), float(face_yaw), "trafficlight", (1, 1, 1, 1), TRAFFICLIGHT))


def _roads(L: Layout, out, occ, sidewalks):
    for ri, r in enumerate(L.roads):
        ha, hb = L.node_hw[r.a], L.node_hw[r.b]
        s0, s1 = ha, r.length - hb
        curved = len(r.pts) > 2
        ov = 0.35 if curved else 0.0
        _strip(r, s0, s1, 0.0, r.half_w, ROAD_Z, 0.02, "asphalt", (1, 1, 1, 1), ROAD, out, ov, 0.001)
        white, yellow = (0.95, 0.95, 0.95, 1), (0.95, 0.78, 0.25, 1)
        lz = ROAD_Z + 0.004
        if r.lanes == 1:
            _strip(r, s0, s1, 0.0, 0.07, lz, 0.004, "line_dashed|0.333x1", white if r.zone == "suburb" else yellow, ROADLINE, out, ov)
        else:
            for o in (-0.15, 0.15):
                _strip(r, s0, s1, o, 0.06, lz, 0.004, "line_solid|0.1x1", yellow, ROADLINE, out, ov)
            for o in (-r.lane_w, r.lane_w):
                _strip(r, s0, s1, o, 0.07, lz, 0.004, "line_dashed|0.333x1", white, ROADLINE, out, ov)
        if r.park or r.lanes > 1:
            for o in (-r.drive_hw + 0.1, r.drive_hw - 0.1):
                _strip(r, s0, s1, o, 0.07, lz, 0.004, "line_solid|0.1x1", white, ROADLINE, out, ov)
        lv = 0.004 * r.level
        for side in (-1, 1):
            o = side * (r.half_w + r.sidewalk_w / 2)
            _strip(r, s0 - 1.0, s1 + 1.0, o, r.sidewalk_w / 2, SIDEWALK_Z + lv, SIDEWALK_Z + lv, "sidewalk", (1, 1, 1, 1), SIDEWALK, out, ov)
            _strip(r, s0 - 1.0, s1 + 1.0, side * (r.half_w + 0.12), 0.12, SIDEWALK_Z + 0.03 + lv, SIDEWALK_Z + 0.03 + lv,
                   "concrete", (0.85, 0.85, 0.85, 1), SIDEWALK, out, ov)
            pa, _ = r.sample(s0 + 2)
            pb, _ = r.sample(s1 - 2)
            _, ta = r.sample(s0 + 2)
            n = np.array([-ta[1], ta[0]])
            _, tb = r.sample(s1 - 2)
            nb = np.array([-tb[1], tb[0]])
            sidewalks.append((pa + n * o, pb + nb * o))
        if r.zone == "downtown":  # zebra crossings at both ends, stripes across the road
            for s, sgn in ((s0 + 1.6, 1), (s1 - 1.6, -1)):
                p, t = r.sample(s)
                out.append(G("box", (r.drive_hw, 1.5, 0.002), (float(p[0]), float(p[1]), ROAD_Z + 0.003), _yaw(t) + np.pi / 2,
                             "crosswalk|0.5x0.5", (1, 1, 1, 1), ROADLINE))
        occ.stamp_line(r.pts, 2 * (r.half_w + r.sidewalk_w))
    for k, p in enumerate(L.nodes):
        r = L.roads[L.node_roads[k][0]]
        t = r.sample(0.0 if r.a == k else r.length)[1]
        hw = L.node_hw[k] + 0.4
        out.append(G("box", (hw, hw, 0.009), (float(p[0]), float(p[1]), ROAD_Z - 0.002 - 0.009), _yaw(t), "asphalt", (1, 1, 1, 1), ROAD))
        occ.stamp_poly(_rect(p, t, hw, hw))


def _frontage(L: Layout, rng, out, occ, parking):
    """Buildings, fences, walls, trees, lights and signs along both sides of every road."""
    for r in L.roads:
        s0, s1 = L.node_hw[r.a], r.length - L.node_hw[r.b]
        zone = r.zone
        for side in (-1, 1):
            edge = r.half_w + r.sidewalk_w  # distance of the sidewalk's outer edge from the centre line
            s = s0 + rng.uniform(0, 4)
            while s < s1 - 6:
                if zone == "downtown":
                    w, d, sb, gap = rng.uniform(12, 28), rng.uniform(14, 24), rng.uniform(0.6, 1.5), rng.uniform(0.0, 1.5)
                    h = rng.choice([rng.uniform(10, 30), rng.uniform(25, 60), rng.uniform(50, 95)], p=[0.5, 0.35, 0.15])
                elif zone == "suburb":
                    w, d, sb, gap = rng.uniform(9, 15), rng.uniform(8, 12), rng.uniform(6, 10), rng.uniform(6, 14)
                    h = rng.uniform(3.5, 7.5)
                else:
                    w, d, sb, gap = rng.uniform(22, 55), rng.uniform(18, 40), rng.uniform(6, 14), rng.uniform(8, 20)
                    h = rng.uniform(7, 16)
                w = min(w, s1 - s)
                if w < 7:
                    break
                p, t = r.sample(s + w / 2)
                n = side * np.array([-t[1], t[0]])
                c = p + n * (edge + sb + d / 2)
                poly = _rect(c, t, w / 2, d / 2)
                if not occ.free(poly):
                    s += 2.0
                    continue
                occ.stamp_poly(_rect(c, t, w / 2 + 0.3, d / 2 + 0.3))
                _building(rng, zone, c, t, w, d, h, out)
                if zone == "suburb":
                    fc = p + n * (edge + 0.8)
                    u = rng.random()
                    if u < 0.45:
                        out.append(G("box", ((w + gap) / 2 - 1.5, 0.04, 0.55), (float(fc[0]), float(fc[1]), 0.55), _yaw(t),
                                     f"fence|{max(1, round((w + gap) / 1.2))}x1", _rgba(rng, (0.9, 0.85, 0.8), 0.1), FENCE))
                    elif u < 0.75:
                        out.append(G("box", ((w + gap) / 2 - 1.5, 0.4, 0.6), (float(fc[0]), float(fc[1]), 0.6), _yaw(t),
                                     f"hedge|{max(1, round(w / 2))}x1", _rgba(rng, (0.8, 1.0, 0.8), 0.1), VEGETATION))
                    dp = p + t * (w / 2 + gap / 2) + n * (edge + 3.5)
                    if occ.free(_rect(dp, n, 2.4, 1.1)):  # driveway slot, car nose to the street
                        parking.append((dp[0], dp[1], _yaw(-n)))
                    tc = c + n * (d / 2 + rng.uniform(3, 8)) + t * rng.uniform(-w / 2, w / 2)
                    if rng.random() < 0.4:
                        _tree(rng, float(tc[0]), float(tc[1]), out, rng.uniform(1.0, 1.5))
                elif zone == "industrial" and rng.random() < 0.6:
                    wc = p + n * (edge + sb * 0.5)
                    seg = (w + gap) / 2 - 4
                    if seg > 2:
                        out.append(G("box", (seg, 0.15, 1.2), (float(wc[0]), float(wc[1]), 1.2), _yaw(t),
                                     f"wall|{max(1, round(seg / 2))}x1", _rgba(rng, (0.9, 0.9, 0.88), 0.06), WALL))
                s += w + gap
            # street furniture on the sidewalk's outer half
            step = {"downtown": 26.0, "suburb": 24.0, "industrial": 30.0}[zone]
            s = s0 + rng.uniform(3, step)
            k = 0
            while s < s1 - 3:
                p, t = r.sample(s)
                n = side * np.array([-t[1], t[0]])
                q = p + n * (edge - 0.6)
                u = rng.random()
                if k % 2 == (0 if side > 0 else 1):
                    _streetlight(float(q[0]), float(q[1]), _yaw(-n), out)
                elif zone == "suburb" or u < 0.6:
                    qt = p + n * (edge + (0.8 if zone == "suburb" else -0.8))
                    _tree(rng, float(qt[0]), float(qt[1]), out, 1.1 if zone == "suburb" else 0.9)
                elif zone == "downtown" and u < 0.8:
                    out.append(G("cylinder", (0.3, 0.5, 0), (float(q[0]), float(q[1]), 0.65), 0.0, "metal",
                                 _rgba(rng, (0.3, 0.45, 0.3), 0.1), STATIC))
                elif zone == "downtown":  # pedestrian guard railing along the curb
                    qc = p + n * (r.half_w + 0.45)
                    out.append(G("box", (3.0, 0.03, 0.5), (float(qc[0]), float(qc[1]), SIDEWALK_Z + 0.5), _yaw(t),
                                 "fence|5x1", (0.75, 0.78, 0.8, 1), FENCE))
                s += step * rng.uniform(0.7, 1.3)
                k += 1
            if zone == "industrial" and r.lanes > 1 and rng.random() < 0.5:  # guardrail along an arterial
                a0 = s0 + rng.uniform(5, 20)
                a1 = min(s1 - 5, a0 + rng.uniform(30, 70))
                if a1 - a0 > 10:
                    _strip(r, a0, a1, side * (edge - 0.25), 0.05, 0.8, 0.35, "metal|6x1", (0.8, 0.8, 0.82, 1), GUARDRAIL, out)
            if r.park:
                s = s0 + 4
                while s < s1 - 4:
                    p, t = r.sample(s)
                    n = side * np.array([-t[1], t[0]])
                    c = p + n * (r.drive_hw + PARK_W / 2)
                    parking.append((c[0], c[1], _yaw(t * side)))
                    s += 6.5
        # signs and traffic lights where the road meets a node, on the right of traffic arriving there
        for end, node in ((0, r.a), (1, r.b)):
            deg = len(L.node_roads[node])
            s = s0 - 0.5 if end == 0 else s1 + 0.5
            p, t = r.sample(s)
            arrive = -t if end == 0 else t  # direction of traffic arriving at the node on its right lane
            right = np.array([arrive[1], -arrive[0]])
            q = p + right * (r.half_w + r.sidewalk_w - 0.5)
            face = _yaw(-arrive)
            if deg >= 3 and zone != "suburb" and (end + node) % 2 == 0:
                _trafficlight(float(q[0]), float(q[1]), face, out)
            elif rng.random() < 0.55:
                _sign(rng, float(q[0]), float(q[1]), face, out, "sign_stop" if zone == "suburb" and deg >= 3 else None)


def _fill(L: Layout, rng, out, occ):
    """Parks and lots: trees on free ground inside blocks; the river strip of town 5."""
    x0, y0, x1, y1 = L.bounds
    n_trees = {"downtown": 25, "suburb": 90, "industrial": 40}
    zone_counts = {}
    for r in L.roads:
        zone_counts[r.zone] = zone_counts.get(r.zone, 0) + 1
    main = max(zone_counts, key=zone_counts.get)
    tries = n_trees[main] * 4
    placed = 0
    for _ in range(tries):
        if placed >= n_trees[main]:
            break
        p = rng.uniform((x0 - 40, y0 - 40), (x1 + 40, y1 + 40))
        if occ.free(_rect(p, np.array([1.0, 0.0]), 2.5, 2.5)):
            _tree(rng, float(p[0]), float(p[1]), out, rng.uniform(1.0, 1.6))
            occ.stamp_poly(_rect(p, np.array([1.0, 0.0]), 3.0, 3.0))
            placed += 1
    if L.water:
        wx0, wy0, wx1, wy1 = L.water
        out.append(G("box", ((wx1 - wx0) / 2, (wy1 - wy0) / 2, 0.05), ((wx0 + wx1) / 2, (wy0 + wy1) / 2, -0.03), 0.0,
                     "water", (0.8, 0.9, 1.0, 1), WATER))
        for bx in (wx0 - 6, wx1 + 6):  # embankment walls and a row of trees on each bank
            out.append(G("box", (1.0, (wy1 - wy0) / 2, 0.6), (bx, (wy0 + wy1) / 2, 0.3), 0.0,
                         f"wall|{int((wy1 - wy0) / 4)}x1", (0.85, 0.85, 0.8, 1), WALL))
            for y in np.arange(wy0 + 10, wy1 - 10, 25.0):
                _tree(rng, float(bx + (8 if bx > wx1 else -8)), float(y + rng.uniform(-5, 5)), out, 1.3)


@lru_cache(maxsize=None)
def town_plan(town: int, area: str) -> Plan:
    """Every static geom of the town map (cached; fixed per town and area)."""
    L = town_layout(town, area)
    rng = np.random.default_rng(np.random.SeedSequence([MAP_SEEDS[town], AREAS[town].index(area), 1]))
    out: list[G] = []
    sidewalks: list = []
    parking: list = []
    occ = _Occupancy(L.bounds)
    if L.water:
        wx0, wy0, wx1, wy1 = L.water
        occ.stamp_poly(np.array([[wx0 - 12, wy0], [wx1 + 12, wy0], [wx1 + 12, wy1], [wx0 - 12, wy1]]))
    _roads(L, out, occ, sidewalks)
    _frontage(L, rng, out, occ, parking)
    _fill(L, rng, out, occ)
    xy = np.array([g.pos[:2] for g in out])
    sz = np.array([g.size[:2] if g.kind in ("box", "ellipsoid") else (g.size[0], g.size[0]) for g in out])
    yaw = np.array([g.yaw for g in out])
    c, sn = np.abs(np.cos(yaw)), np.abs(np.sin(yaw))
    ex, ey = c * sz[:, 0] + sn * sz[:, 1], sn * sz[:, 0] + c * sz[:, 1]
    bbox = (float((xy[:, 0] - ex).min()), float((xy[:, 1] - ey).min()), float((xy[:, 0] + ex).max()), float((xy[:, 1] + ey).max()))
    return Plan(tuple(out), np.array(parking, float).reshape(-1, 3), tuple(sidewalks), bbox)


# --- cars (parked, and the geoms of moving traffic) -------------------------------------------------

CAR_COLOURS = [(0.9, 0.9, 0.9), (0.15, 0.15, 0.17), (0.7, 0.1, 0.1), (0.15, 0.25, 0.6), (0.6, 0.6, 0.62),
               (0.9, 0.75, 0.2), (0.2, 0.45, 0.25), (0.5, 0.3, 0.2), (0.85, 0.45, 0.15)]


def car_geoms(rng, x=0.0, y=0.0, yaw=0.0) -> list[G]:
    """A low-poly car (body, cabin, two wheel axles) centred at (x, y) on the ground, facing yaw."""
    L = rng.uniform(2.0, 2.5)
    W = rng.uniform(0.85, 0.95)
    colour = CAR_COLOURS[rng.integers(len(CAR_COLOURS))]
    colour = (*colour, 1.0)
    c, s = np.cos(yaw), np.sin(yaw)
    off = lambda dx: (x + c * dx, y + s * dx)
    out = [G("box", (L, W, 0.35), (*off(0.0), 0.7), yaw, "carbody|1x1", colour, VEHICLE),
           G("box", (L * 0.5, W * 0.92, 0.3), (*off(-0.2), 1.33), yaw, "carbody|1x1", colour, VEHICLE)]
    for dx in (L * 0.62, -L * 0.62):
        out.append(G("cylinder", (0.33, W + 0.02, 0), (*off(dx), 0.33), yaw, "tyre", (1, 1, 1, 1), VEHICLE, np.pi / 2))
    return out


def parked_cars(plan: Plan, rng, fraction: float, max_cars: int = 90) -> list[G]:
    """Cars in a random subset of the parking slots (sequence-dependent)."""
    n = len(plan.parking)
    if n == 0:
        return []
    take = rng.permutation(n)[: min(max_cars, int(fraction * n))]
    out = []
    for i in np.sort(take):
        x, y, yaw = plan.parking[i]
        out.extend(car_geoms(rng, float(x), float(y), float(yaw + rng.normal(0, 0.03))))
    return out
