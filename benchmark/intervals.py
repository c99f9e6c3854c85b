"""Paired bootstrap intervals over test recordings (or blocks of them) and training seeds.

A verdict read off one difference of two grand means is noise when there are four test recordings
and one training seed (issue 15: retraining with another seed moved the I-vs-RAM Net gap from +87%
to +31%). So every effect a claim measures is recomputed on resampled data and the verdict is read
from the interval it spans (:func:`verdict`).

**What is resampled.** The evaluation records, per training seed, each model's metrics per *unit*:
a block of a test recording (the predictions counted from frames whose times fall in the same
``block_s`` seconds, :func:`benchmark.evaluate.evaluate`). With at least :data:`MIN_RECORDINGS` test
recordings the bootstrap draws whole recordings (the blocks of a recording stay together); with
fewer it draws blocks, which treats the blocks of one recording as independent and so understates
the spread between scenes: the report says which. Training seeds, where the run trained more than
one, are drawn too (a two-level bootstrap: seeds and units, each with replacement).

**Paired.** One draw of seeds and units serves every model, frame rate and frame index of a
replicate, so a difference between two models is taken on the same recordings and seeds.

**The estimate** of a metric is the mean over frames pooled over the drawn seeds and units (sums over
frames divided by frame counts, each unit and seed counted as often as drawn); without resampling it
is the run's grand mean averaged over seeds.

Row 0 of every array here is that point estimate, rows ``1 .. S`` (only with several seeds) each
seed alone, the rest the bootstrap replicates. NumPy only; seeded, so a run's intervals are
reproducible.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

__all__ = ["MIN_RECORDINGS", "MIN_UNITS", "REPLICATES", "LEVEL", "BOOTSTRAP_SEED", "Resampling", "Design", "UnitTable",
           "design", "pooled_means", "percentile_interval", "verdict", "VERDICTS"]

#: with fewer test recordings the bootstrap draws blocks of recordings instead of recordings.
MIN_RECORDINGS = 8
#: with fewer resampling units there is no interval: every verdict is "inconclusive".
MIN_UNITS = 5
REPLICATES = 2000
LEVEL = 0.95
BOOTSTRAP_SEED = 0

VERDICTS = ("supported", "contradicted", "inconclusive")


@dataclass(frozen=True)
class Resampling:
    """How the intervals were drawn, for the report."""

    unit: str  # "recording" or "block"
    units: int  # units drawn from (recordings or blocks)
    recordings: int
    block_s: float
    seeds: tuple[int, ...]
    replicates: int
    level: float
    bootstrap_seed: int

    @property
    def enough(self) -> bool:
        return self.units >= MIN_UNITS

    def describe(self) -> str:
        """One sentence: what was resampled, how often, at what level."""
        what = (f"the {self.units} test recordings" if self.unit == "recording" else
                f"the {self.units} blocks of {self.block_s:g} s of {self.recordings} test recording(s) (fewer than "
                f"{MIN_RECORDINGS} recordings: blocks drawn as if independent, which understates the spread between scenes)")
        seeds = f" and the {len(self.seeds)} training seeds ({', '.join(map(str, self.seeds))})" if len(self.seeds) > 1 else \
            f" (one training seed, {self.seeds[0]}: the spread between seeds is not in the intervals)"
        if not self.enough:
            return (f"none: {self.units} resampling unit(s), fewer than {MIN_UNITS}; every verdict is inconclusive"
                    f"{seeds}.")
        return (f"{self.level:.0%} percentile intervals from {self.replicates:,} paired bootstrap resamples of {what}{seeds}; "
                f"bootstrap seed {self.bootstrap_seed}.")

    def to_dict(self) -> dict[str, Any]:
        return {"unit": self.unit, "units": self.units, "recordings": self.recordings, "block_s": self.block_s,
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


def design(units: Sequence[tuple[str, int]], seeds: Sequence[int], block_s: float, *, replicates: int = REPLICATES,
           level: float = LEVEL, bootstrap_seed: int = BOOTSTRAP_SEED) -> Design:
    """The resampling weights for ``units`` ((recording key, block) pairs) and training ``seeds``.

    Recordings are drawn whole when there are at least :data:`MIN_RECORDINGS`, else blocks
    (module docstring); seeds with replacement when there are several.
    """
    keys = sorted({key for key, _ in units})
    unit = "recording" if len(keys) >= MIN_RECORDINGS else "block"
    cluster = np.array([keys.index(key) for key, _ in units] if unit == "recording" else range(len(units)), dtype=int)
    n_clusters = len(keys) if unit == "recording" else len(units)
    resampling = Resampling(unit, n_clusters, len(keys), block_s, tuple(seeds), replicates, level, bootstrap_seed)
    rng = np.random.default_rng(bootstrap_seed)
    n_seeds = len(seeds)
    drawn_clusters = rng.multinomial(n_clusters, np.full(n_clusters, 1 / n_clusters), size=replicates) if n_clusters else \
        np.zeros((replicates, 0), int)
    drawn_seeds = rng.multinomial(n_seeds, np.full(n_seeds, 1 / n_seeds), size=replicates) if n_seeds > 1 else \
        np.ones((replicates, n_seeds), int)
    alone = np.eye(n_seeds) if n_seeds > 1 else np.zeros((0, n_seeds))
    seed_weights = np.vstack([np.ones((1, n_seeds)), alone, drawn_seeds]).astype(float)
    unit_weights = np.vstack([np.ones((1 + len(alone), len(units))), drawn_clusters[:, cluster]]).astype(float)
    return Design(seed_weights, unit_weights, resampling)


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
