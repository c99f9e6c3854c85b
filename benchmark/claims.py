"""The paper's claims of Sec. V-A and V-B, each as an effect with a paired interval and a three-way verdict.

Every claim is one number computed from the per-index means of the evaluation (:class:`Claim`):
a relative difference of two models' errors, the smallest of several such differences, or a relative
trend over frame indices. Its *region* is the set of values that agree with the paper (``(0, inf)``
for "lower error", ``(-0.05, 0.05)`` for "flat"). The same number is computed on every bootstrap
replicate (:mod:`benchmark.intervals`: recordings or their units drawn within their weather preset,
units also within moving or stopped, and training seeds) and the verdict comes from the interval:

* **supported**: the interval lies inside the region; **contradicted**: wholly outside it (for a
  direction: the opposite direction); **inconclusive**: it straddles the region's edge, or the run
  has too few units for an interval; **untested**: the run lacks a model or frame index the effect needs.

The primary verdict is on abs rel, the paper's metric (Fig. 4). The same effect on SI log and on the
median-scaled abs rel (both blind to the overall scale, :mod:`benchmark.metrics`) is given beside
it, so a reader can tell a difference in layout from a difference in scale.

Definitions (``m(X, n)``: mean abs rel of model X at frame index n, frames at the claim's rate; K the
grids per frame, 5 at 5 Hz and 25 at 1 Hz):

* *reduction* of X against Y at n: ``1 - m(X, n) / m(Y, n)`` (the paper's "49% reduction");
* *smallest reduction*: the minimum of the reductions over the listed pairs and every frame index
  both models are scored at (within the given range): one number, so "at every index" has one interval;
* *relative change*: ``m(X, n) / m(Y, n') - 1``;
* *relative trend* of X over indices a..b: the least-squares slope of m(X, n) over n = a..b, times
  (b - a), divided by the mean of m(X, n) there: the fitted change across the range as a fraction
  of the error's level (all indices of the range must be scored).

Tolerances where the paper gives a word, not a number: "a few percent" = within 10%
(:data:`FEW_PERCENT`), "flat" / "plateau" = a relative trend within 5% (:data:`FLAT`); the plateau
starts at index 20 (:data:`PLATEAU_INDEX`, the paper's). "Slightly", "gracefully" and "drastically"
are not scored: the verdicts test the direction, the effect shows the size.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple, Optional

import numpy as np

from benchmark.intervals import Design, Resampling, UnitTable, design, percentile_interval, verdict

__all__ = ["Claim", "CLAIMS", "CLAIM_METRICS", "FEW_PERCENT", "FLAT", "PLATEAU_INDEX", "check_claims", "LABELS"]

#: the primary metric (the paper's), then the scale-free ones.
CLAIM_METRICS = ("abs_rel", "si_log", "abs_rel_med")
FEW_PERCENT = 0.10
FLAT = 0.05
PLATEAU_INDEX = 20

LABELS = {"ramnet": "RAM Net", "e": "E", "i": "I", "ei": "E+I", "ei-ff": "E+I no rec.", "constant": "constant (train mean log depth)"}
_BASELINES = ("e", "i", "ei", "ei-ff")
_HZ5, _HZ1 = 5.0, 1.0
_POSITIVE = (0.0, math.inf)
_FEW_PERCENT_REGION = (-FEW_PERCENT, FEW_PERCENT)
_FLAT_REGION = (-FLAT, FLAT)


class Effect(NamedTuple):
    """An effect on every row of the design, and what it was read from (point values) for the report."""

    values: np.ndarray
    detail: str


@dataclass(frozen=True)
class _View:
    """The per-index means of one metric, per row of the design."""

    table: UnitTable
    metric: str
    k: dict[float, int]

    def m(self, model: str, rate: float, index: int) -> np.ndarray:
        return self.table.mean(rate, model, index, self.metric)

    def indices(self, model: str, rate: float, lo: int = 0, hi: Optional[int] = None) -> list[int]:
        hi = self.k[rate] if hi is None else hi
        return [n for n in self.table.indices(rate, model) if lo <= n <= hi]


def _label(model: str) -> str:
    return LABELS.get(model, model)


def _reduction(v: _View, rate: float, model: str, baseline: str, index: int) -> Effect:
    a, b = v.m(model, rate, index), v.m(baseline, rate, index)
    return Effect(1 - a / b, f"{_label(model)} {a[0]:.3f}, {_label(baseline)} {b[0]:.3f}")


def _smallest_reduction(v: _View, rate: float, pairs: list[tuple[str, str]], hi: Optional[int] = None) -> Effect:
    """min over (model, baseline) in ``pairs`` and every index both are scored at (<= ``hi``)."""
    comparisons = [(a, b, n) for a, b in pairs for n in v.indices(b, rate, hi=hi) if n in v.indices(a, rate, hi=hi)]
    if not comparisons:
        raise KeyError(pairs)
    stack = np.stack([1 - v.m(a, rate, n) / v.m(b, rate, n) for a, b, n in comparisons])
    a, b, n = comparisons[int(np.argmin(stack[:, 0]))]
    return Effect(stack.min(axis=0), f"{len(comparisons)} comparisons; smallest: {_label(a)} {v.m(a, rate, n)[0]:.3f} vs "
                                     f"{_label(b)} {v.m(b, rate, n)[0]:.3f} at index {n}")


def _change(v: _View, model: str, index: int, rate: float, other_rate: float, other_model: Optional[str] = None) -> Effect:
    other_model = other_model or model
    a, b = v.m(model, rate, index), v.m(other_model, other_rate, index)
    at = (f" at {rate:g} Hz", f" at {other_rate:g} Hz") if rate != other_rate else ("", "")
    return Effect(a / b - 1, f"{_label(model)} {a[0]:.3f}{at[0]}, {_label(other_model)} {b[0]:.3f}{at[1]}")


def _trend(v: _View, model: str, rate: float, lo: int, hi: Optional[int]) -> Effect:
    hi = v.k[rate] if hi is None else hi
    idx = v.indices(model, rate, lo, hi)
    if idx != list(range(lo, hi + 1)) or len(idx) < 2:
        raise KeyError((model, rate, lo, hi))
    ys = np.stack([v.m(model, rate, n) for n in idx])  # (indices, rows)
    x = np.array(idx, float) - np.mean(idx)
    slope = (x[:, None] * (ys - ys.mean(axis=0))).sum(axis=0) / (x**2).sum()
    return Effect(slope * (hi - lo) / ys.mean(axis=0), f"{_label(model)} {ys[0, 0]:.3f} at index {lo} -> {ys[-1, 0]:.3f} at index {hi}")


def _late_change(v: _View, rate: float, model: str, other: str) -> Effect:
    """Mean of ``model`` over indices PLATEAU_INDEX..K-1 over that of ``other``, minus 1."""
    idx = list(range(PLATEAU_INDEX, v.k[rate]))
    if not idx or any(n not in v.indices(model, rate) or n not in v.indices(other, rate) for n in idx):
        raise KeyError((model, other, rate))
    a = np.mean([v.m(model, rate, n) for n in idx], axis=0)
    b = np.mean([v.m(other, rate, n) for n in idx], axis=0)
    return Effect(a / b - 1, f"{_label(model)} {a[0]:.3f}, {_label(other)} {b[0]:.3f} (mean of indices {idx[0]}-{idx[-1]})")


def _beats_constant(v: _View, rate: float) -> Effect:
    const = v.table.constant(rate, v.metric)
    models = [m for m in LABELS if m != "constant" and 0 in v.indices(m, rate)]
    if not models:
        raise KeyError(rate)
    stack = np.stack([1 - v.m(m, rate, 0) / const for m in models])
    worst = models[int(np.argmin(stack[:, 0]))]
    return Effect(stack.min(axis=0), f"closest: {_label(worst)} {v.m(worst, rate, 0)[0]:.3f}, constant {const[0]:.3f}")


@dataclass(frozen=True)
class Claim:
    """One claim: what the paper says and its figure, the effect measured (defined in ``effect``) and
    the region of effect values that agree with the paper."""

    id: str
    section: str
    text: str
    paper: str
    paper_effect: Optional[float]
    effect: str
    region: tuple[float, float]
    compute: Callable[[_View], Effect]


_ALL_VS_RAMNET = [("ramnet", b) for b in _BASELINES]

CLAIMS: tuple[Claim, ...] = (
    Claim("A1", "V-A", "RAM Net below E at frame index 4", "49% lower", 0.49,
          "reduction of RAM Net against E at index 4, 5 Hz", _POSITIVE, lambda v: _reduction(v, _HZ5, "ramnet", "e", 4)),
    Claim("A2", "V-A", "RAM Net below E+I at frame index 4", "38% lower", 0.38,
          "reduction of RAM Net against E+I at index 4, 5 Hz", _POSITIVE, lambda v: _reduction(v, _HZ5, "ramnet", "ei", 4)),
    Claim("A3", "V-A", "RAM Net below every baseline at every frame index", "all data points (Fig. 4a-b); printed, index 0: "
          "0.198 vs I 0.208, E+I no rec. 0.211, E+I 0.216 (smallest 4.8%)", 1 - 0.198 / 0.208,
          "smallest reduction of RAM Net against E, I, E+I, E+I no rec. over indices 0..K-1, 5 Hz", _POSITIVE,
          lambda v: _smallest_reduction(v, _HZ5, _ALL_VS_RAMNET, hi=v.k[_HZ5] - 1)),
    Claim("A4", "V-A", "I within a few percent of RAM Net at index 0", "I 5% higher", 0.05,
          "relative change of I against RAM Net at index 0, 5 Hz", _FEW_PERCENT_REGION,
          lambda v: _change(v, "i", 0, _HZ5, _HZ5, "ramnet")),
    Claim("A5", "V-A", "RAM Net's error rises gracefully with the frame index", "rises (Fig. 4b, no value printed)", None,
          "relative trend of RAM Net over indices 0..K, 5 Hz", _POSITIVE, lambda v: _trend(v, "ramnet", _HZ5, 0, None)),
    Claim("A6", "V-A", "E+I's error rises with the frame index (events and the copied frame drift apart)",
          "rises (Fig. 4b, no value printed)", None,
          "relative trend of E+I over indices 0..K-1, 5 Hz", _POSITIVE, lambda v: _trend(v, "ei", _HZ5, 0, v.k[_HZ5] - 1)),
    Claim("A7", "V-A", "E flat over the frame index (it never sees a frame)", "constant metrics over time", 0.0,
          "relative trend of E over indices 0..K-1, 5 Hz", _FLAT_REGION,
          lambda v: _trend(v, "e", _HZ5, 0, v.k[_HZ5] - 1)),
    Claim("A8", "V-A", "E the worst model at every frame index", "worst performance", None,
          "smallest reduction of RAM Net, I, E+I, E+I no rec. against E over the indices both are scored at, 5 Hz",
          _POSITIVE, lambda v: _smallest_reduction(v, _HZ5, [(m, "e") for m in ("ramnet", "i", "ei", "ei-ff")], hi=v.k[_HZ5] - 1)),
    Claim("A9", "V-A", "E+I no recurrence slightly below E+I at index 0", "0.211 vs 0.216 (2.3% lower)", 1 - 0.211 / 0.216,
          "reduction of E+I no rec. against E+I at index 0, 5 Hz", _POSITIVE, lambda v: _reduction(v, _HZ5, "ei-ff", "ei", 0)),
    Claim("A10", "this project", "every model below the constant prediction at index 0", "–", None,
          "smallest reduction of each model at index 0 against the constant prediction, 5 Hz", _POSITIVE,
          lambda v: _beats_constant(v, _HZ5)),
    Claim("B1", "V-B", "RAM Net's error after the frame higher at 1 Hz than at 5 Hz", "decreases (Fig. 4c, no value printed)", None,
          "relative change of RAM Net at index 0, 1 Hz against 5 Hz", _POSITIVE, lambda v: _change(v, "ramnet", 0, _HZ1, _HZ5)),
    Claim("B2", "V-B", "I slightly worse at 1 Hz than at 5 Hz", "slightly worse (no value printed)", None,
          "relative change of I at index 0, 1 Hz against 5 Hz", _POSITIVE, lambda v: _change(v, "i", 0, _HZ1, _HZ5)),
    Claim("B3", "V-B", "RAM Net degrades gracefully with the frame index at 1 Hz", "degrades gracefully (Fig. 4c)", None,
          "relative trend of RAM Net over indices 0..K, 1 Hz", _POSITIVE, lambda v: _trend(v, "ramnet", _HZ1, 0, None)),
    Claim("B4", "V-B", f"RAM Net reaches a plateau at index {PLATEAU_INDEX} at 1 Hz", f"plateau at index {PLATEAU_INDEX}", 0.0,
          f"relative trend of RAM Net over indices {PLATEAU_INDEX}..K, 1 Hz", _FLAT_REGION,
          lambda v: _trend(v, "ramnet", _HZ1, PLATEAU_INDEX, None)),
    Claim("B5", "V-B", "RAM Net below E+I and E at every frame index at 1 Hz", "retains a low error compared to E+I and E", None,
          "smallest reduction of RAM Net against E and E+I over indices 0..K-1, 1 Hz", _POSITIVE,
          lambda v: _smallest_reduction(v, _HZ1, [("ramnet", "e"), ("ramnet", "ei")], hi=v.k[_HZ1] - 1)),
    Claim("B6", "V-B", "E+I's error grows with the frame index at 1 Hz", "grows drastically", None,
          "relative trend of E+I over indices 0..K-1, 1 Hz", _POSITIVE, lambda v: _trend(v, "ei", _HZ1, 0, v.k[_HZ1] - 1)),
    Claim("B7", "V-B", "E+I's error ends above E's at 1 Hz", "even surpassing E", None,
          f"relative change of E+I against E, each averaged over indices {PLATEAU_INDEX}..K-1, 1 Hz", _POSITIVE,
          lambda v: _late_change(v, _HZ1, "ei", "e")),
    Claim("B8", "V-B", "E flat over the frame index at 1 Hz (a trend is the position in the recording, not the index)",
          "constant (as at 5 Hz)", 0.0, "relative trend of E over indices 0..K-1, 1 Hz", _FLAT_REGION,
          lambda v: _trend(v, "e", _HZ1, 0, v.k[_HZ1] - 1)),
)


def _score(claim: Claim, view: _View, d: Design) -> dict[str, Any]:
    """The effect's point value, per-seed values, interval and verdict on one metric; raises KeyError if untestable."""
    with np.errstate(divide="ignore", invalid="ignore"):  # a zero error (a degenerate unit) gives inf, left out of the interval
        effect = claim.compute(view)
    interval = percentile_interval(effect.values[d.replicates], d.resampling.level) if d.resampling.enough else None
    return {"effect": float(effect.values[0]), "interval": list(interval) if interval else None,
            "per_seed": [float(x) for x in effect.values[d.per_seed]], "verdict": verdict(interval, claim.region),
            "detail": effect.detail}


def _check(claim: Claim, table: UnitTable, d: Design, k: dict[float, int]) -> dict[str, Any]:
    out = {"id": claim.id, "section": claim.section, "claim": claim.text, "paper": claim.paper, "paper_effect": claim.paper_effect,
           "effect_definition": claim.effect, "region": list(claim.region), "metrics": {}}
    for metric in CLAIM_METRICS:
        try:
            out["metrics"][metric] = _score(claim, _View(table, metric, k), d)
        except KeyError:
            out["metrics"] = {}
            break
    out["verdict"] = out["metrics"]["abs_rel"]["verdict"] if out["metrics"] else "untested"
    return out


def check_claims(evaluation: dict[str, Any]) -> tuple[list[dict[str, Any]], Resampling]:
    """Every claim of :data:`CLAIMS` on an evaluation of :func:`benchmark.evaluate.merge_seeds`, its
    intervals stratified by the test recordings' weather presets (``presets``) and the units' motion.

    Returns:
        one dict per claim (id, section, claim, paper, paper_effect, effect_definition, region,
        verdict: that of abs rel or "untested", metrics: {metric: effect, interval, per_seed, verdict, detail})
        and how the intervals were drawn.
    """
    seeds = list(evaluation["per_seed"])
    units = [tuple(u) for u in evaluation["units"]]
    d = design(units, seeds, evaluation["block_s"], strata=[evaluation["presets"][u[0]] for u in units])
    per_unit = {s: evaluation["per_seed"][s]["per_unit"] for s in seeds}
    table = UnitTable(per_unit, evaluation["constant_per_unit"], d)
    k = {float(rate): int(v) for rate, v in evaluation["grids_per_frame"].items()}
    return [_check(c, table, d, k) for c in CLAIMS], d.resampling
