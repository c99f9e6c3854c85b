"""Frame-index bookkeeping of the streaming evaluation: what each model predicts, what is scored
(the 1 Hz case: no index whose frame has not arrived), the per-unit records, the seeds merged."""

from collections import Counter

import numpy as np
import pytest
import torch

import ramnet
from benchmark.evaluate import _UPDATES, _Arrival, _Runner, evaluate, merge_seeds, scored, unit_block
from test_ramnet_datasets import LABEL_HZ, SECONDS, _write_sequence


def _stream(name, k=5, n=11):
    torch.manual_seed(0)
    runner = _Runner(name, ramnet.build_model(name, base_channels=4).eval())
    out = []
    with torch.inference_mode():
        for j in range(1, n + 1):
            events = torch.randn(1, 5, 16, 16)
            image = torch.rand(1, 1, 16, 16) if j % k == 0 else None
            window = torch.randn(1, 5, 16, 16) if image is not None else None
            out.append([index for index, _ in runner.step(_Arrival(events, image, window, j % k, k))])
    return runner, out


def test_ramnet_predicts_after_every_grid_and_after_the_frame():
    runner, out = _stream("ramnet")
    assert out[:5] == [[1], [2], [3], [4], [5, 0]]  # the grid at the frame time is index K, then the frame: 0
    assert out[9] == [5, 0] and out[10] == [1]
    assert set(runner.times) == {"voxel", "image"}


def test_baselines_indices():
    assert _stream("e")[1][:5] == [[1], [2], [3], [4], [0]]  # E's grid at the frame time is its index 0
    assert _stream("ei")[1][:5] == [[1], [2], [3], [4], [0]]
    assert _stream("i")[1][:6] == [[], [], [], [], [0], []]
    assert _stream("ei-ff")[1][:6] == [[], [], [], [], [0], []]


def test_update_kinds_are_timed_apart():
    assert set(_stream("e")[0].times) == {"voxel"}
    assert set(_stream("ei")[0].times) == {"voxel", "image"}  # E+I's step at a frame time is an image update
    assert set(_stream("i")[0].times) == set(_stream("ei-ff")[0].times) == {"image"}
    assert len(_stream("ramnet", n=10)[0].times["image"]) == 2


def test_ei_holds_the_last_frame():
    runner, _ = _stream("ei", n=7)
    assert runner.state.last_image is not None and runner.state.last_image.shape == (1, 1, 16, 16)


def test_ei_stacks_the_last_frame_seen_as_training_does():
    """Streamed grid by grid, E+I gives what its packaged forward gives (released dataset.py:342-372)."""
    torch.manual_seed(0)
    model = ramnet.build_model("ei", base_channels=4).eval()
    events, images = torch.randn(1, 2, 5, 5, 16, 16), torch.rand(1, 2, 1, 16, 16)
    runner = _Runner("ei", model)
    with torch.inference_mode():
        expected, _ = model(events, images)
        streamed = []
        for j in range(1, 11):
            p, g = divmod(j - 1, 5)
            image = images[:, p] if j % 5 == 0 else None
            streamed += [pred for _, pred in runner.step(_Arrival(events[:, p, g], image, None, j % 5, 5))]
    assert torch.equal(torch.stack(streamed, dim=1), expected.flatten(1, 2))


def test_every_registered_model_has_a_streaming_protocol():
    assert list(_UPDATES) == ramnet.list_models()


def test_a_model_without_registry_name_is_refused():
    from ramnet.baselines import RecurrentUNet

    with pytest.raises(ValueError, match="build_model"):
        _Runner("e", RecurrentUNet("e", base_channels=4))


KEY = "town05/seq_0001"
N_GRIDS = int(SECONDS * LABEL_HZ)  # 31: grids j = 1 .. 31


@pytest.fixture(scope="module")
def stream_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("stream")
    _write_sequence(root, KEY, seed=0)
    return root


def _evaluate(root, warmup, *, block_s=2.0, seed=0):
    torch.manual_seed(seed)
    models = {name: ramnet.build_model(name, base_channels=4) for name in ramnet.list_models()}
    return evaluate(models, root, [KEY], frame_rates_hz=(5.0, 1.0), warmup_grids=warmup, constant_depth_m=10.0,
                    max_depth_m=1000.0, block_s=block_s, progress=False)


def _frames(ev, rate):
    return {model: {index: m["frames"] for index, m in curve.items()} for model, curve in ev["per_index"][rate].items()}


def _hand_count(k, warmup, indices_after):
    """Scored frames per index, counted by hand from the rule: a prediction of index n after grid j counts from
    the frame at grid j - n, which must exist (a positive multiple of k) and j must be past the warm-up."""
    counts = Counter()
    for j in range(1, N_GRIDS + 1):
        for n in indices_after(j):
            frame = j - n
            if j > warmup and frame >= k and frame % k == 0:
                counts[n] += 1
    return dict(sorted(counts.items()))


def test_at_1hz_no_index_is_scored_before_its_frame_arrives(stream_root):
    """Frames at 1 Hz come at grid 25: RAM Net's prediction after that grid (index 25) is from a state that
    never saw a frame and is not scored; index 0 (after the frame) and 1..6 after it are, once each."""
    frames = _frames(_evaluate(stream_root, warmup=10), 1.0)
    assert frames["ramnet"] == {n: 1 for n in range(7)}  # no 25, no 11..24
    assert frames["e"] == frames["ei"] == {n: 1 for n in range(7)}
    assert frames["i"] == frames["ei-ff"] == {0: 1}
    assert frames["ramnet"] == _hand_count(25, 10, lambda j: [25, 0] if j % 25 == 0 else [j % 25])


def test_index_k_only_after_a_previous_frame_at_5hz(stream_root):
    """Without warm-up the first frame (grid 5) has no frame before it: index 5 is scored from grid 10 on."""
    ev = _evaluate(stream_root, warmup=0)
    frames = _frames(ev, 5.0)
    assert frames["ramnet"] == {0: 6, 1: 6, 2: 5, 3: 5, 4: 5, 5: 5}  # index 5 at grids 10..30, index 1 at 6..31
    assert frames["ramnet"] == _hand_count(5, 0, lambda j: [5, 0] if j % 5 == 0 else [j % 5])
    assert frames["e"] == {0: 6, 1: 6, 2: 5, 3: 5, 4: 5}
    assert ev["constant"][5.0]["frames"] == N_GRIDS - 4  # every grid from the first frame on
    assert _frames(_evaluate(stream_root, warmup=10), 5.0)["ramnet"] == {0: 4, 1: 5, 2: 4, 3: 4, 4: 4, 5: 4}


def test_scoring_rule_and_blocks_by_hand():
    assert not scored(25, 25, 25, 10) and scored(25, 0, 25, 10) and scored(50, 25, 25, 10)
    assert not scored(10, 0, 5, 10) and scored(15, 5, 5, 10)
    # 2 s blocks: 10 frames at 5 Hz (frames at grids 5..50 -> block 0, 55.. -> 1), 2 frames at 1 Hz
    assert [unit_block(g, 5, 5.0, 2.0) for g in (5, 50, 55, 100)] == [0, 0, 1, 1]
    assert [unit_block(g, 25, 1.0, 2.0) for g in (25, 50, 75, 100, 125)] == [0, 0, 1, 1, 2]


def test_per_unit_records_add_up_to_the_grand_means(stream_root):
    ev = _evaluate(stream_root, warmup=10, block_s=0.4)  # 2 frames per block at 5 Hz: blocks 0, 1, 2
    assert ev["units"] == [[KEY, 0, "moving"], [KEY, 1, "moving"], [KEY, 2, "moving"]]  # the car drives throughout
    for rate in (5.0, 1.0):
        for model, curve in ev["per_index"][rate].items():
            for index, means in curve.items():
                cell = ev["per_unit"][rate][model][index]
                n = np.array(cell["frames"])
                assert n.sum() == means["frames"], (rate, model, index)
                for metric in ("abs_rel", "si_log", "abs_rel_med"):
                    values = np.array([v if v is not None else 0.0 for v in cell[metric]])
                    assert (values * n).sum() / n.sum() == pytest.approx(means[metric]), (rate, model, index, metric)
    # at 5 Hz and warm-up 10, RAM Net's index 5 counts from frames 10, 15, 20, 25 (blocks 0, 1, 1, 2)
    assert ev["per_unit"][5.0]["ramnet"][5]["frames"] == [1, 2, 1]
    assert ev["constant_per_unit"][5.0]["frames"] == [4, 10, 7]  # grids 11-14 | 15-24 | 25-31 by their last frame


def test_merge_seeds_averages_the_tables_and_keeps_each_seed(stream_root):
    a, b = _evaluate(stream_root, warmup=10, seed=0), _evaluate(stream_root, warmup=10, seed=1)
    merged = merge_seeds({0: a, 1: b})
    assert merged["seeds"] == [0, 1] and set(merged["per_seed"]) == {0, 1}
    mean = merged["per_index"][5.0]["ramnet"][0]
    assert mean["abs_rel"] == pytest.approx((a["per_index"][5.0]["ramnet"][0]["abs_rel"] + b["per_index"][5.0]["ramnet"][0]["abs_rel"]) / 2)
    assert mean["frames"] == a["per_index"][5.0]["ramnet"][0]["frames"]
    assert merged["per_seed"][1]["per_unit"] is b["per_unit"]


def test_bf16_and_channels_last_give_the_same_metrics_within_tolerance(stream_root):
    torch.manual_seed(0)
    models = {name: ramnet.build_model(name, base_channels=4) for name in ("ramnet", "e", "i")}
    runs = {}
    for precision, channels_last in (("fp32", False), ("fp32", True), ("bf16", False)):
        runs[precision, channels_last] = evaluate(models, stream_root, [KEY], frame_rates_hz=(5.0,), warmup_grids=10,
                                                  constant_depth_m=10.0, max_depth_m=1000.0, precision=precision,
                                                  channels_last=channels_last, progress=False)["per_index"][5.0]
    base = runs["fp32", False]
    for (precision, channels_last), curves in runs.items():
        tol = 1e-5 if precision == "fp32" else 2e-2  # channels-last: float rounding; bf16: 8 bits of mantissa
        for model, curve in curves.items():
            for index, means in curve.items():
                assert means["abs_rel"] == pytest.approx(base[model][index]["abs_rel"], rel=tol), (precision, channels_last, model, index)


def test_claims_read_the_evaluations_units(tmp_path):
    """evaluate -> merge_seeds -> check_claims: two recordings of three 0.4 s blocks are six units; the point
    effect is the one of the grand means, and an interval is drawn."""
    from benchmark.claims import check_claims

    keys = ["town05/seq_0001", "town05/seq_0003"]
    for i, key in enumerate(keys):
        _write_sequence(tmp_path, key, seed=i)
    torch.manual_seed(0)
    models = {name: ramnet.build_model(name, base_channels=4) for name in ("ramnet", "e")}
    ev = merge_seeds({0: evaluate(models, tmp_path, keys, frame_rates_hz=(5.0,), warmup_grids=10, constant_depth_m=10.0,
                                  max_depth_m=1000.0, block_s=0.4, progress=False)})
    checked, resampling = check_claims(ev)
    assert (resampling.unit, resampling.units, resampling.recordings) == ("block", 6, 2)
    a1 = next(c for c in checked if c["id"] == "A1")["metrics"]["abs_rel"]
    curves = ev["per_index"][5.0]
    assert a1["effect"] == pytest.approx(1 - curves["ramnet"][4]["abs_rel"] / curves["e"][4]["abs_rel"])
    assert a1["interval"] is not None and a1["interval"][0] <= a1["effect"] <= a1["interval"][1]
