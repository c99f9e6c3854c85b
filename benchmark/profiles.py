"""Benchmark profiles: what data to generate, how wide the nets are, how long they train.

Three profiles (frozen dataclasses, validated on creation, ``to_dict`` for the report):

* ``paper``: the paper's settings (Sec. III-F, IV): 512x256 renders, 224x224 random crops, batch 8,
  Adam 3e-4, base 32, samples of 10 packages, 27,000 iterations. Meant for a GPU.
* ``quick`` (default): sized from measurements so that data generation, the training of all five
  models and the evaluation finish within 60 minutes on a 2-core CPU without GPU (README, "Benchmark").
  Same architectures and protocol, narrower (base 8) and smaller (160x80 renders, 64x128 crops); one
  change to the loss, lambda = 0.5 in the SI term (see ``Profile.si_lambda`` and the README).
* ``smoke``: a couple of minutes, used by the tests; tiny everything, shorter samples.

The training protocol is fixed by the paper and shared by all profiles: packages of K = 5 voxel grids
at 25 Hz followed by a frame (5 Hz), full backpropagation through a sample, RAM Net supervised after
the frame and after each package's 5th grid, the baselines after the frame only.
"""

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Optional

from ramnet.names import MODEL_NAMES

if TYPE_CHECKING:
    from eventsim.render.config import RenderConfig

__all__ = ["DataSpec", "Profile", "PROFILES", "get_profile", "MODEL_NAMES", "TRAIN_FRAME_RATE_HZ"]

#: frames per second in training samples: a package is K = label rate / 5 Hz voxel grids, then a frame
TRAIN_FRAME_RATE_HZ = 5.0


@dataclass(frozen=True)
class DataSpec:
    """The dataset a profile generates: towns 1-3 for training, town 5 for validation and test.

    Town 5's sequence ``i`` is in the validation area for even ``i`` and the test area for odd ``i``
    (``scenes.town_split``), so ``town5_sequences = 2 n`` gives n of each.
    """

    train_towns: tuple[int, ...] = (1, 2, 3)
    train_sequences: int = 2  # per training town
    town5_sequences: int = 4  # indices 0 .. n-1, val and test alternating (scenes.town_split)
    seconds: float = 4.0
    width: int = 160
    height: int = 80
    rate_hz: int = 500
    label_rate_hz: int = 25
    seed: int = 0
    workers: int = 2

    def __post_init__(self) -> None:
        if not self.train_towns or any(t not in (1, 2, 3) for t in self.train_towns):
            raise ValueError(f"train_towns must be a subset of (1, 2, 3), got {self.train_towns}")
        if self.train_sequences < 1 or self.town5_sequences < 2:
            raise ValueError(f"need >= 1 training sequence per town and >= 2 town-5 sequences (one val, one test), got {self.train_sequences}, {self.town5_sequences}")

    def render_config(self) -> "RenderConfig":
        """The render settings of every town (the rest are RenderConfig's defaults)."""
        from eventsim.render.config import RenderConfig  # here, not at the top: `benchmark --help` loads no zarr

        return RenderConfig(seconds=self.seconds, width=self.width, height=self.height, rate_hz=self.rate_hz,
                            label_rate_hz=self.label_rate_hz)

    def towns(self) -> tuple[tuple[int, int], ...]:
        """(town, number of sequences) for every town the spec renders, training towns first."""
        return tuple((t, self.train_sequences) for t in self.train_towns) + ((5, self.town5_sequences),)

    def expected_sequences(self) -> dict[str, str]:
        """``townNN/seq_NNNN`` -> split, for every sequence of the spec."""
        from eventsim.formats.manifest import sequence_key
        from scenes import town_split

        return {sequence_key(t, i): town_split(t, i) for t, n in self.towns() for i in range(n)}


@dataclass(frozen=True)
class Profile:
    """Everything one ``benchmark run`` is configured by, besides the data location."""

    name: str
    data: DataSpec
    # --- models (the paper's architectures; only the width may shrink)
    base_channels: int = 32
    num_encoders: int = 3
    # --- training (Sec. III-F)
    crop: tuple[int, int] = (224, 224)  # (h, w) random crop
    batch_size: int = 8
    lr: float = 3e-4
    # lambda of the SI loss: 1 (the paper's) makes it blind to a constant in log depth, so nothing
    # but long training pins the overall scale that abs rel measures; see the quick profile.
    si_lambda: float = 1.0
    iterations: int = 27_000
    sequence_length: int = 10  # packages per sample
    step: int = 5  # packages between sample starts
    checkpoint_every: int = 500
    val_every: int = 500
    val_samples: int = 64  # validation samples (full frame, no flip) per validation
    # --- evaluation (Sec. V)
    eval_frame_rates_hz: tuple[float, ...] = (5.0, 1.0)  # Fig. 4b, Fig. 4c
    warmup_grids: int = 10  # the released test.py skips the first 2 packages (10 grids) of a recording
    qualitative_frames: int = 3
    # --- execution
    threads: int = 1  # torch intra-op threads (docs/PERFORMANCE.md: 2 win on an idle 2-core VM, lose badly on a busy one)
    notes: str = ""

    def __post_init__(self) -> None:
        divisor = 2**self.num_encoders
        if any(c % divisor or c < 8 for c in self.crop):
            raise ValueError(f"crop {self.crop} must be multiples of {divisor} (2 ** num_encoders) and >= 8")
        if not 0.0 <= self.si_lambda <= 1.0:
            raise ValueError(f"si_lambda must be in [0, 1], got {self.si_lambda}")
        for name in ("batch_size", "iterations", "sequence_length", "step", "checkpoint_every", "val_every", "val_samples"):
            if getattr(self, name) < 1:
                raise ValueError(f"Profile.{name} must be >= 1, got {getattr(self, name)}")
        problem = self.unfit(width=self.data.width, height=self.data.height, seconds=self.data.seconds,
                             label_rate_hz=self.data.label_rate_hz)
        if problem:
            raise ValueError(f"profile {self.name}: {problem}")

    def unfit(self, *, width: int, height: int, seconds: float, label_rate_hz: float) -> Optional[str]:
        """Why this profile cannot train and evaluate on renders with these settings, or None if it can.

        Checked for the profile's own data on creation and for a dataset of the user's own before a run.
        """
        if self.crop[0] > height or self.crop[1] > width:
            return f"the {self.crop[1]}x{self.crop[0]} crop (WxH) is larger than its {width}x{height} frames"
        rates = (TRAIN_FRAME_RATE_HZ, *self.eval_frame_rates_hz)
        if any(abs(label_rate_hz / r - round(label_rate_hz / r)) > 1e-6 or round(label_rate_hz / r) < 1 for r in rates):
            return f"its labels at {label_rate_hz:g} Hz are not a multiple of the frame rates ({', '.join(f'{r:g}' for r in rates)} Hz)"
        k = round(label_rate_hz / TRAIN_FRAME_RATE_HZ)
        packages = int(seconds * label_rate_hz - 1) // k
        if packages < self.sequence_length:
            return f"its {seconds:g} s sequences hold {packages} packages of {k} grids, fewer than the {self.sequence_length} of a sample"
        return None

    def model_options(self) -> dict[str, Any]:
        return {"base_channels": self.base_channels, "num_encoders": self.num_encoders}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


PROFILES: dict[str, Profile] = {
    "paper": Profile(
        name="paper",
        data=DataSpec(train_sequences=40, town5_sequences=40, seconds=10.0, width=512, height=256, workers=16),
        notes="The paper's settings (Sec. III-F): 224x224 crops, batch 8, Adam 3e-4, base 32, L = 10, 27k iterations; for a GPU.",
    ),
    "quick": Profile(
        name="quick",
        data=DataSpec(train_sequences=6, town5_sequences=8, seconds=4.0, width=160, height=80, workers=2),
        base_channels=8,
        crop=(64, 128),
        batch_size=2,
        lr=1e-3,
        si_lambda=0.5,
        iterations=300,
        step=1,
        checkpoint_every=25,
        val_every=50,
        val_samples=8,
        threads=2,
        notes="Sized for 60 min on a 2-core CPU (README, Benchmark): base 8 instead of 32, 160x80 renders with 64x128 crops, "
              "batch 2, lr 1e-3 for the short schedule, 300 iterations, overlapping samples (step 1 package), "
              "SI loss lambda 0.5 (Eigen et al.'s training value; the paper's 1 leaves the absolute scale untrained at this length).",
    ),
    "smoke": Profile(
        name="smoke",
        data=DataSpec(train_towns=(1,), train_sequences=1, town5_sequences=2, seconds=1.2, width=64, height=32, workers=2),
        base_channels=4,
        crop=(32, 48),
        batch_size=2,
        lr=1e-3,
        iterations=4,
        sequence_length=2,
        step=1,
        checkpoint_every=2,
        val_every=2,
        val_samples=2,
        qualitative_frames=2,
        notes="For the tests: every stage, tiny sizes; samples of 2 packages.",
    ),
}


def get_profile(name: str) -> Profile:
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown profile {name!r}; choose one of {sorted(PROFILES)}") from None
