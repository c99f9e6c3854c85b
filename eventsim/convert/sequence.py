"""Converting one sequence: intensity frames -> events.h5, streaming.

:class:`SequenceConverter` takes frames as they come (read from a render.zarr by
:func:`convert_sequence`, or handed over by the renderer as it renders them) and simulates
``KERNEL_FRAMES`` frames per kernel call, each call's events appended to the writer at once, so
memory stays bounded however long the sequence. The per-pixel state carries across calls, so the
events are the same as from one pass over all frames, however the frames are handed over.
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
from eventsim.formats.render_zarr import has_frames, open_render

__all__ = ["convert_sequence", "simulate_frames", "events_attrs", "SequenceSimulator", "SequenceConverter", "KERNEL_FRAMES"]

log = logging.getLogger(__name__)

# Frames per kernel call: 2 keeps one call's events (about 3.5 x 10^5 on the dense 256 x 256
# benchmark) in L2 cache: 117 Mev/s against 54 Mev/s with 50 frames per call (docs/PERFORMANCE.md).
KERNEL_FRAMES = 2


def events_attrs(config: ConvertConfig, seed: int, c_pos: float, c_neg: float, extra: dict[str, Any]) -> dict[str, Any]:
    """Root attributes of events.h5 (docs/FORMAT.md): the drawn thresholds and every setting.

    All but ``source_sha256``, which :meth:`SequenceConverter.close` adds: the fused path knows
    render.zarr's digest only once the render store is complete, after the last frame.
    """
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

    def step(self, frames: np.ndarray, t_us: np.ndarray, out: tuple[np.ndarray, ...] | None = None) -> dict[str, np.ndarray]:
        """Events of the intervals ending at ``frames``; arrays are valid until the next call (``out``: see esim.simulate_chunk)."""
        t_prev = self.state.prev_t_us
        ev = esim.simulate_chunk(self.state, frames, t_us, self.lut, self.cp, self.cn, self.refractory_us, out)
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


_EVENT_DTYPES = {"x": np.uint16, "y": np.uint16, "t": np.int64, "p": np.uint8}


class _Collected:
    """Events of consecutive kernel calls, unpacked by the kernel straight into arrays sized by projection.

    Keeping a copy of each call's events and concatenating them at the end wrote every event
    twice into fresh memory, and on this VM first-touch page faults cost as much as the
    simulation. Here the kernel writes each call's events once, into the free end of the output
    (:meth:`free`); a call that does not fit there (or whose events the noise merge has moved)
    is copied in instead, after the arrays have been reserved for the events so far plus the
    remaining calls at the average rate so far, with a quarter to spare. Pages never written are
    never faulted in, and the trim at the end hands them back without a copy (realloc shrinks a
    large block in place).
    """

    def __init__(self, n_calls: int):
        self.n_calls = n_calls
        self.calls = 0
        self.n = 0
        self.arrays = {k: np.empty(0, dtype) for k, dtype in _EVENT_DTYPES.items()}

    def free(self) -> tuple[np.ndarray, ...]:
        """Views of the unused end of the arrays, for the kernel to unpack the next call's events into."""
        return tuple(a[self.n :] for a in self.arrays.values())

    def add(self, ev: dict[str, np.ndarray]) -> None:
        """Take a call's events: already in place when the kernel wrote them into :meth:`free`, else copied."""
        m = len(ev["t"])
        end = self.n + m
        self.calls += 1
        in_place = m > 0 and np.may_share_memory(ev["t"], self.arrays["t"])
        if not in_place and end > len(self.arrays["t"]):
            remaining = max(0, self.n_calls - self.calls)
            self._grow(end + end * remaining * 5 // (4 * self.calls) + 4096)
        if not in_place:
            for k, a in self.arrays.items():
                a[self.n : end] = ev[k]
        self.n = end

    def _grow(self, size: int) -> None:
        for k, a in self.arrays.items():
            grown = np.empty(size, a.dtype)
            grown[: self.n] = a[: self.n]
            self.arrays[k] = grown

    def result(self) -> dict[str, np.ndarray]:
        for a in self.arrays.values():
            a.resize(self.n, refcheck=False)  # in place: the views handed to the kernel are no longer used
        return self.arrays


def simulate_frames(frames: np.ndarray, t_us: np.ndarray, *, config: ConvertConfig, seed: int, chunk: int = KERNEL_FRAMES) -> dict[str, np.ndarray]:
    """All events of in-memory frames (T, H, W) uint8 at t_us (T,) int64.

    Returns dict x, y (uint16), t (int64 us), p (uint8), plus the drawn thresholds c_pos, c_neg
    (floats): the same events as ``convert_sequence`` writes for these frames. For tests and notebooks.
    """
    frames = np.asarray(frames)
    t_us = np.asarray(t_us)
    esim.check_frames(frames, t_us, None, "frames")
    t_us = t_us.astype(np.int64, copy=False)
    sim = SequenceSimulator(frames[0], int(t_us[0]), config, seed)
    out = _Collected(n_calls=-(-(len(frames) - 1) // chunk) + 1)
    for s in range(1, len(frames), chunk):
        out.add(sim.step(frames[s : s + chunk], t_us[s : s + chunk], out.free()))
    out.add(sim.finish())
    ev: dict[str, Any] = out.result()
    ev["c_pos"], ev["c_neg"] = sim.c_pos, sim.c_neg
    return ev


class SequenceConverter:
    """Frames in time order, as they come -> one events.h5 (bounded memory, through a temporary name).

    What :func:`convert_sequence` runs on a render.zarr's frames and the renderer on each frame as
    it renders it (``eventsim render --events``): the same draws from ``seed``, the same kernel, so
    the same events and, for the same frames, the same file. Frames are buffered to
    ``KERNEL_FRAMES`` per kernel call, so ``add`` of one frame at a time gives the same events as
    ``add`` of all of them at once. A context manager: leaving it without :meth:`close`, through
    an exception or not, deletes the partial file.

    Args:
        events_path: the events.h5 to write.
        first_frame: (H, W) uint8, where every pixel's reference starts; its time is ``t_first_us``,
            stored as the file's ``t_offset``.
        config: conversion settings.
        seed: the sequence's convert seed (``sequence_seed(..., stage=STAGE_CONVERT)``).
        t_end_us: time of the last frame: ``ms_to_idx`` covers every millisecond up to it.
        extra_attrs: more root attributes (the render's town and sequence).
        where: the frames' source, named in error messages.
    """

    def __init__(self, events_path: Path, first_frame: np.ndarray, t_first_us: int, *, config: ConvertConfig,
                 seed: int, t_end_us: int, extra_attrs: dict[str, Any], where: str):
        self._start = time.perf_counter()
        first = np.asarray(first_frame)
        esim.check_frames(first[None], np.array([t_first_us], np.int64), None, where)
        self._sim = SequenceSimulator(first, int(t_first_us), config, seed)
        self._where = where
        self._shape = first.shape
        self._t_last = int(t_first_us)
        self._n_frames = 1
        self._pending: tuple[np.ndarray, np.ndarray] | None = None  # fewer than KERNEL_FRAMES frames not yet simulated
        self._closed = False
        attrs = events_attrs(config, seed, self._sim.c_pos, self._sim.c_neg, extra_attrs)
        self._writer = EventsWriter(Path(events_path), width=first.shape[1], height=first.shape[0], t_offset_us=int(t_first_us),
                                    attrs=attrs, t_end_us=int(t_end_us))

    def __enter__(self) -> "SequenceConverter":
        return self

    def __exit__(self, *exc: Any) -> None:
        if not self._closed:
            self.abort()

    def add(self, frames: np.ndarray, t_us: np.ndarray) -> None:
        """Simulate frames (n, H, W) uint8 at t_us (n,), strictly increasing and after the previous frames."""
        frames = np.asarray(frames)
        t_us = np.asarray(t_us)
        esim.check_frames(frames, t_us, self._t_last, self._where)
        if frames.shape[1:] != self._shape:
            raise FormatError(f"{self._where}: frames of shape {frames.shape[1:]} after frames of shape {self._shape}")
        if len(frames) == 0:
            return
        t_us = t_us.astype(np.int64, copy=False)
        self._t_last = int(t_us[-1])
        self._n_frames += len(frames)
        if self._pending is not None:
            frames = np.concatenate([self._pending[0], frames])
            t_us = np.concatenate([self._pending[1], t_us])
            self._pending = None
        whole = len(frames) - len(frames) % KERNEL_FRAMES
        for j in range(0, whole, KERNEL_FRAMES):
            self._step(frames[j : j + KERNEL_FRAMES], t_us[j : j + KERNEL_FRAMES])
        if whole < len(frames):
            self._pending = (frames[whole:].copy(), t_us[whole:].copy())  # the caller may reuse its buffer

    def _step(self, frames: np.ndarray, t_us: np.ndarray) -> None:
        ev = self._sim.step(frames, t_us)
        self._writer.append(ev["x"], ev["y"], ev["t"], ev["p"])

    def close(self, source_sha256: str | None = None) -> dict[str, Any]:
        """Simulate what is buffered, write the last events and ``source_sha256``, and rename the file into place.

        Returns:
            Summary: n_events, n_frames, c_pos, c_neg, seconds (since the converter was made).
        """
        if self._pending is not None:
            self._step(*self._pending)
            self._pending = None
        ev = self._sim.finish()
        self._writer.append(ev["x"], ev["y"], ev["t"], ev["p"])
        self._writer.close(attrs={"source_sha256": source_sha256 or ""})
        self._closed = True
        sim = self._sim
        summary = {"n_events": len(self._writer), "n_frames": self._n_frames, "c_pos": sim.c_pos, "c_neg": sim.c_neg,
                   "seconds": time.perf_counter() - self._start}
        log.info("%s: %d events from %d frames in %.1f s (C+ %.4f, C- %.4f)", self._writer.path, summary["n_events"],
                 self._n_frames, summary["seconds"], sim.c_pos, sim.c_neg)
        return summary

    def abort(self) -> None:
        """Delete the partial file (idempotent)."""
        self._closed = True
        self._writer.abort()


def _read_step(frames_per_chunk: int, chunk: int) -> int:
    """Frames per zarr read: a whole number (at least one) of the array's chunks, so that no chunk is decoded twice."""
    return max(1, frames_per_chunk // chunk) * chunk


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
    if not has_frames(root):
        raise FormatError(f"{render_path}: its intensity frames were not kept (rendered with --events, without --keep-frames): "
                          "render it again with --keep-frames, or with --events and the new settings")
    intensity = root["intensity"]
    t_all = np.asarray(root["t_us"][:], np.int64)
    n_frames = intensity.shape[0]
    if n_frames == 0:
        raise FormatError(f"{render_path}: intensity has no frames")
    step = _read_step(config.frames_per_chunk, intensity.chunks[0])
    block = np.asarray(intensity[:step])
    extra = {k: int(root.attrs[k]) for k in ("town", "sequence") if k in root.attrs}
    with SequenceConverter(events_path, block[0], int(t_all[0]), config=config, seed=seed, t_end_us=int(t_all[-1]),
                           extra_attrs=extra, where=f"{render_path}/intensity") as converter:
        if progress is not None:
            progress(1)
        block, s = block[1:], 1
        while len(block):
            converter.add(block, t_all[s : s + len(block)])
            if progress is not None:
                progress(len(block))
            s += len(block)
            block = np.asarray(intensity[s : s + step])
        summary = converter.close(source_sha256)
    summary["seconds"] = time.perf_counter() - start
    return summary
