"""Weather presets: fog only where there is fog, lamps and headlights at night, every draw JSON-able."""

import json

import numpy as np
import pytest

import scenes
from scenes.weather import PRESETS, draw_weather

CLEAR = ("clear_noon", "clear_afternoon", "cloudy", "dusk", "night")


def _draws(n: int = 400) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for s in range(n):
        w = draw_weather(np.random.default_rng(s))
        out.setdefault(w["name"], w)
    return out


def test_every_preset_drawn_and_json_able():
    draws = _draws()
    assert set(draws) == set(PRESETS)
    for w in draws.values():
        json.loads(json.dumps(w))
        assert 0.0 <= w["wet"] <= 1.0
        assert {"lit_windows", "street_lamps", "headlights"} <= set(w)


def test_fog_only_in_foggy_presets():
    for name, w in _draws().items():
        if name in CLEAR:
            assert w["fog_start_m"] is None and w["fog_end_m"] is None, name
        else:
            assert 0 < w["fog_start_m"] < w["fog_end_m"], name


def test_night_lights_everything_and_noon_nothing():
    draws = _draws()
    night, noon = draws["night"], draws["clear_noon"]
    assert night["street_lamps"] and night["lit_windows"] and night["headlights"] and night["key_light"] == "moon"
    assert draws["dusk"]["street_lamps"]
    assert not (noon["street_lamps"] or noon["lit_windows"] or noon["headlights"])
    assert max(night["ambient"]) < 0.1


def test_draw_is_deterministic():
    assert draw_weather(np.random.default_rng(5)) == draw_weather(np.random.default_rng(5))


def _seed_with(town: int, preset: str) -> scenes.Scene:
    cam = scenes.CameraConfig()
    for s in range(200):
        sc = scenes.build_scene(town, seed=s, camera=cam)
        if sc.weather["name"] == preset:
            return sc
    raise AssertionError(preset)


@pytest.mark.parametrize("preset,on", [("night", True), ("clear_noon", False)])
def test_headlights_and_lamp_pools_only_when_lit(preset, on):
    sc = _seed_with(1, preset)
    m = sc.compile()
    assert bool(m.light("headlight_l").active) == on and bool(m.light("headlight_r").active) == on
    assert (sc.meta["geoms_lamp_pools"] > 0) == on
    # the sun rides ahead of the ego car, casting the shadows; the fill light lights them
    assert m.light("sun").castshadow and not m.light("fill").castshadow
    assert m.body_rootid[m.light_bodyid[m.light("sun").id]] == m.body("ego").id
    if preset == "clear_noon":  # no fog: its range lies past the far plane
        assert m.vis.map.fogstart * m.stat.extent >= m.vis.map.zfar * m.stat.extent
