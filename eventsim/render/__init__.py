"""Scenes -> frames: the off-screen camera (renderer), one sequence (sequence), settings (config),
a dataset folder of them (dataset) and the ``eventsim render`` command (command).

Importing this package imports neither mujoco nor zarr: :func:`render_dataset` loads on first
use, chooses the GL platform (eventsim/gl.py), then imports the renderer.
"""

from typing import TYPE_CHECKING

from eventsim.render.config import RenderConfig
from scenes.lazy import lazy_members

if TYPE_CHECKING:
    from eventsim.render.dataset import RenderSummary, render_dataset

__all__ = ["RenderConfig", "RenderSummary", "render_dataset"]

# The dataset stage imports zarr: it loads on first use, so that `eventsim --help` does not.
__getattr__, __dir__ = lazy_members(__name__, globals(), {"RenderSummary": "eventsim.render.dataset",
                                                          "render_dataset": "eventsim.render.dataset"})
