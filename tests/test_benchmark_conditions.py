"""Results per condition (weather preset, moving or stopped), intervals drawn within strata, the balance flag.

The conditions of every scored frame are read from the render (preset, the ego car's speed at the
label's time); the tables pool the units of each condition, so they add up to the grand means; the
report shows each seed's value and marks those worse than the constant. The stratified bootstrap
keeps every stratum's count in every replicate, so a stratum of one cluster adds no spread.
"""

import numpy as np
import pytest
import torch

import ramnet
from benchmark.claims import check_claims
from benchmark.evaluate import _tables, evaluate, label_stopped, merge_seeds
from benchmark.intervals import MIN_RECORDINGS, design, pooled_means
from benchmark.metrics import MetricAccumulator
from benchmark.report import _balance_line, _conditions_section, balance
from eventsim.errors import FormatError
from scenes.config import PRESET_FAMILIES, STOPPED_M_S, preset_cycle
from test_benchmark_claims import _evaluation
from test_ramnet_datasets import LABEL_DT, LABEL_HZ, SECONDS, _write_sequence

# --- the conditions of each scored frame


def test_label_stopped_reads_the_speed_at_each_labels_vehicle_row():
    vehicle_t = np.arange(0, 11_000, 1000, dtype=np.int64)  # 1 kHz
    speed = np.array([5.0, 0.0, 0.0, 0.0, STOPPED_M_S, 0.0, 0.0, 0.0, STOPPED_M_S - 0.01, 0.0, 9.0], np.float32)
    stopped = label_stopped(np.array([0, 4000, 8000, 10_000]), vehicle_t, speed, "r.zarr")
    assert stopped.tolist() == [False, False, True, False]  # at 0.3 m/s the car moves: stopped is below it
    with pytest.raises(FormatError) as info:
        label_stopped(np.array([0, 4500]), vehicle_t, speed, "r.zarr")
    assert str(info.value).startswith("r.zarr: label 1 (t = 4500 us) has no vehicle state") and "\n" not in str(info.value)
    with pytest.raises(FormatError, match="label 1 .t = 12000 us"):  # past the last vehicle state
        label_stopped(np.array([0, 12_000]), vehicle_t, speed, "r.zarr")


FOG, CLEAR, STILL = "town05/seq_0001", "town05/seq_0003", "town05/seq_0005"
STOP_S = 0.72  # the foggy recording's car stops here: at grid 18, between the frames of grids 15 and 20


@pytest.fixture(scope="module")
def conditions_ev(tmp_path_factory):
    root = tmp_path_factory.mktemp("conditions")
    _write_sequence(root, FOG, seed=0, preset="fog", speed=lambda t: 6.0 if t < STOP_S else 0.0)
    _write_sequence(root, CLEAR, seed=1, preset="clear_noon")
    _write_sequence(root, STILL, seed=2, preset="night", speed=lambda t: 0.1)
    torch.manual_seed(0)
    models = {name: ramnet.build_model(name, base_channels=4) for name in ("ramnet", "i")}
    ev = evaluate(models, root, [FOG, CLEAR, STILL], frame_rates_hz=(5.0, 1.0), warmup_grids=10, constant_depth_m=10.0,
                  max_depth_m=1000.0, block_s=0.4, progress=False)
    return merge_seeds({0: ev})


def test_every_unit_carries_the_motion_at_its_labels_time(conditions_ev):
    """The constant is scored on grids 11..31 at 5 Hz; grid j's label is at j x 40 ms; the foggy car stops at grid 18, so
    grids 18 and 19, counted from the frame of grid 15, are stopped: the motion is the label's, not the frame's."""
    ev = conditions_ev
    assert ev["presets"] == {FOG: "fog", CLEAR: "clear_noon", STILL: "night"}
    expected = {}
    for key in (FOG, CLEAR, STILL):
        for j in range(11, int(SECONDS * LABEL_HZ) + 1):
            t = j * LABEL_DT / 1e6
            stopped = key == STILL or (key == FOG and t >= STOP_S)
            unit = (key, ((j - j % 5) // 5 - 1) // 2, "stopped" if stopped else "moving")  # blocks of 2 frames
            expected[unit] = expected.get(unit, 0) + 1
    got = {tuple(u): n for u, n in zip(ev["units"], ev["constant_per_unit"][5.0]["frames"]) if n}
    assert got == expected
    assert (FOG, 1, "moving") in got and (FOG, 1, "stopped") in got  # the block of frames 15 and 20 splits at the stop


def test_condition_tables_add_up_to_the_grand_means_and_to_the_units(conditions_ev):
    ev = conditions_ev
    for rate in (5.0, 1.0):
        tables = {name: c for name, c in ev["per_seed"][0]["conditions"][rate].items()}
        tables["constant"] = ev["constant_conditions"][rate]
        for name, conditions in tables.items():
            grand = ev["constant"][rate] if name == "constant" else ev["per_index"][rate][name][0]
            cell = ev["constant_per_unit"][rate] if name == "constant" else ev["per_seed"][0]["per_unit"][rate][name][0]
            for kind in ("weather", "motion"):
                rows = conditions[kind].values()
                assert sum(r["frames"] for r in rows) == grand["frames"], (rate, name, kind)
                for metric in ("abs_rel", "si_log", "delta1", "rmse"):
                    pooled = sum(r[metric] * r["frames"] for r in rows) / grand["frames"]
                    assert pooled == pytest.approx(grand[metric]), (rate, name, kind, metric)
            for preset, key in (("fog", FOG), ("clear_noon", CLEAR), ("night", STILL)):  # one recording each: its units' mean
                n = np.array([f if u[0] == key else 0 for u, f in zip(ev["units"], cell["frames"])])
                values = np.array([v or 0.0 for v in cell["abs_rel"]])
                assert conditions["weather"][preset]["abs_rel"] == pytest.approx((values * n).sum() / n.sum()), (rate, name, preset)
            weather, motion = conditions["weather"], conditions["motion"]
            assert weather["clear_noon"]["frames_stopped"] == 0
            assert weather["night"]["frames_stopped"] == weather["night"]["frames"]
            # index 0 at 5 Hz: grids 15, 20, 25, 30; the constant: grids 11-31; at 1 Hz grids 25-31: stopped from grid 18 on
            expected = {(5.0, True): (21, 14), (5.0, False): (4, 3), (1.0, True): (7, 7), (1.0, False): (1, 1)}[rate, name == "constant"]
            assert (weather["fog"]["frames"], weather["fog"]["frames_stopped"]) == expected, (rate, name)
            assert motion["stopped"]["frames"] == motion["stopped"]["frames_stopped"] == sum(w["frames_stopped"] for w in weather.values())
    assert balance(ev["presets"], ev["units"])["stopped_throughout"] == [STILL]


# --- the report's tables, on hand-built frames with known errors

A, B = "town05/seq_0001", "town05/seq_0003"


def _frames_evaluation(fog_error: float) -> dict:
    """One seed's evaluation at 5 Hz: recording A (fog) at abs rel ``fog_error`` on 4 moving and 2 stopped frames, B (clear
    noon) at 0.5 on 4 moving frames; SI log 40 everywhere; the constant at abs rel 1.0, SI log 50 on every frame."""
    acc, unit_acc = MetricAccumulator(), MetricAccumulator()
    frames = [((A, 0, "moving"), fog_error)] * 4 + [((A, 1, "stopped"), fog_error)] * 2 + [((B, 0, "moving"), 0.5)] * 4
    for unit, error in frames:
        for group, metrics in (((5.0, "ramnet", 0), {"abs_rel": error, "si_log": 40.0}), ((5.0,), {"abs_rel": 1.0, "si_log": 50.0})):
            acc.add(group, metrics)
            unit_acc.add((*group, unit), metrics)
    return {**_tables(acc, unit_acc, {"ramnet": None}, (5.0,), {A: "fog", B: "clear_noon"}),
            "block_s": 2.0, "grids_per_frame": {5.0: 5}, "timing_ms": {}, "qualitative": []}


def _table(lines: list[str], title: str) -> dict[str, list[str]]:
    """The rows of the table under ``title``: first cell -> the other cells."""
    start = lines.index(title)
    rows = {}
    for line in lines[start + 1:]:
        if line.startswith("### "):
            break
        if line.startswith("| ") and not line.startswith("| condition"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0]] = cells[1:]
    return rows


def test_condition_table_shows_each_seeds_value_and_marks_those_worse_than_the_constant():
    ev = merge_seeds({0: _frames_evaluation(2.0), 1: _frames_evaluation(0.9)})
    lines = _conditions_section(ev, ["ramnet"], balance(ev["presets"], ev["units"]))
    abs_rel = _table(lines, "### abs rel per condition, images at 5 Hz\n")
    # recordings | frames | stopped | constant | RAM Net seed 0 / seed 1
    assert abs_rel == {
        "clear_noon": ["1", "4", "0%", "1.000", "0.500 / 0.500"],
        "fog": ["1", "6", "33%", "1.000", "**2.000** / 0.900"],
        "moving": ["2", "8", "0%", "1.000", "**1.250** / 0.700"],  # (4 x 2.0 + 4 x 0.5) / 8; (4 x 0.9 + 4 x 0.5) / 8
        "stopped": ["1", "2", "100%", "1.000", "**2.000** / 0.900"],
    }
    assert list(abs_rel) == ["clear_noon", "fog", "moving", "stopped"]  # presets in PRESET_FAMILIES' order, then the motion
    si_log = _table(lines, "### SI log per condition, images at 5 Hz\n")
    assert si_log["fog"] == ["1", "6", "33%", "50.0", "40.0 / 40.0"]  # below the constant: not marked
    assert "Seeds 0 / 1" in " ".join(lines)


# --- intervals resampled within strata

#: three recordings (fewer than MIN_RECORDINGS: units are drawn): A (fog) moves in blocks 0-1 and stops in block 1,
#: B (fog) moves in blocks 0-2, C (clear noon) in blocks 0-1.
UNITS = [("A", 0, "moving"), ("A", 1, "moving"), ("A", 1, "stopped"), ("B", 0, "moving"), ("B", 1, "moving"), ("B", 2, "moving"),
         ("C", 0, "moving"), ("C", 1, "moving")]
PRESETS = {"A": "fog", "B": "fog", "C": "clear_noon"}


def _stratum_sizes(units, strata_of, weights):
    """{stratum: (replicates,) summed weights}."""
    out = {}
    for i, u in enumerate(units):
        s = strata_of(u)
        out[s] = out.get(s, 0) + weights[:, i]
    return out


def test_units_are_drawn_within_preset_and_motion_each_keeping_its_count():
    d = design(UNITS, [0], 2.0, strata=[PRESETS[u[0]] for u in UNITS])
    r = d.resampling
    assert (r.unit, r.units, r.strata, r.single_strata) == ("block", 8, 3, 1)
    w = d.unit_weights[d.replicates]
    sizes = _stratum_sizes(UNITS, lambda u: (PRESETS[u[0]], u[2]), w)
    assert {s: set(v.tolist()) for s, v in sizes.items()} == {("fog", "moving"): {5}, ("fog", "stopped"): {1}, ("clear_noon", "moving"): {2}}
    assert (w[:, 2] == 1).all()  # A's stopped part, alone in its stratum: drawn once every time
    assert len(np.unique(w[:, [0, 1, 3, 4, 5]], axis=0)) > 50  # the others are drawn, not fixed
    assert "within its stratum (weather preset and moving or stopped: 3 strata, 1 of them of a single part, where the interval " \
           "understates the spread" in r.describe()


def test_a_stratum_of_one_cluster_gives_its_own_mean_no_spread():
    d = design(UNITS, [0], 2.0, strata=[PRESETS[u[0]] for u in UNITS])
    rng = np.random.default_rng(1)
    counts = rng.integers(1, 10, size=(1, len(UNITS))).astype(float)
    sums = counts * rng.uniform(0.2, 2.0, size=(1, len(UNITS)))
    alone = np.where(np.arange(len(UNITS)) == 2, 1.0, 0.0)  # only A's stopped part holds frames
    assert np.ptp(pooled_means(sums * alone, counts * alone, d)) == 0.0
    fog_moving = np.isin(np.arange(len(UNITS)), [0, 1, 3, 4, 5]).astype(float)
    assert np.ptp(pooled_means(sums * fog_moving, counts * fog_moving, d)) > 0  # a stratum of five: spread


def test_recordings_are_drawn_whole_within_their_preset():
    """10 recordings (4 fog, 4 clear noon, 2 night), each with a moving and a stopped part: drawn as recordings."""
    presets = {f"r{i}": p for i, p in enumerate(["fog"] * 4 + ["clear_noon"] * 4 + ["night"] * 2)}
    units = [(key, 0, motion) for key in presets for motion in ("moving", "stopped")]
    d = design(units, [0, 1], 2.0, strata=[presets[u[0]] for u in units])
    assert (d.resampling.unit, d.resampling.units, d.resampling.strata, d.resampling.single_strata) == ("recording", 10, 3, 0)
    w = d.unit_weights[d.replicates]
    assert np.array_equal(w[:, 0::2], w[:, 1::2])  # a recording's moving and stopped parts stay together
    per_recording = {key: w[:, 2 * i] for i, key in enumerate(presets)}
    sizes = _stratum_sizes(list(presets), presets.get, np.stack(list(per_recording.values()), axis=1))
    assert {s: set(v.tolist()) for s, v in sizes.items()} == {"fog": {4}, "clear_noon": {4}, "night": {2}}
    again = design(units, [0, 1], 2.0, strata=[presets[u[0]] for u in units])
    assert np.array_equal(again.unit_weights, d.unit_weights) and np.array_equal(again.seed_weights, d.seed_weights)
    other = design(units, [0, 1], 2.0, strata=[presets[u[0]] for u in units], bootstrap_seed=1)
    assert not np.array_equal(other.unit_weights, d.unit_weights)


def test_the_spread_is_the_one_within_presets():
    """Foggy recordings at 2.0, clear ones at 0.5, no spread within either: stratified, every replicate holds 4 of each
    and gives 1.25; drawn from one stratum, the share of fog varies and so does the mean."""
    keys = [f"r{i}" for i in range(MIN_RECORDINGS)]
    units = [(key, 0, "moving") for key in keys]
    sums, counts = np.array([[2.0] * 4 + [0.5] * 4]) * 10, np.full((1, MIN_RECORDINGS), 10.0)
    stratified = pooled_means(sums, counts, design(units, [0], 2.0, strata=["fog"] * 4 + ["clear_noon"] * 4))
    assert stratified == pytest.approx(np.full_like(stratified, 1.25))
    assert np.ptp(pooled_means(sums, counts, design(units, [0], 2.0, strata=["fog"] * MIN_RECORDINGS))) > 0.3


def test_bad_strata_are_refused_in_one_line():
    with pytest.raises(ValueError, match=r"^2 strata labels for 8 units: give one label per unit$"):
        design(UNITS, [0], 2.0, strata=["fog", "fog"])
    with pytest.raises(ValueError, match=r"^recording A: its units are labelled 'fog' and 'night'"):
        design(UNITS, [0], 2.0, strata=["fog", "night", *["fog"] * 6])


def test_check_claims_stratifies_by_the_evaluations_presets():
    ev = _evaluation({0: {5.0: {"e": {4: 0.5}, "ramnet": {4: 0.3}}}}, recordings=12, noise=0.1)
    ev["presets"] = {key: ("fog" if i % 3 == 0 else "clear_noon") for i, key in enumerate(ev["presets"])}
    _, resampling = check_claims(ev)
    assert (resampling.unit, resampling.strata, resampling.single_strata) == ("recording", 2, 0)
    assert resampling.to_dict()["strata"] == 2
    ev["presets"] = {key: f"p{i}" for i, key in enumerate(ev["presets"])}  # a preset per recording, one unit each: nothing varies
    checked, resampling = check_claims(ev)
    assert resampling.unit == "block" and (resampling.strata, resampling.single_strata) == (12, 12)
    assert not resampling.enough and resampling.describe().startswith("none: 0 resampling unit(s) in strata of two or more")
    assert all(c["verdict"] == "inconclusive" for c in checked if c["metrics"])


def test_recordings_of_presets_of_their_own_are_drawn_as_blocks():
    """8 recordings of 8 presets, 4 blocks each: drawn whole, within their preset, they would not vary; their blocks do."""
    presets = dict(zip("abcdefgh", [p for pair in PRESET_FAMILIES.values() for p in pair]))
    units = [(key, b, "moving") for key in presets for b in range(4)]
    r = design(units, [0], 2.0, strata=[presets[u[0]] for u in units]).resampling
    assert (r.unit, r.units, r.strata, r.single_strata, r.enough) == ("block", 32, 8, 0, True)
    assert "share their weather preset with another" in r.describe()
    presets["h"] = "fog"  # now two foggy recordings, but only 2 of 8 that share a preset: still blocks
    assert design(units, [0], 2.0, strata=[presets[u[0]] for u in units]).resampling.unit == "block"
    twice = {f"{key}2": p for key, p in presets.items()}  # 16 recordings, every preset at least twice
    units2 = units + [(f"{key}2", b, "moving") for key in presets for b in range(4)]
    r = design(units2, [0], 2.0, strata=[{**presets, **twice}[u[0]] for u in units2]).resampling
    assert (r.unit, r.units, r.strata, r.single_strata) == ("recording", 16, 7, 0)


# --- is the test set balanced?


def _moving(keys):
    return [(key, 0, "moving") for key in keys]


def test_a_test_set_drawn_by_the_rule_is_balanced():
    for n in (4, 5, 8):
        presets = {f"town05/seq_{2 * i + 1:04d}": p for i, p in enumerate(preset_cycle(0)[:n])}
        test_set = balance(presets, _moving(presets))
        assert test_set["unbalanced"] == [] and test_set["stopped_throughout"] == [], n
        assert set(test_set["presets"]) == {p for pair in PRESET_FAMILIES.values() for p in pair}
        assert sum(test_set["families"].values()) == n
    assert _balance_line(test_set).startswith("Test set: 8 test recording(s)")


def test_an_unbalanced_test_set_is_flagged_with_names():
    presets = {"a": "fog", "b": "fog", "c": "haze", "d": "clear_noon"}
    units = _moving("abc") + [("d", 0, "stopped"), ("d", 1, "stopped")]
    test_set = balance(presets, units)
    assert test_set["presets"]["fog"] == 2 and test_set["presets"]["night"] == 0 and test_set["families"]["mist"] == 3
    assert test_set["stopped_throughout"] == ["d"]
    presets_line, families_line, still_line = test_set["unbalanced"]
    assert presets_line.startswith("the presets' counts differ by more than one (clear_noon 1, clear_afternoon 0,") and "fog 2" in presets_line
    assert families_line == "the families' counts differ by more than one (clear 1, cloud 0, mist 3, low light 0)"
    assert still_line == "the ego car is stopped throughout d (clear_noon)"
    line = _balance_line(test_set)
    assert line.startswith("**Unbalanced test set**: the presets' counts") and "stopped throughout d" in line
    # every preset at most once, but mist twice and cloud never: the families' counts flag it
    only_families = balance({"a": "fog", "b": "haze", "c": "clear_noon"}, _moving("abc"))["unbalanced"]
    assert len(only_families) == 1 and only_families[0].startswith("the families' counts")
