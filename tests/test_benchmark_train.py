"""How a training batch is fed to each model (the state a sample starts from), and the history a resume leaves."""

import json

import pytest
import torch

import ramnet
from benchmark.train import run_model
from ramnet.baselines import RecurrentUNetState


def _batch(grids_per_package: int) -> dict[str, torch.Tensor]:
    torch.manual_seed(1)
    return {"events": torch.randn(1, 2, grids_per_package, 5, 16, 16), "image": torch.rand(1, 2, 1, 16, 16),
            "prev_image": torch.rand(1, 1, 16, 16)}


def test_ei_starts_from_the_frame_before_the_sample():
    torch.manual_seed(0)
    model, batch = ramnet.build_model("ei", base_channels=4).eval(), _batch(5)
    with torch.no_grad():
        expected, _ = model(batch["events"], batch["image"], RecurrentUNetState(None, batch["prev_image"]))
        from_zeros, _ = model(batch["events"], batch["image"], None)
        got = run_model(model, batch)
    assert torch.equal(got, expected) and not torch.equal(got, from_zeros)


@pytest.mark.parametrize("name, grids", [("ramnet", 5), ("e", 5), ("i", 5), ("ei-ff", 1)])
def test_the_other_models_start_from_zeros(name, grids):
    torch.manual_seed(0)
    model, batch = ramnet.build_model(name, base_channels=4).eval(), _batch(grids)
    with torch.no_grad():
        expected, _ = model(batch["events"], batch["image"], None)
        assert torch.equal(run_model(model, batch), expected)


def test_resume_cuts_the_history_back_to_the_checkpoint(tmp_path):
    from benchmark.train import _trim_history

    path = tmp_path / "history.jsonl"
    lines = [json.dumps({"iteration": i, "loss": 1.0 / i}) + "\n" for i in range(1, 5)]
    path.write_text("".join(lines) + '{"iteration": 5, "lo')  # killed while writing iteration 5
    _trim_history(path, 2)
    assert path.read_text() == "".join(lines[:2])
    _trim_history(path, 0)
    assert path.read_text() == "" and not list(tmp_path.glob(".*"))
