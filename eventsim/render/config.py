"""The resolved configuration of the render stage, validated on creation."""

from dataclasses import asdict, dataclass, fields
from typing import Any

from eventsim.errors import ConfigError

__all__ = ["RenderConfig"]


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
    width: int = 512
    height: int = 256
    hfov_deg: float = 90.0
    rate_hz: int = 500
    label_rate_hz: int = 25
    physics_rate_hz: int = 1000
    max_depth_m: float = 1000.0
    # Geoms beyond this are not drawn, and the fog is made to end here so that they fade out
    # rather than pop (docs/PERFORMANCE.md: the cost of rendering grows with geoms drawn).
    # None draws everything in view, with the weather's own fog.
    view_distance_m: float | None = 250.0
    # Geoms imaging smaller than this radius (pixels) are not drawn: without anti-aliasing they
    # would only flicker in single pixels.
    min_pixel_radius: float = 1.5

    def __post_init__(self) -> None:
        if not self.seconds > 0:
            raise ConfigError(f"--seconds must be > 0, got {self.seconds}")
        if not self.lead_in_s >= 0:
            raise ConfigError(f"--lead-in must be >= 0 s, got {self.lead_in_s}")
        if self.width < 8 or self.height < 8 or self.width % 8 or self.height % 8:
            raise ConfigError(f"--resolution must be at least 8x8 and multiples of 8 (RAM Net's encoders halve it 3 times), got {self.width}x{self.height}")
        if not 1.0 <= self.hfov_deg <= 170.0:
            raise ConfigError(f"--hfov must be in [1, 170] degrees, got {self.hfov_deg}")
        if self.physics_rate_hz <= 0 or 1_000_000 % self.physics_rate_hz:
            raise ConfigError(f"physics rate must divide 1 MHz (integer microsecond steps), got {self.physics_rate_hz} Hz")
        if self.rate_hz <= 0 or self.physics_rate_hz % self.rate_hz:
            raise ConfigError(f"--rate must divide the physics rate {self.physics_rate_hz} Hz, got {self.rate_hz}")
        if self.label_rate_hz <= 0 or self.rate_hz % self.label_rate_hz:
            raise ConfigError(f"--label-rate must divide --rate {self.rate_hz} Hz, got {self.label_rate_hz}")
        if self.n_labels < 1:
            raise ConfigError(f"--seconds {self.seconds} gives no label frame at {self.label_rate_hz} Hz")
        if not self.max_depth_m > 0:
            raise ConfigError(f"max depth must be > 0 m, got {self.max_depth_m}")
        if not self.min_pixel_radius >= 0:
            raise ConfigError(f"min pixel radius must be >= 0, got {self.min_pixel_radius}")
        if self.view_distance_m is not None and not self.view_distance_m > 0:
            raise ConfigError(f"view distance must be > 0 m or None, got {self.view_distance_m}")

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
        """Physics steps driven before the first vehicle state."""
        return int(round(self.lead_in_s * self.physics_rate_hz))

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
