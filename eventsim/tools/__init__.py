"""Dataset tools: ``info``, ``validate``, ``export --format eventscape``, ``view`` (docs/FORMAT.md).

Each tool is a library function here; ``eventsim.tools.commands`` is the thin click shell. The
functions load their modules (zarr, h5py, OpenCV) on first use, so that `eventsim --help` does not.
"""

from typing import TYPE_CHECKING

from scenes.lazy import lazy_members

if TYPE_CHECKING:
    from eventsim.tools.dataset import SequenceRef, find_sequences, resolve_sequence
    from eventsim.tools.export import export_eventscape
    from eventsim.tools.info import dataset_info, format_info, sequence_info
    from eventsim.tools.validate import Problem, validate_dataset
    from eventsim.tools.view import make_preview

_LAZY = {
    "eventsim.tools.dataset": ("SequenceRef", "find_sequences", "resolve_sequence"),
    "eventsim.tools.export": ("export_eventscape",),
    "eventsim.tools.info": ("dataset_info", "format_info", "sequence_info"),
    "eventsim.tools.validate": ("Problem", "validate_dataset"),
    "eventsim.tools.view": ("make_preview",),
}

__all__ = [name for names in _LAZY.values() for name in names]

__getattr__, __dir__ = lazy_members(__name__, globals(), {name: module for module, names in _LAZY.items() for name in names})
