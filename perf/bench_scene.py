"""What building a scene costs before the first frame: textures, compile, GL upload.

Usage:
    .venv/bin/python perf/bench_scene.py

Per town, sequence 0 of master seed 0 at 512x256, the towns one after another in one process
(a scene pays for generating the texture images no earlier scene of the process made): the
number of textures and their memory with mipmaps (width x height x channels x 4/3), the seconds
of ``scenes.build_scene``, of ``compile``, and of creating the ``MjrContext`` (which uploads the
textures to GL; median of 3). Figures go in docs/REALISM.md ("Texture memory and upload").
"""

import time

from eventsim.gl import configure_gl

configure_gl()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import scenes  # noqa: E402
from eventsim.seeds import sequence_seed  # noqa: E402


def texture_mib(model: mujoco.MjModel) -> float:
    """Memory of the model's 2D textures with their mipmaps (a third more), MiB."""
    two_d = model.tex_type == mujoco.mjtTexture.mjTEXTURE_2D
    texels = model.tex_width[two_d] * model.tex_height[two_d] * model.tex_nchannel[two_d]
    return float(texels.sum()) * 4 / 3 / 2**20


def measure(town: int) -> str:
    camera = scenes.CameraConfig(width=512, height=256)
    t0 = time.perf_counter()
    scene = scenes.build_scene(town, seed=sequence_seed(0, town, 0), camera=camera, split=scenes.town_split(town, 0))
    t1 = time.perf_counter()
    model = scene.compile()
    t2 = time.perf_counter()
    gl = mujoco.GLContext(640, 480)
    gl.make_current()
    uploads = []
    try:
        for _ in range(3):
            t = time.perf_counter()
            context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
            uploads.append(time.perf_counter() - t)
            context.free()
    finally:
        gl.free()
    return (f"town {town}: textures {model.ntex}, 2D texture memory with mipmaps {texture_mib(model):.1f} MiB, "
            f"build {t1 - t0:.2f} s, compile {t2 - t1:.2f} s, GL context (upload) {np.median(uploads):.2f} s")


def main() -> None:
    for town in scenes.TOWNS:
        print(measure(town), flush=True)


if __name__ == "__main__":
    main()
