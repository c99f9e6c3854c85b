"""Claims and their intervals on synthetic per-recording errors with known effects.

A clear effect must be "supported", the reversed one "contradicted", a zero effect "inconclusive";
intervals shrink with more recordings, cover the spread between seeds, are reproducible; each effect
matches its definition computed by hand (or by np.polyfit for the trends).
"""

import math

import numpy as np
import pytest

from benchmark.claims import CLAIMS, check_claims
from benchmark.intervals import MIN_RECORDINGS, design, percentile_interval, pooled_means, verdict
from benchmark.report import _claims_section

#: noiseless curves shaped as the paper's Fig. 4b-c (abs rel per frame index)
CURVES = {
    5.0: {"ramnet": {n: 0.20 + 0.01 * n for n in range(6)}, "e": {n: 0.40 for n in range(5)}, "i": {0: 0.21},
          "ei": {n: 0.25 + 0.02 * n for n in range(5)}, "ei-ff": {0: 0.24}},
    1.0: {"ramnet": {n: 0.22 + 0.004 * min(n, 20) for n in range(26)}, "e": {n: 0.40 for n in range(25)}, "i": {0: 0.23},
          "ei": {n: 0.26 + 0.01 * n for n in range(25)}, "ei-ff": {0: 0.25}},
}
CONSTANT = 0.8


def _cell(values, frames=10):
    return {"frames": [frames] * len(values), "abs_rel": list(values), "si_log": list(values), "abs_rel_med": list(values)}


def _evaluation(curves_by_seed, *, recordings=8, blocks=1, noise=0.0, rng_seed=0, si_log=None):
    """An evaluation as merge_seeds returns it: per unit, each curve value times (1 + noise z), z ~ N(0, 1)
    per unit, model, index and seed. ``si_log``: {(rate, model, index): value} overrides the SI log means."""
    rng = np.random.default_rng(rng_seed)
    units = [[f"town05/seq_{2 * r + 1:04d}", b, "moving"] for r in range(recordings) for b in range(blocks)]
    per_seed = {}
    for seed, curves in curves_by_seed.items():
        per_unit = {}
        for rate, models in curves.items():
            for model, curve in models.items():
                for index, value in curve.items():
                    cell = _cell(value * (1 + noise * rng.standard_normal(len(units))))
                    if si_log and (rate, model, index) in si_log:
                        cell["si_log"] = [si_log[rate, model, index]] * len(units)
                    per_unit.setdefault(rate, {}).setdefault(model, {})[index] = cell
        per_seed[seed] = {"per_unit": per_unit}
    return {"per_seed": per_seed, "units": units, "block_s": 2.0, "grids_per_frame": {5.0: 5, 1.0: 25},
            "presets": {u[0]: "clear_noon" for u in units},  # one stratum: the draws of an unstratified bootstrap
            "constant_per_unit": {rate: _cell([CONSTANT] * len(units)) for rate in (5.0, 1.0)}}


def _two_models(effect, recordings, *, noise=0.1, rng_seed=0, copies=1):
    """RAM Net and E at index 4 (claim A1): per recording E = 0.5 (1 + noise z), RAM Net = E (1 - effect) (1 + noise w);
    ``copies``: the recordings repeated, i.e. more recordings with the same spread."""
    rng = np.random.default_rng(rng_seed)
    e = 0.5 * (1 + noise * rng.standard_normal(recordings))
    r = e * (1 - effect) * (1 + noise * rng.standard_normal(recordings))
    ev = _evaluation({0: {5.0: {}}}, recordings=recordings * copies)
    ev["per_seed"][0]["per_unit"] = {5.0: {"e": {4: _cell(np.tile(e, copies))}, "ramnet": {4: _cell(np.tile(r, copies))}}}
    return ev


def _claim(ev, claim_id):
    checked, resampling = check_claims(ev)
    return next(c for c in checked if c["id"] == claim_id), resampling


def test_clear_effect_supported_reversed_contradicted():
    supported, resampling = _claim(_two_models(0.3, 12), "A1")
    assert resampling.unit == "recording" and resampling.units == 12
    assert supported["verdict"] == "supported" and supported["metrics"]["abs_rel"]["interval"][0] > 0
    contradicted, _ = _claim(_two_models(-0.3, 12), "A1")
    assert contradicted["verdict"] == "contradicted" and contradicted["metrics"]["abs_rel"]["interval"][1] < 0


def test_zero_effect_is_inconclusive():
    """RAM Net = E + 0.05 on half the recordings and - 0.05 on the other half: no effect, but noise."""
    e = np.full(12, 0.5)
    ev = _evaluation({0: {5.0: {}}}, recordings=12)
    ev["per_seed"][0]["per_unit"] = {5.0: {"e": {4: _cell(e)}, "ramnet": {4: _cell(e + np.tile([0.05, -0.05], 6))}}}
    claim, _ = _claim(ev, "A1")
    lo, hi = claim["metrics"]["abs_rel"]["interval"]
    assert claim["metrics"]["abs_rel"]["effect"] == pytest.approx(0.0, abs=1e-12) and lo < 0 < hi
    assert claim["verdict"] == "inconclusive"


def test_interval_shrinks_with_more_recordings():
    """The same spread over 4 and 16 times as many recordings: the interval narrows as 1 / sqrt(n)."""
    def width(copies):
        lo, hi = _claim(_two_models(0.2, 8, copies=copies), "A1")[0]["metrics"]["abs_rel"]["interval"]
        return hi - lo

    assert width(4) == pytest.approx(width(1) / 2, rel=0.2)
    assert width(16) == pytest.approx(width(1) / 4, rel=0.2)


def test_seeded_and_reproducible():
    ev = _two_models(0.1, 10)
    assert check_claims(ev) == check_claims(ev)
    units, seeds = [tuple(u) for u in ev["units"]], [0]
    strata = ["clear_noon"] * len(units)
    a, b = design(units, seeds, 2.0, strata=strata), design(units, seeds, 2.0, strata=strata, bootstrap_seed=1)
    assert np.array_equal(a.unit_weights, design(units, seeds, 2.0, strata=strata).unit_weights)
    assert not np.array_equal(a.unit_weights, b.unit_weights)


def test_few_recordings_resample_blocks_and_too_few_units_give_no_interval():
    _, resampling = _claim(_evaluation({0: CURVES}, recordings=MIN_RECORDINGS - 1, blocks=3), "A1")
    assert (resampling.unit, resampling.units, resampling.recordings) == ("block", 3 * (MIN_RECORDINGS - 1), MIN_RECORDINGS - 1)
    assert "blocks of 2 s" in resampling.describe()
    checked, resampling = check_claims(_evaluation({0: CURVES}, recordings=1, blocks=2))
    assert not resampling.enough and resampling.describe().startswith("none: 2 resampling unit(s)")
    assert all(c["verdict"] == "inconclusive" for c in checked)  # even A1's 40% reduction
    assert all(m["interval"] is None for c in checked for m in c["metrics"].values())


def test_blocks_of_a_recording_are_drawn_together_with_enough_recordings():
    d = design([("a", 0), ("a", 1), *[(f"r{i}", 0) for i in range(MIN_RECORDINGS - 1)]], [0], 2.0, strata=["fog"] * (MIN_RECORDINGS + 1))
    replicates = d.unit_weights[d.replicates]
    assert np.array_equal(replicates[:, 0], replicates[:, 1])  # the two blocks of recording a
    assert (replicates.sum(axis=1) >= MIN_RECORDINGS).all()


def test_the_spread_between_seeds_is_in_the_interval():
    """Seed 0: RAM Net 30% below E; seed 1: 30% above. Each alone is clear; both together are not."""
    curves = lambda r: {5.0: {"e": {4: 0.5}, "ramnet": {4: 0.5 * r}}}  # noqa: E731
    both = _evaluation({0: curves(0.7), 1: curves(1.3)}, recordings=10, noise=0.02)
    claim, resampling = _claim(both, "A1")
    assert resampling.seeds == (0, 1) and "2 training seeds" in resampling.describe()
    assert claim["metrics"]["abs_rel"]["per_seed"] == pytest.approx([0.3, -0.3], abs=0.03)
    assert claim["verdict"] == "inconclusive"
    assert _claim(_evaluation({0: curves(0.7)}, recordings=10, noise=0.02), "A1")[0]["verdict"] == "supported"


def test_every_effect_matches_its_definition_by_hand():
    """Noiseless recordings: every replicate equals the point, so each effect is its closed form."""
    checked, _ = check_claims(_evaluation({0: CURVES}, recordings=8))
    effect = {c["id"]: c["metrics"]["abs_rel"]["effect"] for c in checked}
    r5, e5, ei5, r1, ei1 = (CURVES[5.0]["ramnet"], CURVES[5.0]["e"], CURVES[5.0]["ei"], CURVES[1.0]["ramnet"], CURVES[1.0]["ei"])

    def trend(curve, lo, hi):  # an independent reference: np.polyfit
        x = np.arange(lo, hi + 1)
        y = np.array([curve[n] for n in x])
        return np.polyfit(x, y, 1)[0] * (hi - lo) / y.mean()

    assert effect["A1"] == pytest.approx(1 - 0.24 / 0.40)
    assert effect["A2"] == pytest.approx(1 - 0.24 / 0.33)
    assert effect["A3"] == pytest.approx(1 - 0.20 / 0.21)  # the smallest gap: I at index 0
    assert effect["A4"] == pytest.approx(0.21 / 0.20 - 1)
    assert effect["A5"] == pytest.approx(trend(r5, 0, 5))
    assert effect["A6"] == pytest.approx(trend(ei5, 0, 4))
    assert effect["A7"] == pytest.approx(0.0, abs=1e-12)
    assert effect["A8"] == pytest.approx(1 - 0.33 / 0.40)  # E+I at index 4 comes closest to E
    assert effect["A9"] == pytest.approx(1 - 0.24 / 0.25)
    assert effect["A10"] == pytest.approx(1 - 0.40 / CONSTANT)
    assert effect["B1"] == pytest.approx(0.22 / 0.20 - 1)
    assert effect["B2"] == pytest.approx(0.23 / 0.21 - 1)
    assert effect["B3"] == pytest.approx(trend(r1, 0, 25))
    assert effect["B4"] == pytest.approx(0.0, abs=1e-12)  # flat from index 20 on
    assert effect["B5"] == pytest.approx(1 - r1[0] / ei1[0])  # closest: E+I at index 0
    assert effect["B6"] == pytest.approx(trend(ei1, 0, 24))
    assert effect["B7"] == pytest.approx(np.mean([ei1[n] for n in range(20, 25)]) / 0.40 - 1)
    assert effect["B8"] == pytest.approx(0.0, abs=1e-12)
    assert {c["id"] for c in checked} == {c.id for c in CLAIMS}
    assert all(c["verdict"] == "supported" for c in checked)  # the paper's shape holds in CURVES


def test_scale_free_verdicts_are_computed_apart():
    """abs rel says RAM Net is better than E at index 4; SI log says the layout is worse."""
    ev = _evaluation({0: CURVES}, recordings=8, noise=0.01, si_log={(5.0, "ramnet", 4): 60.0, (5.0, "e", 4): 40.0})
    claim, _ = _claim(ev, "A1")
    assert claim["metrics"]["abs_rel"]["verdict"] == "supported"
    assert claim["metrics"]["si_log"]["verdict"] == "contradicted"
    assert claim["metrics"]["si_log"]["effect"] == pytest.approx(1 - 60 / 40)


def test_missing_model_or_index_is_untested():
    curves = {5.0: {"ramnet": CURVES[5.0]["ramnet"], "e": CURVES[5.0]["e"]}, 1.0: {"ramnet": {n: 0.3 for n in range(5)}}}
    checked = {c["id"]: c for c in check_claims(_evaluation({0: curves}))[0]}
    assert checked["A1"]["verdict"] == "supported"
    assert checked["A2"]["verdict"] == checked["B4"]["verdict"] == "untested"  # no E+I; 1 Hz indices stop at 4
    assert checked["A2"]["metrics"] == {}
    lines = _claims_section(list(checked.values()), {"description": "test."})
    assert sum("untested" in line for line in lines) >= 2


def test_verdict_from_the_interval_and_region():
    positive, within = (0.0, math.inf), (-0.05, 0.05)
    assert verdict((0.01, 0.3), positive) == "supported"
    assert verdict((-0.3, -0.01), positive) == "contradicted"
    assert verdict((-0.01, 0.3), positive) == "inconclusive"
    assert verdict((-0.02, 0.03), within) == "supported"
    assert verdict((0.06, 0.2), within) == "contradicted"
    assert verdict((0.01, 0.2), within) == "inconclusive"
    assert verdict(None, positive) == "inconclusive"


def test_pooled_means_weight_frames_and_draws_by_hand():
    d = design([("a", 0), ("b", 0)], [0], 2.0, strata=["fog", "fog"], replicates=1)
    d.unit_weights[1] = [2.0, 0.0]  # a drawn twice, b never
    sums, counts = np.array([[3.0, 10.0]]), np.array([[3.0, 5.0]])  # means 1 and 2 over 3 and 5 frames
    assert pooled_means(sums, counts, d) == pytest.approx([13 / 8, 1.0])
    assert percentile_interval(np.array([np.nan] * 5 + [1.0] * 5)) is None  # half the draws lack data
