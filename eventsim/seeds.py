"""Seeds of sequences, derived so that output never depends on worker count or order."""

import numpy as np

__all__ = ["sequence_seed", "STAGE_RENDER", "STAGE_CONVERT"]

# Each stage draws from its own stream, so adding a random draw to one stage never shifts another's.
STAGE_RENDER = 0
STAGE_CONVERT = 1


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
