"""Settings of the frames -> events conversion, validated on creation and recorded in every events.h5."""

import dataclasses
from dataclasses import dataclass
from typing import Any

from eventsim.errors import ConfigError

__all__ = ["ConvertConfig"]


@dataclass(frozen=True)
class ConvertConfig:
    """How ``eventsim convert`` turns frames into events (docs/FORMAT.md, "Event model").

    Attributes:
        threshold_range: (low, high); each sequence draws its contrast threshold C uniformly
            from it, in log-intensity units. The paper's range is [0.15, 0.25].
        separate_polarities: draw C+ and C- independently from the range (default: one C for both).
        refractory_us: an event closer than this to its pixel's last emitted event is dropped
            (the reference still moves), microseconds.
        log_eps: L = log(I / 255 + log_eps).
        threshold_sigma: fixed-pattern mismatch: per-pixel C = max(0.01, C + N(0, sigma)), drawn once
            per sequence (log units; 0 = off).
        shot_noise_rate_hz: random events, each pixel a Poisson process of this rate, polarity 50/50.
        leak_rate_hz: ON events from reference leak: each pixel fires periodically at this rate,
            with a random phase per pixel.
        hot_pixel_fraction: fraction of pixels that are hot (chosen once per sequence).
        hot_pixel_rate_hz: Poisson rate of each hot pixel's events, polarity 50/50.
        frames_per_chunk: frames read and simulated per step; bounds memory, never changes output.
    """

    threshold_range: tuple[float, float] = (0.15, 0.25)
    separate_polarities: bool = False
    refractory_us: int = 100
    log_eps: float = 1e-3
    threshold_sigma: float = 0.0
    shot_noise_rate_hz: float = 0.0
    leak_rate_hz: float = 0.0
    hot_pixel_fraction: float = 0.0
    hot_pixel_rate_hz: float = 0.0
    frames_per_chunk: int = 50

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.threshold_range)
        object.__setattr__(self, "threshold_range", (lo, hi))
        if not 0.01 <= lo <= hi <= 5.0:
            raise ConfigError(f"threshold_range must satisfy 0.01 <= low <= high <= 5, got ({lo}, {hi})")
        if int(self.refractory_us) != self.refractory_us or self.refractory_us < 0:
            raise ConfigError(f"refractory_us must be a whole number >= 0, got {self.refractory_us}")
        object.__setattr__(self, "refractory_us", int(self.refractory_us))
        if not 0 < self.log_eps <= 1:
            raise ConfigError(f"log_eps must be in (0, 1], got {self.log_eps}")
        for name in ("threshold_sigma", "shot_noise_rate_hz", "leak_rate_hz", "hot_pixel_rate_hz"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.hot_pixel_fraction <= 1:
            raise ConfigError(f"hot_pixel_fraction must be in [0, 1], got {self.hot_pixel_fraction}")
        if self.frames_per_chunk < 1:
            raise ConfigError(f"frames_per_chunk must be >= 1, got {self.frames_per_chunk}")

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
        """The settings that change the events (frames_per_chunk does not): the up-to-date key."""
        d = self.to_dict()
        del d["frames_per_chunk"]
        return d
