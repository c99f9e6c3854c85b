"""Frames -> events: the ESIM event model (esim), optional noise (noise), one sequence
(sequence), settings (config), a dataset folder (dataset) and the ``eventsim convert`` command (command)."""

from eventsim.convert.config import ConvertConfig
from eventsim.convert.dataset import ConvertSummary, convert_dataset
from eventsim.convert.sequence import convert_sequence, simulate_frames

__all__ = ["ConvertConfig", "ConvertSummary", "convert_dataset", "convert_sequence", "simulate_frames"]
