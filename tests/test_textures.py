"""Procedural textures: pure functions of (name, variant), multi-scale asphalt, night facades, seeded scenes."""

import cv2
import numpy as np
import pytest

import scenes
from scenes import textures as T

NAMES = ["road@1,3.5,1", "asphalt", "line_dashed", "line_solid" + T.YELLOW, "crosswalk", "sidewalk", "kerb", "facade_brick",
         "shopfront", "door_house", "door_industrial", "grass"]


@pytest.mark.parametrize("name", NAMES)
def test_texture_is_a_pure_function_of_name_and_variant(name):
    gen = T.TEXTURES[T.kind_of(name)][0]
    fresh = gen(name, np.random.default_rng([T.hash_str(name), 3]))
    assert np.array_equal(T.image(name, 3), fresh)
    assert not np.array_equal(T.image(name, 3), T.image(name, 4))
    assert T.png(name, 3) == T.png(name, 3)


def _band_power(log_img: np.ndarray, sigma: float) -> float:
    """RMS of a difference-of-Gaussians band at ``sigma`` texels (an octave wide)."""
    lo = cv2.GaussianBlur(log_img, (0, 0), sigma)
    return float(np.sqrt(np.mean((cv2.GaussianBlur(log_img, (0, 0), sigma / 2) - lo) ** 2)))


@pytest.mark.parametrize("name", ["road@1,3.5,1", "road@2,3.75,0", "asphalt"])
def test_asphalt_has_detail_at_several_scales_but_is_not_static(name):
    g = np.log(T.image(name, 0)[..., 0].astype(np.float32) + 1.0)
    fine, middle, coarse = (_band_power(g, s) for s in (1.0, 8.0, 64.0))
    assert fine > 0.03, "no aggregate"
    assert middle > 0.02, "no cracks, seams or patches at the decimetre scale"
    assert coarse > 0.015, "no mottling or patches at the metre scale"
    assert fine < 0.2, "TV static"


def test_road_wheel_tracks_are_darker_where_the_wheels_run():
    lanes, lane_w, park = 1, 3.5, True
    img = T.image(T.road_texture(lanes, lane_w, park), 0)[..., 0].astype(float)
    half_w = lanes * lane_w + 2.4
    row = lambda y: int((half_w - y) / (2 * half_w) * img.shape[0])
    track = np.mean([np.median(img[row(c + d)]) for c in (-1.75, 1.75) for d in (-0.8, 0.8)])
    between = np.mean([np.median(img[row(c)]) for c in (-1.75, 1.75)])
    assert track < 0.93 * between


def test_night_facade_is_dark_with_lit_windows():
    for f in T.LIT_AT_NIGHT:
        day, night = T.image(f, 1).astype(float), T.image(f + T.NIGHT, 1).astype(float)
        assert night.shape == day.shape
        assert night.mean() < 0.75 * day.mean()
        assert (night.max(-1) > 150).mean() > 0.02, f"{f}: no lit window"


@pytest.mark.parametrize("name", ["line_solid", "line_dashed"])
def test_yellow_lines_carry_their_paint_and_wear_down_to_gray_asphalt(name):
    """The paint's colour is in the image (lines draw with a white rgba), so a worn spot shows gray asphalt, not a
    yellow-tinted (brown) one."""
    for variant in range(3):
        img = T.image(name + T.YELLOW, variant).astype(float)
        b, g, r = img[..., 0], img[..., 1], img[..., 2]
        paint, worn = g > 125, img.max(-1) < 118  # faded yellow keeps g > 125; bare asphalt is under 118
        assert paint.mean() > 0.2 and worn.mean() > 0.05
        assert (r[paint] - b[paint]).mean() > 100, "paint is not yellow"
        assert np.mean(np.abs(r[worn] - b[worn]) < 1) > 0.99, "worn paint is tinted"
        white = T.image(name, variant).astype(float)
        assert np.abs(white[..., 2] - white[..., 0]).max() < 1


def test_shop_front_and_facade_tiles_count_their_cells():
    assert T.tile_cells("shopfront") == (T.SHOP_UNITS, 1) and T.tile_cells("facade_brick") == (T.CELLS, T.CELLS)
    assert T.tile_cells("door_house") == (1, 1)
    assert T.image("shopfront", 0).shape[1] == T.SHOP_UNITS * T.SHOP_W


def test_finish_table():
    dry, wet = T.finish("road@1,3.5,1", {}), T.finish("road@1,3.5,1", {"wet": 1.0})
    assert dry.darken == 0 and wet.darken > 0.3 and wet.specular > dry.specular and wet.shininess > dry.shininess
    assert T.finish("line_solid", {"wet": 1.0}) == T.finish("line_solid", {})  # markings keep their brightness
    lit = T.finish("facade_office", {"lit_windows": True})
    assert lit.texture == "facade_office" + T.NIGHT and lit.emission > 0.5
    assert T.finish("shopfront", {"lit_windows": True}).texture == "shopfront" + T.NIGHT
    assert T.finish("road@1,3.5,1", {"lit_windows": True}).emission == 0
    dark = cv2.imdecode(np.frombuffer(T.png("crosswalk", 0, wet.darken), np.uint8), cv2.IMREAD_COLOR).astype(float)
    base = T.image("crosswalk", 0).astype(float)
    paint, tar = base > 200, base < 110
    assert dark[tar].mean() < 0.75 * base[tar].mean() and dark[paint].mean() > 0.93 * base[paint].mean()


def _model(town, seed, split=None):
    return scenes.build_scene(town, seed=seed, camera=scenes.CameraConfig(), split=split).compile()


def test_scene_textures_are_the_seeds_variants():
    m = _model(1, 3)
    named = 0
    for i in range(m.ntex):
        name, _, variant = m.texture(i).name.partition("#")
        if not variant:
            continue  # the sky
        named += 1
        h, w, c = T.image(name, int(variant)).shape
        assert (m.tex_height[i], m.tex_width[i], m.tex_nchannel[i]) == (h, w, c)
    assert named > 20


def test_same_seed_same_textures_other_seed_other_textures():
    a, b, c = _model(5, 2, "test"), _model(5, 2, "test"), _model(5, 9, "test")
    assert a.ntex == b.ntex and np.array_equal(a.tex_data, b.tex_data)
    assert a.tex_data.shape != c.tex_data.shape or not np.array_equal(a.tex_data, c.tex_data)
