"""Static town content: a plan of geoms (roads, lines, sidewalks, curbs, buildings, props) per map.

The plan is a pure function of (town, area), computed once per process and cached; adding it to an
MjSpec is a loop over plain records. Parked cars depend on the sequence seed and are drawn from the
plan's parking slots by :func:`parked_cars`.
"""

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from scenes.classes import SemanticClass
from scenes.layout import AREAS, MAP_SEEDS, PARK_W, Layout, Road, town_layout
from scenes.textures import (ASPHALT_TILE_M, KERB_TILE_M, LINE_TILE_M, ROAD_TILE_M, YELLOW, hash_str, road_texture, tile_cells,
                              uniform)

__all__ = ["G", "Plan", "town_plan", "parked_cars", "car_geoms", "material_spec", "SIGNAL_MATERIAL", "SIGNAL_ON",
           "SIGNAL_OFF", "signalized", "stop_controlled", "tagged", "crossing_at", "ZEBRA_AT_M", "ZEBRA_HALF_M"]

ROAD_Z = 0.02  # top of the carriageway
SIDEWALK_Z = 0.15
KERB_HALF_M = 0.12  # half width of the kerb stone strip at the sidewalk's road edge
ZEBRA_AT_M = 1.6  # a zebra's centre line this far past node_hw, out of the junction
ZEBRA_HALF_M = 1.5  # half the zebra's width along the road
PARKED_HALF_LEN_M = 2.5  # the longest parked car's half length (car_geoms)
# Traffic-light lamps: geoms of this material glow at their rgba alone (flat white texture, emission 1), so the driver
# switches a lamp by writing SIGNAL_ON[colour] or SIGNAL_OFF into model.geom_rgba. Plans draw every lamp OFF.
SIGNAL_MATERIAL = "signal"
SIGNAL_ON = {"red": (1.0, 0.12, 0.08, 1.0), "yellow": (1.0, 0.72, 0.05, 1.0), "green": (0.1, 1.0, 0.45, 1.0)}
SIGNAL_OFF = (0.06, 0.06, 0.06, 1.0)


@dataclass(frozen=True)
class G:
    """One geom: kind box|cylinder|sphere|ellipsoid|capsule, MuJoCo half sizes, world pose (yaw, roll)."""

    kind: str
    size: tuple
    pos: tuple
    yaw: float
    mat: str
    rgba: tuple
    cls: int  # a SemanticClass
    roll: float = 0.0
    tag: str = ""  # a unique name the driver finds the geom by (signal lamps, stop signs, crossings); "" for most


@dataclass(frozen=True)
class Plan:
    """A map's static content: its geoms, the slots parked cars may take, and where pedestrians walk."""

    geoms: tuple
    parking: np.ndarray  # (P, 3) x, y, yaw of parking slots
    sidewalks: tuple  # ((p0, p1), ...) pedestrian walking segments, 2-vectors, on sidewalks
    bbox: tuple  # xmin, ymin, xmax, ymax of all static geometry


SLOTS = 3  # texture slots per texture name: neighbouring roads and buildings take different variants
ROAD_SLOTS = 2  # fewer for the carriageways, whose textures are the largest (2 MiB each with mipmaps)


def _slot(xy, slots: int = SLOTS) -> int:
    """The texture slot of a geom at ``xy``: a stable hash of its position, so the (seed-free, cached) plan
    spreads a sequence's variants over its buildings and roads."""
    return hash_str(f"{float(xy[0]):.1f},{float(xy[1]):.1f}") % slots


def material_spec(mat: str) -> tuple[str, int, bool, tuple, float]:
    """Material name -> (texture, slot, texuniform, texrepeat, emission). Names: 'tex[#slot][|u x v]'; for a
    texture of cells (a facade's bays and floors, a shop front's shops) u x v count cells, of which the texture
    holds :func:`scenes.textures.tile_cells`."""
    head, _, rep = mat.partition("|")
    tex, _, slot = head.partition("#")
    if rep:
        u, v = rep.split("x")
        texrepeat = (float(u), float(v))
    else:
        texrepeat = {"asphalt": (2 / ASPHALT_TILE_M,) * 2, "sidewalk": (0.25, 0.25), "grass": (0.2, 0.2), "dirt": (0.2, 0.2),
                     "water": (0.1, 0.1), "concrete": (0.5, 0.5), "roof": (0.5, 0.5)}.get(tex, (1.0, 1.0))
    cu, cv = tile_cells(tex)
    texrepeat = (texrepeat[0] / cu, texrepeat[1] / cv)
    emission = 1.0 if tex == SIGNAL_MATERIAL else 0.0
    return tex, int(slot or 0), uniform(tex), texrepeat, emission


def _rgba(rng: np.random.Generator, base: tuple, var: float = 0.08) -> tuple:
    c = np.clip(np.asarray(base, float) + rng.uniform(-var, var, 3), 0, 1)
    return (float(c[0]), float(c[1]), float(c[2]), 1.0)


class _Occupancy:
    """A 0.5 m grid of taken ground, so buildings never overlap roads, sidewalks or each other."""

    RES = 0.5

    def __init__(self, bounds: tuple[float, float, float, float], margin: float = 150.0) -> None:
        self.x0, self.y0 = bounds[0] - margin, bounds[1] - margin
        w = int((bounds[2] - bounds[0] + 2 * margin) / self.RES) + 1
        h = int((bounds[3] - bounds[1] + 2 * margin) / self.RES) + 1
        self.grid = np.zeros((h, w), np.uint8)

    def _px(self, xy: np.ndarray) -> np.ndarray:
        return np.round((np.asarray(xy) - (self.x0, self.y0)) / self.RES).astype(np.int32)

    def stamp_line(self, pts: np.ndarray, width: float) -> None:
        cv2.polylines(self.grid, [self._px(pts)], False, 1, max(1, int(width / self.RES)))

    def stamp_poly(self, poly: np.ndarray) -> None:
        cv2.fillPoly(self.grid, [self._px(poly)], 1)

    def free(self, poly: np.ndarray) -> bool:
        px = self._px(poly)
        lo, hi = px.min(0), px.max(0) + 1
        if (lo < 0).any() or hi[0] >= self.grid.shape[1] or hi[1] >= self.grid.shape[0]:
            return False
        mask = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), np.uint8)
        cv2.fillPoly(mask, [px - lo], 1)
        return not (mask & self.grid[lo[1]:hi[1], lo[0]:hi[0]]).any()


def _rect(c: np.ndarray, t: np.ndarray, hl: float, hw: float) -> np.ndarray:
    """The corners of a rectangle centred at ``c``, half length ``hl`` along unit ``t``, half width ``hw``."""
    n = np.array([-t[1], t[0]])
    return np.array([c + t * hl + n * hw, c - t * hl + n * hw, c - t * hl - n * hw, c + t * hl - n * hw])


def _yaw(t: np.ndarray) -> float:
    return float(np.arctan2(t[1], t[0]))


def _band(pts: np.ndarray, offset: float, half_w: float, z_top: float, thick: float, mat: str, rgba: tuple, cls: int,
          out: list[G], alt: float = 0.0) -> None:
    """Boxes covering the band [offset - half_w, offset + half_w] (+ left) beside the polyline ``pts``, one per piece.
    At each bend a box runs on to the mitre line of the band's outer edge there and stops at that of its inner edge,
    so the outer side of the bend shows no wedge and the inner side no box pokes past the band; every other box
    sits ``alt`` higher so the overlaps never z-fight."""
    d = np.diff(pts, axis=0)
    seg = np.linalg.norm(d, axis=1)
    t = d / seg[:, None]
    turn = np.arctan2(t[:-1, 0] * t[1:, 1] - t[:-1, 1] * t[1:, 0], (t[:-1] * t[1:]).sum(1))
    reach = np.tan(np.abs(turn) / 2) * (half_w - np.sign(turn) * offset) + 0.01
    ext = np.concatenate([[0.0], reach, [0.0]])  # how far each piece runs past its vertices
    for k in range(len(seg)):
        half = 0.5 * (seg[k] + ext[k] + ext[k + 1])
        if half <= 0.0:
            continue
        n = np.array([-t[k, 1], t[k, 0]])
        c = pts[k] + t[k] * (half - ext[k]) + n * offset
        zt = z_top + (alt if k % 2 else 0.0)
        out.append(G("box", (half, half_w, thick / 2), (float(c[0]), float(c[1]), zt - thick / 2), _yaw(t[k]), mat,
                     rgba, cls))


def _strip(road: Road, s0: float, s1: float, offset: float, half_w: float, z_top: float, thick: float, mat: str,
           rgba: tuple, cls: int, out: list[G], alt: float = 0.0) -> None:
    """Boxes covering the band [offset - half_w, offset + half_w] beside the centre line over [s0, s1]."""
    cuts = [s0] + [c for c in road.cum[1:-1] if s0 + 0.2 < c < s1 - 0.2] + [s1]
    _band(road.sample(np.array(cuts))[0], offset, half_w, z_top, thick, mat, rgba, cls, out, alt)


# --- per-zone content ----------------------------------------------------------------------------------

FACADE_STYLES = {"downtown": ("facade_brick", "facade_office", "facade_concrete"), "suburb": ("facade_house",),
                 "industrial": ("facade_industrial", "facade_concrete")}
BUILDING_COLOURS = {
    "downtown": [(0.95, 0.9, 0.85), (0.85, 0.8, 0.75), (0.75, 0.78, 0.85), (0.95, 0.85, 0.7), (0.7, 0.7, 0.72), (0.9, 0.75, 0.7)],
    "suburb": [(1.0, 0.95, 0.85), (0.85, 0.9, 1.0), (0.95, 0.85, 0.85), (0.9, 1.0, 0.85), (1.0, 1.0, 1.0), (0.95, 0.9, 0.7)],
    "industrial": [(0.8, 0.82, 0.85), (0.75, 0.8, 0.75), (0.9, 0.85, 0.75), (0.7, 0.75, 0.85), (0.85, 0.7, 0.65)],
}
SIGNS = ("sign_limit", "sign_yield", "sign_arrow")  # drawn where no rule applies; stop signs stand where cars stop


FRONT_HALF_DEPTH = 0.05  # a shop front or door stands this far proud of the facade, half of it
SHOP_UNIT_M = 6.0  # width of one shop of a downtown shop front
DOOR_TEXTURE = {"suburb": "door_house", "industrial": "door_industrial"}
DOOR_COLOURS = {
    "suburb": [(0.55, 0.14, 0.12), (0.15, 0.32, 0.2), (0.15, 0.2, 0.42), (0.97, 0.97, 0.94), (0.5, 0.33, 0.2), (0.2, 0.2, 0.22)],
    "industrial": [(0.9, 0.9, 0.9), (0.62, 0.64, 0.68), (0.3, 0.42, 0.62), (0.38, 0.52, 0.38), (0.78, 0.38, 0.26)],
}


def _street_front(rng: np.random.Generator, zone: str, c: np.ndarray, t: np.ndarray, n: np.ndarray, w: float, d: float,
                  floor_h: float, bays: int, slot: int, out: list[G]) -> None:
    """What a passer-by sees at street level on the face towards the road (``n`` points away from it): downtown a
    shop front over the whole ground floor (a shop every SHOP_UNIT_M, fascia, windows, doors), a suburban house's
    front door between two of its ``bays`` (clear of the windows), an industrial unit's loading doors (two on a
    wide one). Thin boxes just proud of the facade; the texture slot is the building's."""
    face = c - n * (d / 2 + FRONT_HALF_DEPTH)
    yaw = _yaw(t)
    if zone == "downtown":
        units = max(1, round(w / SHOP_UNIT_M))
        out.append(G("box", (w / 2, FRONT_HALF_DEPTH, floor_h / 2), (float(face[0]), float(face[1]), floor_h / 2), yaw,
                     f"shopfront#{slot}|{units}x1", (1, 1, 1, 1), SemanticClass.BUILDING))
        return
    colour = _rgba(rng, DOOR_COLOURS[zone][rng.integers(len(DOOR_COLOURS[zone]))], 0.04)
    if zone == "suburb":
        along = [w * (int(rng.integers(1, bays)) / bays - 0.5) if bays > 1 else 0.33 * w]
        half = (0.55, 1.1)
    else:
        dw, dh = rng.uniform(3.5, 5.0), min(4.6, 0.72 * floor_h)
        along = [rng.uniform(-1, 1) * max(0.0, w / 2 - dw / 2 - 1.5)] if w < 35 else [-w / 4, w / 4]
        half = (dw / 2, dh / 2)
    for a in along:
        p = face + t * a
        out.append(G("box", (half[0], FRONT_HALF_DEPTH, half[1]), (float(p[0]), float(p[1]), half[1]), yaw,
                     f"{DOOR_TEXTURE[zone]}#{slot}", colour, SemanticClass.BUILDING))


def _building(rng: np.random.Generator, zone: str, c: np.ndarray, t: np.ndarray, n: np.ndarray, w: float, d: float,
              h: float, out: list[G]) -> None:
    """A block building of footprint w x d and height h at ``c`` facing along ``t`` (``n`` away from the road), styled
    for its zone, with its street front."""
    style = FACADE_STYLES[zone][rng.integers(len(FACADE_STYLES[zone]))]
    floor = {"downtown": 3.5, "suburb": 3.0, "industrial": 6.0}[zone]
    bay = {"facade_office": 3.0, "facade_brick": 3.5, "facade_concrete": 4.0, "facade_house": 4.0, "facade_industrial": 6.0}[style]
    nu, nv = max(1, round(0.5 * (w + d) / bay)), max(1, round(h / floor))
    colour = _rgba(rng, BUILDING_COLOURS[zone][rng.integers(len(BUILDING_COLOURS[zone]))], 0.05)
    slot = _slot(c)
    out.append(G("box", (w / 2, d / 2, h / 2), (float(c[0]), float(c[1]), h / 2), _yaw(t), f"{style}#{slot}|{nu}x{nv}", colour, SemanticClass.BUILDING))
    _street_front(rng, zone, c, t, n, w, d, h / nv, nu, slot, out)
    if zone == "suburb":  # gable roof: a box rolled 45 degrees about the ridge
        r = (d / 2 + 0.4) / np.sqrt(2)
        roof = _rgba(rng, [(0.55, 0.25, 0.2), (0.3, 0.3, 0.33), (0.45, 0.35, 0.3)][rng.integers(3)], 0.04)
        out.append(G("box", (w / 2 + 0.3, r, r), (float(c[0]), float(c[1]), h), _yaw(t), "roof", roof, SemanticClass.BUILDING, np.pi / 4))
    elif zone == "downtown" and h > 30 and rng.random() < 0.5:  # setback top floors
        h2 = rng.uniform(6, 20)
        out.append(G("box", (w * 0.35, d * 0.35, h2 / 2), (float(c[0]), float(c[1]), h + h2 / 2), _yaw(t),
                     f"{style}#{slot}|{max(1, nu // 2)}x{max(1, round(h2 / floor))}", colour, SemanticClass.BUILDING))
    elif zone == "industrial" and rng.random() < 0.4:  # rooftop unit / chimney
        out.append(G("cylinder", (0.6, 4.0, 0), (float(c[0]), float(c[1]), h + 4.0), 0.0, "metal", (0.6, 0.55, 0.5, 1), SemanticClass.STATIC))


def _tree(rng: np.random.Generator, x: float, y: float, out: list[G], scale: float = 1.0) -> None:
    """A trunk and a crown: a tall conifer ellipsoid three times in ten, else a broad one."""
    h = rng.uniform(3.0, 5.0) * scale
    out.append(G("cylinder", (0.18 * scale, h / 2, 0), (x, y, h / 2), 0.0, "bark", (1, 1, 1, 1), SemanticClass.VEGETATION))
    green = _rgba(rng, (0.8, 1.0, 0.8), 0.15)
    if rng.random() < 0.3:  # conifer
        r = rng.uniform(1.2, 1.8) * scale
        out.append(G("ellipsoid", (r, r, 2.6 * r), (x, y, h + 1.6 * r), float(rng.uniform(0, 3)), "foliage", green, SemanticClass.VEGETATION))
    else:
        r = rng.uniform(1.8, 3.0) * scale
        out.append(G("ellipsoid", (r, r * rng.uniform(0.85, 1.1), 0.8 * r), (x, y, h + 0.5 * r), float(rng.uniform(0, 3)), "foliage", green, SemanticClass.VEGETATION))


def _streetlight(x: float, y: float, yaw_to_road: float, out: list[G]) -> None:
    """A post, an arm reaching over the kerb, and a lamp head under the arm's end. The head's material
    "lamp" is the builder's (it glows when the weather lights the street lamps; the builder lays the
    light pools under each head, facing the head's yaw), so it is not a texture of scenes.textures."""
    out.append(G("cylinder", (0.1, 3.6, 0), (x, y, 3.6), 0.0, "metal", (0.45, 0.47, 0.5, 1), SemanticClass.POLE))
    dx, dy = np.cos(yaw_to_road), np.sin(yaw_to_road)
    out.append(G("box", (0.9, 0.12, 0.08), (x + 0.9 * dx, y + 0.9 * dy, 7.1), float(yaw_to_road), "metal", (0.4, 0.42, 0.45, 1), SemanticClass.POLE))
    out.append(G("box", (0.3, 0.16, 0.05), (x + 1.5 * dx, y + 1.5 * dy, 6.97), float(yaw_to_road), "lamp", (1, 1, 1, 1), SemanticClass.POLE))


def _sign(rng: np.random.Generator, x: float, y: float, face_yaw: float, out: list[G], kind: str | None = None,
          tag: str = "") -> None:
    """A sign on a post; ``kind`` None draws one of SIGNS; ``tag`` names the sign's face."""
    kind = kind or SIGNS[rng.integers(len(SIGNS))]
    out.append(G("cylinder", (0.05, 1.3, 0), (x, y, 1.3), 0.0, "metal", (0.6, 0.6, 0.62, 1), SemanticClass.POLE))
    out.append(G("box", (0.03, 0.4, 0.4), (x, y, 2.45), float(face_yaw), kind, (1, 1, 1, 1), SemanticClass.TRAFFICSIGN, tag=tag))


LAMP_COLOURS = ("red", "yellow", "green")  # top to bottom


def _trafficlight(x: float, y: float, face_yaw: float, tag: str, out: list[G]) -> None:
    """A pole, a dark housing facing ``face_yaw`` and three round lamps on its face (red top, green bottom), each
    tagged ``{tag}/{colour}`` and drawn OFF; the driver lights them."""
    out.append(G("cylinder", (0.09, 2.0, 0), (x, y, 2.0), 0.0, "metal", (0.25, 0.27, 0.3, 1), SemanticClass.POLE))
    out.append(G("box", (0.15, 0.2, 0.55), (x, y, 4.5), float(face_yaw), "metal", (0.12, 0.12, 0.13, 1), SemanticClass.TRAFFICLIGHT))
    fx, fy = x + 0.15 * np.cos(face_yaw), y + 0.15 * np.sin(face_yaw)
    for k, colour in enumerate(LAMP_COLOURS):
        out.append(G("ellipsoid", (0.035, 0.13, 0.13), (float(fx), float(fy), 4.5 + 0.34 * (1 - k)), float(face_yaw),
                     SIGNAL_MATERIAL, SIGNAL_OFF, SemanticClass.TRAFFICLIGHT, tag=f"{tag}/{colour}"))


# --- roads and junctions ---------------------------------------------------------------------------

Sidewalks = list[tuple[np.ndarray, np.ndarray]]  # (p0, p1) pedestrian walking segments


def _across(tex: str, slot: int, tile_m: float, half_w: float) -> str:
    """A strip's material whose texture spans its full width once and ``tile_m`` of its length (texuniform)."""
    return f"{tex}#{slot}|{2 / tile_m:.6g}x{1 / half_w:.6g}"


def _kerb_mat(slot: int) -> str:
    return _across("kerb", slot, KERB_TILE_M, KERB_HALF_M)


def _carriageway(r: Road, s0: float, s1: float, out: list[G]) -> None:
    """The asphalt between the junctions and its lines: centre, lane and (with parking or two lanes) edge lines.
    The asphalt's texture spans the carriageway's width, so its wheel tracks follow the lanes."""
    slot = _slot(r.pts[0], ROAD_SLOTS)
    road = _across(road_texture(r.lanes, r.lane_w, r.park), slot, ROAD_TILE_M, r.half_w)
    _strip(r, s0, s1, 0.0, r.half_w, ROAD_Z, 0.02, road, (1, 1, 1, 1), SemanticClass.ROAD, out, 0.001)
    lz = ROAD_Z + 0.004
    paint = lambda o, hw, tex: _strip(r, s0, s1, o, hw, lz, 0.004, _across(tex, slot, LINE_TILE_M, hw), (1, 1, 1, 1),
                                      SemanticClass.ROADLINE, out)  # the colour is in the texture (YELLOW)
    if r.lanes == 1:
        paint(0.0, 0.07, "line_dashed" if r.zone == "suburb" else "line_dashed" + YELLOW)
    else:
        for o in (-0.15, 0.15):
            paint(o, 0.06, "line_solid" + YELLOW)
        for o in (-r.lane_w, r.lane_w):
            paint(o, 0.07, "line_dashed")
    if r.park or r.lanes > 1:
        for o in (-r.drive_hw + 0.1, r.drive_hw - 0.1):
            paint(o, 0.07, "line_solid")


def _sidewalks(L: Layout, k: int, s0: float, s1: float, out: list[G], sidewalks: Sidewalks) -> None:
    """Both sidewalks and curbs, into the junctions up to where the corners take over (layout.walk_start), and a
    pedestrian walk along the middle of each."""
    r = L.roads[k]
    lv = 0.004 * r.level
    for side in (-1, 1):
        o = side * (r.half_w + r.sidewalk_w / 2)
        slot = _slot(r.pts[0] * side)  # one slot per side
        a, b = L.walk_start(k, r.a, side), r.length - L.walk_start(k, r.b, side)
        _strip(r, a, b, o, r.sidewalk_w / 2, SIDEWALK_Z + lv, SIDEWALK_Z + lv, f"sidewalk#{slot}", (1, 1, 1, 1),
               SemanticClass.SIDEWALK, out, 0.001)
        _strip(r, a, b, side * (r.half_w + KERB_HALF_M), KERB_HALF_M, SIDEWALK_Z + 0.03 + lv, SIDEWALK_Z + 0.03 + lv,
               _kerb_mat(slot), (0.85, 0.85, 0.85, 1), SemanticClass.SIDEWALK, out, 0.001)
        pa, ta = r.sample(s0 + 2)
        pb, tb = r.sample(s1 - 2)
        n = np.array([-ta[1], ta[0]])
        nb = np.array([-tb[1], tb[0]])
        sidewalks.append((pa + n * o, pb + nb * o))


def tagged(plan: Plan, kind: str) -> list[tuple[G, int, int, str]]:
    """Every geom of ``plan`` tagged ``{kind}/{node}/{road}[/{rest}]`` (signal, stop, crossing), in plan order,
    as (geom, node, road, rest); the one reader of the tag format the builders below write."""
    out = []
    for g in plan.geoms:
        head, _, tail = g.tag.partition("/")
        if head == kind:
            node, road, *rest = tail.split("/")
            out.append((g, int(node), int(road), "/".join(rest)))
    return out


def signalized(L: Layout, node: int) -> bool:
    """A junction with traffic lights: three or more roads, not all of them suburban."""
    roads = L.node_roads[node]
    return len(roads) >= 3 and any(L.roads[k].zone != "suburb" for k in roads)


def stop_controlled(L: Layout, node: int) -> bool:
    """A suburban junction of three or more roads: a stop sign on every approach."""
    return len(L.node_roads[node]) >= 3 and not signalized(L, node)


def crossing_at(L: Layout, k: int, node: int) -> bool:
    """Whether road ``k`` has a zebra crossing at its end at ``node``: downtown roads and signalized approaches."""
    return L.roads[k].zone == "downtown" or signalized(L, node)


def _zebras(L: Layout, k: int, s0: float, s1: float, out: list[G]) -> None:
    """Zebra crossings across road ``k`` at each end that :func:`crossing_at` picks, tagged crossing/{node}/{road};
    stripes across the driving lanes (pedestrians walk the crossing curb to curb)."""
    r = L.roads[k]
    for node, s in ((r.a, s0 + ZEBRA_AT_M), (r.b, s1 - ZEBRA_AT_M)):
        if not crossing_at(L, k, node):
            continue
        p, t = r.sample(s)
        out.append(G("box", (r.drive_hw, ZEBRA_HALF_M, 0.002), (float(p[0]), float(p[1]), ROAD_Z + 0.003), _yaw(t) + np.pi / 2,
                     f"crosswalk#{_slot(p)}|0.5x0.5", (1, 1, 1, 1), SemanticClass.ROADLINE, tag=f"crossing/{node}/{k}"))


def _junctions(L: Layout, out: list[G], occ: _Occupancy) -> None:
    """A square of asphalt under each node, just below the roads so their overlaps never z-fight."""
    for k, p in enumerate(L.nodes):
        r = L.roads[L.node_roads[k][0]]
        t = r.sample(0.0 if r.a == k else r.length)[1]
        hw = L.node_hw[k] + 0.4
        out.append(G("box", (hw, hw, 0.009), (float(p[0]), float(p[1]), ROAD_Z - 0.002 - 0.009), _yaw(t), f"asphalt#{_slot(p)}",
                     (1, 1, 1, 1), SemanticClass.ROAD))
        occ.stamp_poly(_rect(p, t, hw, hw))


def _corner_walks(L: Layout, out: list[G]) -> None:
    """The sidewalk round every junction corner (layout.corners): sidewalk and kerb boxes beside the corner's kerb
    line, on the side away from the carriageway, as wide as the wider of the two sidewalks they join. They sit
    between the two roads' sidewalk levels, so they never z-fight with either."""
    for c in L.corners:
        ra, rb = L.roads[c.road_a], L.roads[c.road_b]
        lv = 0.004 * max(ra.level, rb.level) + 0.002
        slot = _slot(c.kerb[0])
        w = max(ra.sidewalk_w, rb.sidewalk_w)
        _band(c.kerb, -w / 2, w / 2, SIDEWALK_Z + lv, SIDEWALK_Z + lv, f"sidewalk#{slot}",
              (1, 1, 1, 1), SemanticClass.SIDEWALK, out, 0.001)
        _band(c.kerb, -KERB_HALF_M, KERB_HALF_M, SIDEWALK_Z + 0.03 + lv, SIDEWALK_Z + 0.03 + lv, _kerb_mat(slot),
              (0.85, 0.85, 0.85, 1), SemanticClass.SIDEWALK, out, 0.001)


def _roads(L: Layout, out: list[G], occ: _Occupancy, sidewalks: Sidewalks) -> None:
    """Carriageways, lane lines, sidewalks, curbs and zebra crossings of every road, the sidewalk corners and the
    junction patches."""
    for k, r in enumerate(L.roads):
        s0, s1 = L.node_hw[r.a], r.length - L.node_hw[r.b]
        _carriageway(r, s0, s1, out)
        _sidewalks(L, k, s0, s1, out, sidewalks)
        _zebras(L, k, s0, s1, out)
        occ.stamp_line(r.pts, 2 * (r.half_w + r.sidewalk_w))
    _corner_walks(L, out)
    _junctions(L, out, occ)


# --- frontage: what stands along each kerb -------------------------------------------------------

Parking = list[tuple[float, float, float]]  # x, y, yaw of each parking slot, as the plan collects them


@dataclass(frozen=True)
class _Kerb:
    """One side of a road between its junctions: the strip where frontage stands."""

    road: Road
    side: int  # +1 left of the centre line (looking from node a to node b), -1 right
    s0: float  # arc lengths where the road's straight part begins and ends
    s1: float

    @property
    def edge(self) -> float:
        """Distance of the sidewalk's outer edge from the centre line."""
        return self.road.half_w + self.road.sidewalk_w

    def at(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The centre-line point and tangent at arc length ``s``, and the unit normal towards this side."""
        p, t = self.road.sample(s)
        return p, t, self.side * np.array([-t[1], t[0]])


@dataclass(frozen=True)
class _Lot:
    """A built plot: footprint w x d, setback from the sidewalk, gap to the next plot, and where it stands
    (the centre-line point p, tangent t and normal n at its middle; c, the building's centre)."""

    w: float
    d: float
    setback: float
    gap: float
    p: np.ndarray
    t: np.ndarray
    n: np.ndarray
    c: np.ndarray


def _lot_size(rng: np.random.Generator, zone: str) -> tuple[float, float, float, float, float]:
    """Width, depth, setback, gap and height of the next plot of ``zone``: tight towers downtown, yards elsewhere."""
    if zone == "downtown":
        w, d, sb, gap = rng.uniform(12, 28), rng.uniform(14, 24), rng.uniform(0.6, 1.5), rng.uniform(0.0, 1.5)
        h = rng.choice([rng.uniform(10, 30), rng.uniform(25, 60), rng.uniform(50, 95)], p=[0.5, 0.35, 0.15])
    elif zone == "suburb":
        w, d, sb, gap = rng.uniform(9, 15), rng.uniform(8, 12), rng.uniform(6, 10), rng.uniform(6, 14)
        h = rng.uniform(3.5, 7.5)
    else:
        w, d, sb, gap = rng.uniform(22, 55), rng.uniform(18, 40), rng.uniform(6, 14), rng.uniform(8, 20)
        h = rng.uniform(7, 16)
    return w, d, sb, gap, h


def _yard(rng: np.random.Generator, kerb: _Kerb, lot: _Lot, out: list[G], occ: _Occupancy, parking: Parking) -> None:
    """A suburban front yard: a picket fence or a hedge along the sidewalk, a driveway slot, perhaps a tree."""
    p, t, n, c, edge = lot.p, lot.t, lot.n, lot.c, kerb.edge
    w, d, gap = lot.w, lot.d, lot.gap
    fc = p + n * (edge + 0.8)
    u = rng.random()
    if u < 0.45:
        out.append(G("box", ((w + gap) / 2 - 1.5, 0.04, 0.55), (float(fc[0]), float(fc[1]), 0.55), _yaw(t),
                     f"fence|{max(1, round((w + gap) / 1.2))}x1", _rgba(rng, (0.9, 0.85, 0.8), 0.1), SemanticClass.FENCE))
    elif u < 0.75:
        out.append(G("box", ((w + gap) / 2 - 1.5, 0.4, 0.6), (float(fc[0]), float(fc[1]), 0.6), _yaw(t),
                     f"hedge|{max(1, round(w / 2))}x1", _rgba(rng, (0.8, 1.0, 0.8), 0.1), SemanticClass.VEGETATION))
    dp = p + t * (w / 2 + gap / 2) + n * (edge + 3.5)
    if occ.free(_rect(dp, n, 2.4, 1.1)):  # driveway slot, car nose to the street
        parking.append((dp[0], dp[1], _yaw(-n)))
    tc = c + n * (d / 2 + rng.uniform(3, 8)) + t * rng.uniform(-w / 2, w / 2)
    if rng.random() < 0.4:
        _tree(rng, float(tc[0]), float(tc[1]), out, rng.uniform(1.0, 1.5))


def _boundary_wall(rng: np.random.Generator, kerb: _Kerb, lot: _Lot, out: list[G]) -> None:
    """An industrial plot's block wall, halfway between the sidewalk and the warehouse."""
    wc = lot.p + lot.n * (kerb.edge + lot.setback * 0.5)
    seg = (lot.w + lot.gap) / 2 - 4
    if seg > 2:
        out.append(G("box", (seg, 0.15, 1.2), (float(wc[0]), float(wc[1]), 1.2), _yaw(lot.t),
                     f"wall|{max(1, round(seg / 2))}x1", _rgba(rng, (0.9, 0.9, 0.88), 0.06), SemanticClass.WALL))


def _buildings(rng: np.random.Generator, kerb: _Kerb, out: list[G], occ: _Occupancy, parking: Parking) -> None:
    """Plots one after another along the kerb, each building where the ground is free, with its yard or wall."""
    zone = kerb.road.zone
    s = kerb.s0 + rng.uniform(0, 4)
    while s < kerb.s1 - 6:
        w, d, sb, gap, h = _lot_size(rng, zone)
        w = min(w, kerb.s1 - s)
        if w < 7:
            break
        p, t, n = kerb.at(s + w / 2)
        c = p + n * (kerb.edge + sb + d / 2)
        if not occ.free(_rect(c, t, w / 2, d / 2)):
            s += 2.0
            continue
        occ.stamp_poly(_rect(c, t, w / 2 + 0.3, d / 2 + 0.3))
        _building(rng, zone, c, t, n, w, d, h, out)
        lot = _Lot(w, d, sb, gap, p, t, n, c)
        if zone == "suburb":
            _yard(rng, kerb, lot, out, occ, parking)
        elif zone == "industrial" and rng.random() < 0.6:
            _boundary_wall(rng, kerb, lot, out)
        s += w + gap


FURNITURE_STEP_M = {"downtown": 26.0, "suburb": 24.0, "industrial": 30.0}


def _furniture_piece(rng: np.random.Generator, kerb: _Kerb, k: int, s: float, out: list[G]) -> None:
    """The ``k``-th piece along the kerb: every other one a street light (staggered across the road), else a
    tree, a planter or a guard railing by zone."""
    zone, edge = kerb.road.zone, kerb.edge
    p, t, n = kerb.at(s)
    q = p + n * (edge - 0.6)
    u = rng.random()
    if k % 2 == (0 if kerb.side > 0 else 1):
        _streetlight(float(q[0]), float(q[1]), _yaw(-n), out)
    elif zone == "suburb" or u < 0.6:
        qt = p + n * (edge + (0.8 if zone == "suburb" else -0.8))
        _tree(rng, float(qt[0]), float(qt[1]), out, 1.1 if zone == "suburb" else 0.9)
    elif zone == "downtown" and u < 0.8:
        out.append(G("cylinder", (0.3, 0.5, 0), (float(q[0]), float(q[1]), 0.65), 0.0, "metal",
                     _rgba(rng, (0.3, 0.45, 0.3), 0.1), SemanticClass.STATIC))
    elif zone == "downtown":  # pedestrian guard railing along the curb
        qc = p + n * (kerb.road.half_w + 0.45)
        out.append(G("box", (3.0, 0.03, 0.5), (float(qc[0]), float(qc[1]), SIDEWALK_Z + 0.5), _yaw(t),
                     "fence|5x1", (0.75, 0.78, 0.8, 1), SemanticClass.FENCE))


def _furniture(rng: np.random.Generator, kerb: _Kerb, out: list[G]) -> None:
    """Street furniture on the sidewalk's outer half, at jittered intervals of the zone's step."""
    step = FURNITURE_STEP_M[kerb.road.zone]
    s = kerb.s0 + rng.uniform(3, step)
    k = 0
    while s < kerb.s1 - 3:
        _furniture_piece(rng, kerb, k, s, out)
        s += step * rng.uniform(0.7, 1.3)
        k += 1


def _guardrail(rng: np.random.Generator, kerb: _Kerb, out: list[G]) -> None:
    """A stretch of guardrail at the sidewalk's outer edge, if the drawn stretch is longer than 10 m."""
    a0 = kerb.s0 + rng.uniform(5, 20)
    a1 = min(kerb.s1 - 5, a0 + rng.uniform(30, 70))
    if a1 - a0 > 10:
        _strip(kerb.road, a0, a1, kerb.side * (kerb.edge - 0.25), 0.05, 0.8, 0.35, "metal|6x1", (0.8, 0.8, 0.82, 1),
               SemanticClass.GUARDRAIL, out)


def _curb_parking(kerb: _Kerb, parking: Parking, zebra_a: bool, zebra_b: bool) -> None:
    """Slots every 6.5 m in the parking lane, cars facing the traffic of their side; at an end with a zebra
    (``zebra_a``, ``zebra_b``: at node a, b) the slots keep the longest parked car clear of its walkway."""
    clear = ZEBRA_AT_M + ZEBRA_HALF_M + PARKED_HALF_LEN_M + 0.1
    s = kerb.s0 + (clear if zebra_a else 4.0)
    while s < kerb.s1 - (clear if zebra_b else 4.0):
        p, t, n = kerb.at(s)
        c = p + n * (kerb.road.drive_hw + PARK_W / 2)
        parking.append((c[0], c[1], _yaw(t * kerb.side)))
        s += 6.5


def _junction_signs(L: Layout, k: int, s0: float, s1: float, rng: np.random.Generator, out: list[G]) -> None:
    """What stands where road ``k`` meets each of its nodes, on the right of arriving traffic: a light head
    (signal/{node}/{road}) at a signalized junction, a stop sign (stop/{node}/{road}) at a stop-controlled one,
    elsewhere perhaps a sign with no rule."""
    r = L.roads[k]
    for end, node in ((0, r.a), (1, r.b)):
        s = s0 - 0.5 if end == 0 else s1 + 0.5
        p, t = r.sample(s)
        arrive = -t if end == 0 else t  # direction of traffic arriving at the node on its right lane
        right = np.array([arrive[1], -arrive[0]])
        q = p + right * (r.half_w + r.sidewalk_w - 0.5)
        face = _yaw(-arrive)
        if signalized(L, node):
            _trafficlight(float(q[0]), float(q[1]), face, f"signal/{node}/{k}", out)
        elif stop_controlled(L, node):
            _sign(rng, float(q[0]), float(q[1]), face, out, "sign_stop", f"stop/{node}/{k}")
        elif rng.random() < 0.55:
            _sign(rng, float(q[0]), float(q[1]), face, out)


def _frontage(L: Layout, rng: np.random.Generator, out: list[G], occ: _Occupancy, parking: Parking) -> None:
    """Buildings, fences, walls, trees, lights and signs along both sides of every road.

    The passes run in a fixed order per kerb (buildings, furniture, guardrail, parking, then the
    road's junction signs) because they share the map's random stream: reordering them would move
    everything drawn after.
    """
    for k, r in enumerate(L.roads):
        s0, s1 = L.node_hw[r.a], r.length - L.node_hw[r.b]
        for side in (-1, 1):
            kerb = _Kerb(r, side, s0, s1)
            _buildings(rng, kerb, out, occ, parking)
            _furniture(rng, kerb, out)
            if r.zone == "industrial" and r.lanes > 1 and rng.random() < 0.5:  # guardrail along an arterial
                _guardrail(rng, kerb, out)
            if r.park:
                _curb_parking(kerb, parking, crossing_at(L, k, r.a), crossing_at(L, k, r.b))
        _junction_signs(L, k, s0, s1, rng, out)


def _fill(L: Layout, rng: np.random.Generator, out: list[G], occ: _Occupancy) -> None:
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
                     "water", (0.8, 0.9, 1.0, 1), SemanticClass.WATER))
        for bx in (wx0 - 6, wx1 + 6):  # embankment walls and a row of trees on each bank
            out.append(G("box", (1.0, (wy1 - wy0) / 2, 0.6), (bx, (wy0 + wy1) / 2, 0.3), 0.0,
                         f"wall|{int((wy1 - wy0) / 4)}x1", (0.85, 0.85, 0.8, 1), SemanticClass.WALL))
            for y in np.arange(wy0 + 10, wy1 - 10, 25.0):
                _tree(rng, float(bx + (8 if bx > wx1 else -8)), float(y + rng.uniform(-5, 5)), out, 1.3)


@lru_cache(maxsize=None)
def town_plan(town: int, area: str) -> Plan:
    """Every static geom of the town map (cached; fixed per town and area)."""
    L = town_layout(town, area)
    rng = np.random.default_rng(np.random.SeedSequence([MAP_SEEDS[town], AREAS[town].index(area), 1]))
    out: list[G] = []
    sidewalks: Sidewalks = []
    parking: Parking = []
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


def car_geoms(rng: np.random.Generator, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> list[G]:
    """A low-poly car (body, cabin, two wheel axles) centred at (x, y) on the ground, facing yaw."""
    L = rng.uniform(2.0, PARKED_HALF_LEN_M)
    W = rng.uniform(0.85, 0.95)
    colour = CAR_COLOURS[rng.integers(len(CAR_COLOURS))]
    colour = (*colour, 1.0)
    c, s = np.cos(yaw), np.sin(yaw)
    off = lambda dx: (x + c * dx, y + s * dx)
    out = [G("box", (L, W, 0.35), (*off(0.0), 0.7), yaw, "carbody|1x1", colour, SemanticClass.VEHICLE),
           G("box", (L * 0.5, W * 0.92, 0.3), (*off(-0.2), 1.33), yaw, "carbody|1x1", colour, SemanticClass.VEHICLE)]
    for dx in (L * 0.62, -L * 0.62):
        out.append(G("cylinder", (0.33, W + 0.02, 0), (*off(dx), 0.33), yaw, "tyre", (1, 1, 1, 1), SemanticClass.VEHICLE, np.pi / 2))
    return out


def parked_cars(plan: Plan, rng: np.random.Generator, fraction: float, max_cars: int = 90) -> list[G]:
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
