"""Seeds of sequences, derived so that output never depends on worker count or order."""

import numpy as np

from eventsim.errors import check_number

__all__ = ["sequence_seed", "check_master_seed", "MAX_MASTER_SEED", "STAGE_RENDER", "STAGE_CONVERT"]

# Master seeds are recorded in dataset.json and every file's attributes; below 2^63 they fit the
# int64 of any reader.
MAX_MASTER_SEED = (1 << 63) - 1

# Each stage draws from its own stream, so adding a random draw to one stage never shifts another's.
STAGE_RENDER = 0
STAGE_CONVERT = 1


def check_master_seed(master_seed: object) -> int:
    """``master_seed`` (the ``--seed`` option) as an int in [0, MAX_MASTER_SEED], else ConfigError."""
    return check_number("--seed", master_seed, 0, MAX_MASTER_SEED, integer=True)


def sequence_seed(master_seed: int, town: int, index: int, stage: int = STAGE_RENDER) -> int:
    """A 63-bit seed that depends on (master seed, town, sequence index, stage) alone.

    Uses numpy's SeedSequence (a hash designed for this), not ``hash()`` or arithmetic on the
    inputs, so neighbouring sequences get unrelated streams.
    """
    for name, value in (("master_seed", master_seed), ("town", town), ("index", index)):
        if int(value) < 0:
            raise ValueError(f"{name} must be >= 0, got {value}")
    seq = np.random.SeedSequence([int(master_seed), int(town), int(index), int(stage)])
    return int(seq.generate_state(2, dtype=np.uint32).astype(np.uint64) @ np.array([1 << 31, 1], dtype=np.uint64)) & ((1 << 63) - 1)
