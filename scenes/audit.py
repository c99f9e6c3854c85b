"""The world's rules checked on a drive: what tests/test_world.py asserts and perf/world_stats.py counts.

:func:`audit_drive` builds a sequence's world without its looks (``build_scene(..., visual=False)``,
which drives exactly as the full world does), drives it for a while and records, independently of
the models that should make them hold:

* every pair of actors whose footprints overlap (cars as boxes, the ego car included, pedestrians
  as discs), at every decision (100 Hz);
* every pedestrian whose footprint touches the carriageway (``Layout.on_road``) outside a tagged
  crossing's curb-to-curb rectangle, every ``ped_every`` decisions;
* the traffic model's stop-line passes (state of the light, whether the car held a grant), the
  cars waiting at a red light, which colours each signalized approach showed, whether both phase
  groups of a junction were ever green together, and whether the lamps drawn match the states.

An :class:`Audit` adds up with ``+``, so seeds can be audited in any number of processes.
"""

from dataclasses import dataclass, field

import mujoco
import numpy as np

from scenes.actors import footprint_overlaps
from scenes.builder import build_scene
from scenes.camera import CameraConfig
from scenes.config import split_area
from scenes.driver import CONTROL_EVERY
from scenes.layout import town_layout
from scenes.pedestrians import crossing_rects, in_rects
from scenes.signals import COLOURS, GREEN
from scenes.town import SIGNAL_OFF, SIGNAL_ON, town_plan

__all__ = ["Audit", "audit_drive"]


@dataclass
class Audit:
    """What one or more drives of one map showed (see the module docstring); ``seen`` is a bit mask of the
    colours (1 << state) each signalized approach showed, in the order of ``Signals.approaches``."""

    seconds: float = 0.0
    overlaps: list = field(default_factory=list)  # (seed, t, kind, i, j)
    ped_on_road: list = field(default_factory=list)  # (seed, t, pedestrian)
    ped_samples: int = 0
    line_passes: list = field(default_factory=list)  # the traffic model's stop-line events, with the seed
    waiting_at_red: int = 0  # car-decisions spent waiting at a red light
    seen: np.ndarray | None = None
    both_green: int = 0
    lamps_ok: bool = True

    def __add__(self, other: "Audit") -> "Audit":
        seen = self.seen if other.seen is None else other.seen if self.seen is None else self.seen | other.seen
        return Audit(self.seconds + other.seconds, self.overlaps + other.overlaps, self.ped_on_road + other.ped_on_road,
                     self.ped_samples + other.ped_samples, self.line_passes + other.line_passes,
                     self.waiting_at_red + other.waiting_at_red, seen, self.both_green + other.both_green,
                     self.lamps_ok and other.lamps_ok)


def _lamps_match(drv) -> bool:
    """After sync_visuals: every head has exactly its state's lamp lit, in that lamp's colour, the others dark."""
    sig = drv.plan.signals
    ids, _ = sig.lamp_rgba(drv.data.time)
    states = sig.states(drv.data.time)
    lit = np.array([states[a] == shows for _, a, shows in sig.lamps])
    on = np.array([SIGNAL_ON[COLOURS[shows]] for _, _, shows in sig.lamps])
    return bool(np.allclose(drv.model.geom_rgba[ids], np.where(lit[:, None], on, SIGNAL_OFF)))


def _groups_green_together(sig, states: np.ndarray) -> bool:
    """Whether any junction has a green in both phase groups."""
    nodes = np.array([n for n, _ in sig.approaches])
    g0 = (states == GREEN) & (sig.group == 0)
    g1 = (states == GREEN) & (sig.group == 1)
    return bool(np.intersect1d(nodes[g0], nodes[g1]).size)


def audit_drive(town: int, split: str | None, seed: int, seconds: float = 10.0, *, ped_every: int = 5,
                light_every: int = 10, lamp_checks: tuple[int, ...] = (0, 500, 999)) -> Audit:
    """Drive sequence ``seed`` of ``town``/``split`` for ``seconds`` from rest and audit it (module docstring);
    the lamps are drawn (``sync_visuals``) and compared at the decisions numbered in ``lamp_checks``."""
    _, area = split_area(town, split)
    sc = build_scene(town, seed=seed, camera=CameraConfig(), split=split, visual=False)
    m = sc.compile()
    d = mujoco.MjData(m)
    drv = sc.make_driver(m, d, np.random.default_rng(seed))
    sig = drv.plan.signals
    layout = town_layout(town, area)
    zebras = np.array([r for _, _, r in crossing_rects(layout, town_plan(town, area))]).reshape(-1, 5)
    out = Audit(seconds=seconds, seen=np.zeros(len(sig.approaches), int))
    for k in range(int(round(seconds / m.opt.timestep / CONTROL_EVERY))):
        cars, peds = drv.cars(), drv.peds()
        out.overlaps += [(seed, round(d.time, 2), kind, i, j) for kind, i, j in footprint_overlaps(cars, peds)]
        if k % ped_every == 0 and len(peds.xy):
            off = layout.on_road(peds.xy, 0.25)
            if len(zebras):
                off &= ~in_rects(zebras, peds.xy, 0.25)
            out.ped_on_road += [(seed, round(d.time, 2), int(i)) for i in np.flatnonzero(off)]
            out.ped_samples += len(peds.xy)
        if k % light_every == 0 and len(sig.approaches):
            states = sig.states(d.time)
            out.seen |= 1 << states
            out.both_green += int(_groups_green_together(sig, states))
        if k in lamp_checks and len(sig.lamps):
            drv.sync_visuals()
            out.lamps_ok &= _lamps_match(drv)
        for _ in range(CONTROL_EVERY):
            drv.step()
        out.waiting_at_red += drv.waiting_at_red()
    out.line_passes = [dict(e, seed=seed) for e in drv.events]
    return out
