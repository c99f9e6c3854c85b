"""Lighting and weather presets, one drawn per sequence.

A preset fixes the look (sun strength, sky colours, fog range, ambient); the sun's azimuth and
elevation are drawn inside the preset's range. Fog distances are metres here and converted to units
of ``stat.extent`` when written to the spec; the renderer switches the fog flag on.
"""

import numpy as np

__all__ = ["PRESETS", "draw_weather"]

# elevation range (deg), sun diffuse, ambient, fill diffuse, sky zenith, sky horizon, fog start/end (m), haze
PRESETS = {
    "clear_noon": dict(elev=(50, 75), sun=0.75, ambient=0.38, fill=0.15, zenith=(0.30, 0.50, 0.85), horizon=(0.72, 0.82, 0.95), fog=(250, 1000), haze=0.25),
    "clear_afternoon": dict(elev=(22, 45), sun=0.7, ambient=0.36, fill=0.15, zenith=(0.28, 0.45, 0.8), horizon=(0.85, 0.85, 0.88), fog=(200, 900), haze=0.3),
    "cloudy": dict(elev=(35, 70), sun=0.45, ambient=0.5, fill=0.2, zenith=(0.55, 0.6, 0.68), horizon=(0.8, 0.82, 0.85), fog=(150, 700), haze=0.35),
    "overcast": dict(elev=(40, 80), sun=0.25, ambient=0.62, fill=0.25, zenith=(0.62, 0.64, 0.67), horizon=(0.78, 0.79, 0.8), fog=(100, 550), haze=0.4),
    "haze": dict(elev=(25, 60), sun=0.5, ambient=0.45, fill=0.2, zenith=(0.6, 0.65, 0.72), horizon=(0.85, 0.84, 0.8), fog=(40, 320), haze=0.6),
    "fog": dict(elev=(30, 70), sun=0.2, ambient=0.6, fill=0.25, zenith=(0.7, 0.72, 0.74), horizon=(0.8, 0.81, 0.82), fog=(5, 130), haze=0.8),
    "dusk": dict(elev=(4, 12), sun=0.6, ambient=0.22, fill=0.1, zenith=(0.18, 0.22, 0.42), horizon=(0.95, 0.6, 0.35), fog=(150, 800), haze=0.5,
                 sun_rgb=(1.0, 0.65, 0.4)),
}


def draw_weather(rng: np.random.Generator) -> dict:
    """A JSON-able weather description: preset name, sun direction (unit vector the light travels), colours, fog."""
    name = list(PRESETS)[int(rng.integers(len(PRESETS)))]
    p = PRESETS[name]
    elev = np.radians(rng.uniform(*p["elev"]))
    azim = rng.uniform(0, 2 * np.pi)
    to_sun = np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    k = rng.uniform(0.9, 1.1)
    sun_rgb = np.asarray(p.get("sun_rgb", (1.0, 0.97, 0.92)))
    fog0, fog1 = p["fog"]
    jitter = rng.uniform(0.85, 1.2)
    return {
        "name": name,
        "sun_elevation_deg": float(np.degrees(elev)),
        "sun_azimuth_deg": float(np.degrees(azim)),
        "sun_dir": [float(v) for v in -to_sun],
        "sun_diffuse": [float(v) for v in np.clip(p["sun"] * k * sun_rgb, 0, 1)],
        "ambient": [float(v) for v in np.clip(p["ambient"] * k * np.array([0.95, 0.98, 1.05]), 0, 1)],
        "fill_diffuse": [p["fill"]] * 3,
        "sky_zenith": list(p["zenith"]),
        "sky_horizon": list(p["horizon"]),
        "fog_start_m": float(fog0 * jitter),
        "fog_end_m": float(fog1 * jitter),
        "fog_rgb": list(p["horizon"]),
        "haze": float(p["haze"]),
    }
