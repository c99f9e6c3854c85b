"""The world obeys its rules, on every town and area, over 50 seeds of 10 s of physics (no rendering).

scenes.audit drives each seed and records, per decision (100 Hz), every pair of actors whose
footprints overlap (cars as boxes, the ego car included, pedestrians as discs); at 20 Hz, every
pedestrian whose footprint touches the carriageway outside a crossing; every stop-line pass, the
cars waiting at red, the colours each signalized approach showed and whether the lamps drawn match.
These checks fail on the world before issue 13 (traffic cars overlapped, pedestrians walked across
the road, the lamps were fixed). The seeds are shared by two processes (CI's machine has two cores).
"""

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from functools import reduce
from operator import add

import pytest

from scenes.audit import Audit, audit_drive
from scenes.signals import RED

AREAS = [(1, None), (2, None), (3, None), (5, "val"), (5, "test")]
SEEDS = range(50)
SECONDS = 10.0
WORKERS = 2


def _audit_seeds(job: tuple) -> Audit:
    """One worker's share of the seeds: independent worlds, added up."""
    town, split, seeds = job
    return reduce(add, (audit_drive(town, split, seed, SECONDS) for seed in seeds))


@pytest.fixture(scope="module", params=AREAS, ids=lambda a: f"town{a[0]}{a[1] or ''}")
def world(request) -> tuple[int, Audit]:
    town, split = request.param
    jobs = [(town, split, list(SEEDS[i::WORKERS])) for i in range(WORKERS)]
    with ProcessPoolExecutor(WORKERS, mp_context=multiprocessing.get_context("spawn")) as pool:
        return town, reduce(add, pool.map(_audit_seeds, jobs))


def test_no_footprints_overlap(world):
    _, a = world
    assert not a.overlaps, f"{len(a.overlaps)} overlaps, first {a.overlaps[:5]}"


def test_no_pedestrian_on_the_carriageway_outside_crossings(world):
    _, a = world
    assert a.ped_samples > 0
    assert not a.ped_on_road, f"{len(a.ped_on_road)} pedestrian samples on the road, first {a.ped_on_road[:5]}"


def test_no_car_passes_a_red_light_and_cars_wait_at_red(world):
    _, a = world
    red = [e for e in a.line_passes if e["state"] == RED]
    assert not red, f"{len(red)} stop lines passed on red, first {red[:3]}"
    ungranted = [e for e in a.line_passes if not e["granted"]]
    assert not ungranted, f"{len(ungranted)} junctions entered without a grant, first {ungranted[:3]}"
    assert len(a.line_passes) > len(SEEDS), "hardly anyone crossed a junction"
    if len(a.seen):
        assert a.waiting_at_red > 0, "nobody ever waited at a red light"


def test_every_light_cycles(world):
    town, a = world
    if not len(a.seen):
        assert town == 2  # the suburb has stop signs only
        return
    assert (a.seen == 0b111).all(), f"{int((a.seen != 0b111).sum())} approaches never showed all three colours"
    assert a.both_green == 0, "both phase groups of a junction were green at once"
    assert a.lamps_ok, "a lamp's colour did not match its light's state"
