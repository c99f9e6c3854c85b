"""The ego camera's configuration and its name in the built model."""

import math
from dataclasses import asdict, dataclass

import numpy as np

from scenes.errors import SceneConfigError

__all__ = ["CameraConfig", "CAMERA_NAME"]

# The camera renderers look up in the compiled model (scenes.vehicle mounts it on the ego car).
CAMERA_NAME = "ego_cam"


@dataclass(frozen=True)
class CameraConfig:
    """The ego camera: image size, horizontal field of view, mount pose in the vehicle frame (m, deg)."""

    width: int = 512
    height: int = 256
    hfov_deg: float = 90.0
    mount_pos_m: tuple = (1.0, 0.0, 1.6)
    mount_pitch_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 8 or v > 4096:
                raise SceneConfigError(f"CameraConfig.{name} must be an integer in [8, 4096], got {v!r}")
        if not 10.0 <= float(self.hfov_deg) <= 170.0:
            raise SceneConfigError(f"CameraConfig.hfov_deg must be in [10, 170] degrees, got {self.hfov_deg!r}")
        if len(self.mount_pos_m) != 3:
            raise SceneConfigError(f"CameraConfig.mount_pos_m must be (x, y, z) metres, got {self.mount_pos_m!r}")
        if not -45.0 <= float(self.mount_pitch_deg) <= 45.0:
            raise SceneConfigError(f"CameraConfig.mount_pitch_deg must be in [-45, 45], got {self.mount_pitch_deg!r}")
        object.__setattr__(self, "mount_pos_m", tuple(float(v) for v in self.mount_pos_m))

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view: 2 atan(tan(hfov / 2) * height / width)."""
        return math.degrees(2 * math.atan(math.tan(math.radians(self.hfov_deg) / 2) * self.height / self.width))

    def to_dict(self) -> dict:
        """JSON-able fields, with the derived vertical field of view for readers of the metadata."""
        d = asdict(self)
        d["mount_pos_m"] = list(self.mount_pos_m)
        d["fovy_deg"] = self.fovy_deg
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "CameraConfig":
        """The inverse of :meth:`to_dict`; derived and unknown keys are ignored."""
        return cls(**{k: d[k] for k in ("width", "height", "hfov_deg", "mount_pos_m", "mount_pitch_deg") if k in d})
