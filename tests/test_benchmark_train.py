"""How a training batch is fed to each model (the state a sample starts from), and the history a resume leaves."""

import json

import numpy as np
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


# --- the loss weighting, the learning-rate schedule, the batch loader, the paper profile at tiny size

class _Fixed(torch.nn.Module):
    """A "model" that predicts given maps: the loss of known residuals, through the training loss."""

    num_supervised_steps = 1
    build_options = {"name": "i"}

    def __init__(self, predictions: torch.Tensor) -> None:
        super().__init__()
        self.predictions = predictions

    def forward(self, events, images, state):
        return self.predictions, None


def _ramp_batch(slopes: list[float]) -> tuple[_Fixed, dict[str, torch.Tensor]]:
    """One package of 8x8 frames per image whose residual is ``slope * column`` (0 ... 7): per image
    SI (lambda 1) = slope^2 var(0..7) = 5.25 slope^2; per scale s (1, 2, 4, 8) the normalised Sobel
    d/dx of the pooled ramp is s * slope inside and half that in the two replicate-padded border
    columns of the 8 / s wide map: mean |d/dx| = slope * (7/8, 2 * 3/4, 4 * 1/2, 0), d/dy = 0, so the
    multi-scale term (mean over scales) = slope * 4.375 / 4 = 1.09375 slope."""
    b = len(slopes)
    target = torch.full((b, 1, 1, 8, 8), 0.5)
    ramp = torch.arange(8.0).expand(8, 8)
    predictions = (target + torch.stack([s * ramp for s in slopes]).view(b, 1, 1, 8, 8)).unsqueeze(2)  # (N, L, S, 1, H, W)
    batch = {"events": torch.zeros(b, 1, 5, 5, 8, 8), "image": torch.zeros(b, 1, 1, 8, 8), "prev_image": torch.zeros(b, 1, 8, 8),
             "depth": target, "valid": torch.ones(b, 1, 1, 8, 8, dtype=torch.bool)}
    return _Fixed(predictions), batch


@pytest.mark.parametrize("grad_batch, expected", [
    # mean_b SI_b = 5.25 (0.01 + 0.04 + 0.16) / 3 = 0.3675; gradient terms 1.09375 x (0.1, 0.2, 0.4)
    ("sum", 0.3675 + 0.25 * 1.09375 * (0.1 + 0.2 + 0.4)),  # released: 0.25 x the sum over the batch = 0.55890625
    ("mean", 0.3675 + 0.25 * 1.09375 * (0.1 + 0.2 + 0.4) / 3),  # the paper's per-label mean = 0.43130208
])
def test_gradient_term_weighted_over_the_batch_as_chosen(grad_batch, expected):
    from benchmark.profiles import get_profile
    from benchmark.train import _profile_loss

    profile = get_profile("smoke").with_overrides(batch_size=3, si_lambda=1.0, grad_batch=grad_batch)
    model, batch = _ramp_batch([0.1, 0.2, 0.4])
    assert float(_profile_loss(model, batch, profile)) == pytest.approx(expected, rel=1e-6)


def test_released_weighting_is_every_profiles_default():
    from benchmark.profiles import PROFILES

    assert {p.grad_batch for p in PROFILES.values()} == {"sum"}
    assert PROFILES["paper"].grad_weight_per_image == 0.25 * 8  # the released code at batch 8


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    """32x16 synthetic recordings of 2.2 s (10 packages: one paper-length sample): town 1 sequences 0-1
    (train), town 5 sequences 0 and 2 (val) and 1 (test)."""
    from test_tools_common import write_sequence

    root = tmp_path_factory.mktemp("tiny") / "DATA"
    for town, index in ((1, 0), (1, 1), (5, 0), (5, 1), (5, 2)):
        write_sequence(root, town, index, seconds=2.2)
    return root


def _small(**changes):
    """The smoke profile on :func:`tiny_data`'s 32x16 frames."""
    from benchmark.profiles import get_profile

    return get_profile("smoke").with_overrides(crop=(16, 16), **changes)


def test_batch_of_an_iteration_is_the_same_whatever_the_worker_count(tiny_data):
    from benchmark.train import training_batch, training_loader, training_samples

    ds = training_samples(_small(), tiny_data, "packages", seed=4)
    iterations = range(len(ds) - 3, len(ds) + 3)  # across the end of the first epoch
    loaded = {w: list(training_loader(ds, iterations, 2, 4, w, torch.device("cpu"))) for w in (0, 2)}
    for i, it in enumerate(iterations):
        alone = training_batch(ds, it, 2, 4, torch.device("cpu"))
        for w in (0, 2):
            assert all(torch.equal(loaded[w][i][k], alone[k]) for k in alone), (it, w)
    assert not torch.equal(loaded[0][0]["events"], loaded[0][1]["events"])  # batches do differ


def test_learning_rate_halves_and_a_resume_with_workers_gives_the_same_checkpoint(tiny_data, tmp_path):
    from benchmark.train import model_dir, train_model

    profile = _small(iterations=5, lr_halve_every=2, checkpoint_every=2, val_every=2)
    train_model("e", profile, tiny_data, tmp_path / "a", seed=3, progress=False)
    assert train_model("e", profile, tiny_data, tmp_path / "b", seed=3, progress=False, stop_after=3)["interrupted"]
    train_model("e", profile.with_overrides(loader_workers=2), tiny_data, tmp_path / "b", seed=3, progress=False)
    a, b = (model_dir(tmp_path / run, "e", 3) for run in ("a", "b"))
    history = [[json.loads(line) for line in (d / "history.jsonl").read_text().splitlines()] for d in (a, b)]
    assert history[0] == history[1]
    assert [r["lr"] for r in history[0]] == [1e-3, 1e-3, 5e-4, 5e-4, 2.5e-4]
    last = [torch.load(d / "last.pt", weights_only=True) for d in (a, b)]
    assert last[0]["schedule"] == last[1]["schedule"] and last[0]["schedule"]["_last_lr"] == [2.5e-4]  # iteration 6's
    for key in last[0]["model"]:
        assert torch.equal(last[0]["model"][key], last[1]["model"][key]), key
    for sa, sb in zip(last[0]["optimizer"]["state"].values(), last[1]["optimizer"]["state"].values()):
        assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_without_halving_the_rate_stays(tiny_data, tmp_path):
    from benchmark.train import model_dir, train_model

    train_model("ei-ff", _small(iterations=3, lr_halve_every=None), tiny_data, tmp_path, seed=0, progress=False)
    history = (model_dir(tmp_path, "ei-ff", 0) / "history.jsonl").read_text().splitlines()
    assert [json.loads(line)["lr"] for line in history] == [1e-3] * 3


@pytest.mark.filterwarnings("ignore:This DataLoader will create 4 worker processes")  # more than this machine's 2 cores
def test_paper_profile_trains_end_to_end_at_tiny_size(tiny_data, tmp_path):
    """The paper's settings (base 32, batch 8, samples of 10 packages, its loss weighting, 4 loader
    workers) for one iteration on 16x16 crops: a dry run of ``--iterations``, 10-20 s on this CPU."""
    from benchmark.profiles import get_profile
    from benchmark.train import model_dir, train_model
    from ramnet.checkpoint import load_checkpoint

    paper = get_profile("paper")
    done = train_model("ramnet", paper.with_overrides(iterations=1, crop=(16, 16)), tiny_data, tmp_path, seed=0, device="auto",
                       progress=False)
    assert (done["iterations"], done["device"], done["loader_workers"], done["parameters"]) == (1, "cpu", 4, 14_884_353)
    assert done["train_samples"] == 2 and done["val_samples"] == 2  # one 10-package sample per recording
    model, _, extra = load_checkpoint(model_dir(tmp_path, "ramnet", 0) / "best.pt")
    assert extra["iteration"] == 1 and model.build_options["base_channels"] == 32
    history = [json.loads(line) for line in (model_dir(tmp_path, "ramnet", 0) / "history.jsonl").read_text().splitlines()]
    assert len(history) == 1 and history[0]["lr"] == paper.lr and history[0]["val_loss"] == done["best_val"] and done["select_on"] == "loss"


# --- where an untrained net's predictions start (Profile.start_at_mean_depth)

def test_mean_target_is_the_labels_mean_normalised_log_depth(tmp_path):
    from test_ramnet_datasets import H, LABEL_HZ, SECONDS, W, _depth_of_label, _write_sequence

    from benchmark.train import mean_target
    from eventsim.formats.manifest import MANIFEST_FORMAT, save_manifest
    from ramnet.datasets import SequenceDataset

    keys = ["town01/seq_0000", "town02/seq_0000"]
    for i, key in enumerate(keys):
        _write_sequence(tmp_path, key, i)
    save_manifest(tmp_path, {"format": MANIFEST_FORMAT, "configs": {}, "sequences": {k: {"split": "train", "files": {}} for k in keys}})
    ds = SequenceDataset(tmp_path, "train", crop_size=None, sequence_length=1)
    enc = ramnet.DepthEncoding()
    labels = range(0, int(SECONDS * LABEL_HZ) + 1, 5)
    # every label: one sky pixel at Dmax (encoded 1), the rest at the label's depth
    want = sum((H * W - 1) * float(enc.encode(_depth_of_label(j))) + 1.0 for j in labels) / (len(labels) * H * W)
    assert mean_target(ds) == pytest.approx(want, rel=1e-6)  # encode works in float32


@pytest.mark.parametrize("name", ["ramnet", "e", "i", "ei", "ei-ff"])
def test_start_at_sets_every_models_untrained_prediction(name):
    torch.manual_seed(0)
    model = ramnet.build_model(name, base_channels=4).eval()
    model.decoder.start_at(0.3)
    torch.nn.init.zeros_(model.decoder.pred.conv.weight)  # what the bias alone predicts
    grids = 1 if name == "ei-ff" else 5
    with torch.no_grad():
        predictions, _ = model(torch.randn(1, 2, grids, 5, 16, 16), torch.rand(1, 2, 1, 16, 16), None)
    assert torch.allclose(predictions, torch.tensor(0.3), atol=1e-6)
    with pytest.raises(ValueError, match="in \\(0, 1\\)"):
        model.decoder.start_at(1.0)


# --- checkpoint selection on validation abs rel (Profile.select_on)

def test_frame_abs_rel_is_the_paper_metric_at_each_package_end():
    """Two packages of two steps; only each package's last step counts, in metres, sky left out."""
    from benchmark.train import _frame_abs_rel

    enc = ramnet.DepthEncoding()
    truth = torch.tensor([[10.0, 20.0], [40.0, 1000.0]])  # one sky pixel (Dmax)
    target = enc.encode(truth)
    wrong = enc.encode(truth * 3)  # at the first step of each package: ignored
    preds = torch.stack([torch.stack([wrong, enc.encode(truth * 1.5)]), torch.stack([wrong, enc.encode(truth * 0.5)])])
    batch = {"depth": torch.stack([target, target])[None, :, None]}  # (1, L, 1, H, W)
    got = _frame_abs_rel(preds[None, :, :, None], batch, enc)
    assert got == pytest.approx((0.5 + 0.5) / 2, rel=1e-5)  # |1.5 t - t| / t and |0.5 t - t| / t on the three ground pixels


def test_selection_on_abs_rel_picks_the_lowest_validation_abs_rel(tiny_data, tmp_path):
    from benchmark.train import model_dir, train_model
    from ramnet.checkpoint import load_checkpoint

    done = train_model("i", _small(iterations=6, val_every=1, checkpoint_every=3, select_on="abs_rel"), tiny_data, tmp_path, seed=1,
                       progress=False)
    history = [json.loads(line) for line in (model_dir(tmp_path, "i", 1) / "history.jsonl").read_text().splitlines()]
    best = min(history, key=lambda r: r["val_abs_rel"])
    assert done["select_on"] == "abs_rel" and done["best_iteration"] == best["iteration"] and done["best_val"] == best["val_abs_rel"]
    assert load_checkpoint(model_dir(tmp_path, "i", 1) / "best.pt")[2]["iteration"] == best["iteration"]
    assert len({r["val_abs_rel"] for r in history}) > 1  # the score moves, so the test can tell


# --- the prediction's overall offset fitted on training samples (Profile.offset_fit_samples)

def _offset_batch(noise: float) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Two samples of three packages, two supervised steps: logits = logit(target) + 0.37 (+ noise)."""
    torch.manual_seed(2)
    target = torch.rand(2, 3, 1, 12, 16) * 0.8 + 0.1
    valid = torch.rand(2, 3, 1, 12, 16) > 0.1
    logits = torch.logit(target).unsqueeze(2).expand(2, 3, 2, 1, 12, 16) + 0.37 + noise * torch.randn(2, 3, 2, 1, 12, 16)
    return logits, {"depth": target, "valid": valid}


def test_best_offset_undoes_a_known_offset():
    from benchmark.train import best_offset

    logits, batch = _offset_batch(noise=0.0)
    assert best_offset(logits, batch, si_lambda=0.5, grad_weight=2.0) == pytest.approx(-0.37, abs=1e-6)


def test_best_offset_is_the_minimum_of_the_loss_on_a_fine_grid():
    """Against a plain search: the training loss at 4,001 offsets, its lowest within one grid step."""
    from benchmark.train import best_offset

    logits, batch = _offset_batch(noise=0.6)
    got = best_offset(logits, batch, si_lambda=0.5, grad_weight=2.0)
    grid = torch.linspace(-2.0, 2.0, 4001)
    losses = [float(ramnet.sequence_loss(torch.sigmoid(logits + d), batch["depth"], batch["valid"], num_supervised_steps=2,
                                         grad_weight=2.0, n_lambda=0.5)) for d in grid]
    assert abs(got - float(grid[int(np.argmin(losses))])) <= 1e-3
    assert abs(got + 0.37) > 0.01  # the noise moves the optimum: the grid decides, not the known offset


def test_calibrated_copy_holds_the_training_samples_best_offset(tiny_data, tmp_path):
    """Training goes on from the uncalibrated weights (the copy is what validation scores and best.pt keeps);
    the last validation's shift is found again from last.pt, the copy calibrated again moves by nothing,
    and a copy pushed by 0.5 comes back by 0.5; the history and best.pt record the shifts."""
    from benchmark.train import _prepare, calibrated, model_dir, train_model
    from ramnet.checkpoint import load_checkpoint

    profile = _small(iterations=4, val_every=2, checkpoint_every=2, offset_fit_samples=2)
    train_model("i", profile, tiny_data, tmp_path, seed=0, progress=False)
    folder = model_dir(tmp_path, "i", 0)
    history = [json.loads(line) for line in (folder / "history.jsonl").read_text().splitlines()]
    shifts = {r["iteration"]: r["offset_shift"] for r in history if "offset_shift" in r}
    assert list(shifts) == [2, 4] and all(shifts.values())
    best = load_checkpoint(folder / "best.pt")[2]
    assert best["offset_shift"] == shifts[best["iteration"]]
    job = _prepare("i", profile, tiny_data, tmp_path / "again", 0, torch.device("cpu"))
    job.model.load_state_dict(torch.load(folder / "last.pt", weights_only=True)["model"])
    assert len(job.fit_indices) == 2
    bias = job.model.decoder.pred.conv.bias.clone()
    copy, shift = calibrated(job.model, job.fit_ds, job.fit_indices, profile, torch.device("cpu"))
    assert shift == pytest.approx(shifts[4], abs=1e-6) and torch.equal(job.model.decoder.pred.conv.bias, bias)
    assert torch.allclose(copy.decoder.pred.conv.bias, bias + shift)
    assert abs(calibrated(copy, job.fit_ds, job.fit_indices, profile, torch.device("cpu"))[1]) < 1e-3
    copy.decoder.shift(0.5)
    assert calibrated(copy, job.fit_ds, job.fit_indices, profile, torch.device("cpu"))[1] == pytest.approx(-0.5, abs=1e-3)
