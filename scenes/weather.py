"""Lighting and weather presets, one drawn per sequence.

A preset fixes the look (key light strength, sky colours, fog range, ambient, what is lit); the
key light's azimuth and elevation are drawn inside the preset's range. The key light is the sun,
or at night a weak moon (``key_light``). Fog distances are metres here and converted to units of
``stat.extent`` when written to the spec; presets without fog carry ``fog_start_m`` and
``fog_end_m`` None, and the renderer switches MuJoCo's fog off for them, so clear weather shows
the far field with no fade (real clear-weather images have no brightness-with-distance cue).

The flags say what the world lights: ``street_lamps`` (emissive lamp heads and their light pools,
as bright as ``lamp_glow`` in [0, 1] against the daylight),
``lit_windows`` (facade emission, read by the materials), ``headlights`` (the ego car's two spot
lights); ``wet`` in [0, 1] darkens the road and strengthens its markings (read by the materials).
"""

import numpy as np

from scenes.errors import SceneConfigError

__all__ = ["PRESETS", "draw_weather"]

_NO_FOG = None
# elev: key light elevation range (deg); sun: key light diffuse; ambient; fill: fill diffuse; zenith, horizon: sky;
# fog: start/end (m) or None; haze: skybox horizon band; wet: range of the wet look; lamps: street lamps, lit
# windows and headlights on, with the lamps' glow against the daylight (1: full night).
PRESETS = {
    "clear_noon": dict(elev=(50, 75), sun=0.75, ambient=0.38, fill=0.15, zenith=(0.30, 0.50, 0.85), horizon=(0.72, 0.82, 0.95),
                       fog=_NO_FOG, haze=0.2, wet=(0.0, 0.0)),
    "clear_afternoon": dict(elev=(22, 45), sun=0.7, ambient=0.36, fill=0.15, zenith=(0.28, 0.45, 0.8), horizon=(0.85, 0.85, 0.88),
                            fog=_NO_FOG, haze=0.25, wet=(0.0, 0.0)),
    "cloudy": dict(elev=(35, 70), sun=0.45, ambient=0.5, fill=0.2, zenith=(0.55, 0.6, 0.68), horizon=(0.8, 0.82, 0.85),
                   fog=_NO_FOG, haze=0.3, wet=(0.0, 0.3)),
    # An overcast sky scatters: a light fog that takes a quarter of the contrast at 1 km, and often a wet road.
    "overcast": dict(elev=(40, 80), sun=0.25, ambient=0.62, fill=0.25, zenith=(0.62, 0.64, 0.67), horizon=(0.78, 0.79, 0.8),
                     fog=(300, 3000), haze=0.4, wet=(0.3, 1.0)),
    "haze": dict(elev=(25, 60), sun=0.5, ambient=0.45, fill=0.2, zenith=(0.6, 0.65, 0.72), horizon=(0.85, 0.84, 0.8),
                 fog=(60, 700), haze=0.6, wet=(0.0, 0.0)),
    "fog": dict(elev=(30, 70), sun=0.2, ambient=0.6, fill=0.25, zenith=(0.7, 0.72, 0.74), horizon=(0.8, 0.81, 0.82),
                fog=(5, 130), haze=0.8, wet=(0.2, 0.6)),
    "dusk": dict(elev=(4, 12), sun=0.6, ambient=0.22, fill=0.1, zenith=(0.18, 0.22, 0.42), horizon=(0.95, 0.6, 0.35),
                 fog=_NO_FOG, haze=0.5, wet=(0.0, 0.3), sun_rgb=(1.0, 0.65, 0.4), lamps=0.35),
    # The sun is below the horizon: the key light is a weak bluish moon; the sky glows faintly orange over the town.
    "night": dict(elev=(25, 60), sun=0.1, ambient=0.05, fill=0.03, zenith=(0.01, 0.015, 0.04), horizon=(0.09, 0.08, 0.09),
                  fog=_NO_FOG, haze=0.3, wet=(0.0, 0.7), sun_rgb=(0.75, 0.85, 1.0), lamps=1.0, moon=True),
}


def draw_weather(rng: np.random.Generator, preset: str | None = None) -> dict:
    """A JSON-able weather description: preset name, key light direction (unit vector the light travels),
    colours, fog (None: no fog), and what is lit. The same ``rng`` state gives the same dict.

    ``preset`` (a name of :data:`PRESETS`) replaces the drawn preset, which is drawn all the same, so
    the other draws, and a sequence drawn without it, are as before (the split rule of
    :mod:`scenes.config` chooses it)."""
    drawn = list(PRESETS)[int(rng.integers(len(PRESETS)))]
    if preset is not None and preset not in PRESETS:
        raise SceneConfigError(f"unknown weather preset {preset!r}: known presets are {', '.join(PRESETS)}")
    name = drawn if preset is None else preset
    p = PRESETS[name]
    elev = np.radians(rng.uniform(*p["elev"]))
    azim = rng.uniform(0, 2 * np.pi)
    to_sun = np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    k = rng.uniform(0.9, 1.1)
    sun_rgb = np.asarray(p.get("sun_rgb", (1.0, 0.97, 0.92)))
    jitter = rng.uniform(0.85, 1.2)
    wet = rng.uniform(*p["wet"])
    fog = p["fog"]
    glow = float(p.get("lamps", 0.0))
    return {
        "name": name,
        "key_light": "moon" if p.get("moon") else "sun",
        "sun_elevation_deg": float(np.degrees(elev)),
        "sun_azimuth_deg": float(np.degrees(azim)),
        "sun_dir": [float(v) for v in -to_sun],
        "sun_diffuse": [float(v) for v in np.clip(p["sun"] * k * sun_rgb, 0, 1)],
        "ambient": [float(v) for v in np.clip(p["ambient"] * k * np.array([0.95, 0.98, 1.05]), 0, 1)],
        "fill_diffuse": [p["fill"]] * 3,
        "sky_zenith": list(p["zenith"]),
        "sky_horizon": list(p["horizon"]),
        "fog_start_m": None if fog is None else float(fog[0] * jitter),
        "fog_end_m": None if fog is None else float(fog[1] * jitter),
        "fog_rgb": list(p["horizon"]),
        "haze": float(p["haze"]),
        "street_lamps": glow > 0,
        "lamp_glow": glow,
        "lit_windows": glow > 0,
        "headlights": glow > 0,
        "wet": float(wet),
    }
