"""The fixed settings of the towns: which exist, their styles and splits, what a sequence of each holds.

The split rule lives here alone (towns 1-3 train; town 5's sequences alternate val, test), and
so does the map area that holds each split; callers ask :func:`town_split` and
:func:`split_area` rather than restating them.
"""

from scenes.errors import SceneError
from scenes.layout import AREAS

__all__ = ["TOWNS", "TOWN_STYLES", "SPLITS", "N_TRAFFIC", "N_PEDS", "PARKED_FRACTION", "ROAD_SPEEDS_MPS",
           "check_town", "town_split", "split_area"]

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
