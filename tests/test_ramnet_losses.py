"""Scale-invariant and multi-scale gradient losses."""

import pytest
import torch

from ramnet.losses import multi_scale_gradient_loss, scale_invariant_loss, sequence_loss


def _maps(seed=0, n=2, h=32, w=40):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, 1, h, w, generator=g), torch.rand(n, 1, h, w, generator=g)


def test_si_loss_zero_for_perfect_prediction_and_shift_invariant():
    pred, target = _maps()
    assert scale_invariant_loss(target, target).item() == pytest.approx(0.0, abs=1e-7)
    base = scale_invariant_loss(pred, target)
    assert base.item() > 0
    shifted = scale_invariant_loss(pred + 0.3, target)  # a constant in log depth = a global scale
    torch.testing.assert_close(shifted, base, atol=1e-6, rtol=1e-5)
    # per image: different constants per image change nothing either
    per_image = scale_invariant_loss(pred + torch.tensor([0.1, -0.2]).view(2, 1, 1, 1), target)
    torch.testing.assert_close(per_image, base, atol=1e-6, rtol=1e-5)


def test_si_loss_formula_and_valid_pixels_only():
    pred, target = _maps(1, n=1)
    valid = torch.zeros_like(target, dtype=torch.bool)
    valid[..., :10, :] = True
    target_nan = target.clone()
    target_nan[..., 20:, :] = float("nan")
    r = (pred - target)[valid]
    expected = (r**2).mean() - r.mean() ** 2
    torch.testing.assert_close(scale_invariant_loss(pred, target, valid), expected)
    garbage = pred.clone()
    garbage[~valid] = 1e6
    torch.testing.assert_close(scale_invariant_loss(garbage, target, valid), expected)
    r2 = (pred - target)[..., :20, :]
    torch.testing.assert_close(scale_invariant_loss(pred, target_nan), (r2**2).mean() - r2.mean() ** 2)
    assert scale_invariant_loss(pred, target, torch.zeros_like(valid)).item() == 0.0


def test_gradient_loss_zero_for_perfect_or_shifted_prediction():
    pred, target = _maps(2)
    assert multi_scale_gradient_loss(target, target).item() == pytest.approx(0.0, abs=1e-7)
    assert multi_scale_gradient_loss(target + 0.5, target).item() == pytest.approx(0.0, abs=1e-6)
    assert multi_scale_gradient_loss(pred, target).item() > 0


def test_gradient_loss_single_scale_matches_sobel():
    pred, target = _maps(3, n=1, h=16, w=16)
    r = pred - target
    kx = torch.tensor([[-1.0, 0, 1], [-2, 0, 2], [-1, 0, 1]]) / 8
    padded = torch.nn.functional.pad(r, (1, 1, 1, 1), mode="replicate")
    gx = torch.nn.functional.conv2d(padded, kx.view(1, 1, 3, 3))
    gy = torch.nn.functional.conv2d(padded, kx.t().reshape(1, 1, 3, 3))
    expected = gx.abs().mean() + gy.abs().mean()
    torch.testing.assert_close(multi_scale_gradient_loss(pred, target, num_scales=1), expected)


def test_gradient_loss_ignores_invalid_pixels():
    pred, target = _maps(4, n=1)
    valid = torch.ones_like(target, dtype=torch.bool)
    valid[..., 8:16, 8:16] = False
    base = multi_scale_gradient_loss(pred, target, valid)
    garbage = pred.clone()
    garbage[~valid] = 100.0
    torch.testing.assert_close(multi_scale_gradient_loss(garbage, target, valid), base)
    assert torch.isfinite(multi_scale_gradient_loss(pred, target, torch.zeros_like(valid)))


def test_sequence_loss_sums_supervised_steps_over_packages():
    g = torch.Generator().manual_seed(5)
    preds = torch.rand(2, 3, 6, 1, 16, 16, generator=g)
    targets = torch.rand(2, 3, 1, 16, 16, generator=g)
    got = sequence_loss(preds, targets, num_supervised_steps=2)
    expected = sum(
        scale_invariant_loss(preds[:, l, k], targets[:, l]) + 0.25 * multi_scale_gradient_loss(preds[:, l, k], targets[:, l])
        for l in range(3)
        for k in (4, 5)
    ) / 3
    torch.testing.assert_close(got, expected)
    with pytest.raises(ValueError, match="num_supervised_steps"):
        sequence_loss(preds, targets, num_supervised_steps=7)
