"""Procedural textures: numpy + cv2 images encoded as PNG bytes for ``spec.assets``.

A texture is a pure function of its name and a variant number in ``range(BANK)``. A sequence's
textures are drawn from its seed: a material name carries a slot (``tex#slot``, from a hash of the
geom's position), and :func:`pick_variant` maps (the sequence's texture key, texture, slot) to one
variant of the bank. So neighbouring buildings and roads differ, sequences differ, and a process
makes at most ``BANK`` images of a name (cached). Images are BGR (cv2 order); MuJoCo decodes the PNG.

Names: ``kind`` or ``kind@params`` (a road cross-section, a night facade); see :data:`TEXTURES`.

Mapping notes (MuJoCo 4.0.1 classic renderer, measured): with ``texuniform=True`` a box's *top* face
tiles with a period of ``2 / texrepeat`` metres along local x (texture columns) and y (rows), anchored
at the face's -x, +y corner (row 0 on the +y edge); its *side* faces scale with the x/y half-sizes
instead of their own size, so vertical surfaces (facades, fences, walls) use ``texuniform=False``,
where ``texrepeat`` counts repeats per face, anchored at the face's top edge (a fractional repeat cuts
the bottom). Road textures (``road@...``) span the carriageway's full width once (v period
``2 * half_w``, texrepeat v ``1 / half_w``), so the wheel tracks lie where the lanes' wheels run, and
``ROAD_TILE_M`` along it: their texels are ~3 cm along the road and ~1 cm across, which matches the
foreshortening of a road seen from 1.5 m (MuJoCo's plain mipmaps pick the level of the longer
footprint axis, so square texels would blur the across-road detail first).
"""

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from scenes.layout import PARK_W

__all__ = ["TEXTURES", "FACADES", "LIT_AT_NIGHT", "BANK", "ROAD_TILE_M", "ASPHALT_TILE_M", "LINE_TILE_M", "KERB_TILE_M", "CELLS",
           "SHOP_UNITS", "SHOP_W", "NIGHT", "YELLOW", "Finish", "finish", "road_texture", "kind_of", "tile_cells", "uniform",
           "pick_variant", "image", "png", "hash_str"]

BANK = 6  # variants of each texture a sequence may pick from; a process makes at most this many per name
ROAD_TILE_M = 32.0  # length of road one road texture covers before it repeats
ASPHALT_TILE_M = 16.0  # period of the plain asphalt (junctions), square
LINE_TILE_M = 24.0  # length of lane line one line texture covers (four 6 m dash periods)
KERB_TILE_M = 8.0  # length of kerb one kerb texture covers
NIGHT = "@night"  # suffix of a facade's night look: dark walls, some windows lit, same layout as by day


def hash_str(s: str) -> int:
    """A stable (process-independent) 32-bit hash, unlike ``hash()`` with PYTHONHASHSEED."""
    h = 2166136261
    for ch in s.encode():
        h = ((h ^ ch) * 16777619) & 0xFFFFFFFF
    return h


def kind_of(name: str) -> str:
    """The generator of a texture name: the part before its first '@'."""
    return name.partition("@")[0]


def _field(rng: np.random.Generator, h: int, w: int, cells: list[tuple[float, float]], amps: list[float]) -> np.ndarray:
    """Multi-octave value noise of shape (h, w), tileable: octave k is a random grid of cells[k] = (rows, cols)
    cells, wrap-padded and resized (cubic), weighted by amps[k]. Not clipped."""
    out = np.zeros((h, w), np.float32)
    for (cy, cx), a in zip(cells, amps):
        cy, cx = max(1, int(round(cy))), max(1, int(round(cx)))
        g = np.pad(rng.uniform(-1, 1, (cy, cx)).astype(np.float32), ((0, 1), (0, 1)), mode="wrap")
        up = cv2.resize(g, (w + w // cx, h + h // cy), interpolation=cv2.INTER_CUBIC)
        out += a * up[:h, :w]
    return out


def _noise(rng: np.random.Generator, size: int, scales=(4, 16, 64), amps=(0.5, 0.3, 0.2)) -> np.ndarray:
    """Square noise in [-1, 1] with ``scales`` cells across per octave."""
    return np.clip(_field(rng, size, size, [(s, s) for s in scales], list(amps)), -1, 1)


def _gray(g: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.clip(g, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


# --- asphalt and what is painted on it ---------------------------------------------------------------

def _walk(rng: np.random.Generator, start: np.ndarray, step: np.ndarray, n: int, h: int, w: int) -> np.ndarray:
    """A crack's polyline: ``n`` steps of mean ``step`` (px, x/y) with sideways wander, clipped to the image."""
    pts = [start]
    for _ in range(n):
        d = step + rng.normal(0, 0.45, 2) * np.abs(step).max()
        pts.append(np.clip(pts[-1] + d, 0, (w - 1, h - 1)))
    return np.round(pts).astype(np.int32)


def _asphalt(rng: np.random.Generator, h: int, w: int, row_m: float, col_m: float, tracks: tuple = (),
            thermal: bool = False) -> np.ndarray:
    """Gray asphalt (float, 0-255) of h rows of ``row_m`` metres by w columns of ``col_m`` metres.

    Built in log intensity, as a camera sees contrast: mottling at 0.7-8 m (a few percent), the
    aggregate per texel (stones and voids, a few percent), repair patches (10-25% darker or lighter,
    with cut edges), cracks and sealed cracks, with ``thermal`` a few cracks across the whole width (rows:
    an aged road's transverse cracks), a transverse joint at column 0 (where one road box
    meets the next) and sometimes another, and darker, smoother wheel tracks centred on the rows in
    ``tracks`` (the tyres polish the aggregate and leave rubber).
    """
    py, px = 1.0 / row_m, 1.0 / col_m
    cells = [(h / (m * py), w / (m * px)) for m in (8.0, 2.5, 0.7, 0.25)]
    L = _field(rng, h, w, cells, [0.13, 0.12, 0.1, 0.09])
    grain = 0.06 * rng.standard_normal((h, w), dtype=np.float32)
    grain += cv2.GaussianBlur(0.16 * rng.standard_normal((h, w), dtype=np.float32), (0, 0), 1.2)  # stones of 2-4 cm
    u = rng.random((h, w), dtype=np.float32)
    grain[u < 0.05] += 0.22  # light stones
    grain[u > 0.98] -= 0.3  # voids
    rows = np.arange(h, dtype=np.float32)[:, None]
    wear = np.zeros((h, 1), np.float32)
    for t in tracks:
        wear = np.maximum(wear, np.exp(-0.5 * ((rows - t) / (0.22 * py)) ** 2))
    wear = wear * (0.75 + 0.25 * _field(rng, 1, w, [(1, w / (6 * px))], [1.0]))
    L += grain * (1 - 0.6 * wear) - 0.16 * wear
    marks = np.zeros((h, w), np.float32)
    for _ in range(int(rng.integers(3, 8))):  # repair patches, axis-aligned like utility cuts
        ph, pw = int(rng.uniform(0.6, 2.5) * py), int(rng.uniform(0.6, 3.5) * px)
        y0, x0 = int(rng.integers(0, max(1, h - ph))), int(rng.integers(4, max(5, w - pw - 4)))
        tone = rng.choice([-1, 1]) * rng.uniform(0.12, 0.3)
        patch = L[y0:y0 + ph, x0:x0 + pw]
        patch[:] = 0.4 * patch + tone + 0.03 * rng.standard_normal(patch.shape, dtype=np.float32)
        cv2.rectangle(marks, (x0, y0), (x0 + pw, y0 + ph), -0.3, 2)
    for _ in range(int(rng.integers(8, 20))):  # cracks, mostly along the road; some sealed with tar (wide, dark)
        sealed = rng.random() < 0.4
        ang = rng.normal(0, 0.35) + (np.pi / 2 if rng.random() < 0.25 else 0.0)
        step = np.array([np.cos(ang) * 0.4 * px, np.sin(ang) * 0.4 * py])
        pts = _walk(rng, rng.uniform((0, 0), (w, h)), step, int(rng.integers(4, 16)), h, w)
        cv2.polylines(marks, [pts], False, -0.4 if sealed else -0.6, 6 if sealed else 2)
    for _ in range(int(rng.integers(0, 4)) if thermal else 0):  # thermal cracks: across the whole width
        x = rng.uniform(0, w)
        pts = _walk(rng, np.array([x, 0.0]), np.array([0.0, 0.5 * py]), int(np.ceil(h / (0.5 * py))) + 2, h, w)
        cv2.polylines(marks, [pts], False, -0.5, 2)
    marks[:, :2] = -0.35  # the transverse joint where texture tiles (and road boxes) meet
    if rng.random() < 0.5:
        x = int(rng.integers(w // 4, 3 * w // 4))
        marks[:, x:x + 2] = -0.3
        L[:, x + 2:] += rng.uniform(-0.04, 0.04)  # the two pours differ in tone
    L += marks
    return 96.0 * np.exp(L, out=L)


def road_texture(lanes: int, lane_w: float, park: bool) -> str:
    """The texture name of a carriageway's cross-section (see the module notes for its mapping)."""
    return f"road@{lanes},{lane_w:g},{int(park)}"


def _road(name: str, rng: np.random.Generator) -> np.ndarray:
    """The whole width of a carriageway (rows, row 0 at its +y edge) by ROAD_TILE_M of its length (columns),
    with the wheel tracks of every driving lane (wheels 0.8 m either side of the lane's centre)."""
    lanes, lane_w, park = (float(v) for v in name.partition("@")[2].split(","))
    half_w = lanes * lane_w + (PARK_W if park else 0.0)
    h, w = 512, 1024
    row_m = 2 * half_w / h
    centres = [s * (k + 0.5) * lane_w for k in range(int(lanes)) for s in (-1, 1)]
    tracks = tuple((half_w - (c + d)) / row_m for c in centres for d in (-0.8, 0.8))
    return _gray(_asphalt(rng, h, w, row_m, ROAD_TILE_M / w, tracks, thermal=True))


def _plain_asphalt(name: str, rng: np.random.Generator) -> np.ndarray:
    n = 512
    return _gray(_asphalt(rng, n, n, ASPHALT_TILE_M / n, ASPHALT_TILE_M / n))


def _paint_cover(rng: np.random.Generator, h: int, w: int, col_m: float, wear: float) -> np.ndarray:
    """Where worn paint still covers (bool, h x w): ragged edges along the rows' ends and worn-off patches."""
    rows = np.abs(np.arange(h, dtype=np.float32)[:, None] - (h - 1) / 2)
    edge = h / 2 - 1.0 - 1.5 * np.abs(_field(rng, 1, w, [(1, w * col_m / 0.3), (1, w * col_m / 0.05)], [1.0, 0.6]))
    worn = _field(rng, h, w, [(2, w * col_m / 0.8), (4, w * col_m / 0.15)], [1.0, 0.5])
    return (rows < edge) & (worn > wear - 1.0)


YELLOW = "@yellow"  # suffix of a line texture painted yellow (the paint's colour is in the image, so wear shows asphalt)
PAINT_BGR = {"": (230.0, 230.0, 230.0), YELLOW: (60.0, 180.0, 220.0)}


def _line(name: str, rng: np.random.Generator) -> np.ndarray:
    """A lane line's full width (rows) by LINE_TILE_M of its length (columns): paint (white, or yellow for a name
    ending in YELLOW) faded by a slow factor, worn in patches down to the gray asphalt, with ragged edges; a
    ``line_dashed`` has 3 m dashes with 3 m gaps, each dash worn differently. Lines draw with a white rgba."""
    h, w = 32, 1024
    col_m = LINE_TILE_M / w
    cover = _paint_cover(rng, h, w, col_m, rng.uniform(0.0, 0.35))
    if kind_of(name) == "line_dashed":
        x = (np.arange(w) * col_m + rng.normal(0, 0.02, w)) % 6.0
        cover &= (x < 3.0)[None, :]
    fade = (0.88 + 0.12 * _field(rng, 1, w, [(1, 5)], [1.0])) * (1 + rng.normal(0, 0.04, (h, w)))
    paint = fade[..., None] * np.asarray(PAINT_BGR[YELLOW if name.endswith(YELLOW) else ""], np.float32)
    under = 96 * (1 + rng.normal(0, 0.06, (h, w, 1)))
    return np.clip(np.where(cover[..., None], paint, under), 0, 255).astype(np.uint8)


def _crosswalk(name: str, rng: np.random.Generator) -> np.ndarray:
    """4 m of asphalt with 0.5 m stripes every metre along the columns: ragged stripe edges, paint worn in patches."""
    n, px_m = 256, 4.0 / 256
    g = _asphalt(rng, n, n, px_m, px_m)
    x = np.arange(n)[None, :] * px_m + 0.03 * _field(rng, n, 1, [(n * px_m / 0.2, 1)], [1.0])
    worn = _field(rng, n, n, [(5, 5), (24, 24)], [1.0, 0.5]) < -0.45
    paint = (x % 1.0 < 0.5) & ~worn
    return _gray(np.where(paint, 228 * (1 + rng.normal(0, 0.04, (n, n))), g))


# --- sidewalks and kerbs -------------------------------------------------------------------------------

def _slabs(rng: np.random.Generator, h: int, w: int, px_m: float, slab_m: tuple[float, float], base: float,
           tone: float) -> np.ndarray:
    """Gray (float) of slabs slab_m (along rows, along columns) in metres with dark joints, a tone per slab,
    mottling, grain and a few cracked slabs; ``px_m`` metres per texel."""
    sy, sx = (max(2, int(round(s / px_m))) for s in slab_m)
    ny, nx = -(-h // sy), -(-w // sx)
    per = np.kron(rng.normal(0, tone, (ny, nx)), np.ones((sy, sx)))[:h, :w]
    L = per + _field(rng, h, w, [(h * px_m / 3, w * px_m / 3), (h * px_m / 0.6, w * px_m / 0.6)], [0.05, 0.03])
    L += rng.normal(0, 0.03, (h, w))
    marks = np.zeros((h, w), np.float32)
    for _ in range(int(rng.integers(2, 6))):  # cracked slabs
        y, x = int(rng.integers(0, ny)) * sy, int(rng.integers(0, nx)) * sx
        pts = _walk(rng, np.array([x, y + rng.uniform(0, sy)]), np.array([sx / 4, rng.normal(0, sy / 8)]), 4, h, w)
        cv2.polylines(marks, [pts], False, -0.3, 1)
    for _ in range(int(rng.integers(3, 9))):  # stains and gum
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        r = int(rng.uniform(0.02, 0.25) / px_m)
        cv2.circle(marks, c, max(1, r), float(-rng.uniform(0.08, 0.2)), -1)
    marks[::sy, :] = -0.4
    marks[:, ::sx] = -0.4
    marks[1::sy, :] = np.minimum(marks[1::sy, :], -0.15)
    return base * np.exp(L + marks)


def _sidewalk(name: str, rng: np.random.Generator) -> np.ndarray:
    """8 m square of paving slabs (a size per variant), their rows aligned to the strip's +y edge."""
    n, tile = 512, 8.0
    slab = [(0.5, 0.5), (0.8, 0.8), (0.5, 1.0), (1.0, 1.0)][int(rng.integers(4))]
    return _gray(_slabs(rng, n, n, tile / n, slab, 168.0, 0.07))


def _kerb(name: str, rng: np.random.Generator) -> np.ndarray:
    """The kerb's width (rows) by KERB_TILE_M of its length: 1 m stones with joints, chipped arrises."""
    h, w = 32, 512
    g = _slabs(rng, h, w, KERB_TILE_M / w, (1.0, 1.0), 178.0, 0.08)
    g[:2] *= np.exp(rng.uniform(-0.25, 0, (2, w)))
    return _gray(g)


def _concrete(name: str, rng: np.random.Generator) -> np.ndarray:
    n = 128
    g = 160 + 25 * _noise(rng, n, (4, 16, 64), (0.3, 0.3, 0.4))
    g[:, ::32] -= 50  # expansion joints
    return _gray(g)


# --- vertical surfaces (one tile per repeat, texuniform off) ---------------------------------------

CELL = 96  # texels per bay and per floor of a facade
CELLS = 4  # a facade texture is CELLS bays by CELLS floors, so windows vary within a building

# style: wall gray, window box in a cell (x0, y0, x1, y1), frame BGR, frame width, sill, spandrel band
_FACADE = {
    "brick": dict(wall=150, box=(24, 18, 72, 74), frame=(205, 205, 210), fw=3, sill=True, band=0),
    "office": dict(wall=118, box=(5, 8, 91, 80), frame=(72, 72, 78), fw=3, sill=False, band=14),
    "concrete": dict(wall=190, box=(18, 22, 78, 70), frame=(150, 150, 150), fw=3, sill=True, band=6),
    "house": dict(wall=205, box=(30, 24, 66, 68), frame=(245, 245, 245), fw=3, sill=True, band=0),
    "industrial": dict(wall=165, box=(12, 8, 84, 26), frame=(110, 110, 110), fw=2, sill=False, band=0),
}


def _wall_of(style: str, rng: np.random.Generator, n: int) -> np.ndarray:
    """The wall's gray (float, n x n) by style, with weathering at the scale of the whole tile."""
    x, y = np.arange(n)[None, :], np.arange(n)[:, None]
    if style == "brick":  # 15 cm courses, half-bond, a tone per brick, light mortar
        course = y // 4
        brick = (x + 4 * (course % 2)) // 8
        g = 150 * np.exp(rng.normal(0, 0.07, (n // 4 + 1, n // 8 + 2))[course, brick])
        g = np.where((y % 4 == 0) | ((x + 4 * (course % 2)) % 8 == 0), 0.85 * g, g)
    elif style == "house":
        g = 205 - 40 * (y % 12 == 0) - 15 * (y % 12 == 1)
    elif style == "industrial":  # corrugated metal
        g = 165 + 30 * np.sin(x * 2 * np.pi / 10.0)
    elif style == "concrete":  # precast panels, a joint each floor and bay
        g = 190 * np.exp(np.kron(rng.normal(0, 0.04, (CELLS, CELLS)), np.ones((CELL, CELL))))
        g = np.where((x % CELL < 2) | (y % CELL < 2), 0.75 * g, g)
    else:
        g = np.full((n, n), float(_FACADE[style]["wall"]))
    return g * np.exp(_field(rng, n, n, [(2, 2), (8, 8), (32, 32)], [0.06, 0.04, 0.03]))


def _window(rng: np.random.Generator, h: int, w: int, night: bool, lit: bool) -> np.ndarray:
    """One window's glass (BGR float): sky reflection by day with blinds and curtains; at night lit warm or dark."""
    t = np.linspace(0, 1, h)[:, None, None]
    if night:
        if not lit:
            return np.full((h, w, 3), 14.0) * rng.uniform(0.7, 1.3)
        warm = np.array([rng.uniform(80, 150), rng.uniform(170, 215), 255.0]) * rng.uniform(0.75, 1.0)
        glass = warm[None, None] * (1.0 - 0.25 * t)
    else:
        base = np.array([115, 95, 80], float) * rng.uniform(0.55, 1.15)
        glass = base[None, None] * (0.75 + 0.55 * t)
    blind = int(rng.uniform(0, 0.6) * h) if rng.random() < 0.5 else 0
    glass[:blind] = glass[:blind] * 0.35 + (0.65 * 190 if not night else 0.65 * glass[:blind])
    if rng.random() < 0.35:  # curtains at the sides
        cw = int(rng.uniform(0.12, 0.3) * w)
        tone = rng.uniform(0.4, 0.9)
        glass[:, :cw] *= tone
        glass[:, w - cw:] *= tone
    return glass + rng.normal(0, 4, (h, w, 1))


def _facade(name: str, rng: np.random.Generator) -> np.ndarray:
    """CELLS x CELLS bays and floors of a style (from the name): wall, frames, mullions, sills with their
    shadow, a spandrel or floor band, and windows that differ one from the next (blinds, curtains, tone).
    The night look (name ending in NIGHT) has the same layout: a dark wall, a share of the windows lit."""
    night = name.endswith(NIGHT)
    style = kind_of(name).split("_", 1)[1]
    p, n = _FACADE[style], CELL * CELLS
    wall = _wall_of(style, rng, n)
    img = np.repeat(wall[..., None], 3, -1)
    lit_share = rng.uniform(0.25, 0.55)
    x0, y0, x1, y1 = p["box"]
    fw, frame = p["fw"], np.asarray(p["frame"], float)
    for r in range(CELLS):
        for c in range(CELLS):
            oy, ox = r * CELL, c * CELL
            if p["band"]:  # spandrel / floor band at the foot of each floor
                img[oy + CELL - p["band"]:oy + CELL, ox:ox + CELL] *= 0.7
            if style == "industrial" and rng.random() < 0.4:
                continue  # blank bay
            lit = rng.random() < lit_share
            img[oy + y0 - fw:oy + y1 + fw, ox + x0 - fw:ox + x1 + fw] = frame
            img[oy + y0:oy + y1, ox + x0:ox + x1] = _window(rng, y1 - y0, x1 - x0, night, lit)
            xm = ox + (x0 + x1) // 2
            img[oy + y0:oy + y1, xm - 1:xm + 1] = frame  # mullion
            if style in ("office", "concrete"):
                ym = oy + (y0 + y1) // 2
                img[ym - 1:ym + 1, ox + x0:ox + x1] = frame
            if p["sill"]:
                sy = oy + y1 + fw
                img[sy:sy + 4, ox + x0 - fw - 3:ox + x1 + fw + 3] = min(255.0, 1.25 * wall[sy:sy + 4, ox + x0].mean())
                img[sy + 4:sy + 7, ox + x0 - fw - 3:ox + x1 + fw + 3] *= 0.55  # its shadow
                streak = img[sy + 7:sy + 30, ox + x0:ox + x1]  # rain streaks below the sill
                streak *= np.linspace(0.85, 1.0, len(streak))[:, None, None]
    if night:
        glass = np.zeros((n, n), bool)
        for r in range(CELLS):
            for c in range(CELLS):
                glass[r * CELL + y0:r * CELL + y1, c * CELL + x0:c * CELL + x1] = True
        img = np.where(glass[..., None], img, img * 0.1)
    return np.clip(img, 0, 255).astype(np.uint8)


# --- street level: shop fronts and doors (one thin box in front of a building's ground floor) -------------

SHOP_UNITS = 4  # a shop-front texture is SHOP_UNITS shops side by side (one ground floor high)
SHOP_W, SHOP_H = 192, 128  # texels of one shop (about 6 m by one floor: 3 cm texels)
# fascia (sign band) colours, BGR: dark green, red, navy, black, cream, wood, teal, plum
_FASCIA = [(40, 70, 25), (35, 35, 150), (80, 40, 20), (25, 25, 25), (200, 225, 235), (45, 80, 120), (110, 110, 30), (70, 30, 80)]


def _glass(rng: np.random.Generator, h: int, w: int, night: bool) -> np.ndarray:
    """Display-window glass (BGR float): by day the sky's reflection over a dim interior with goods in it (shelves,
    racks, a poster); at night a lit interior with the goods dark against it."""
    t = np.linspace(0, 1, h)[:, None, None]
    warm, dim = rng.uniform((110, 175), (200, 235)), rng.uniform(0.6, 1.2)  # both drawn: day and night share a layout
    inside = np.array([warm[0], warm[1], 255.0]) if night else np.array([70, 62, 55]) * dim
    img = np.broadcast_to(inside * (1.0 - 0.2 * t), (h, w, 3)).copy()
    for _ in range(int(rng.integers(3, 9))):  # goods: dark blocks on the lower two thirds
        gw, gh = int(rng.uniform(0.08, 0.35) * w), int(rng.uniform(0.1, 0.4) * h)
        x, y = int(rng.integers(0, max(1, w - gw))), int(rng.integers(h // 3, max(h // 3 + 1, h - gh)))
        tone = rng.uniform(0.25, 0.9, 3) * (0.6 if night else 1.0)
        img[y:y + gh, x:x + gw] *= tone
    if not night:  # the sky's reflection, brightest at the top
        img = 0.55 * img + (0.45 * (0.9 - 0.4 * t)) * np.array([205, 185, 165], float)
    if rng.random() < 0.4:  # a poster on the glass
        pw, ph = int(rng.uniform(0.15, 0.3) * w), int(rng.uniform(0.2, 0.35) * h)
        x, y = int(rng.integers(0, max(1, w - pw))), int(rng.integers(h // 6, max(h // 6 + 1, h // 2)))
        img[y:y + ph, x:x + pw] = rng.uniform(60, 240, 3)
    return img + rng.normal(0, 3, (h, w, 1))


def _lettering(rng: np.random.Generator, img: np.ndarray, y0: int, y1: int, x0: int, x1: int, colour: np.ndarray) -> None:
    """A shop's name as blocks of letters (no real text: the face may be mirrored) centred in the band rows y0:y1."""
    lh = max(3, int((y1 - y0) * rng.uniform(0.55, 0.75)))
    words = [int(rng.integers(2, 8)) for _ in range(int(rng.integers(1, 4)))]
    lw, gap = max(2, int(lh * rng.uniform(0.5, 0.75))), max(1, lh // 4)
    width = sum(n * (lw + gap) for n in words) + 2 * lw * (len(words) - 1)
    x = x0 + max(0, (x1 - x0 - width) // 2)
    y = y0 + (y1 - y0 - lh) // 2
    for n in words:
        for _ in range(n):
            if x + lw > x1:
                return
            top = y + (lh // 3 if rng.random() < 0.25 else 0)  # lower-case letters are shorter
            img[top:y + lh, x:x + lw] = colour
            if rng.random() < 0.6:  # a counter (the hole in o, a, e) keeps blocks from reading as bars
                img[top + (y + lh - top) // 3:y + lh - (y + lh - top) // 3, x + lw // 3:x + lw - lw // 3] = img[y0, x0]
            x += lw + gap
        x += 2 * lw


def _shop(rng: np.random.Generator, night: bool) -> tuple[np.ndarray, np.ndarray]:
    """One shop (SHOP_H x SHOP_W, BGR float) and where it glows at night (bool): pilasters, a fascia with the shop's
    name, sometimes an awning, display windows split by mullions over a stall riser, and a door (glazed or solid);
    one shop in eight is shuttered."""
    h, w = SHOP_H, SHOP_W
    stone = rng.uniform(120, 210) * np.array([1.0, rng.uniform(0.95, 1.05), rng.uniform(1.0, 1.12)])
    img = np.broadcast_to(stone, (h, w, 3)) * np.exp(_field(rng, h, w, [(2, 3), (8, 12)], [0.05, 0.04]))[..., None]
    glow = np.zeros((h, w), bool)
    band, pier, riser = int(rng.uniform(0.15, 0.23) * h), int(rng.uniform(0.03, 0.06) * w), int(rng.uniform(0.06, 0.12) * h)
    fascia = np.asarray(_FASCIA[int(rng.integers(len(_FASCIA)))], float)
    img[2:band] = fascia * rng.uniform(0.85, 1.1)
    img[band - 2:band] *= 0.5  # the fascia's lower edge and its shadow
    ink = np.full(3, 245.0) if fascia.mean() < 120 else np.array([30, 30, 30], float)
    if rng.random() < 0.3:
        ink = np.array([60, 190, 230], float)  # gold leaf
    _lettering(rng, img, 2, band - 2, pier + 4, w - pier - 4, ink)
    glow[2:band - 2, pier:w - pier] = (np.abs(img[2:band - 2, pier:w - pier] - ink).sum(-1) < 1) & (ink.mean() > 100)
    top = band + 2
    if rng.random() < 0.3:  # an awning: stripes, shaded to its lower edge, with a scalloped hem
        ah = int(rng.uniform(0.1, 0.16) * h)
        stripe = np.where((np.arange(w) // int(rng.integers(6, 14))) % 2 == 0, 1.0, 0.0)[None, :, None]
        c0, c1 = rng.uniform(40, 220, 3), np.full(3, rng.uniform(200, 240))
        img[top:top + ah] = (stripe * c0 + (1 - stripe) * c1) * np.linspace(1.0, 0.7, ah)[:, None, None]
        top += ah + 1
    frame = np.full(3, rng.choice([30.0, 60.0, 200.0, 110.0]))
    x0, x1, y1 = pier, w - pier, h - riser
    door_w = int(rng.uniform(0.16, 0.22) * w)
    door_x = int(rng.choice([x0 + 2, (w - door_w) // 2, x1 - door_w - 2]))
    if rng.random() < 1 / 8:  # shuttered: a roller shutter over the whole opening
        ribs = 0.85 + 0.15 * np.sin(np.arange(h - top) * 2 * np.pi / 4.0)[:, None, None]
        img[top:h, x0:x1] = rng.uniform(120, 190) * ribs
        img[top:top + 4, x0:x1] *= 0.6  # the shutter box
        return img, glow
    img[top:y1, x0:x1] = frame
    img[y1:h, x0:x1] *= 0.7  # stall riser
    panes = int(rng.integers(1, 4))
    for a, b in ((x0 + 3, door_x - 3), (door_x + door_w + 3, x1 - 3)):
        if b - a < 8:
            continue
        img[top + 3:y1 - 2, a:b] = _glass(rng, y1 - 2 - top - 3, b - a, night)
        glow[top + 3:y1 - 2, a:b] = True
        for k in range(1, panes):  # mullions
            xm = a + k * (b - a) // panes
            img[top + 3:y1 - 2, xm - 1:xm + 1] = frame
    dt = h - int(0.62 * h)  # the door is about 2.2 m of a 3.5 m floor
    img[top:h, door_x - 2:door_x + door_w + 2] = frame
    if rng.random() < 0.7:  # glazed door with a transom above and a push bar
        if dt - top > 12:
            img[top + 3:dt - 3, door_x:door_x + door_w] = _glass(rng, dt - 3 - top - 3, door_w, night)
        img[dt:h - 4, door_x + 3:door_x + door_w - 3] = _glass(rng, h - 4 - dt, door_w - 6, night)
        glow[top + 3:h - 4, door_x:door_x + door_w] = True
        img[dt + (h - dt) // 2:dt + (h - dt) // 2 + 2, door_x + 4:door_x + door_w - 4] = 200
    else:  # solid door
        img[dt:h, door_x:door_x + door_w] = rng.uniform(40, 150, 3)
        img[dt + 4:h - 4, door_x + 4:door_x + door_w - 4] *= 0.85
    return img, glow


def _shopfront(name: str, rng: np.random.Generator) -> np.ndarray:
    """SHOP_UNITS shops side by side, a floor high, each drawn on its own; at night (name ending in NIGHT) the shop
    windows and the lit letters glow and the rest is dark."""
    night = name.endswith(NIGHT)
    shops = [_shop(rng, night) for _ in range(SHOP_UNITS)]
    img, glow = np.concatenate([s[0] for s in shops], 1), np.concatenate([s[1] for s in shops], 1)
    img = img * np.linspace(1.0, 0.85, SHOP_H)[:, None, None]  # grime towards the pavement
    if night:
        img = np.where(glow[..., None], img, img * 0.1)
    return np.clip(img, 0, 255).astype(np.uint8)


def _door_house(name: str, rng: np.random.Generator) -> np.ndarray:
    """A house's front door in its frame (1.1 m by 2.2 m, light: the geom's rgba paints it): raised panels, or a
    glazed top, with a handle and a worn kick plate."""
    h, w = 128, 64
    img = np.full((h, w, 3), 225.0) * (1 + rng.normal(0, 0.02, (h, w, 1)))
    img[:, :5] = img[:, -5:] = img[:4] = 250.0  # frame
    img[:, 5:7] *= 0.6  # the frame's inner shadow
    rows, cols = [(10, 50), (56, 86), (92, 120)], [(12, 30), (34, 52)]
    glazed = rng.random() < 0.4
    for r, (y0, y1) in enumerate(rows):
        for x0, x1 in cols:
            if glazed and r == 0:
                sky = np.linspace(1.3, 0.8, y1 - y0)[:, None, None]  # the sky's reflection, brighter at the top
                img[y0:y1, x0:x1] = np.array([110, 95, 80]) * rng.uniform(0.5, 1.0) * sky
                continue
            img[y0:y0 + 2, x0:x1] *= 0.7  # raised panel: shadow above, light below
            img[y1 - 2:y1, x0:x1] *= 1.1
            img[y0:y1, x0:x0 + 2] *= 0.8
    img[68:74, 50:55] = (60, 110, 150) if rng.random() < 0.5 else (50, 50, 50)  # brass or black handle
    img[h - 10:] *= 0.8
    return np.clip(img, 0, 255).astype(np.uint8)


def _door_industrial(name: str, rng: np.random.Generator) -> np.ndarray:
    """A loading door in its steel frame (light: the geom's rgba paints it): a roller shutter's fine ribs, or a
    sectional door's panels with a row of windows; hazard stripes on the jambs sometimes, dirt near the ground."""
    n = 192
    y = np.arange(n, dtype=np.float32)[:, None]
    if rng.random() < 0.5:
        g = 205 + 18 * np.sin(y * 2 * np.pi / rng.uniform(4.0, 6.0))
    else:
        sec = n // int(rng.integers(4, 7))
        g = np.where(y % sec < 2, 150.0, 215.0) + 8 * np.sin(y * 2 * np.pi / 8.0)
    stain = np.exp(_field(rng, n, n, [(3, 3), (12, 12)], [0.05, 0.04]))
    img = np.repeat((np.broadcast_to(g, (n, n)) * stain)[..., None], 3, -1)
    if rng.random() < 0.4:  # windows in the second section
        for x in range(24, n - 24, 36):
            img[38:54, x:x + 24] = (70, 60, 50)
    img *= np.linspace(1.0, 0.75, n)[:, None, None] ** 2  # dirt and tyre marks near the floor
    img[:, :10] = img[:, -10:] = img[:8] = 95.0  # steel frame
    if rng.random() < 0.5:  # hazard stripes on the jambs
        diag = ((np.arange(n)[:, None] + np.arange(10)[None, :]) // 10) % 2 == 0
        for sl in (slice(0, 10), slice(n - 10, n)):
            img[n // 2:, sl] = np.where(diag[n // 2:, :, None], (20, 190, 235), (25, 25, 25))
    return np.clip(img, 0, 255).astype(np.uint8)


def _grass(name: str, rng: np.random.Generator) -> np.ndarray:
    n = 256
    g = _noise(rng, n, (4, 16, 64, 128), (0.3, 0.3, 0.2, 0.2))
    img = np.empty((n, n, 3), np.float32)
    img[..., 0] = 40 + 20 * g
    img[..., 1] = 115 + 45 * g
    img[..., 2] = 70 + 30 * g
    blades = rng.random((n, n)) < 0.08
    img[blades] *= rng.uniform(0.6, 1.4, (blades.sum(), 1))
    return np.clip(img, 0, 255).astype(np.uint8)


def _dirt(name: str, rng: np.random.Generator) -> np.ndarray:
    n = 256
    g = _noise(rng, n, (8, 32, 128), (0.4, 0.3, 0.3))
    img = np.stack([85 + 25 * g, 115 + 30 * g, 130 + 30 * g], -1)
    pebbles = rng.random((n, n)) < 0.03
    img[pebbles] = rng.uniform(60, 200, (pebbles.sum(), 1))
    return np.clip(img, 0, 255).astype(np.uint8)


def _water(name: str, rng: np.random.Generator) -> np.ndarray:
    n = 256
    g = _noise(rng, n, (4, 16, 64), (0.3, 0.4, 0.3))
    y = np.arange(n)[:, None]
    g += 0.3 * np.sin(y / 3.0 + 4 * g)
    return np.clip(np.stack([120 + 40 * g, 85 + 25 * g, 40 + 15 * g], -1), 0, 255).astype(np.uint8)


def _bark(name: str, rng: np.random.Generator) -> np.ndarray:
    n = 64
    g = _noise(rng, n, (4, 16), (0.5, 0.5))
    g = cv2.resize(g[:, :16], (n, n))  # vertical streaks
    return np.clip(np.stack([45 + 20 * g, 70 + 25 * g, 95 + 30 * g], -1), 0, 255).astype(np.uint8)


def _foliage(name: str, rng: np.random.Generator) -> np.ndarray:
    n = 128
    img = np.zeros((n, n, 3), np.uint8)
    img[:] = (35, 80, 45)
    for _ in range(500):
        c = rng.integers(0, n, 2)
        v = rng.uniform(0.5, 1.6)
        cv2.circle(img, (int(c[0]), int(c[1])), int(rng.integers(2, 6)), (int(35 * v), int(105 * v), int(55 * v)), -1)
    return img


def _hedge(name: str, rng: np.random.Generator) -> np.ndarray:
    return cv2.resize(_foliage(name, rng), (64, 64))


def _fence(name: str, rng: np.random.Generator) -> np.ndarray:
    n = 64
    img = np.full((n, n, 3), 200, np.uint8)
    img[:, :] = (150, 175, 195)
    for k in range(0, n, 16):  # wooden slats, dark gaps
        img[:, k:k + 3] = (50, 60, 70)
    img[8:12, :] = (90, 105, 120)
    img[52:56, :] = (90, 105, 120)
    noise = rng.normal(0, 8, (n, n, 1))
    return np.clip(img + noise, 0, 255).astype(np.uint8)


def _wall(name: str, rng: np.random.Generator) -> np.ndarray:
    n = 128
    g = 150 + 20 * _noise(rng, n, (4, 16, 64), (0.3, 0.3, 0.4))
    for r in range(0, n, 32):  # concrete blocks
        g[r:r + 2, :] = 95
        off = 32 if (r // 32) % 2 else 0
        g[r:r + 32, off::64] = 95
    return _gray(g)


def _metal(name: str, rng: np.random.Generator) -> np.ndarray:
    n = 64
    g = 170 + 20 * _noise(rng, n, (4, 16), (0.5, 0.5))
    g[28:36, :] -= 50
    return _gray(g)


def _carbody(name: str, rng: np.random.Generator) -> np.ndarray:
    """Car side: paint (white, tinted by rgba) with a dark window band, door seams and wheels arches."""
    img = np.full((64, 128, 3), 230, np.uint8)
    img[4:26, 18:110] = (40, 35, 30)  # windows
    img[4:26, 62:66] = 200  # B pillar
    cv2.line(img, (62, 26), (62, 60), (120, 120, 120), 1)
    cv2.line(img, (100, 26), (100, 58), (120, 120, 120), 1)
    cv2.circle(img, (26, 64), 14, (25, 25, 25), -1)
    cv2.circle(img, (102, 64), 14, (25, 25, 25), -1)
    img[40:44, :] = (170, 170, 170)
    return img


def _tyre(name: str, rng: np.random.Generator) -> np.ndarray:
    img = np.full((32, 32, 3), 25, np.uint8)
    cv2.circle(img, (16, 16), 9, (150, 150, 150), -1)
    cv2.circle(img, (16, 16), 3, (60, 60, 60), -1)
    return img


def _person(name: str, rng: np.random.Generator) -> np.ndarray:
    img = np.zeros((64, 32, 3), np.uint8)
    img[:30] = (230, 230, 230)  # shirt (tinted)
    img[30:] = (110, 70, 45)  # trousers
    img[30:, 15:17] = (60, 40, 25)
    return img


def _sign(name: str, rng: np.random.Generator) -> np.ndarray:
    kind = name.split("_", 1)[1]
    img = np.full((128, 128, 3), 235, np.uint8)
    if kind == "stop":
        img[:] = (40, 40, 200)
        pts = np.array([[40, 8], [88, 8], [120, 40], [120, 88], [88, 120], [40, 120], [8, 88], [8, 40]], np.int32)
        cv2.polylines(img, [pts], True, (255, 255, 255), 6)
        cv2.putText(img, "STOP", (14, 80), cv2.FONT_HERSHEY_SIMPLEX, 1.3, (255, 255, 255), 4)
    elif kind == "limit":
        cv2.circle(img, (64, 64), 56, (40, 40, 210), 14)
        cv2.putText(img, "30", (28, 84), cv2.FONT_HERSHEY_SIMPLEX, 2.0, (20, 20, 20), 6)
    elif kind == "yield":
        img[:] = (235, 235, 235)
        cv2.polylines(img, [np.array([[8, 12], [120, 12], [64, 116]], np.int32)], True, (40, 40, 210), 14)
    else:  # blue direction sign
        img[:] = (150, 80, 20)
        cv2.arrowedLine(img, (20, 64), (108, 64), (255, 255, 255), 12, tipLength=0.4)
    return img


def _signal(name: str, rng: np.random.Generator) -> np.ndarray:
    """A traffic-light lamp's lens: flat white, so the geom's rgba (written by the driver) is its colour."""
    return np.full((4, 4, 3), 255, np.uint8)


def _roof(name: str, rng: np.random.Generator) -> np.ndarray:
    n = 64
    g = 110 + 25 * _noise(rng, n, (4, 16), (0.5, 0.5))
    g[::8, :] -= 30
    return _gray(g)


FACADES = ("facade_brick", "facade_office", "facade_concrete", "facade_house", "facade_industrial")
LIT_AT_NIGHT = (*FACADES, "shopfront")  # textures with a NIGHT look (windows lit), glowing when the weather lights them

# kind -> (generator(name, rng), uniform): uniform textures are world-scaled (flat surfaces), others per face.
TEXTURES = {
    "road": (_road, True),
    "asphalt": (_plain_asphalt, True),
    "line_solid": (_line, True),
    "line_dashed": (_line, True),
    "crosswalk": (_crosswalk, True),
    "sidewalk": (_sidewalk, True),
    "kerb": (_kerb, True),
    "concrete": (_concrete, True),
    "grass": (_grass, True),
    "dirt": (_dirt, True),
    "water": (_water, True),
    "foliage": (_foliage, False),
    "hedge": (_hedge, False),
    "bark": (_bark, False),
    "fence": (_fence, False),
    "wall": (_wall, False),
    "metal": (_metal, False),
    "carbody": (_carbody, False),
    "tyre": (_tyre, False),
    "person": (_person, False),
    "roof": (_roof, True),
    "signal": (_signal, False),
    "sign_stop": (_sign, False),
    "sign_limit": (_sign, False),
    "sign_yield": (_sign, False),
    "sign_arrow": (_sign, False),
    "shopfront": (_shopfront, False),
    "door_house": (_door_house, False),
    "door_industrial": (_door_industrial, False),
    **{f: (_facade, False) for f in FACADES},
}


def tile_cells(name: str) -> tuple[int, int]:
    """How many cells (bays x floors, shops x 1) one tile of texture ``name`` holds; (1, 1) for most."""
    kind = kind_of(name)
    return (CELLS, CELLS) if kind in FACADES else (SHOP_UNITS, 1) if kind == "shopfront" else (1, 1)


def uniform(name: str) -> bool:
    """Whether texture ``name`` maps world-scaled (texuniform) or per face."""
    return TEXTURES[kind_of(name)][1]


def pick_variant(key: int, name: str, slot: int) -> int:
    """The variant (in range(BANK)) that a sequence's texture ``key`` gives ``slot`` of texture ``name``:
    a hash, so it does not depend on the order in which materials are made."""
    return int(np.random.SeedSequence([key, hash_str(name), slot]).generate_state(1)[0] % BANK)


# --- the material side of the weather ------------------------------------------------------------------

@dataclass(frozen=True)
class Finish:
    """How a material looks under a weather: the texture drawn, the wet darkening of its image (0: none),
    and the material's specular, shininess and emission."""

    texture: str
    darken: float
    specular: float
    shininess: float
    emission: float


# How much a fully wet surface darkens (dark texels most, so paint keeps its brightness and gains contrast).
WET_DARKEN = {"road": 0.5, "asphalt": 0.5, "crosswalk": 0.5, "sidewalk": 0.35, "kerb": 0.3, "concrete": 0.3}
DRY_SPECULAR, DRY_SHININESS = 0.05, 0.1
WET_SPECULAR, WET_SHININESS = 0.5, 0.7  # a wet surface's gain at wet = 1
NIGHT_EMISSION = 1.0  # lit windows glow at their texture's colour, unlit by any light


def finish(tex: str, weather: dict) -> Finish:
    """The one table of weather on materials: with ``lit_windows`` a facade or shop front takes its night texture
    and glows; with ``wet`` > 0 (quantised to quarters, so a process makes few images) roads, sidewalks and
    kerbs darken and turn specular; everything else is as in dry daylight."""
    kind = kind_of(tex)
    if weather.get("lit_windows", False) and kind in LIT_AT_NIGHT:
        return Finish(tex + NIGHT, 0.0, DRY_SPECULAR, DRY_SHININESS, NIGHT_EMISSION)
    wet = round(4 * float(weather.get("wet", 0.0))) / 4
    if kind in WET_DARKEN and wet > 0:
        return Finish(tex, WET_DARKEN[kind] * wet, DRY_SPECULAR + WET_SPECULAR * wet, DRY_SHININESS + WET_SHININESS * wet, 0.0)
    return Finish(tex, 0.0, DRY_SPECULAR, DRY_SHININESS, 0.0)


# --- images and their cache ---------------------------------------------------------------------------

@lru_cache(maxsize=32)
def image(name: str, variant: int) -> np.ndarray:
    """BGR uint8 image of texture ``name``, variant ``variant``: a pure function of the two (a night
    facade draws from its day texture's seed, so both share a layout). Cached per process."""
    seed = [hash_str(name.removesuffix(NIGHT)), int(variant)]
    out = TEXTURES[kind_of(name)][0](name, np.random.default_rng(seed))
    out.flags.writeable = False
    return out


def _wet(img: np.ndarray, darken: float) -> np.ndarray:
    """A wet look: each texel darkened by ``darken`` times its darkness (water darkens rough, dark surfaces most)."""
    f = img.astype(np.float32)
    return np.clip(f * (1 - darken * (1 - f / 255.0)), 0, 255).astype(np.uint8)


@lru_cache(maxsize=160)
def png(name: str, variant: int = 0, darken: float = 0.0) -> bytes:
    """PNG bytes of texture ``name`` (see :func:`image`), wet-darkened by ``darken``; cached per process."""
    img = image(name, variant)
    ok, buf = cv2.imencode(".png", _wet(img, darken) if darken else img, [cv2.IMWRITE_PNG_COMPRESSION, 0])
    if not ok:
        raise RuntimeError(f"cannot encode texture {name!r}")
    return buf.tobytes()
