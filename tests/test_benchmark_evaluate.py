"""Frame-index bookkeeping of the streaming evaluation, and the claims read from a results table."""

import pytest
import torch

import ramnet
from benchmark.evaluate import _UPDATES, _Arrival, _Runner
from benchmark.report import claims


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


def _table(values):
    return {"per_index": {5.0: {m: {i: {"abs_rel": v} for i, v in curve.items()} for m, curve in values.items()}},
            "constant": {5.0: {"abs_rel": 0.5}}}


def test_claims_supported_when_the_papers_shape_holds():
    ev = _table({"ramnet": {0: 0.198, 4: 0.22}, "e": {0: 0.43, 4: 0.43}, "i": {0: 0.208}, "ei": {0: 0.216, 4: 0.35}, "ei-ff": {0: 0.211}})
    result = claims(ev)
    assert [c["supported"] for c in result] == [True, True, True, True, True]
    assert "49% lower than E" in result[0]["ours"]


def test_claims_refuted_and_untestable():
    ev = _table({"ramnet": {0: 0.3, 4: 0.5}, "e": {0: 0.4, 4: 0.4}, "i": {0: 0.2}, "ei": {0: 0.3, 4: 0.25}, "ei-ff": {0: 0.6}})
    result = claims(ev)
    assert [c["supported"] for c in result] == [False, False, False, False, False]
    assert claims(_table({"ramnet": {0: 0.2}}))[0]["supported"] is None
