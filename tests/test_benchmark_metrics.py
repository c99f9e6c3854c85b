"""benchmark.metrics against hand-computed values, incl. the sky mask and the empty-cutoff case."""

import math

import numpy as np
import pytest

from benchmark.metrics import MetricAccumulator, cutoff_mae, depth_metrics, frame_metrics, valid_mask

MAX = 1000.0
LN2 = math.log(2.0)


def _frame():
    # two labelled pixels (gt 1 m and 4 m; predictions 2 m and 4 m) and one sky pixel (gt = max depth)
    gt = np.array([[1.0, 4.0, MAX]])
    pred = np.array([[2.0, 4.0, 3.0]])
    return pred, gt


def test_valid_mask_excludes_sky_nan_and_zero():
    gt = np.array([1.0, MAX, np.nan, 0.0, 999.0, np.inf])
    assert valid_mask(gt, MAX).tolist() == [True, False, False, False, True, False]


def test_standard_set_hand_computed():
    pred, gt = _frame()
    m = depth_metrics(pred, gt, valid_mask(gt, MAX))
    # per pixel: |d| = 1, 0; d^2/t = 1, 0; g = ln 2, 0; max ratio = 2, 1
    assert m["abs_rel"] == pytest.approx(0.5)
    assert m["sq_rel"] == pytest.approx(0.5)
    assert m["rmse"] == pytest.approx(math.sqrt(0.5))
    assert m["rmse_log"] == pytest.approx(LN2 / math.sqrt(2))
    assert m["si_log"] == pytest.approx(100 * math.sqrt(LN2**2 / 2 - (LN2 / 2) ** 2))
    assert m["delta1"] == pytest.approx(0.5)  # 2 > 1.25
    assert m["delta2"] == pytest.approx(0.5)  # 2 > 1.5625
    assert m["delta3"] == pytest.approx(0.5)  # 2 > 1.953125
    assert m["mae"] == pytest.approx(0.5)
    # median scaling: median gt 2.5, median pred 3 -> pred x 5/6 = 5/3, 10/3 -> |.| / t = 2/3, 1/6
    assert m["abs_rel_med"] == pytest.approx((2 / 3 + 1 / 6) / 2)
    assert m["scale"] == pytest.approx(3.0 / 2.5)  # the factor the median scaling divides out


def test_median_scaled_abs_rel_is_blind_to_scale_alone():
    gt = np.array([[2.0, 5.0, 11.0, MAX]])
    layout = np.array([[2.5, 4.0, 12.0, 1.0]])
    mask = valid_mask(gt, MAX)
    base = depth_metrics(layout, gt, mask)
    scaled = depth_metrics(7.0 * layout, gt, mask)
    assert scaled["abs_rel_med"] == pytest.approx(base["abs_rel_med"]) and scaled["si_log"] == pytest.approx(base["si_log"])
    assert scaled["abs_rel"] > 5 * base["abs_rel"]
    assert depth_metrics(3.0 * gt, gt, mask)["abs_rel_med"] == pytest.approx(0.0, abs=1e-12)


def test_sq_rel_is_standard_not_released():
    gt, pred = np.array([2.0]), np.array([4.0])
    m = depth_metrics(pred, gt, np.array([True]))
    assert m["sq_rel"] == pytest.approx(4.0 / 2.0)  # (p - t)^2 / t, the released code would give 1.0


def test_cutoffs_and_empty_cutoff():
    pred, gt = _frame()
    mask = valid_mask(gt, MAX)
    assert cutoff_mae(pred, gt, mask, 10.0) == pytest.approx(0.5)
    assert cutoff_mae(pred, gt, mask, 3.0) == pytest.approx(1.0)  # only the 1 m pixel
    assert cutoff_mae(pred, gt, mask, 0.5) is None  # no pixel under the cutoff: left out, not NaN
    m = frame_metrics(pred, gt, MAX, (0.5, 3.0))
    assert "mae_0.5m" not in m and m["mae_3m"] == pytest.approx(1.0)


def test_depth_bands_hand_computed():
    # true depths 1, 4 (band 0-5), 7 (5-10), 30 (20-40), 200 (80-max), sky; predictions off by known factors
    gt = np.array([[1.0, 4.0, 7.0, 30.0, 200.0, MAX]])
    pred = np.array([[2.0, 3.0, 7.0, 45.0, 100.0, 5.0]])
    m = frame_metrics(pred, gt, MAX)
    assert m["abs_rel_0-5m"] == pytest.approx((1.0 + 0.25) / 2)
    assert m["abs_rel_5-10m"] == pytest.approx(0.0)
    assert m["abs_rel_20-40m"] == pytest.approx(0.5)
    assert m["abs_rel_80m-max"] == pytest.approx(0.5)
    assert "abs_rel_10-20m" not in m and "abs_rel_40-80m" not in m  # no pixel there: left out, as a cutoff
    acc = MetricAccumulator()
    acc.add(("x",), m)
    acc.add(("x",), frame_metrics(np.array([[15.0]]), np.array([[10.0]]), MAX))
    mean = acc.mean(("x",))
    assert mean["abs_rel_10-20m"] == pytest.approx(0.5) and mean["frames_abs_rel_10-20m"] == 1
    assert mean["abs_rel_0-5m"] == pytest.approx(0.625) and mean["frames"] == 2


def test_all_sky_frame_gives_no_metric():
    gt = np.full((2, 2), MAX)
    assert depth_metrics(np.ones_like(gt), gt, valid_mask(gt, MAX)) is None
    assert frame_metrics(np.ones_like(gt), gt, MAX) == {}


def test_accumulator_leaves_empty_cutoff_frames_out():
    acc = MetricAccumulator()
    pred, gt = _frame()
    acc.add(("k",), frame_metrics(pred, gt, MAX))  # mae 0.5, mae_10m 0.5
    acc.add(("k",), frame_metrics(np.array([[40.0]]), np.array([[50.0]]), MAX))  # mae 10, no pixel < 10 m
    mean = acc.mean(("k",))
    assert mean["mae"] == pytest.approx((0.5 + 10.0) / 2)
    assert mean["mae_10m"] == pytest.approx(0.5) and mean["frames_mae_10m"] == 1
    assert mean["mae_20m"] == pytest.approx(0.5)  # 50 m is above 20 m too
    assert mean["frames"] == 2
    assert not any(isinstance(v, float) and math.isnan(v) for v in mean.values())


def test_nonpositive_prediction_is_an_error():
    with pytest.raises(ValueError, match="> 0"):
        depth_metrics(np.array([0.0]), np.array([1.0]), np.array([True]))
