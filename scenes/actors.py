"""What moves in a world, as the traffic model, the pedestrians, the tests and the recorder see it.

Every actor is a footprint on the ground plane: a car an oriented box (centre, heading, half
length along the heading, half width across it), a pedestrian a disc of :data:`PED_RADIUS_M`.
The views are snapshots at one control time (100 Hz); the overlap tests are the one definition of
"two actors touch" that the traffic rules avoid and tests/test_world.py checks.
"""

from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property

import numpy as np

from scenes.classes import SemanticClass

__all__ = ["CAR_HALF_LEN_M", "CAR_HALF_WID_M", "PED_RADIUS_M", "ActorClass", "SemanticClass", "CarsView", "PedsView",
           "ActorTable", "PED_ID_BASE", "box_overlaps", "box_disc_overlaps", "footprint_overlaps"]

# The ego car's footprint half extents (scenes.vehicle's body, with its wheels).
CAR_HALF_LEN_M, CAR_HALF_WID_M = 2.25, 0.9
PED_RADIUS_M = 0.25
# Actor ids: traffic cars 0.., pedestrians PED_ID_BASE.. (stable within a sequence).
PED_ID_BASE = 1000


class ActorClass(IntEnum):
    """What kind of actor a row of an :class:`ActorTable` is."""

    CAR = 0
    PEDESTRIAN = 1


@dataclass(frozen=True)
class CarsView:
    """Every car at one control time, the ego car LAST (index -1)."""

    xy: np.ndarray  # (N, 2) footprint centre, metres
    heading: np.ndarray  # (N,) rad
    speed: np.ndarray  # (N,) m/s along heading
    half_len: np.ndarray  # (N,)
    half_wid: np.ndarray  # (N,)

    @cached_property
    def half(self) -> np.ndarray:
        """(N, 2) half length, half width."""
        return np.stack([self.half_len, self.half_wid], 1)


@dataclass(frozen=True)
class PedsView:
    """Every pedestrian at one control time."""

    xy: np.ndarray  # (P, 2)
    vel: np.ndarray  # (P, 2) m/s
    on_road: np.ndarray  # (P,) bool: on a crossing (the only place pedestrians may be on the road)


@dataclass(frozen=True)
class ActorTable:
    """The actors of a sequence, fixed for its length: what render.zarr's ``actors/`` group describes."""

    ids: np.ndarray  # (A,) int32: traffic cars 0.., then pedestrians PED_ID_BASE..
    kind: np.ndarray  # (A,) uint8 ActorClass
    semantic: np.ndarray  # (A,) uint8 SemanticClass (VEHICLE / PEDESTRIAN)
    size_m: np.ndarray  # (A, 3) float32 full length, width, height of the actor's box


def _axes(yaw: np.ndarray) -> np.ndarray:
    """(M, 2, 2): per box its unit x axis (heading) and y axis (left)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)


def box_overlaps(xy_a: np.ndarray, yaw_a: np.ndarray, half_a: np.ndarray, xy_b: np.ndarray, yaw_b: np.ndarray,
                 half_b: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Whether oriented boxes a[k] and b[k] overlap, for M pairs at once (separating axis theorem).

    ``xy`` (M, 2), ``yaw`` (M,), ``half`` (M, 2) = (half length, half width); ``margin`` grows
    both boxes by that much on every side. Touching counts as overlapping. Returns (M,) bool.
    """
    xy_a, xy_b = np.atleast_2d(xy_a), np.atleast_2d(xy_b)
    ax_a, ax_b = _axes(np.atleast_1d(yaw_a)), _axes(np.atleast_1d(yaw_b))
    ha, hb = np.atleast_2d(half_a) + margin, np.atleast_2d(half_b) + margin
    d = xy_b - xy_a
    sep = np.zeros(len(d), bool)
    for axes in (ax_a, ax_b):
        for k in range(2):
            u = axes[:, k]  # (M, 2)
            ra = (ha * np.abs(np.einsum("mij,mj->mi", ax_a, u))).sum(1)
            rb = (hb * np.abs(np.einsum("mij,mj->mi", ax_b, u))).sum(1)
            sep |= np.abs((d * u).sum(1)) > ra + rb
    return ~sep


def box_disc_overlaps(xy_box: np.ndarray, yaw: np.ndarray, half: np.ndarray, xy_disc: np.ndarray,
                      r: float | np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Whether box[k] and disc[k] overlap, for M pairs (the disc centre clamped into the box's frame).

    Shapes as :func:`box_overlaps`; ``r`` a scalar or (M,). Touching counts. Returns (M,) bool.
    """
    ax = _axes(np.atleast_1d(yaw))
    d = np.atleast_2d(xy_disc) - np.atleast_2d(xy_box)
    local = np.einsum("mij,mj->mi", ax, d)
    h = np.atleast_2d(half) + margin
    gap = local - np.clip(local, -h, h)
    return (gap ** 2).sum(1) <= (np.asarray(r) + margin) ** 2


def _close_pairs(xy_a: np.ndarray, r_a: np.ndarray, xy_b: np.ndarray, r_b: np.ndarray,
                 upper: bool) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (a, b) whose bounding circles touch; ``upper``: a and b are one set, only a < b."""
    d2 = ((xy_a[:, None] - xy_b[None]) ** 2).sum(-1)
    close = d2 <= (r_a[:, None] + r_b[None]) ** 2
    if upper:
        close &= np.arange(len(xy_a))[:, None] < np.arange(len(xy_b))[None]
    return np.nonzero(close)


def footprint_overlaps(cars: CarsView, peds: PedsView, margin: float = 0.0) -> list[tuple[str, int, int]]:
    """Every overlapping pair: ("car-car", i, j) with i < j, ("car-ped", car, ped), ("ped-ped", i, j).

    Indices are rows of the views (the ego car is row ``len(cars.xy) - 1``), in a fixed order. Pairs
    whose bounding circles do not touch are ruled out first (the exact tests run on the few left).
    """
    out: list[tuple[str, int, int]] = []
    half = cars.half
    r_car = np.hypot(half[:, 0], half[:, 1]) + margin
    r_ped = np.full(len(peds.xy), PED_RADIUS_M + margin)
    i, j = _close_pairs(cars.xy, r_car, cars.xy, r_car, True)
    if len(i):
        hit = box_overlaps(cars.xy[i], cars.heading[i], half[i], cars.xy[j], cars.heading[j], half[j], margin)
        out += [("car-car", int(a), int(b)) for a, b in zip(i[hit], j[hit])]
    c, q = _close_pairs(cars.xy, r_car, peds.xy, r_ped, False)
    if len(c):
        hit = box_disc_overlaps(cars.xy[c], cars.heading[c], half[c], peds.xy[q], PED_RADIUS_M, margin)
        out += [("car-ped", int(a), int(b)) for a, b in zip(c[hit], q[hit])]
    i, j = _close_pairs(peds.xy, r_ped, peds.xy, r_ped, True)
    out += [("ped-ped", int(a), int(b)) for a, b in zip(i, j)]
    return out
