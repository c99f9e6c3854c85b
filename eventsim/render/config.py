"""The resolved configuration of the render stage, validated on creation."""

from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from eventsim.errors import ConfigError, check_number
from scenes.camera import CameraConfig

__all__ = ["RenderConfig", "CONDITIONS", "check_keep_frames", "recorded_render_config", "MAX_SUPERSAMPLE", "MAX_SECONDS", "MAX_LEAD_IN_S", "MAX_SIZE_PX", "MAX_DISTANCE_M"]

# events.h5 stores times as 32-bit microseconds from the first frame (71.6 min): an hour fits.
MAX_SECONDS = 3600.0
# Ten minutes of driving before the first frame: far more than any drive needs to reach speed
# (the bound of the lead-in and of its spread alike).
MAX_LEAD_IN_S = 600.0
# The lead-in's draw is its own stream of the sequence seed: (seed, this constant).
LEAD_IN_STREAM = 0x1EAD_1
# How a sequence's conditions are chosen (the ``conditions`` field).
CONDITIONS = ("balanced", "drawn")
# Samples per pixel side; 4 (16 samples) already costs about 10x a plain frame on llvmpipe.
MAX_SUPERSAMPLE = 4
# The camera's largest image side (scenes.CameraConfig).
MAX_SIZE_PX = 4096
# Depth range and view distance: 100 km, beyond any town.
MAX_DISTANCE_M = 100_000.0


def _set(config: object, name: str, value: object) -> None:
    object.__setattr__(config, name, value)  # a frozen dataclass normalising its own field


@dataclass(frozen=True)
class RenderConfig:
    """What one sequence is rendered with (the town, index and seed come with the task).

    The three clocks are locked to the physics step: frames every ``physics_rate_hz /
    rate_hz`` steps, labels every ``rate_hz / label_rate_hz`` frames, so every label time is a
    frame time and every frame time a vehicle-state time.
    """

    seconds: float = 10.0
    # The car drives this long before the first frame, so that a sequence is a clip of a drive
    # (the car at speed, traffic spread out) rather than a start from rest.
    lead_in_s: float = 3.0
    # ... plus a uniform draw in [0, lead_in_spread_s] per sequence (lead_in_steps), so that a clip
    # starts anywhere in a long drive and turns, stops and starts appear at their natural rates
    # (docs/REALISM.md, "Motion").
    lead_in_spread_s: float = 30.0
    width: int = 512
    height: int = 256
    hfov_deg: float = 90.0
    rate_hz: int = 500
    label_rate_hz: int = 25
    physics_rate_hz: int = 1000
    max_depth_m: float = 1000.0
    # Level of detail by size: beyond this distance only geoms imaging at least
    # ``far_pixel_radius`` pixels are drawn (docs/PERFORMANCE.md: the cost of rendering grows
    # with the geoms drawn). None applies no distance rule.
    view_distance_m: float | None = 250.0
    far_pixel_radius: float = 3.0
    # Geoms imaging smaller than this radius (pixels) are not drawn: they would cover a pixel or
    # less and only flicker.
    min_pixel_radius: float = 1.5
    # Anti-aliasing: each pixel of the gray and RGB streams is the mean of supersample x
    # supersample samples (depth and labels stay one sample at the pixel centre).
    supersample: int = 2
    # Sun shadows (shadow maps): off by default, because they halve the 500 Hz speed on a CPU.
    shadows: bool = False
    # Whether render.zarr keeps the 500 Hz gray frames (``intensity``). Only a fused render
    # (``eventsim render --events``), which converts them as they are drawn, may drop them: they
    # are most of the store and nothing but a later conversion reads them (check_keep_frames).
    keep_frames: bool = True
    # "balanced": the weather presets spread over each split by rule and still clips kept only in
    # their share (scenes.config); "drawn": both left to each sequence's seed, as renders before
    # the rule were (recorded_render_config), so such a dataset keeps its draw.
    conditions: str = "balanced"

    def __post_init__(self) -> None:
        # Every range has a documented maximum, so that no value (inf, NaN, 1e300) reaches the
        # arithmetic below or the renderer: options are checked before any work starts.
        check_number("--seconds", self.seconds, 0, MAX_SECONDS, unit="s", low_open=True)
        check_number("--lead-in", self.lead_in_s, 0, MAX_LEAD_IN_S, unit="s")
        check_number("--lead-in-spread", self.lead_in_spread_s, 0, MAX_LEAD_IN_S, unit="s")
        self._set_resolution()
        check_number("--hfov", self.hfov_deg, 10, 170, unit="degrees")
        _set(self, "physics_rate_hz", check_number("physics_rate_hz", self.physics_rate_hz, 1, 1_000_000, unit="Hz", integer=True))
        if 1_000_000 % self.physics_rate_hz:
            raise ConfigError(f"physics rate must divide 1 MHz (integer microsecond steps), got {self.physics_rate_hz} Hz")
        _set(self, "rate_hz", check_number("--rate", self.rate_hz, 1, self.physics_rate_hz, unit="Hz", integer=True))
        if self.physics_rate_hz % self.rate_hz:
            raise ConfigError(f"--rate must divide the physics rate {self.physics_rate_hz} Hz, got {self.rate_hz}")
        _set(self, "label_rate_hz", check_number("--label-rate", self.label_rate_hz, 1, self.rate_hz, unit="Hz", integer=True))
        if self.rate_hz % self.label_rate_hz:
            raise ConfigError(f"--label-rate must divide --rate {self.rate_hz} Hz, got {self.label_rate_hz}")
        if self.n_labels < 1:
            raise ConfigError(f"--seconds {self.seconds} gives no label frame at {self.label_rate_hz} Hz")
        check_number("max_depth_m", self.max_depth_m, 0, MAX_DISTANCE_M, unit="m", low_open=True)
        check_number("min_pixel_radius", self.min_pixel_radius, 0, 100, unit="pixels")
        check_number("far_pixel_radius", self.far_pixel_radius, 0, 100, unit="pixels")
        _set(self, "supersample", check_number("--supersample", self.supersample, 1, MAX_SUPERSAMPLE, integer=True))
        if self.conditions not in CONDITIONS:
            raise ConfigError(f"--conditions must be one of {', '.join(CONDITIONS)}, got {self.conditions!r}")
        for name in ("shadows", "keep_frames"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if self.view_distance_m is not None:
            try:
                check_number("--view-distance", self.view_distance_m, 0, MAX_DISTANCE_M, unit="m", low_open=True)
            except ConfigError as exc:
                raise ConfigError(f"{exc} (0 draws everything)") from None
        self.camera()  # the scene's own checks of the camera, which the ranges above satisfy

    def _set_resolution(self) -> None:
        message = f"--resolution must be WIDTHxHEIGHT, each a whole number in [8, {MAX_SIZE_PX}], got {self.width}x{self.height}"
        for name in ("width", "height"):
            try:
                value = check_number("--resolution", getattr(self, name), 8, MAX_SIZE_PX, integer=True)
            except ConfigError:
                raise ConfigError(message) from None
            _set(self, name, value)

    def camera(self) -> CameraConfig:
        """The ego camera these settings describe."""
        return CameraConfig(width=self.width, height=self.height, hfov_deg=self.hfov_deg)

    @property
    def step_us(self) -> int:
        return 1_000_000 // self.physics_rate_hz

    @property
    def steps_per_frame(self) -> int:
        return self.physics_rate_hz // self.rate_hz

    @property
    def frames_per_label(self) -> int:
        return self.rate_hz // self.label_rate_hz

    @property
    def n_vehicle(self) -> int:
        """Vehicle states: one per physics step over the duration (t = 0 included, end excluded)."""
        return int(round(self.seconds * self.physics_rate_hz))

    @property
    def n_lead_in(self) -> int:
        """The fewest physics steps driven before the first vehicle state (the lead-in without its spread)."""
        return int(round(self.lead_in_s * self.physics_rate_hz))

    def lead_in_steps(self, seed: int, draw: int = 0) -> int:
        """Physics steps sequence ``seed`` drives before its first vehicle state: ``lead_in_s`` plus a uniform draw
        in [0, ``lead_in_spread_s``] from an independent Generator on (seed, LEAD_IN_STREAM), or for a still
        clip's ``draw``-th redraw (scenes.config.still_allowed) on (seed, LEAD_IN_STREAM, draw)."""
        stream = [int(seed), LEAD_IN_STREAM] + ([int(draw)] if draw else [])
        # abs: -0.0 passes the >= 0 check but numpy refuses it as the high end; every other value is unchanged
        spread_s = np.random.default_rng(stream).uniform(0.0, abs(self.lead_in_spread_s))
        return int(round((self.lead_in_s + spread_s) * self.physics_rate_hz))

    @property
    def n_frames(self) -> int:
        return -(-self.n_vehicle // self.steps_per_frame)

    @property
    def n_labels(self) -> int:
        return -(-self.n_frames // self.frames_per_label)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RenderConfig":
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"unknown render settings {sorted(unknown)}; known: {sorted(names)}")
        return cls(**d)


def recorded_render_config(d: dict[str, Any]) -> dict[str, Any]:
    """A recorded render config (render.zarr's ``config`` attribute, dataset.json's ``configs.render``)
    with the value a field had before it existed: ``keep_frames`` True, since every earlier render kept
    its frames; ``conditions`` "drawn", since earlier renders left them to the seed. Comparing through
    this keeps files written before the field up to date."""
    return {"keep_frames": True, "conditions": "drawn", **d}


def check_keep_frames(config: RenderConfig, fused: bool) -> None:
    """Refuse a render that would drop its frames without converting them (no ``--events``).

    Raises:
        ConfigError: naming the fix.
    """
    if not config.keep_frames and not fused:
        raise ConfigError("--keep-frames is only optional with --events: a render without events keeps its frames for "
                          "`eventsim convert`; add --events to convert while rendering, or keep the frames")
