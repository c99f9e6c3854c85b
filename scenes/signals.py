"""Traffic lights: a fixed-time cycle per signalized junction, drawn from the sequence seed.

The signalized approaches are the plan's lamp tags ``signal/{node}/{road}/{colour}``
(scenes.town), so a light exists in the world exactly where someone obeys it. A junction's
approaches fall into two phase groups by axis (those within 45 degrees of collinear with the
lowest-numbered road share group 0, the rest are group 1); the cycle is group 0 green for G0,
yellow 3 s, all red 1.5 s, group 1 green for G1, yellow 3 s, all red 1.5 s, with G0 and G1 drawn
per junction in [8, 16] s and the cycle's phase uniform. Pedestrians cross a road while its own
approach is red, from the cross traffic's green to the end of its all-red (the parallel phase).
"""

import math
import mujoco
import numpy as np

from scenes.layout import Layout
from scenes.town import SIGNAL_OFF, SIGNAL_ON, Plan, tagged

__all__ = ["GREEN", "YELLOW", "RED", "YELLOW_S", "ALL_RED_S", "GREEN_RANGE_S", "Signals", "draw_signals", "signal_tags"]

GREEN, YELLOW, RED = 0, 1, 2
COLOURS = ("green", "yellow", "red")  # indexed by state
YELLOW_S = 3.0
ALL_RED_S = 1.5
GREEN_RANGE_S = (8.0, 16.0)
SAME_AXIS_DEG = 45.0


def signal_tags(plan: Plan) -> list[tuple[int, int, str]]:
    """(node, road, colour) of every lamp tag in the plan, in plan order."""
    return [(node, road, colour) for _, node, road, colour in tagged(plan, "signal")]


def _away(L: Layout, node: int, road: int) -> np.ndarray:
    """Unit direction of ``road`` leaving ``node``."""
    r = L.roads[road]
    p0, p1 = (r.pts[0], r.pts[1]) if r.a == node else (r.pts[-1], r.pts[-2])
    d = p1 - p0
    return d / max(float(np.linalg.norm(d)), 1e-9)


def _groups(L: Layout, node: int, roads: list[int]) -> list[int]:
    """Phase group (0/1) of each approach ``roads`` (sorted) of ``node``: by axis, relative to the first."""
    ref = _away(L, node, roads[0])
    cos_max = math.cos(math.radians(SAME_AXIS_DEG))
    return [0 if abs(float(_away(L, node, k) @ ref)) >= cos_max else 1 for k in roads]


class Signals:
    """The light cycles of one sequence. Approaches are (node, road) pairs: traffic arriving at ``node`` on ``road``.

    Arrays are per approach, in sorted (node, road) order: ``group`` its phase group, and per
    approach its junction's ``green0``/``green1`` durations and ``offset`` (s) into the cycle.
    ``lamps`` holds (tag, approach index, state it shows) per lamp geom.
    """

    def __init__(self, approaches: tuple[tuple[int, int], ...], group: np.ndarray, green0: np.ndarray,
                 green1: np.ndarray, offset: np.ndarray, lamps: tuple[tuple[str, int, int], ...]) -> None:
        self.approaches, self.group, self.green0, self.green1, self.offset = approaches, group, green0, green1, offset
        self.lamps = lamps
        self.cycle = green0 + green1 + 2 * (YELLOW_S + ALL_RED_S)
        self._index = {a: i for i, a in enumerate(approaches)}
        self._lamp_approach = np.array([a for _, a, _ in lamps], int)
        self._lamp_shows = np.array([s for _, _, s in lamps], int)
        self._lamp_on = np.array([SIGNAL_ON[COLOURS[s]] for s in self._lamp_shows], float).reshape(-1, 4)
        self._lamp_ids: np.ndarray | None = None

    def index(self, node: int, road: int) -> int:
        """The approach index of (node, road), or -1 where it has no light."""
        return self._index.get((int(node), int(road)), -1)

    def states(self, t: float) -> np.ndarray:
        """(A,) GREEN/YELLOW/RED of every approach at time ``t`` (vectorised :meth:`state`)."""
        x = np.mod(t + self.offset, self.cycle) - np.where(self.group == 0, 0.0, self.green0 + YELLOW_S + ALL_RED_S)
        green = np.where(self.group == 0, self.green0, self.green1)
        return np.where((x >= 0) & (x < green), GREEN, np.where((x >= green) & (x < green + YELLOW_S), YELLOW, RED))

    def signalized(self, node: int, road: int) -> bool:
        """Whether traffic arriving at ``node`` on ``road`` has a light."""
        return self.index(node, road) >= 0

    def state(self, node: int, road: int, t: float) -> int:
        """The light for vehicles arriving at ``node`` on ``road`` at time ``t``; GREEN where there is none."""
        i = self.index(node, road)
        return GREEN if i < 0 else int(self.states(t)[i])

    def walk_time_left(self, node: int, road: int, t: float) -> float:
        """Seconds pedestrians may still be on the crossing of ``road`` at ``node``.

        At a light: what is left of the cross traffic's green, yellow and all-red while ``road``'s own
        approach is red (0 otherwise): pedestrians walk with the parallel phase and must be off when
        ``road``'s traffic gets green. Unsignalized crossings (zebras): ``math.inf``, pedestrians have
        priority and watch the cars themselves.
        """
        i = self.index(node, road)
        if i < 0:
            return math.inf
        g0, g1 = float(self.green0[i]), float(self.green1[i])
        start, green = (g0 + YELLOW_S + ALL_RED_S, g1) if self.group[i] == 0 else (0.0, g0)  # the cross group's green
        length = green + YELLOW_S + ALL_RED_S
        x = float(np.mod(t + self.offset[i], self.cycle[i])) - start
        return length - x if 0.0 <= x < length else 0.0

    def bind(self, model: mujoco.MjModel) -> None:
        """Look up the lamp geoms in ``model`` (scenes.builder names them by their tags)."""
        self._lamp_ids = np.array([model.geom(tag).id for tag, _, _ in self.lamps], int)

    def lamp_rgba(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(geom ids (K,), rgba (K, 4)) of every lamp at time ``t``: its colour where lit, SIGNAL_OFF where dark."""
        if self._lamp_ids is None:
            raise RuntimeError("Signals.lamp_rgba needs bind(model) first")
        lit = self.states(t)[self._lamp_approach] == self._lamp_shows
        return self._lamp_ids, np.where(lit[:, None], self._lamp_on, np.asarray(SIGNAL_OFF, float))


def draw_signals(layout: Layout, plan: Plan, rng: np.random.Generator) -> Signals:
    """The cycles of every signalized junction of ``plan`` (see the module docstring); draws 3 numbers per junction."""
    tags = signal_tags(plan)
    approaches = tuple(sorted({(n, r) for n, r, _ in tags}))
    index = {a: i for i, a in enumerate(approaches)}
    n_a = len(approaches)
    group, g0, g1, off = np.zeros(n_a, int), np.zeros(n_a), np.zeros(n_a), np.zeros(n_a)
    for node in sorted({n for n, _ in approaches}):
        roads = [r for n, r in approaches if n == node]
        green = rng.uniform(*GREEN_RANGE_S, 2)
        phase = rng.uniform(0.0, float(green.sum()) + 2 * (YELLOW_S + ALL_RED_S))
        for r, grp in zip(roads, _groups(layout, node, roads)):
            i = index[(node, r)]
            group[i], g0[i], g1[i], off[i] = grp, green[0], green[1], phase
    state_of = {c: s for s, c in enumerate(COLOURS)}
    lamps = tuple((f"signal/{n}/{r}/{c}", index[(n, r)], state_of[c]) for n, r, c in tags)
    return Signals(approaches, group, g0, g1, off, lamps)
