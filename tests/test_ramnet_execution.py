"""Device, precision and memory format: bf16 autocast and channels-last compute the same predictions,
losses and metrics as float32 NCHW, to the stated tolerances, for every model (on the CPU)."""

import numpy as np
import pytest
import torch

import ramnet
from benchmark.metrics import depth_metrics, valid_mask
from benchmark.train import _loss
from ramnet import DepthEncoding
from ramnet.execution import autocast, place_model, resolve_device

CPU = torch.device("cpu")
#: bf16 keeps 8 bits of mantissa (relative rounding 2^-9 = 0.2%); through 15 recurrent steps of a tiny
#: net the normalised log depth (in (0, 1)) moves by at most 0.003 here, so: 0.01 on predictions
#: (0.057 in log depth at alpha 5.7, 6% in depth at worst); 1% on losses and on the frame's metrics
BF16_PREDICTION_ATOL, BF16_RELATIVE = 1e-2, 1e-2
#: channels-last reorders the same sums: float32 rounding
CHANNELS_LAST_ATOL = 1e-5


def _model_and_batch(name: str) -> tuple[torch.nn.Module, dict[str, torch.Tensor]]:
    torch.manual_seed(0)
    model = ramnet.build_model(name, base_channels=4)
    g = torch.Generator().manual_seed(1)
    grids = 1 if model.event_input == "window" else 5
    batch = {"events": torch.randn(2, 3, grids, 5, 32, 48, generator=g), "image": torch.rand(2, 3, 1, 32, 48, generator=g),
             "prev_image": torch.rand(2, 1, 32, 48, generator=g), "depth": 0.3 + 0.5 * torch.rand(2, 3, 1, 32, 48, generator=g),
             "valid": torch.ones(2, 3, 1, 32, 48, dtype=torch.bool)}
    return model, batch


def _predict(model: torch.nn.Module, batch: dict[str, torch.Tensor], precision: str) -> torch.Tensor:
    from benchmark.train import run_model

    with torch.no_grad(), autocast(CPU, precision):
        return run_model(model, batch).float()


def _metrics(prediction: torch.Tensor, target: torch.Tensor) -> dict[str, float]:
    """abs rel, SI log, delta < 1.25 of every frame together, in metres."""
    encoding = DepthEncoding()
    pred_m, gt_m = encoding.decode(prediction.numpy()), encoding.decode(target.numpy())
    found = depth_metrics(pred_m, gt_m, valid_mask(gt_m, encoding.max_depth_m))
    return {k: found[k] for k in ("abs_rel", "si_log", "delta1")}


@pytest.mark.parametrize("name", ramnet.list_models())
def test_bf16_autocast_gives_the_fp32_predictions_loss_and_metrics(name):
    model, batch = _model_and_batch(name)
    model.eval()
    fp32, bf16 = _predict(model, batch, "fp32"), _predict(model, batch, "bf16")
    assert (fp32 - bf16).abs().max() <= BF16_PREDICTION_ATOL and not torch.equal(fp32, bf16)  # bf16 did compute
    with torch.no_grad():
        losses = [float(_loss(model, batch, 1.0, 2.0, precision)) for precision in ("fp32", "bf16")]
    assert losses[1] == pytest.approx(losses[0], rel=BF16_RELATIVE)
    target = batch["depth"][:, :, None].expand_as(fp32)
    got, want = _metrics(bf16, target), _metrics(fp32, target)
    assert got == pytest.approx(want, rel=BF16_RELATIVE)


@pytest.mark.parametrize("name", ramnet.list_models())
def test_channels_last_gives_the_same_predictions_and_gradients(name):
    model, batch = _model_and_batch(name)
    reference = _predict(model.eval(), batch, "fp32")
    model.train()
    _loss(model, batch, 1.0, 2.0).backward()
    grads = {n: p.grad.clone() for n, p in model.named_parameters()}
    model.zero_grad()
    place_model(model, CPU, channels_last=True)
    assert all(p.is_contiguous(memory_format=torch.channels_last) for p in model.parameters() if p.ndim == 4)
    got = _predict(model.eval(), batch, "fp32")
    torch.testing.assert_close(got, reference, atol=CHANNELS_LAST_ATOL, rtol=0)
    model.train()
    _loss(model, batch, 1.0, 2.0).backward()
    for n, p in model.named_parameters():
        torch.testing.assert_close(p.grad, grads[n], atol=CHANNELS_LAST_ATOL, rtol=1e-4, msg=n)


def test_channels_last_states_stay_channels_last():
    model = place_model(ramnet.build_model("ramnet", base_channels=4), CPU, channels_last=True)
    state = model.update_events(torch.randn(1, 5, 32, 48), model.update_image(torch.rand(1, 1, 32, 48), None))
    assert all(s.is_contiguous(memory_format=torch.channels_last) for s in state)  # no layout change per step


def test_device_auto_and_a_missing_gpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == CPU and resolve_device("cpu") == CPU
    with pytest.raises(ValueError, match="device cuda: torch sees no CUDA GPU"):
        resolve_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == torch.device("cuda")


def test_unknown_precision_is_refused():
    with pytest.raises(ValueError, match="precision must be one of"):
        autocast(CPU, "fp16")
