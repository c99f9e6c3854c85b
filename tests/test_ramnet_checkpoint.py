"""Checkpoint files: written whole, and any unreadable or foreign file is one FormatError naming it."""

import pytest
import torch

import ramnet
from eventsim.errors import FormatError
from ramnet.checkpoint import load_checkpoint, load_state, save_state


def test_state_round_trip_leaves_no_temporary_file(tmp_path):
    save_state(tmp_path / "s.pt", {"w": torch.arange(3), "step": 7})
    state = load_state(tmp_path / "s.pt")
    assert torch.equal(state["w"], torch.arange(3)) and state["step"] == 7
    assert [p.name for p in tmp_path.iterdir()] == ["s.pt"]


@pytest.mark.parametrize("content, words", [
    (None, "missing"),
    (b"", "not a readable checkpoint (EOFError: truncated, damaged or not a torch file)"),
    (b"hello", "not a readable checkpoint ("),
    ("half", "not a readable checkpoint (PytorchStreamReader failed reading zip archive"),
])
def test_unreadable_file_is_a_format_error_with_the_callers_fix(tmp_path, content, words):
    path = tmp_path / "c.pt"
    if content == "half":
        save_state(path, {"w": torch.zeros(1000)})
        content = path.read_bytes()[:600]
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(FormatError, match=rf"^{path}: .*; train it again$") as info:
        load_state(path, fix="train it again")
    assert words in str(info.value)


def test_state_that_is_not_a_dict_or_not_a_model_is_refused(tmp_path):
    torch.save(torch.zeros(2), tmp_path / "t.pt")
    with pytest.raises(FormatError, match="holds a Tensor, not a checkpoint dict"):
        load_state(tmp_path / "t.pt")
    save_state(tmp_path / "s.pt", {"format": "something-else"})
    with pytest.raises(FormatError, match=r"s.pt: not a ramnet checkpoint \(expected format 'ramnet-checkpoint/1'\); write it again"):
        load_checkpoint(tmp_path / "s.pt")


def test_checkpoint_still_rebuilds_its_model(tmp_path):
    torch.manual_seed(0)
    model = ramnet.build_model("i", base_channels=4)
    ramnet.save_checkpoint(tmp_path / "m.pt", model, depth_encoding=ramnet.DepthEncoding(max_depth_m=80.0))
    loaded, encoding, _ = load_checkpoint(tmp_path / "m.pt")
    assert encoding.max_depth_m == 80.0
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), loaded.state_dict().values()))
