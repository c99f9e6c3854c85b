"""Converting one sequence: render.zarr's intensity frames -> events.h5, streaming.

Frames are read ``config.frames_per_chunk`` at a time (a zarr chunk) and simulated a few frames
per kernel call, each call's events appended to the writer at once, so memory stays bounded
however long the sequence. The per-pixel state carries across calls, so the events are the same
as from one pass over all frames.
"""

import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from eventsim.convert import esim
from eventsim.convert.config import ConvertConfig
from eventsim.convert.noise import NoiseModel, draw_thresholds, merge_sorted, threshold_pattern
from eventsim.errors import FormatError
from eventsim.formats.events_h5 import EventsWriter
from eventsim.formats.render_zarr import open_render

__all__ = ["convert_sequence", "simulate_frames", "events_attrs", "SequenceSimulator", "KERNEL_FRAMES"]

log = logging.getLogger(__name__)

# Frames per kernel call: 2 keeps one call's events (about 3.5 x 10^5 on the dense 256 x 256
# benchmark) in L2 cache: 117 Mev/s against 54 Mev/s with 50 frames per call (docs/PERFORMANCE.md).
KERNEL_FRAMES = 2


def events_attrs(config: ConvertConfig, seed: int, c_pos: float, c_neg: float, source_sha256: str | None, extra: dict[str, Any]) -> dict[str, Any]:
    """Root attributes of events.h5 (docs/FORMAT.md): the drawn thresholds and every setting."""
    from eventsim import __version__

    return {
        "contrast_threshold_pos": c_pos,
        "contrast_threshold_neg": c_neg,
        "threshold_range_low": config.threshold_range[0],
        "threshold_range_high": config.threshold_range[1],
        "threshold_sigma": config.threshold_sigma,
        "refractory_period_us": config.refractory_us,
        "log_eps": config.log_eps,
        "seed": int(seed),
        "shot_noise_rate_hz": config.shot_noise_rate_hz,
        "leak_rate_hz": config.leak_rate_hz,
        "hot_pixel_fraction": config.hot_pixel_fraction,
        "hot_pixel_rate_hz": config.hot_pixel_rate_hz,
        "intensity_encoding": config.intensity_encoding,
        "tie_order": "t, then y * width + x, then emission order",
        "generator_version": __version__,
        "config_json": json.dumps(config.output_dict(), sort_keys=True),
        "source_sha256": source_sha256 or "",
        **extra,
    }


class SequenceSimulator:
    """One sequence's random draws (C, mismatch, noise) and kernel state; ``step`` turns frames into sorted events.

    Args:
        first_frame: (H, W) uint8, where every pixel's reference starts.
        t_first_us: its time.
        config: conversion settings.
        seed: the sequence's convert seed.
    """

    def __init__(self, first_frame: np.ndarray, t_first_us: int, config: ConvertConfig, seed: int):
        height, width = first_frame.shape
        rng = np.random.default_rng(seed)
        self.c_pos, self.c_neg = draw_thresholds(rng, config)
        self.cp = threshold_pattern(rng, self.c_pos, config.threshold_sigma, width * height)
        self.cn = self.cp if (config.threshold_sigma == 0 and self.c_neg == self.c_pos) else threshold_pattern(rng, self.c_neg, config.threshold_sigma, width * height)
        self.noise = NoiseModel.create(rng, seed, config, width, height, t_first_us) if config.noisy else None
        self.refractory_us = config.refractory_us
        self.lut = esim.log_lut(config.log_eps, config.intensity_encoding)
        self.state = esim.new_state(first_frame, t_first_us, self.lut)
        self.width = width
        self.k = 0  # index of the next frame interval

    def step(self, frames: np.ndarray, t_us: np.ndarray) -> dict[str, np.ndarray]:
        """Events of the intervals ending at ``frames``; arrays are valid until the next call."""
        t_prev = self.state.prev_t_us
        ev = esim.simulate_chunk(self.state, frames, t_us, self.lut, self.cp, self.cn, self.refractory_us)
        if self.noise is not None:
            edges = np.concatenate([[t_prev], t_us])
            parts = [self.noise.events(self.k + i, int(edges[i]), int(edges[i + 1])) for i in range(len(t_us))]
            noise = {key: np.concatenate([p[key] for p in parts]) for key in ("x", "y", "t", "p")}
            ev = merge_sorted(ev, noise, self.width)
        self.k += len(t_us)
        return ev

    def finish(self) -> dict[str, np.ndarray]:
        """Events at exactly the last frame's time."""
        return esim.flush_carry(self.state)


def simulate_frames(frames: np.ndarray, t_us: np.ndarray, *, config: ConvertConfig, seed: int, chunk: int = KERNEL_FRAMES) -> dict[str, np.ndarray]:
    """All events of in-memory frames (T, H, W) uint8 at t_us (T,) int64.

    Returns dict x, y (uint16), t (int64 us), p (uint8), plus the drawn thresholds c_pos, c_neg
    (floats): the same events as ``convert_sequence`` writes for these frames. For tests and notebooks.
    """
    frames = np.asarray(frames)
    esim.check_frames(frames, np.asarray(t_us), None, "frames")
    sim = SequenceSimulator(frames[0], int(t_us[0]), config, seed)
    parts = []
    for s in range(1, len(frames), chunk):
        ev = sim.step(frames[s : s + chunk], np.asarray(t_us[s : s + chunk], np.int64))
        parts.append({k: v.copy() for k, v in ev.items()})
    parts.append(sim.finish())
    out = {k: np.concatenate([p[k] for p in parts]) for k in ("x", "y", "t", "p")}
    out["c_pos"], out["c_neg"] = sim.c_pos, sim.c_neg
    return out


def convert_sequence(
    render_path: Path,
    events_path: Path,
    *,
    config: ConvertConfig,
    seed: int,
    progress: Callable[[int], None] | None = None,
    source_sha256: str | None = None,
) -> dict[str, Any]:
    """Write ``events_path`` from ``render_path``'s intensity frames.

    Args:
        render_path: a sequence's render.zarr (validated by open_render).
        events_path: the events.h5 to write (through a temporary name; nothing is left on error).
        config: conversion settings.
        seed: the sequence's convert seed (``sequence_seed(..., stage=STAGE_CONVERT)``).
        progress: called with the number of frames done, as they are done.
        source_sha256: digest of render.zarr, recorded so a later run can tell the file is up to date.

    Returns:
        Summary: n_events, n_frames, c_pos, c_neg, seconds.
    """
    start = time.perf_counter()
    render_path = Path(render_path)
    root = open_render(render_path)
    intensity = root["intensity"]
    t_all = np.asarray(root["t_us"][:], np.int64)
    n_frames, height, width = intensity.shape
    if n_frames == 0:
        raise FormatError(f"{render_path}: intensity has no frames")
    first = np.asarray(intensity[0])
    sim = SequenceSimulator(first, int(t_all[0]), config, seed)
    extra = {k: int(root.attrs[k]) for k in ("town", "sequence") if k in root.attrs}
    attrs = events_attrs(config, seed, sim.c_pos, sim.c_neg, source_sha256, extra)
    where = f"{render_path}/intensity"
    with EventsWriter(events_path, width=width, height=height, t_offset_us=int(t_all[0]), attrs=attrs, t_end_us=int(t_all[-1])) as writer:
        if progress is not None:
            progress(1)
        step = config.frames_per_chunk
        for s in range(1, n_frames, step):
            block = np.asarray(intensity[s : s + step])
            t_block = t_all[s : s + step]
            esim.check_frames(block, t_block, int(t_all[s - 1]), where)
            for j in range(0, len(block), KERNEL_FRAMES):
                ev = sim.step(block[j : j + KERNEL_FRAMES], t_block[j : j + KERNEL_FRAMES])
                writer.append(ev["x"], ev["y"], ev["t"], ev["p"])
            if progress is not None:
                progress(len(block))
        ev = sim.finish()
        writer.append(ev["x"], ev["y"], ev["t"], ev["p"])
        n_events = len(writer)
    seconds = time.perf_counter() - start
    log.info("%s: %d events from %d frames in %.1f s (C+ %.4f, C- %.4f)", events_path, n_events, n_frames, seconds, sim.c_pos, sim.c_neg)
    return {"n_events": n_events, "n_frames": n_frames, "c_pos": sim.c_pos, "c_neg": sim.c_neg, "seconds": seconds}
