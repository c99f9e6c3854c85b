"""Training losses on normalised log depth (paper Sec. III-F, released ``model/loss.py``).

* :func:`scale_invariant_loss` (Eigen et al.): ``mean(R^2) - lambda mean(R)^2`` with ``R = pred - target``
  over the valid pixels, lambda = 1.
* :func:`multi_scale_gradient_loss` (Li & Snavely): at 4 scales (average pooling by 1, 2, 4, 8) the
  Sobel gradients of R (kornia ``spatial_gradient``, normalised kernel = Sobel / 8, replicate
  padding); ``mean|dR/dx| + mean|dR/dy|`` over the pixels whose whole 3x3 neighbourhood (of valid
  pooled cells) is valid, averaged over the scales.
* :func:`sequence_loss`: ``sum over packages and supervised steps of (SI + 0.25 grad) / L``
  (released ``calculate_total_batch_loss``).

Valid pixels: finite targets (NaN and inf are invalid) and, if given, ``valid`` True. A pooled cell is
valid only if all its pixels are, as NaN propagation makes it in the released code.

Both losses follow the paper's per-label formulas (Eq. 7-8) and are averaged over the batch. The
released code differs twice: its SI loss is one pool over the whole batch (its ``mean(R)^2`` term
mixes images), and it *sums* the gradient loss over the batch (``* target.shape[0]``), which weighs
it ``0.25 x B`` beside the SI term: ``sequence_loss(..., grad_weight=0.25 * B)`` is that weighting
(the benchmark's default, ``benchmark.profiles.Profile.grad_batch``). An image with no valid pixel
contributes 0, not NaN. The released trainer also *logs* RAM Net's loss twice (its two
keys share one dict); :func:`sequence_loss` returns the value that is differentiated, once.
"""

from typing import Optional

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["scale_invariant_loss", "multi_scale_gradient_loss", "sequence_loss"]

_SOBEL_X = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]]) / 8.0


def _residual(pred: Tensor, target: Tensor, valid: Optional[Tensor]) -> tuple[Tensor, Tensor]:
    if pred.shape != target.shape or pred.ndim != 4 or pred.shape[1] != 1:
        raise ValueError(f"pred and target must both be (N, 1, H, W), got {tuple(pred.shape)} and {tuple(target.shape)}")
    mask = torch.isfinite(target)
    if valid is not None:
        mask = mask & valid.to(torch.bool)
    residual = torch.where(mask, pred - torch.where(mask, target, torch.zeros_like(target)), torch.zeros_like(pred))
    return residual, mask


def scale_invariant_loss(pred: Tensor, target: Tensor, valid: Optional[Tensor] = None, *, n_lambda: float = 1.0) -> Tensor:
    """Mean over the batch of ``mean(R^2) - n_lambda mean(R)^2`` per image; pred, target (N, 1, H, W)."""
    residual, mask = _residual(pred, target, valid)
    n = mask.flatten(1).sum(1).to(pred.dtype)
    safe_n = n.clamp(min=1)
    s1 = residual.flatten(1).sum(1) / safe_n
    s2 = residual.pow(2).flatten(1).sum(1) / safe_n
    loss = torch.where(n > 0, s2 - n_lambda * s1.pow(2), torch.zeros_like(s1))
    return loss.mean()


def _gradient_terms(residual: Tensor, mask: Tensor) -> Tensor:
    """Per image ``(sum|gx| + sum|gy|) / n`` over the n pixels with a fully valid 3x3 neighbourhood; (N,)."""
    kx = _SOBEL_X.to(residual)
    kernel = torch.stack([kx, kx.t()]).unsqueeze(1)  # (2, 1, 3, 3): d/dx, d/dy
    grads = F.conv2d(F.pad(residual, (1, 1, 1, 1), mode="replicate"), kernel).abs()  # (N, 2, H, W)
    m = F.pad(mask.to(residual.dtype), (1, 1, 1, 1), mode="replicate")
    ok = (-F.max_pool2d(-m, 3, stride=1)) > 0.5  # all 9 neighbours valid (NaN propagation in the released code)
    count = ok.flatten(1).sum(1).to(residual.dtype)
    total = (grads * ok).flatten(1).sum(1)
    return torch.where(count > 0, total / count.clamp(min=1), torch.zeros_like(total))


def multi_scale_gradient_loss(pred: Tensor, target: Tensor, valid: Optional[Tensor] = None, *, num_scales: int = 4) -> Tensor:
    """Multi-scale Sobel gradient-matching loss, averaged over the scales and the batch."""
    residual, mask = _residual(pred, target, valid)
    mask_f = mask.to(pred.dtype)
    total = residual.new_zeros(residual.shape[0])
    for i in range(num_scales):
        s = 2**i
        if s == 1:
            r, m = residual, mask
        else:
            if residual.shape[-1] < s or residual.shape[-2] < s:
                raise ValueError(f"image {tuple(residual.shape[-2:])} too small for {num_scales} scales")
            # sum of valid residuals / s^2 equals the average pool where every pixel is valid
            r = F.avg_pool2d(residual, s, s)
            m = F.avg_pool2d(mask_f, s, s) > 1.0 - 1e-6
            r = torch.where(m, r, torch.zeros_like(r))
        total = total + _gradient_terms(r, m)
    return (total / num_scales).mean()


def sequence_loss(
    predictions: Tensor,
    targets: Tensor,
    valid: Optional[Tensor] = None,
    *,
    num_supervised_steps: int = 1,
    grad_weight: float = 0.25,
    n_lambda: float = 1.0,
) -> Tensor:
    """Loss of a package sequence: ``sum_l sum_steps (SI + grad_weight * grad) / L``.

    Args:
        predictions: (N, L, S, 1, H, W) from a model's ``forward``.
        targets: (N, L, 1, H, W) normalised log depth at each package's frame time.
        valid: optional (N, L, 1, H, W) bool.
        num_supervised_steps: how many of the last steps of each package sit at the frame time
            (``model.num_supervised_steps``: 2 for RAM Net, "events4" and "image"; 1 otherwise).
    """
    if predictions.ndim != 6 or targets.ndim != 5 or predictions.shape[:2] != targets.shape[:2]:
        raise ValueError(f"predictions (N, L, S, 1, H, W) and targets (N, L, 1, H, W) expected, got {tuple(predictions.shape)} and {tuple(targets.shape)}")
    num_packages, num_steps = predictions.shape[1], predictions.shape[2]
    if not 1 <= num_supervised_steps <= num_steps:
        raise ValueError(f"num_supervised_steps must be in [1, {num_steps}], got {num_supervised_steps}")
    total = predictions.new_zeros(())
    for l in range(num_packages):
        target = targets[:, l]
        mask = None if valid is None else valid[:, l]
        for k in range(num_steps - num_supervised_steps, num_steps):
            pred = predictions[:, l, k]
            total = total + scale_invariant_loss(pred, target, mask, n_lambda=n_lambda)
            total = total + grad_weight * multi_scale_gradient_loss(pred, target, mask)
    return total / num_packages
