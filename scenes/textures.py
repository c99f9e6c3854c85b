"""Procedural textures: numpy + cv2 images encoded as PNG bytes for ``spec.assets``.

Every texture is a pure function of its name (fixed internal seed), cached per process, so building
a scene costs no image work after the first one. Images are BGR (cv2 order); MuJoCo decodes the PNG.

Mapping notes (MuJoCo 4.0.1 classic renderer, measured): with ``texuniform=True`` a box's *top* face
tiles with a period of ``2 / texrepeat`` metres along both local x and y, which suits flat surfaces;
its *side* faces scale with the x/y half-sizes instead of their own size, so vertical surfaces
(facades, fences, walls) use ``texuniform=False``, where ``texrepeat`` counts repeats per face.
"""

from functools import lru_cache

import cv2
import numpy as np

__all__ = ["TEXTURES", "FACADES", "png"]


def _rng(name: str) -> np.random.Generator:
    return np.random.default_rng(abs(hash_str(name)))


def hash_str(s: str) -> int:
    """A stable (process-independent) 32-bit hash, unlike ``hash()`` with PYTHONHASHSEED."""
    h = 2166136261
    for ch in s.encode():
        h = ((h ^ ch) * 16777619) & 0xFFFFFFFF
    return h


def _noise(rng: np.random.Generator, size: int, scales=(4, 16, 64), amps=(0.5, 0.3, 0.2)) -> np.ndarray:
    """Multi-octave value noise in [-1, 1], tileable (wrap-around resize of a small random grid)."""
    out = np.zeros((size, size), np.float32)
    for s, a in zip(scales, amps):
        g = rng.uniform(-1, 1, (s, s)).astype(np.float32)
        g = np.pad(g, ((0, 1), (0, 1)), mode="wrap")
        up = cv2.resize(g, (size + size // s, size + size // s), interpolation=cv2.INTER_CUBIC)
        out += a * up[:size, :size]
    return np.clip(out, -1, 1)


def _tint(gray: np.ndarray, bgr) -> np.ndarray:
    return np.clip(gray[..., None] * np.asarray(bgr, np.float32)[None, None, :] / 255.0, 0, 255).astype(np.uint8)


# --- flat surfaces ---------------------------------------------------------------------------------

def _asphalt(name: str) -> np.ndarray:
    rng, n = _rng(name), 256
    g = 92 + 22 * _noise(rng, n, (8, 32, 128), (0.3, 0.3, 0.4))
    speck = rng.random((n, n)) < 0.04
    g[speck] += rng.uniform(-35, 35, speck.sum())
    img = np.clip(g, 0, 255).astype(np.uint8)
    img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    for _ in range(6):  # cracks and tar patches
        p = rng.integers(0, n, 2)
        pts = [p]
        for _ in range(rng.integers(3, 7)):
            p = np.clip(p + rng.integers(-25, 26, 2), 0, n - 1)
            pts.append(p)
        cv2.polylines(img, [np.array(pts, np.int32)], False, (45, 45, 45), int(rng.integers(1, 3)))
    for _ in range(3):
        c = rng.integers(20, n - 20, 2)
        cv2.ellipse(img, (int(c[0]), int(c[1])), (int(rng.integers(8, 25)), int(rng.integers(5, 15))), float(rng.uniform(0, 180)), 0, 360, (70, 70, 72), -1)
    return img


def _line(name: str, dashed: bool) -> np.ndarray:
    rng = _rng(name)
    img = np.full((16, 128), 235, np.float32) + 12 * rng.standard_normal((16, 128))
    if dashed:  # 128 px = one period: dash in the first half
        img[:, 64:] = 92 + 15 * rng.standard_normal((16, 64))
    return cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def _crosswalk(name: str) -> np.ndarray:
    base = _asphalt("asphalt")[:128, :128].copy()
    for k in range(0, 128, 32):  # stripes along u
        base[:, k:k + 16] = (232, 232, 232)
    return base


def _sidewalk(name: str) -> np.ndarray:
    rng, n = _rng(name), 256
    g = 170 + 18 * _noise(rng, n, (8, 32, 128), (0.4, 0.3, 0.3))
    tiles = rng.uniform(-14, 14, (4, 4))
    g += np.kron(tiles, np.ones((64, 64)))
    g[::64, :] = 105
    g[:, ::64] = 105
    g[1::64, :] = 125
    g[:, 1::64] = 125
    return cv2.cvtColor(np.clip(g, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def _concrete(name: str) -> np.ndarray:
    rng, n = _rng(name), 128
    g = 160 + 25 * _noise(rng, n, (4, 16, 64), (0.3, 0.3, 0.4))
    g[:, ::32] -= 50  # expansion joints
    return cv2.cvtColor(np.clip(g, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def _grass(name: str) -> np.ndarray:
    rng, n = _rng(name), 256
    g = _noise(rng, n, (4, 16, 64, 128), (0.3, 0.3, 0.2, 0.2))
    img = np.empty((n, n, 3), np.float32)
    img[..., 0] = 40 + 20 * g
    img[..., 1] = 115 + 45 * g
    img[..., 2] = 70 + 30 * g
    blades = rng.random((n, n)) < 0.08
    img[blades] *= rng.uniform(0.6, 1.4, (blades.sum(), 1))
    return np.clip(img, 0, 255).astype(np.uint8)


def _dirt(name: str) -> np.ndarray:
    rng, n = _rng(name), 256
    g = _noise(rng, n, (8, 32, 128), (0.4, 0.3, 0.3))
    img = np.stack([85 + 25 * g, 115 + 30 * g, 130 + 30 * g], -1)
    pebbles = rng.random((n, n)) < 0.03
    img[pebbles] = rng.uniform(60, 200, (pebbles.sum(), 1))
    return np.clip(img, 0, 255).astype(np.uint8)


def _water(name: str) -> np.ndarray:
    rng, n = _rng(name), 256
    g = _noise(rng, n, (4, 16, 64), (0.3, 0.4, 0.3))
    y = np.arange(n)[:, None]
    g += 0.3 * np.sin(y / 3.0 + 4 * g)
    return np.clip(np.stack([120 + 40 * g, 85 + 25 * g, 40 + 15 * g], -1), 0, 255).astype(np.uint8)


# --- vertical surfaces (one tile per repeat, texuniform off) ---------------------------------------

def _facade(name: str) -> np.ndarray:
    """One bay x one floor: wall around a window, style from the name."""
    rng, n = _rng(name), 128
    style = name.split("_", 1)[1]
    wall = 200 + 20 * _noise(rng, n, (4, 16, 64), (0.3, 0.3, 0.4))
    if style == "brick":
        wall = 150 + 12 * _noise(rng, n, (8, 32), (0.5, 0.5))
        bricks = np.zeros((n, n), np.float32)
        for r in range(0, n, 8):
            off = 8 if (r // 8) % 2 else 0
            bricks[r, :] = -60
            bricks[r:r + 8, off::16] = -60
        wall += bricks
        win, frame, box = (60, 45, 40), (215, 215, 215), (30, 22, 98, 100)
    elif style == "office":
        wall = 120 + 10 * _noise(rng, n, (4, 16), (0.5, 0.5))
        win, frame, box = (115, 85, 60), (70, 70, 75), (6, 10, 122, 118)
    elif style == "concrete":
        win, frame, box = (70, 60, 50), (150, 150, 150), (22, 30, 106, 92)
    elif style == "house":
        wall = 205 + 10 * _noise(rng, n, (4, 16), (0.5, 0.5))
        wall[::12, :] -= 45  # siding
        win, frame, box = (80, 70, 60), (245, 245, 245), (40, 35, 88, 90)
    else:  # industrial: corrugated metal, a small high window
        x = np.arange(n)[None, :]
        wall = 165 + 30 * np.sin(x * 2 * np.pi / 10.0) + 10 * _noise(rng, n, (4, 16), (0.5, 0.5))
        win, frame, box = (85, 80, 75), (110, 110, 110), (30, 12, 98, 36)
    img = cv2.cvtColor(np.clip(wall, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    x0, y0, x1, y1 = box
    cv2.rectangle(img, (x0 - 4, y0 - 4), (x1 + 4, y1 + 4), frame, -1)
    glass = np.clip(np.asarray(win, np.float32)[None, None] * (0.8 + 0.5 * np.linspace(0, 1, y1 - y0)[:, None, None]) + rng.normal(0, 6, (y1 - y0, x1 - x0, 1)), 0, 255)
    img[y0:y1, x0:x1] = glass.astype(np.uint8)
    xm = (x0 + x1) // 2
    cv2.line(img, (xm, y0), (xm, y1), frame, 3)  # mullions
    if style in ("office", "concrete"):
        cv2.line(img, (x0, (y0 + y1) // 2), (x1, (y0 + y1) // 2), frame, 3)
    img[-6:] = (np.asarray(frame) * 0.7).astype(np.uint8)  # floor slab line
    return img


def _bark(name: str) -> np.ndarray:
    rng, n = _rng(name), 64
    g = _noise(rng, n, (4, 16), (0.5, 0.5))
    g = cv2.resize(g[:, :16], (n, n))  # vertical streaks
    return np.clip(np.stack([45 + 20 * g, 70 + 25 * g, 95 + 30 * g], -1), 0, 255).astype(np.uint8)


def _foliage(name: str) -> np.ndarray:
    rng, n = _rng(name), 128
    img = np.zeros((n, n, 3), np.uint8)
    img[:] = (35, 80, 45)
    for _ in range(500):
        c = rng.integers(0, n, 2)
        v = rng.uniform(0.5, 1.6)
        cv2.circle(img, (int(c[0]), int(c[1])), int(rng.integers(2, 6)), (int(35 * v), int(105 * v), int(55 * v)), -1)
    return img


def _hedge(name: str) -> np.ndarray:
    return cv2.resize(_foliage("foliage"), (64, 64))


def _fence(name: str) -> np.ndarray:
    rng, n = _rng(name), 64
    img = np.full((n, n, 3), 200, np.uint8)
    img[:, :] = (150, 175, 195)
    for k in range(0, n, 16):  # wooden slats, dark gaps
        img[:, k:k + 3] = (50, 60, 70)
    img[8:12, :] = (90, 105, 120)
    img[52:56, :] = (90, 105, 120)
    noise = rng.normal(0, 8, (n, n, 1))
    return np.clip(img + noise, 0, 255).astype(np.uint8)


def _wall(name: str) -> np.ndarray:
    rng, n = _rng(name), 128
    g = 150 + 20 * _noise(rng, n, (4, 16, 64), (0.3, 0.3, 0.4))
    for r in range(0, n, 32):  # concrete blocks
        g[r:r + 2, :] = 95
        off = 32 if (r // 32) % 2 else 0
        g[r:r + 32, off::64] = 95
    return cv2.cvtColor(np.clip(g, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def _metal(name: str) -> np.ndarray:
    rng, n = _rng(name), 64
    g = 170 + 20 * _noise(rng, n, (4, 16), (0.5, 0.5))
    g[28:36, :] -= 50
    return cv2.cvtColor(np.clip(g, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def _carbody(name: str) -> np.ndarray:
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


def _tyre(name: str) -> np.ndarray:
    img = np.full((32, 32, 3), 25, np.uint8)
    cv2.circle(img, (16, 16), 9, (150, 150, 150), -1)
    cv2.circle(img, (16, 16), 3, (60, 60, 60), -1)
    return img


def _person(name: str) -> np.ndarray:
    img = np.zeros((64, 32, 3), np.uint8)
    img[:30] = (230, 230, 230)  # shirt (tinted)
    img[30:] = (110, 70, 45)  # trousers
    img[30:, 15:17] = (60, 40, 25)
    return img


def _sign(name: str) -> np.ndarray:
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


def _trafficlight(name: str) -> np.ndarray:
    img = np.full((96, 32, 3), 30, np.uint8)
    for k, c in enumerate([(40, 40, 230), (40, 200, 230), (80, 220, 60)]):
        cv2.circle(img, (16, 16 + 32 * k), 11, c if k != 1 else (30, 70, 80), -1)
    return img


def _roof(name: str) -> np.ndarray:
    rng, n = _rng(name), 64
    g = 110 + 25 * _noise(rng, n, (4, 16), (0.5, 0.5))
    g[::8, :] -= 30
    return cv2.cvtColor(np.clip(g, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


FACADES = ("facade_brick", "facade_office", "facade_concrete", "facade_house", "facade_industrial")

# name -> (generator, uniform): uniform textures are world-scaled (flat surfaces), others per face.
TEXTURES = {
    "asphalt": (_asphalt, True),
    "line_solid": (lambda n: _line(n, False), True),
    "line_dashed": (lambda n: _line(n, True), True),
    "crosswalk": (_crosswalk, True),
    "sidewalk": (_sidewalk, True),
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
    "trafficlight": (_trafficlight, False),
    "sign_stop": (_sign, False),
    "sign_limit": (_sign, False),
    "sign_yield": (_sign, False),
    "sign_arrow": (_sign, False),
    **{f: (_facade, False) for f in FACADES},
}


@lru_cache(maxsize=None)
def png(name: str) -> bytes:
    """PNG bytes of texture ``name`` (a key of TEXTURES); cached per process."""
    gen, _ = TEXTURES[name]
    ok, buf = cv2.imencode(".png", gen(name), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise RuntimeError(f"cannot encode texture {name!r}")
    return buf.tobytes()
