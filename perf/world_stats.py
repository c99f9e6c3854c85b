"""Issue 13's rule figures: what the world's actors did over many physics-only drives (docs/REALISM.md, "World").

Usage:
    .venv/bin/python perf/world_stats.py                      # 50 seeds x 10 s per town and area, 2 workers
    .venv/bin/python perf/world_stats.py --seeds 10 --seconds 30

Each drive is scenes.audit.audit_drive (the checks tests/test_world.py asserts): per town (town 5 per
area) the table gives the simulated time, footprint overlaps between actors (decisions at 100 Hz
with an overlapping pair), pedestrian samples (20 Hz) on the carriageway outside a crossing out of
all samples, stop-line passes by the light's state and without a grant, car-seconds spent waiting
at a red light, and the signalized approaches that showed all three colours.
"""

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from functools import reduce
from operator import add

from scenes.audit import Audit, audit_drive
from scenes.signals import GREEN, RED, YELLOW

AREAS = [(1, None), (2, None), (3, None), (5, "val"), (5, "test")]


def _audit(job: tuple) -> Audit:
    town, split, seed, seconds = job
    return audit_drive(town, split, seed, seconds)


def _row(town: int, split: str | None, a: Audit, n_seeds: int) -> str:
    by_state = {s: sum(e["state"] == s for e in a.line_passes) for s in (GREEN, YELLOW, RED)}
    ungranted = sum(not e["granted"] for e in a.line_passes)
    ego = sum(e["ego"] for e in a.line_passes)
    cycled = f"{int((a.seen == 0b111).sum())}/{len(a.seen)}" if len(a.seen) else "-"
    return (f"| {town}{' ' + split if split else ''} | {n_seeds} | {a.seconds:.0f} | {len(a.overlaps)} | "
            f"{len(a.ped_on_road)} / {a.ped_samples} | {by_state[GREEN]} / {by_state[YELLOW]} / {by_state[RED]} | {ungranted} | "
            f"{ego} | {a.waiting_at_red / 100:.0f} | {cycled} | {'yes' if a.lamps_ok else 'NO'} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=50, help="sequence seeds 0..N-1 per town and area")
    p.add_argument("--seconds", type=float, default=10.0, help="seconds driven from rest per seed")
    p.add_argument("--workers", type=int, default=2)
    a = p.parse_args()
    t0 = time.perf_counter()
    print("| town | seeds | simulated s | overlapping pairs | pedestrian samples on the road outside crossings / all | "
          "stop-line passes green / yellow / red | without a grant | by the ego car | car-seconds waiting at red | "
          "approaches showing all 3 colours | lamps match |")
    print("|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|---|")
    with ProcessPoolExecutor(a.workers) as pool:
        for town, split in AREAS:
            audits = pool.map(_audit, [(town, split, seed, a.seconds) for seed in range(a.seeds)])
            print(_row(town, split, reduce(add, audits), a.seeds), flush=True)
    print(f"\n{time.perf_counter() - t0:.0f} s with {a.workers} workers")


if __name__ == "__main__":
    main()
