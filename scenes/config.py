"""The fixed settings of the towns: which exist, their styles and splits, what a sequence of each holds.

The split rule lives here alone (towns 1-3 train; town 5's sequences alternate val, test), and
so does the map area that holds each split; callers ask :func:`town_split` and
:func:`split_area` rather than restating them.

So do the conditions each split holds, spread evenly over the splits by rule, not left to the draw. **Weather** (:func:`sequence_preset`): the k-th sequence of a split takes slot
``k + offset`` of a cycle of the eight presets drawn from the master seed, built so that any four
consecutive slots hold one preset of each family of :data:`PRESET_FAMILIES` (clear, cloud, mist,
low light: one in four is dusk or night) and any eight hold every preset once; the three training
towns start a third of the cycle apart, so that the training split as a whole is as even as its
counts allow (every preset within one sequence of every other, tests/test_splits.py). **Still
clips** (:func:`still_allowed`): a clip in which the ego car never moves (below
:data:`STOPPED_M_S` throughout) is kept only in the slots of a split's allotment, a share
:data:`STILL_SHARE` of its sequences, the share of such windows in the world's own drives
(docs/REALISM.md, "Still clips"); elsewhere the render draws the clip's lead-in again
(``eventsim.render.sequence``).
"""

import numpy as np

from scenes.errors import SceneError
from scenes.layout import AREAS
from scenes.weather import PRESETS

__all__ = ["TOWNS", "TOWN_STYLES", "SPLITS", "N_TRAFFIC", "N_PEDS", "PARKED_FRACTION", "ROAD_SPEEDS_MPS",
           "check_town", "town_split", "split_area", "split_position", "PRESET_FAMILIES", "preset_cycle", "sequence_preset",
           "STOPPED_M_S", "STILL_SHARE", "stopped", "is_still", "still_allowed", "MAX_STILL_REDRAWS"]

TOWNS: tuple[int, ...] = (1, 2, 3, 5)
TOWN_STYLES = {1: "downtown grid", 2: "suburb, curved streets", 3: "industrial / arterial", 5: "mixed"}
# A town's sequences cycle through its splits; split k is built in the map area AREAS[town][k].
SPLITS: dict[int, tuple[str, ...]] = {1: ("train",), 2: ("train",), 3: ("train",), 5: ("val", "test")}
N_TRAFFIC = {1: 14, 2: 10, 3: 12, 5: 12}
N_PEDS = {1: 36, 2: 18, 3: 14, 5: 26}
PARKED_FRACTION = {1: 0.08, 2: 0.35, 3: 0.12, 5: 0.15}
# Cruise speed ranges (m/s) per road kind (scenes.traffic.road_kind), drawn per route leg for every car:
# two-lane avenues and arterials are faster, industrial side streets slower.
ROAD_SPEEDS_MPS = {"downtown": (8.0, 11.0), "avenue": (9.0, 12.0), "suburb": (7.0, 10.0), "industrial": (7.0, 10.0),
                   "arterial": (11.0, 15.0)}


def check_town(town: object) -> None:
    """Raise SceneError unless ``town`` is one of :data:`TOWNS`."""
    if town not in TOWNS:
        raise SceneError(f"unknown town {town!r}: valid towns are {', '.join(map(str, TOWNS))}")


def town_split(town: int, index: int) -> str:
    """The split of sequence ``index`` of ``town``: train for towns 1-3; town 5 even -> val, odd -> test."""
    check_town(town)
    splits = SPLITS[town]
    return splits[int(index) % len(splits)]


def split_area(town: int, split: str | None) -> tuple[str, str]:
    """``(split, area)``: the split asked for (None: the town's first) and the map area that holds it.

    Raises SceneError for a split the town does not hold.
    """
    check_town(town)
    splits = SPLITS[town]
    if split is None:
        split = splits[0]
    if split not in splits:
        if len(splits) == 1:
            raise SceneError(f"town {town} has only the {splits[0]!r} split, got split={split!r}")
        raise SceneError(f"town {town} holds the {' and '.join(map(repr, splits))} splits, got split={split!r}")
    return split, AREAS[town][splits.index(split)]


def split_position(town: int, index: int) -> int:
    """Which sequence of its town's split ``index`` is: ``index`` itself in towns 1-3, ``index // 2`` in town 5."""
    check_town(town)
    return int(index) // len(SPLITS[town])


# --- conditions per split (module docstring)

#: the presets by what they do to the image: direct sun, diffuse light, fog that hides the far field,
#: lamps and headlights in low light. Two each, so a cycle of 8 holds each family twice.
PRESET_FAMILIES: dict[str, tuple[str, str]] = {
    "clear": ("clear_noon", "clear_afternoon"),
    "cloud": ("cloudy", "overcast"),
    "mist": ("haze", "fog"),
    "low light": ("dusk", "night"),
}
assert sorted(p for pair in PRESET_FAMILIES.values() for p in pair) == sorted(PRESETS)
# Where each town's sequences enter the cycle: the training towns a third of it apart (town 5's
# validation and test areas both at 0, so validation holds the test set's conditions).
_CYCLE_OFFSET = {1: 0, 2: 3, 3: 6, 5: 0}
# The cycle's own stream of the master seed, apart from every sequence's.
_CYCLE_STREAM = 0x5EA7


def preset_cycle(master_seed: int) -> tuple[str, ...]:
    """The eight presets in the order the sequences of a split take them, drawn from ``master_seed``:
    the families in a drawn order, first one member of each, then the other (module docstring)."""
    rng = np.random.default_rng([int(master_seed), _CYCLE_STREAM])
    families = [list(PRESET_FAMILIES.values())[i] for i in rng.permutation(len(PRESET_FAMILIES))]
    first = rng.integers(2, size=len(families))
    return tuple(f[(int(a) + half) % 2] for half in (0, 1) for f, a in zip(families, first))


def sequence_preset(master_seed: int, town: int, index: int) -> str:
    """The weather preset of sequence ``index`` of ``town`` under the balanced rule (module docstring)."""
    cycle = preset_cycle(master_seed)
    return cycle[(split_position(town, index) + _CYCLE_OFFSET[town]) % len(cycle)]


#: the ego car counts as stopped below this speed (m/s), as perf/motion_stats.py counts a stop.
STOPPED_M_S = 0.3
#: the share of clips that may be still (the ego car stopped throughout): in the world's own drives
#: 4.6% of 8 s windows (the validation and test recordings) and 8.8% of 4 s ones are still
#: (perf/motion_stats.py, docs/REALISM.md "Still clips"); the rounded 8 s share, so no split holds more.
STILL_SHARE = 0.05


#: how often a render draws a still clip's lead-in again before it keeps the clip as it is (flagged still).
MAX_STILL_REDRAWS = 4


def stopped(speed_m_s: np.ndarray) -> np.ndarray:
    """Per sample of the ego car's speed (m/s, signed along its heading), whether it is stopped: slower
    than :data:`STOPPED_M_S` either way."""
    return np.abs(np.asarray(speed_m_s)) < STOPPED_M_S


def is_still(speed_m_s: np.ndarray) -> bool:
    """Whether a clip's ego speeds (any rate) are all :func:`stopped`: the car never moves."""
    return bool(np.all(stopped(speed_m_s)))


def still_allowed(town: int, index: int) -> bool:
    """Whether sequence ``index`` of ``town`` holds a slot of its split's still-clip allotment: every
    1 / STILL_SHARE-th position, the first halfway (the k-th sequence rounds the split's allotment
    k * STILL_SHARE to the nearest whole clip, so a split of fewer than 1 / (2 STILL_SHARE) holds none)."""
    k = split_position(town, index)
    return int(np.floor((k + 1) * STILL_SHARE + 0.5)) > int(np.floor(k * STILL_SHARE + 0.5))
