"""eventsim: EventScape-like synthetic event-camera driving data, generated with MuJoCo.

Public API (stable): ``read_events``, ``open_render``. The command line is ``eventsim`` (see cli.py).
"""

from eventsim.version import __version__

__all__ = ["__version__", "open_render", "read_events"]


def open_render(path):
    """Open a sequence's ``render.zarr`` read-only, validated against the schema (docs/FORMAT.md)."""
    from eventsim.formats.render_zarr import open_render as _open

    return _open(path)


def read_events(path, t_start_us=None, t_end_us=None):
    """Events of ``events.h5`` with ``t_start_us <= t < t_end_us`` (render clock), as a dict x, y, t, p."""
    from eventsim.formats.events_h5 import read_events as _read

    return _read(path, t_start_us, t_end_us)
