"""Settings of the frames -> events conversion, validated on creation and recorded in every events.h5."""

import dataclasses
from dataclasses import dataclass
from typing import Any

from eventsim.errors import ConfigError, check_number

__all__ = ["ConvertConfig", "INTENSITY_ENCODINGS", "MIN_THRESHOLD", "MAX_THRESHOLD", "MAX_RATE_HZ", "MAX_REFRACTORY_US",
           "MAX_FRAMES_PER_CHUNK"]

# Contrast thresholds, log-intensity units: below 0.01 a pixel fires on quantisation steps alone;
# 5 is a factor e^5 = 148 in brightness, beyond what one 8-bit frame can change.
MIN_THRESHOLD = 0.01
MAX_THRESHOLD = 5.0
# Noise rates per pixel: a DVS pixel's bandwidth is of the order of a kilohertz, and a higher
# rate only multiplies the noise events (a 512x256 sensor at 1 kHz is 1.3 x 10^8 events per second).
MAX_RATE_HZ = 1000.0
# One second: a refractory period longer than that silences a pixel for most of a sequence.
MAX_REFRACTORY_US = 1_000_000
MAX_FRAMES_PER_CHUNK = 10_000
# What the log is taken of: the stored display-encoded (sRGB) gray value, or that value decoded
# to linear light with the sRGB transfer function (docs/FORMAT.md, "The event model").
INTENSITY_ENCODINGS = ("display", "linear")


def _threshold_range(value: object) -> tuple[float, float]:
    """``--threshold-range LOW HIGH`` as two floats with MIN_THRESHOLD <= LOW <= HIGH <= MAX_THRESHOLD."""
    shown = " ".join(map(str, value)) if isinstance(value, (tuple, list)) else repr(value)
    message = f"--threshold-range must be two numbers LOW HIGH in [{MIN_THRESHOLD:g}, {MAX_THRESHOLD:g}] (log units), got {shown}"
    try:
        lo, hi = (float(check_number("--threshold-range", v, MIN_THRESHOLD, MAX_THRESHOLD)) for v in value)
    except (TypeError, ValueError):  # not two values, or one out of range (ConfigError is a ValueError)
        raise ConfigError(message) from None
    if lo > hi:
        raise ConfigError(f"--threshold-range must be LOW HIGH with LOW <= HIGH, got {shown}: swap them")
    return lo, hi


@dataclass(frozen=True)
class ConvertConfig:
    """How ``eventsim convert`` turns frames into events (docs/FORMAT.md, "Event model").

    Attributes:
        threshold_range: (low, high); each sequence draws its contrast threshold C uniformly
            from it, in log-intensity units, within [MIN_THRESHOLD, MAX_THRESHOLD]. The paper's
            range is [0.15, 0.25].
        separate_polarities: draw C+ and C- independently from the range (default: one C for both).
        refractory_us: an event closer than this to its pixel's last emitted event is dropped
            (the reference still moves), microseconds, at most MAX_REFRACTORY_US.
        log_eps: L = log(I / 255 + log_eps), I / 255 decoded to linear light first if intensity_encoding is "linear".
        intensity_encoding: "display" (default): the log of the stored gray value, display-encoded
            as the renderer wrote it, as ESIM and CARLA do; "linear": the gray value decoded with
            the sRGB transfer function (IEC 61966-2-1) first, the light a sensor's photodiode sees.
        threshold_sigma: fixed-pattern mismatch: per-pixel C = max(0.01, C + N(0, sigma)), drawn once
            per sequence (log units, at most MAX_THRESHOLD; 0 = off).
        shot_noise_rate_hz: random events, each pixel a Poisson process of this rate, polarity 50/50.
            Every rate is per pixel, in [0, MAX_RATE_HZ].
        leak_rate_hz: ON events from reference leak: each pixel fires periodically at this rate,
            with a random phase per pixel.
        hot_pixel_fraction: fraction of pixels that are hot (chosen once per sequence).
        hot_pixel_rate_hz: Poisson rate of each hot pixel's events, polarity 50/50.
        frames_per_chunk: frames read and simulated per step (at most MAX_FRAMES_PER_CHUNK); bounds
            memory, never changes output.
    """

    threshold_range: tuple[float, float] = (0.15, 0.25)
    separate_polarities: bool = False
    refractory_us: int = 100
    log_eps: float = 1e-3
    intensity_encoding: str = "display"
    threshold_sigma: float = 0.0
    shot_noise_rate_hz: float = 0.0
    leak_rate_hz: float = 0.0
    hot_pixel_fraction: float = 0.0
    hot_pixel_rate_hz: float = 0.0
    frames_per_chunk: int = 50

    def __post_init__(self) -> None:
        # Every value has a documented range with a maximum, so that none (inf, NaN, 1e9 Hz) reaches
        # the random draws or an allocation: options are checked before any work starts.
        object.__setattr__(self, "threshold_range", _threshold_range(self.threshold_range))
        object.__setattr__(self, "refractory_us", check_number("--refractory-us", self.refractory_us, 0, MAX_REFRACTORY_US,
                                                                unit="us", integer=True))
        check_number("--log-eps", self.log_eps, 0, 1, low_open=True)
        if self.intensity_encoding not in INTENSITY_ENCODINGS:
            raise ConfigError(f"--intensity must be one of {', '.join(INTENSITY_ENCODINGS)}, got {self.intensity_encoding!r}")
        check_number("--threshold-sigma", self.threshold_sigma, 0, MAX_THRESHOLD, unit="(log units)")
        for option, name in (("--shot-noise-hz", "shot_noise_rate_hz"), ("--leak-hz", "leak_rate_hz"), ("--hot-pixel-hz", "hot_pixel_rate_hz")):
            check_number(option, getattr(self, name), 0, MAX_RATE_HZ, unit="Hz per pixel")
        check_number("--hot-pixel-fraction", self.hot_pixel_fraction, 0, 1)
        object.__setattr__(self, "frames_per_chunk", check_number("frames_per_chunk", self.frames_per_chunk, 1, MAX_FRAMES_PER_CHUNK,
                                                                   integer=True))

    @property
    def noisy(self) -> bool:
        """Whether any noise model is on (the default output is noise-free)."""
        return bool(self.shot_noise_rate_hz or self.leak_rate_hz or (self.hot_pixel_fraction and self.hot_pixel_rate_hz))

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["threshold_range"] = list(self.threshold_range)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ConvertConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"unknown convert settings {sorted(unknown)}; known: {sorted(names)}")
        d = dict(d)
        if "threshold_range" in d:
            d["threshold_range"] = tuple(d["threshold_range"])
        return cls(**d)

    def output_dict(self) -> dict[str, Any]:
        """The settings that change the events (frames_per_chunk does not): the up-to-date key.

        ``intensity_encoding`` only when not "display", the behaviour from before the setting
        existed: files converted before it stay up to date, and the default output stays the same bytes.
        """
        d = self.to_dict()
        del d["frames_per_chunk"]
        if d["intensity_encoding"] == INTENSITY_ENCODINGS[0]:
            del d["intensity_encoding"]
        return d
