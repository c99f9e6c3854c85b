"""Frames -> events: the ESIM event model (esim), optional noise (noise), one sequence
(sequence), settings (config) and the ``eventsim convert`` command (command)."""

from eventsim.convert.config import ConvertConfig
from eventsim.convert.sequence import convert_sequence, simulate_frames

__all__ = ["ConvertConfig", "convert_sequence", "simulate_frames"]
