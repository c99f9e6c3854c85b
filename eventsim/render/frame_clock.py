"""Adaptive frame timing (``eventsim render --rate adaptive``): frames rendered where the image changes.

ESIM's adaptive sampling (Rebecq et al., CoRL 2018; rpg_esim ``--simulation_adaptive_sampling_method
0``) renders the next frame at ``t + lambda / max |dL/dt|``, so that no pixel's log intensity L
changes by much more than ``lambda`` between two frames: the converter interpolates L linearly
between frames, which is exact while L is linear in time and wrong where a change of several
thresholds happens between two frames. ESIM takes dL/dt from the renderer's optic flow; MuJoCo
gives none, so here the rate is the one the last two frames show, per pixel
``|L_k - L_{k-1}| / (t_k - t_{k-1})``, with L the converter's own log mapping (:data:`LOG_EPS`,
display-encoded gray: ``eventsim convert``'s defaults), and of that a high quantile over the
pixels instead of the max (:data:`DEFAULT_QUANTILE`, why there).

The next interval (:func:`next_interval_steps`) is ``bound / rate`` in whole physics steps,
rounded down, at most :data:`MAX_GROWTH` times the last one, within [1 / ceiling, 1 / floor]
(rounded to steps so that the rate stays within them); it is then cut short at the next frame that
must be there (:func:`next_frame_step`): every label time (labels keep their fixed rate and every
label time is a frame time) and the last physics step (so the frames cover the vehicle clock).

Everything is a pure function of the frames: :class:`AdaptiveClock` holds the last frame and
gives the step of the next, so the same drive gives the same frame times, whoever renders it.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["LOG_EPS", "DEFAULT_QUANTILE", "MAX_GROWTH", "log_table", "change_rate", "step_limits", "next_interval_steps",
           "next_frame_step", "FixedClock", "AdaptiveClock", "adaptive_frame_steps"]

# The converter's default eps (eventsim.convert.config.ConvertConfig.log_eps; a test checks they
# agree), fixed here: the frame times must not depend on the options of a later `eventsim convert`,
# or rendering with and without --events would differ.
LOG_EPS = 1e-3
# A high quantile rather than the max of the per-pixel rates: the max follows one pixel, and one
# pixel changing by a lot is common and says little about the rest of the image (a pole or a
# pedestrian's arm coming into view, a dark pixel stepping by one gray level, which is 0.1 to 1.6
# log units below gray 10). At 0.999 the bound holds for all but 0.1% of the pixels (131 of
# 512x256); measured at about equal frame counts it was as accurate as the max or more, and 0.99 no
# better than it (docs/PERFORMANCE.md, "Adaptive frame timing").
DEFAULT_QUANTILE = 0.999
# The interval grows by at most this factor per frame (the step-size rule of ODE solvers): after a
# quiet interval, in which the rate reads 0 or a gray level's worth, it reaches the floor only in a few
# frames, so a change that starts then is caught early rather than one floor interval late.
MAX_GROWTH = 2.0


def log_table(log_eps: float = LOG_EPS) -> np.ndarray:
    """L = log(g / 255 + eps) for each gray level g = 0..255: (256,) float64, the converter's display mapping
    (:func:`eventsim.convert.esim.log_lut`, imported here: only an adaptive render loads the event kernel's module)."""
    from eventsim.convert.esim import log_lut

    return log_lut(log_eps, "display")


def change_rate(prev_gray: np.ndarray, gray: np.ndarray, dt_steps: int, *, quantile: float, lut: np.ndarray) -> float:
    """The ``quantile`` over pixels of |L(gray) - L(prev_gray)| / dt_steps: log units per physics step.

    Args:
        prev_gray, gray: (H, W) uint8 frames ``dt_steps`` (> 0) physics steps apart.
        quantile: in (0, 1]; 1 is the max.
        lut: :func:`log_table`.
    """
    change = np.abs(lut[gray] - lut[prev_gray]).ravel()
    # the k-th smallest by partition: linear time, where np.quantile sorts (the same value: method "lower")
    k = min(change.size - 1, max(0, math.ceil(quantile * change.size) - 1))
    return float(np.partition(change, k)[k]) / dt_steps


def step_limits(physics_rate_hz: int, floor_hz: float, ceiling_hz: float) -> tuple[int, int]:
    """(fewest, most) physics steps between two frames: the ceiling's interval rounded up, the floor's rounded down.

    Rounded so that the frame rate stays within [floor, ceiling]; never below one step.
    """
    fewest = max(1, math.ceil(physics_rate_hz / ceiling_hz - 1e-9))
    most = max(fewest, math.floor(physics_rate_hz / floor_hz + 1e-9))
    return fewest, most


def next_interval_steps(rate_per_step: float, last_steps: int, *, bound: float, fewest: int, most: int) -> int:
    """Steps to the next frame: ``bound / rate`` rounded down, at most MAX_GROWTH x ``last_steps``, within [fewest, most].

    A rate of 0 (nothing changed) gives the longest interval the growth and the floor allow.
    """
    grown = max(1, math.floor(MAX_GROWTH * last_steps))
    wanted = math.floor(bound / rate_per_step) if rate_per_step > 0 else most
    return int(min(most, max(fewest, min(wanted, grown))))


def next_frame_step(step: int, interval_steps: int, *, steps_per_label: int, last_step: int) -> int:
    """The step of the frame after the one at ``step``: ``step + interval_steps``, or the next label step or
    ``last_step`` if either comes first."""
    next_label = (step // steps_per_label + 1) * steps_per_label
    return min(step + interval_steps, next_label, last_step)


@dataclass
class FixedClock:
    """The frame steps of a fixed rate: every ``steps_per_frame`` steps from 0 up to ``last_step``.

    The same use as :class:`AdaptiveClock` (render at ``next_step``, then :meth:`rendered`), so a
    render runs one loop for both timings.
    """

    steps_per_frame: int
    last_step: int

    def __post_init__(self) -> None:
        self.next_step: int | None = 0

    def rendered(self, step: int, gray: np.ndarray) -> int | None:
        """Take the frame rendered at ``step``; return the step of the next one (None after the last)."""
        following = step + self.steps_per_frame
        self.next_step = following if following <= self.last_step else None
        return self.next_step


@dataclass
class AdaptiveClock:
    """The frame steps of an adaptive render: the first at step 0, each next one from the frame just rendered.

    Use: render at ``clock.next_step``; pass the frame to :meth:`rendered`, which returns the step of
    the next frame (None after the last, at ``last_step``). The rule is the module's.

    Attributes:
        bound: largest change of L (log units) wanted between two frames, at the ``quantile``.
        fewest, most: limits of an interval, physics steps (:func:`step_limits`).
        steps_per_label: labels (forced frames) every this many steps, from 0.
        last_step: the last physics step, always a frame.
        quantile: over the pixels (:data:`DEFAULT_QUANTILE`).
    """

    bound: float
    fewest: int
    most: int
    steps_per_label: int
    last_step: int
    quantile: float = DEFAULT_QUANTILE
    log_eps: float = LOG_EPS

    def __post_init__(self) -> None:
        self.lut = log_table(self.log_eps)
        self.next_step: int | None = 0
        self._prev: tuple[int, np.ndarray] | None = None
        self._interval = self.fewest  # the first interval: at the ceiling, until two frames tell the rate

    def rendered(self, step: int, gray: np.ndarray) -> int | None:
        """Take the frame (H, W) uint8 rendered at ``step`` (== ``next_step``); return the step of the next one."""
        if step != self.next_step:
            raise ValueError(f"frame at step {step}, expected the clock's step {self.next_step}")
        if self._prev is not None:
            prev_step, prev_gray = self._prev
            dt = step - prev_step
            rate = change_rate(prev_gray, gray, dt, quantile=self.quantile, lut=self.lut)
            # the interval the rule wanted last time, not the one a label cut short: a label frame says
            # nothing about the motion, and should not shrink the intervals after it
            self._interval = next_interval_steps(rate, max(dt, self._interval), bound=self.bound, fewest=self.fewest, most=self.most)
        self._prev = (step, np.array(gray, np.uint8, copy=True))
        if step >= self.last_step:
            self.next_step = None
        else:
            self.next_step = next_frame_step(step, self._interval, steps_per_label=self.steps_per_label, last_step=self.last_step)
        return self.next_step


def adaptive_frame_steps(gray_at: Callable[[int], np.ndarray], clock: AdaptiveClock) -> np.ndarray:
    """The frame steps ``clock`` picks when the frame at step s is ``gray_at(s)``: (T,) int64, strictly increasing.

    For measurements and tests on frames rendered beforehand (every step of a drive); a render
    runs the clock inside its own loop over the physics steps.
    """
    steps = []
    step = clock.next_step
    while step is not None:
        steps.append(step)
        step = clock.rendered(step, gray_at(step))
    return np.array(steps, np.int64)
