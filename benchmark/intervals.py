"""Paired bootstrap intervals over test recordings (or blocks of them), within weather presets, and training seeds.

A verdict read off one difference of two grand means is noise when there are four test recordings
and one training seed (issue 15: retraining with another seed moved the I-vs-RAM Net gap from +87%
to +31%). So every effect a claim measures is recomputed on resampled data and the verdict is read
from the interval it spans (:func:`verdict`).

**What is resampled.** The evaluation records, per training seed, each model's metrics per *unit*:
the moving or the stopped frames of a block of a test recording (the predictions counted from frames
whose times fall in the same ``block_s`` seconds, :func:`benchmark.evaluate.evaluate`). With at least
:data:`MIN_RECORDINGS` test recordings that share their weather preset with another (below), the
bootstrap draws whole recordings (the units of a recording stay together); with fewer it draws
units, which treats the blocks of one recording as independent and so understates the spread
between scenes: the report says which. Training seeds,
where the run trained more than one, are drawn too (a two-level bootstrap: seeds and units, each
with replacement).

**Stratified.** The recordings (or units) are drawn with replacement *within* their stratum, each
stratum keeping its own count in every replicate: a recording's stratum is its weather preset, a
unit's its preset and whether the car moves. So a replicate holds as many foggy recordings (or
stopped units) as the test set does: the spread is the one within conditions, not the chance of
drawing the one foggy recording twice or not at all. A stratum of a single recording (or unit) is
drawn once in every replicate and adds no spread: the interval understates the spread there, and
:meth:`Resampling.describe` says how many strata had one; with fewer than :data:`MIN_UNITS` units
in strata of two or more there is no interval. (Hence the rule above: eight recordings of eight
presets drawn as recordings would vary in nothing; their units, within preset and motion, do.)

**Paired.** One draw of seeds and units serves every model, frame rate and frame index of a
replicate, so a difference between two models is taken on the same recordings and seeds.

**The estimate** of a metric is the mean over frames pooled over the drawn seeds and units (sums over
frames divided by frame counts, each unit and seed counted as often as drawn); without resampling it
is the run's grand mean averaged over seeds.

Row 0 of every array here is that point estimate, rows ``1 .. S`` (only with several seeds) each
seed alone, the rest the bootstrap replicates. NumPy only; seeded, so a run's intervals are
reproducible.
"""

from collections import Counter
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

__all__ = ["MIN_RECORDINGS", "MIN_UNITS", "REPLICATES", "LEVEL", "BOOTSTRAP_SEED", "Resampling", "Design", "UnitTable",
           "design", "pooled_means", "percentile_interval", "verdict", "VERDICTS"]

#: with fewer test recordings that share their preset with another, the bootstrap draws blocks of recordings instead.
MIN_RECORDINGS = 8
#: with fewer resampling units in strata of two or more there is no interval: every verdict is "inconclusive".
MIN_UNITS = 5
REPLICATES = 2000
LEVEL = 0.95
BOOTSTRAP_SEED = 0

VERDICTS = ("supported", "contradicted", "inconclusive")


@dataclass(frozen=True)
class Resampling:
    """How the intervals were drawn, for the report."""

    unit: str  # "recording" or "block"
    units: int  # units drawn from (recordings, or moving / stopped parts of blocks)
    recordings: int
    strata: int
    single_strata: int  # strata of one recording or unit: drawn every time, no spread
    block_s: float
    seeds: tuple[int, ...]
    replicates: int
    level: float
    bootstrap_seed: int

    @property
    def varied(self) -> int:
        """Units whose draw varies: those in strata of two or more."""
        return self.units - self.single_strata

    @property
    def enough(self) -> bool:
        return self.varied >= MIN_UNITS

    def describe(self) -> str:
        """One sentence: what was resampled, within which strata, how often, at what level."""
        what = (f"the {self.units} test recordings" if self.unit == "recording" else
                f"the {self.units} moving or stopped parts of blocks of {self.block_s:g} s of {self.recordings} test recording(s) "
                f"(fewer than {MIN_RECORDINGS} recordings that share their weather preset with another: drawn as if independent, "
                "which understates the spread between scenes)")
        by, one = ("weather preset", "recording") if self.unit == "recording" else ("weather preset and moving or stopped", "part")
        single = (f"{self.single_strata} of them of a single {one}, where the interval understates the spread (that {one} is "
                  "drawn every time)" if self.single_strata else "none of them of a single " + one)
        strata = f", each drawn within its stratum ({by}: {self.strata} strata, {single})"
        seeds = f" and the {len(self.seeds)} training seeds ({', '.join(map(str, self.seeds))})" if len(self.seeds) > 1 else \
            f" (one training seed, {self.seeds[0]}: the spread between seeds is not in the intervals)"
        if not self.enough:
            return (f"none: {self.varied} resampling unit(s) in strata of two or more ({self.units} in {self.strata} strata), "
                    f"fewer than {MIN_UNITS}; every verdict is inconclusive{seeds}.")
        return (f"{self.level:.0%} percentile intervals from {self.replicates:,} paired bootstrap resamples of {what}{strata}"
                f"{seeds}; bootstrap seed {self.bootstrap_seed}.")

    def to_dict(self) -> dict[str, Any]:
        return {"unit": self.unit, "units": self.units, "recordings": self.recordings, "strata": self.strata,
                "single_strata": self.single_strata, "block_s": self.block_s,
                "seeds": list(self.seeds), "replicates": self.replicates, "level": self.level,
                "bootstrap_seed": self.bootstrap_seed, "description": self.describe()}


@dataclass(frozen=True)
class Design:
    """The weight of each seed and unit in each row: (rows, seeds) and (rows, units).

    Row 0: all ones (the point estimate); then one row per seed alone when there are several; then
    the replicates.
    """

    seed_weights: np.ndarray
    unit_weights: np.ndarray
    resampling: Resampling

    @property
    def per_seed(self) -> slice:
        n = len(self.resampling.seeds)
        return slice(1, 1 + n) if n > 1 else slice(0, 0)

    @property
    def replicates(self) -> slice:
        return slice(1 + (len(self.resampling.seeds) if len(self.resampling.seeds) > 1 else 0), None)


def design(units: Sequence[tuple], seeds: Sequence[int], block_s: float, *, strata: Sequence[Hashable],
           replicates: int = REPLICATES, level: float = LEVEL, bootstrap_seed: int = BOOTSTRAP_SEED) -> Design:
    """The resampling weights for ``units`` and training ``seeds``.

    Recordings are drawn whole when at least :data:`MIN_RECORDINGS` of them share their label with
    another, else units, each within its stratum (module docstring); seeds with replacement when
    there are several.

    Args:
        units: (recording key, block, *condition), e.g. (key, block, "stopped").
        strata: one label per unit, its recording's (the weather preset); when units are drawn, a unit's
            stratum is its label and its condition.

    Raises:
        ValueError: ``strata`` does not hold one label per unit, or gives the units of one recording different labels.
    """
    if len(strata) != len(units):
        raise ValueError(f"{len(strata)} strata labels for {len(units)} units: give one label per unit")
    label: dict[str, Hashable] = {}
    for u, s in zip(units, strata):
        if label.setdefault(u[0], s) != s:
            raise ValueError(f"recording {u[0]}: its units are labelled {label[u[0]]!r} and {s!r}; a recording's units share its stratum")
    keys = sorted(label)
    shared = sum(n for n in Counter(label.values()).values() if n > 1)
    unit = "recording" if shared >= MIN_RECORDINGS else "block"
    if unit == "recording":
        cluster = np.array([keys.index(u[0]) for u in units], dtype=int)
        cluster_strata = [label[key] for key in keys]
    else:
        cluster = np.arange(len(units))
        cluster_strata = [(s, *u[2:]) for u, s in zip(units, strata)]
    sizes = Counter(cluster_strata)
    resampling = Resampling(unit, len(cluster_strata), len(keys), len(sizes), sum(n == 1 for n in sizes.values()), block_s,
                            tuple(seeds), replicates, level, bootstrap_seed)
    rng = np.random.default_rng(bootstrap_seed)
    n_seeds = len(seeds)
    drawn_clusters = _stratified_draws(cluster_strata, replicates, rng)
    drawn_seeds = rng.multinomial(n_seeds, np.full(n_seeds, 1 / n_seeds), size=replicates) if n_seeds > 1 else \
        np.ones((replicates, n_seeds), int)
    alone = np.eye(n_seeds) if n_seeds > 1 else np.zeros((0, n_seeds))
    seed_weights = np.vstack([np.ones((1, n_seeds)), alone, drawn_seeds]).astype(float)
    unit_weights = np.vstack([np.ones((1 + len(alone), len(units))), drawn_clusters[:, cluster]]).astype(float)
    return Design(seed_weights, unit_weights, resampling)


def _stratified_draws(strata: list[Hashable], replicates: int, rng: np.random.Generator) -> np.ndarray:
    """(replicates, clusters): how often each cluster is drawn, with replacement within its stratum
    (``strata``: one label per cluster), so each stratum keeps its count; strata in sorted order."""
    counts = np.zeros((replicates, len(strata)), int)
    for stratum in sorted(set(strata)):
        members = [i for i, s in enumerate(strata) if s == stratum]
        counts[:, members] = rng.multinomial(len(members), np.full(len(members), 1 / len(members)), size=replicates)
    return counts


def pooled_means(sums: np.ndarray, counts: np.ndarray, d: Design) -> np.ndarray:
    """Pooled mean per row: sum_s sum_u ws wu sums / sum_s sum_u ws wu counts.

    Args:
        sums, counts: (seeds, units): the sum of a metric over a unit's frames and their number.

    Returns:
        (rows,); NaN in a row whose draw holds no frame.
    """
    num = np.einsum("rs,su,ru->r", d.seed_weights, sums, d.unit_weights)
    den = np.einsum("rs,su,ru->r", d.seed_weights, counts, d.unit_weights)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1), np.nan)


def percentile_interval(replicates: np.ndarray, level: float = LEVEL) -> Optional[tuple[float, float]]:
    """The central ``level`` percentile interval of the finite replicates; None if fewer than 90% are finite
    (an index missing from many draws: the interval would describe other data)."""
    values = np.asarray(replicates, float)
    finite = values[np.isfinite(values)]
    if values.size == 0 or finite.size < 0.9 * values.size:
        return None
    tail = (1 - level) / 2 * 100
    lo, hi = np.percentile(finite, [tail, 100 - tail])
    return float(lo), float(hi)


def verdict(interval: Optional[tuple[float, float]], region: tuple[float, float]) -> str:
    """Three-way verdict of an effect whose values in the open ``region`` (lo, hi) agree with the paper.

    "supported": the interval lies inside the region (e.g. above 0 for "lower error"); "contradicted":
    it lies wholly outside; "inconclusive": it overlaps the region's edge, or there is no interval.
    """
    if interval is None:
        return "inconclusive"
    lo, hi = interval
    if region[0] < lo and hi < region[1]:
        return "supported"
    if hi <= region[0] or lo >= region[1]:
        return "contradicted"
    return "inconclusive"


class UnitTable:
    """The evaluation's per-unit metrics, as pooled means per row of a :class:`Design`.

    Args:
        per_unit: {seed: {rate: {model: {index: {"frames": [n per unit], metric: [mean or None per unit]}}}}}.
        constant: {rate: {"frames": [...], metric: [...]}}: the constant prediction (the same for every seed).
        d: the resampling; its seeds order the first axis.
    """

    def __init__(self, per_unit: dict[int, dict[float, dict[str, dict[int, dict[str, list]]]]],
                 constant: dict[float, dict[str, list]], d: Design) -> None:
        self._per_unit, self._constant, self.design = per_unit, constant, d
        self._cache: dict[tuple, np.ndarray] = {}

    def indices(self, rate: float, model: str) -> list[int]:
        """The frame indices ``model`` was scored at, at ``rate``, in every seed."""
        found = [set(seed_table.get(rate, {}).get(model, {})) for seed_table in self._per_unit.values()]
        return sorted(set.intersection(*found)) if found else []

    def mean(self, rate: float, model: str, index: int, metric: str) -> np.ndarray:
        """(rows,) pooled means of ``metric``; KeyError if the run has no such prediction."""
        key = (rate, model, index, metric)
        if key not in self._cache:
            cells = [self._per_unit[s][rate][model][index] for s in self.design.resampling.seeds]
            self._cache[key] = pooled_means(*_sums_counts(cells, metric), self.design)
        return self._cache[key]

    def constant(self, rate: float, metric: str) -> np.ndarray:
        """(rows,) pooled means of the constant prediction; KeyError if it was not scored at ``rate``."""
        key = (rate, "constant", metric)
        if key not in self._cache:
            cell = self._constant[rate]
            self._cache[key] = pooled_means(*_sums_counts([cell] * len(self.design.resampling.seeds), metric), self.design)
        return self._cache[key]


def _sums_counts(cells: list[dict[str, list]], metric: str) -> tuple[np.ndarray, np.ndarray]:
    """(seeds, units) sums and frame counts of ``metric`` from per-unit means and frame counts."""
    if any(metric not in c for c in cells):
        raise KeyError(metric)
    counts = np.array([c["frames"] for c in cells], float)
    means = np.array([[np.nan if v is None else v for v in c[metric]] for c in cells], float)
    return np.where(counts > 0, np.nan_to_num(means) * counts, 0.0), counts
