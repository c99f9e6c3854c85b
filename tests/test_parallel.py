"""eventsim.parallel's local pool: a worker that dies outright (no Python error) costs a rerun, not the batch."""

import os
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import pytest

from eventsim.parallel import run_tasks


def _die_once(*, progress, marker: str, value: int) -> int:
    """Kills its worker process the first time it runs with ``marker`` (as a segfault in a library would)."""
    path = Path(marker)
    if marker and not path.exists():
        path.write_text("died")
        os._exit(1)
    progress(1)
    return value * 10


def test_a_task_whose_worker_dies_runs_again_and_every_result_arrives(tmp_path):
    tasks = [{"marker": str(tmp_path / "m1") if v == 1 else "", "value": v} for v in range(4)]
    got = dict((kw["value"], r) for kw, r in run_tasks(_die_once, tasks, workers=2, total_units=4, desc="t", show_progress=False))
    assert got == {0: 0, 1: 10, 2: 20, 3: 30}
    assert (tmp_path / "m1").read_text() == "died"  # it did die once


def _always_die(*, progress, value: int) -> int:
    os._exit(1)


def test_a_task_that_always_kills_its_worker_fails_after_the_retries():
    with pytest.raises(BrokenProcessPool):
        list(run_tasks(_always_die, [{"value": 1}, {"value": 2}], workers=2, total_units=2, desc="t",
                       show_progress=False, max_retries=1))
