"""Dataset tools: ``info``, ``validate``, ``export --format eventscape``, ``view`` (docs/FORMAT.md).

Each tool is a library function here; ``eventsim.tools.commands`` is the thin click shell.
"""

from eventsim.tools.dataset import SequenceRef, find_sequences, resolve_sequence
from eventsim.tools.export import export_eventscape
from eventsim.tools.info import dataset_info, format_info, sequence_info
from eventsim.tools.validate import Problem, validate_dataset
from eventsim.tools.view import make_preview

__all__ = [
    "SequenceRef",
    "find_sequences",
    "resolve_sequence",
    "dataset_info",
    "format_info",
    "sequence_info",
    "Problem",
    "validate_dataset",
    "export_eventscape",
    "make_preview",
]
