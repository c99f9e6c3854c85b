"""Random parts of a sequence's conversion: the contrast thresholds, and optional sensor noise.

Everything is drawn from generators made from the sequence seed, never from global state. The
order of draws from the sequence generator is fixed (C, then the mismatch pattern, then the hot
pixels, then the leak phases), so switching a noise model on never changes C. Noise events of
frame interval k come from their own generator, seeded with (seed, k): the events do not depend
on how the frames are chunked.

Noise events are added to the signal events; they do not move the pixel's reference level and
are not subject to the refractory period (docs/FORMAT.md).
"""

from dataclasses import dataclass

import numpy as np

from eventsim.convert.config import MIN_THRESHOLD, ConvertConfig

__all__ = ["draw_thresholds", "threshold_pattern", "NoiseModel", "merge_sorted"]

_NOISE_STREAM = 7


def draw_thresholds(rng: np.random.Generator, config: ConvertConfig) -> tuple[float, float]:
    """The sequence's (C+, C-), uniform in ``config.threshold_range``; equal unless separate_polarities."""
    lo, hi = config.threshold_range
    c_pos = float(rng.uniform(lo, hi))
    c_neg = float(rng.uniform(lo, hi)) if config.separate_polarities else c_pos
    return c_pos, c_neg


def threshold_pattern(rng: np.random.Generator, c: float, sigma: float, n_pixels: int) -> np.ndarray:
    """Per-pixel thresholds: (1,) [c] when sigma is 0, else (n_pixels,) max(0.01, c + N(0, sigma)).

    A fixed pattern, drawn once per sequence: re-drawing per interval (ESIM's sigma_C) leaves slow
    signals stuck below the reference.
    """
    if sigma == 0:
        return np.array([c], np.float64)
    return np.maximum(MIN_THRESHOLD, c + rng.normal(0.0, sigma, n_pixels))


@dataclass
class NoiseModel:
    """Shot noise, leak events and hot pixels of one sequence (rates from ConvertConfig).

    Attributes:
        seed: the sequence seed; interval k's random events use SeedSequence([seed, 7, k]).
        width, height: sensor size.
        t_start_us: time of the first frame, where the leak phases start.
        shot_rate_hz, leak_rate_hz, hot_rate_hz: per-pixel rates.
        hot_pixels: (K,) int64 flat indices of the hot pixels.
        leak_phase_us: (H * W,) float64 first leak event of each pixel after t_start_us, or empty.
    """

    seed: int
    width: int
    height: int
    t_start_us: int
    shot_rate_hz: float
    leak_rate_hz: float
    hot_rate_hz: float
    hot_pixels: np.ndarray
    leak_phase_us: np.ndarray

    @classmethod
    def create(cls, rng: np.random.Generator, seed: int, config: ConvertConfig, width: int, height: int, t_start_us: int) -> "NoiseModel":
        n = width * height
        hot = np.flatnonzero(rng.random(n) < config.hot_pixel_fraction) if config.hot_pixel_fraction else np.zeros(0, np.int64)
        phase = rng.uniform(0.0, 1e6 / config.leak_rate_hz, n) if config.leak_rate_hz else np.zeros(0)
        return cls(seed, width, height, int(t_start_us), config.shot_noise_rate_hz, config.leak_rate_hz, config.hot_pixel_rate_hz, hot, phase)

    def events(self, k: int, t0_us: int, t1_us: int) -> dict[str, np.ndarray]:
        """Noise events of frame interval k, times in [t0_us, t1_us), sorted by (t, pixel)."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, _NOISE_STREAM, k]))
        dt = t1_us - t0_us
        n = self.width * self.height
        pix, t, p = [], [], []
        if self.shot_rate_hz:
            m = rng.poisson(self.shot_rate_hz * n * dt * 1e-6)
            pix.append(rng.integers(0, n, m))
            t.append(t0_us + np.floor(rng.random(m) * dt))
            p.append(rng.integers(0, 2, m))
        if self.hot_rate_hz and self.hot_pixels.size:
            counts = rng.poisson(self.hot_rate_hz * dt * 1e-6, self.hot_pixels.size)
            m = int(counts.sum())
            pix.append(np.repeat(self.hot_pixels, counts))
            t.append(t0_us + np.floor(rng.random(m) * dt))
            p.append(rng.integers(0, 2, m))
        if self.leak_rate_hz:
            period = 1e6 / self.leak_rate_hz
            # leak event j of a pixel is at t_start + phase + j * period; those inside [t0, t1):
            first = np.ceil((t0_us - self.t_start_us - self.leak_phase_us) / period)
            stop = np.ceil((t1_us - self.t_start_us - self.leak_phase_us) / period)
            counts = np.maximum(stop - np.maximum(first, 0), 0).astype(np.int64)
            if counts.any():
                q = np.repeat(np.arange(n), counts)
                j = np.maximum(first, 0)[q] + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
                tt = np.floor(self.t_start_us + self.leak_phase_us[q] + j * period)
                pix.append(q)
                t.append(np.clip(tt, t0_us, t1_us - 1))
                p.append(np.ones(q.size, np.int64))
        if not pix:
            return _empty()
        q = np.concatenate(pix).astype(np.int64)
        tt = np.concatenate(t).astype(np.int64)
        pp = np.concatenate(p).astype(np.uint8)
        order = np.lexsort((q, tt))
        q, tt, pp = q[order], tt[order], pp[order]
        return {"x": (q % self.width).astype(np.uint16), "y": (q // self.width).astype(np.uint16), "t": tt, "p": pp}


def _empty() -> dict[str, np.ndarray]:
    return {"x": np.zeros(0, np.uint16), "y": np.zeros(0, np.uint16), "t": np.zeros(0, np.int64), "p": np.zeros(0, np.uint8)}


def merge_sorted(signal: dict[str, np.ndarray], noise: dict[str, np.ndarray], width: int) -> dict[str, np.ndarray]:
    """Signal and noise events in one (t, pixel) order; a signal event precedes a noise event at the same (t, pixel)."""
    if noise["t"].size == 0:
        return signal
    ev = {k: np.concatenate([signal[k], noise[k]]) for k in ("x", "y", "t", "p")}
    pix = ev["y"].astype(np.int64) * width + ev["x"]
    order = np.lexsort((pix, ev["t"]))  # stable: signal (first in the concatenation) wins ties
    return {k: v[order] for k, v in ev.items()}
