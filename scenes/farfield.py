"""The far field: a skyline and hills around the town, so the camera sees structure out to 1 km.

The town's own geoms end a few hundred metres from the camera; beyond them a real camera still
sees distant buildings and hills, and EventScape's depth runs to 1000 m. A few dozen large geoms
fill that band cheaply: a ring of skyline blocks (class building) just outside the town, and
hills (terrain, or vegetation where wooded) behind them, half sunk into the ground. Everything
lies outside the town's static bounding box, so nothing stands in a street. The result is a pure
function of (town, area, seed): its random stream is seeded from those alone.
"""

import numpy as np

from scenes.classes import SemanticClass
from scenes.layout import AREAS
from scenes.town import G, town_plan

__all__ = ["far_field", "N_SKYLINE", "N_HILLS"]

N_SKYLINE = 32  # blocks in the skyline ring
N_HILLS = 10
# per town style: (min, max) height of a skyline block (m), its facade textures
SKYLINE = {1: ((35.0, 160.0), ("facade_office", "facade_concrete", "facade_brick")),
           2: ((12.0, 45.0), ("facade_house", "facade_concrete")),
           3: ((20.0, 80.0), ("facade_industrial", "facade_concrete")),
           5: ((20.0, 110.0), ("facade_office", "facade_concrete", "facade_industrial"))}
FLOOR_M, BAY_M = 3.5, 4.0  # facade repeats: one texture tile per floor and bay
_TINTS = ((0.85, 0.85, 0.88), (0.8, 0.78, 0.72), (0.72, 0.76, 0.82), (0.9, 0.85, 0.78))


def _outside_box(c: np.ndarray, u: np.ndarray, bbox: tuple, clearance: float) -> float:
    """The distance along unit ``u`` from ``c`` at which a ray leaves ``bbox`` grown by ``clearance``."""
    lo = np.array(bbox[:2]) - clearance
    hi = np.array(bbox[2:]) + clearance
    with np.errstate(divide="ignore"):
        t = np.where(u > 0, (hi - c) / u, np.where(u < 0, (lo - c) / u, np.inf))
    return float(t.min())


def _skyline(rng: np.random.Generator, town: int, c: np.ndarray, bbox: tuple) -> list[G]:
    """Blocks on a ring around the town, each just past the bounding box in its direction, some a row deeper."""
    (h0, h1), facades = SKYLINE[town]
    out = []
    for k in range(N_SKYLINE):
        a = 2 * np.pi * (k + rng.uniform(0.2, 0.8)) / N_SKYLINE
        u = np.array([np.cos(a), np.sin(a)])
        w, d = rng.uniform(40, 110), rng.uniform(30, 70)
        h = h0 + (h1 - h0) * rng.random() ** 1.5
        # the block's corner reach is at most its half diagonal: clear the box by that, plus a street's width
        r = _outside_box(c, u, bbox, np.hypot(w, d) / 2 + 30.0) + rng.uniform(0, 220)
        p = c + u * r
        yaw = float(a + rng.uniform(-0.3, 0.3))
        tex = facades[int(rng.integers(len(facades)))]
        tint = _TINTS[int(rng.integers(len(_TINTS)))]
        out.append(G("box", (w / 2, d / 2, h / 2), (float(p[0]), float(p[1]), h / 2), yaw,
                     f"{tex}|{max(1, round((w + d) / 2 / BAY_M))}x{max(1, round(h / FLOOR_M))}", (*tint, 1.0),
                     SemanticClass.BUILDING))
    return out


def _hills(rng: np.random.Generator, c: np.ndarray, bbox: tuple) -> list[G]:
    """Broad ellipsoids centred on the ground behind the skyline: grass terrain, or wooded (vegetation)."""
    out = []
    for k in range(N_HILLS):
        a = 2 * np.pi * (k + rng.uniform(0, 1)) / N_HILLS
        u = np.array([np.cos(a), np.sin(a)])
        rx, ry, rz = rng.uniform(180, 380), rng.uniform(120, 260), rng.uniform(60, 170)
        r = _outside_box(c, u, bbox, max(rx, ry) + 120.0) + rng.uniform(0, 150)
        p = c + u * r
        wooded = rng.random() < 0.5
        mat, cls = ("foliage", SemanticClass.VEGETATION) if wooded else ("grass|0.02x0.02", SemanticClass.TERRAIN)
        tint = (0.55, 0.7, 0.5, 1.0) if wooded else (0.8, 0.9, 0.75, 1.0)
        out.append(G("ellipsoid", (rx, ry, rz), (float(p[0]), float(p[1]), 0.0), float(a), mat, tint, cls))
    return out


def far_field(town: int, area: str, seed: int) -> list[G]:
    """The far-field geoms of one sequence: skyline blocks then hills, all outside the town's bounding box."""
    bbox = town_plan(town, area).bbox
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & ((1 << 63) - 1), town, AREAS[town].index(area), 0xFA]))
    c = np.array([(bbox[0] + bbox[2]) / 2, (bbox[1] + bbox[3]) / 2])
    return _skyline(rng, town, c, bbox) + _hills(rng, c, bbox)
