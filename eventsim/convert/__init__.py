"""Frames -> events: the ESIM event model (esim), optional noise (noise), one sequence
(sequence), settings (config), a dataset folder (dataset) and the ``eventsim convert`` command (command)."""

from typing import TYPE_CHECKING

from eventsim.convert.config import ConvertConfig
from scenes.lazy import lazy_members

if TYPE_CHECKING:
    from eventsim.convert.dataset import ConvertSummary, convert_dataset
    from eventsim.convert.sequence import convert_sequence, simulate_frames

__all__ = ["ConvertConfig", "ConvertSummary", "convert_dataset", "convert_sequence", "simulate_frames"]

# The stage imports numba, zarr and h5py: it loads on first use, so that `eventsim convert --help` does not.
__getattr__, __dir__ = lazy_members(__name__, globals(), {
    "ConvertSummary": "eventsim.convert.dataset", "convert_dataset": "eventsim.convert.dataset",
    "convert_sequence": "eventsim.convert.sequence", "simulate_frames": "eventsim.convert.sequence"})
