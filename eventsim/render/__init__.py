"""Scenes -> frames: the off-screen camera (renderer), one sequence (sequence), settings (config),
a dataset folder of them (dataset) and the ``eventsim render`` command (command).

Importing this package does not import mujoco: :func:`render_dataset` chooses the GL platform
first (eventsim/gl.py), then imports the renderer.
"""

from eventsim.render.config import RenderConfig
from eventsim.render.dataset import RenderSummary, render_dataset

__all__ = ["RenderConfig", "RenderSummary", "render_dataset"]
