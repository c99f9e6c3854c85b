"""The event kernel against independent references: analytic cases and a plain per-pixel loop."""

import numpy as np
import pytest

from eventsim.convert import esim
from eventsim.convert.config import ConvertConfig
from eventsim.convert.noise import draw_thresholds
from eventsim.convert.sequence import simulate_frames
from eventsim.errors import FormatError
from eventsim.seeds import STAGE_CONVERT, sequence_seed

EPS = 1e-3


def L(g):
    return np.log(np.asarray(g, np.float64) / 255.0 + EPS)


def run(frames, t_us, c, refractory_us, c_neg=None, chunk=2):
    """The kernel with a fixed threshold (or per-pixel arrays), through the chunked path."""
    lut = esim.log_lut(EPS)
    cp = np.atleast_1d(np.asarray(c, np.float64))
    cn = cp if c_neg is None else np.atleast_1d(np.asarray(c_neg, np.float64))
    st = esim.new_state(frames[0], t_us[0], lut)
    parts = []
    for s in range(1, len(frames), chunk):
        ev = esim.simulate_chunk(st, frames[s : s + chunk], t_us[s : s + chunk], lut, cp, cn, refractory_us)
        parts.append({k: v.copy() for k, v in ev.items()})
    parts.append(esim.flush_carry(st))
    return {k: np.concatenate([p[k] for p in parts]) for k in "xytp"}


def plain_loop(frames, t_us, c_pos, c_neg, refractory_us):
    """ESIM's rule written as directly as possible: one pixel at a time, levels from integer counts."""
    n, h, w = frames.shape
    cp = np.broadcast_to(np.asarray(c_pos, np.float64).ravel(), (h * w,)) if np.size(c_pos) > 1 else np.full(h * w, float(np.ravel(c_pos)[0]))
    cn = np.broadcast_to(np.asarray(c_neg, np.float64).ravel(), (h * w,)) if np.size(c_neg) > 1 else np.full(h * w, float(np.ravel(c_neg)[0]))
    rows = []
    for y in range(h):
        for x in range(w):
            q = y * w + x
            lv = L(frames[:, y, x])
            base, a, b, last, order = lv[0], 0, 0, None, 0
            for k in range(n - 1):
                l0, l1 = lv[k], lv[k + 1]
                dt = int(t_us[k + 1] - t_us[k])
                while True:
                    if l1 > l0 and base + ((a + 1) * cp[q] - b * cn[q]) <= l1:
                        a += 1
                        level, pol = base + (a * cp[q] - b * cn[q]), 1
                        off = int((level - l0) * (dt / (l1 - l0)))
                    elif l1 < l0 and base + (a * cp[q] - (b + 1) * cn[q]) >= l1:
                        b += 1
                        level, pol = base + (a * cp[q] - b * cn[q]), 0
                        off = int((l0 - level) * (dt / (l0 - l1)))
                    else:
                        break
                    t = int(t_us[k]) + off
                    if last is None or t - last >= refractory_us:
                        last = t
                        rows.append((t, q, order, pol))
                        order += 1
    rows.sort()
    arr = np.array(rows, np.int64).reshape(-1, 4)
    return {"x": arr[:, 1] % w, "y": arr[:, 1] // w, "t": arr[:, 0], "p": arr[:, 3]}


def textured(rng, n, h, w):
    """Random smooth texture moving by a random sub-pixel shift per frame, plus flicker and ties."""
    base = rng.random((h + 8, w + 40))
    frames = []
    for k in range(n):
        s = int(k * 1.7) % 40
        img = 30 + 200 * base[:h, s : s + w] * (0.8 + 0.2 * np.sin(k / 3))
        frames.append(img)
    frames = np.round(np.array(frames)).astype(np.uint8)
    frames[n // 2] = frames[0]  # an exact return to the first frame: ties with every pixel's base
    return frames


def test_linear_ramp_gives_floor_dl_over_c_events_at_analytic_times():
    for g0, g1, c in [(20, 250, 0.2), (40, 200, 0.17), (250, 10, 0.23)]:
        frames = np.array([[[g0]], [[g1]]], np.uint8)
        ev = run(frames, np.array([5_000, 6_000]), c, 0)
        dl = abs(L(g1) - L(g0))
        n = int(np.floor(dl / c))
        assert len(ev["t"]) == n
        assert np.all(ev["p"] == (1 if g1 > g0 else 0))
        expected = 5_000 + np.arange(1, n + 1) * c / dl * 1000
        assert np.all(np.abs(ev["t"] - np.floor(expected)) <= 1)


def test_soft_bar_over_static_background_gives_as_many_on_as_off():
    w, h, core, ramp = 60, 4, 12, 8
    frames = []
    for k in range(w + core + 2 * ramp + 2):
        x = np.arange(w)
        d = np.abs(x - (k - core / 2 - ramp)) - core / 2  # distance outside the core
        dark = np.clip(1 - d / ramp, 0, 1)
        frames.append(np.broadcast_to(200 - 150 * dark, (h, w)))
    frames = np.round(np.array(frames)).astype(np.uint8)
    assert np.all(frames[-1] == frames[0]) and np.all(frames[0] == 200)
    ev = run(frames, np.arange(len(frames)) * 1000, 0.2, 100)
    on, off = int((ev["p"] == 1).sum()), int((ev["p"] == 0).sum())
    assert off >= 4 * w * h and on == off
    q = ev["y"].astype(int) * w + ev["x"]
    np.testing.assert_array_equal(np.bincount(q[ev["p"] == 1], minlength=w * h), np.bincount(q[ev["p"] == 0], minlength=w * h))


def test_slow_ramp_with_mismatch_fires_once_per_threshold():
    rng = np.random.default_rng(3)
    g = np.arange(20, 256)  # one gray level per frame: about 0.004 to 0.05 log units per frame
    frames = np.broadcast_to(g[:, None, None], (len(g), 8, 8)).astype(np.uint8).copy()
    c = np.maximum(0.01, 0.2 + rng.normal(0, 0.02, 64))
    ev = run(frames, np.arange(len(g)) * 2000, c, 100, chunk=5)
    counts = np.bincount(ev["y"].astype(int) * 8 + ev["x"], minlength=64)
    np.testing.assert_array_equal(counts, np.floor((L(255) - L(20)) / c).astype(int))


def _drop_and_advance(times, refractory):
    out, last = [], None
    for t in times:
        if last is None or t - last >= refractory:
            out.append(t)
            last = t
    return out


@pytest.mark.parametrize("first_interval", [True, False])
def test_step_inside_one_interval_follows_drop_and_advance(first_interval):
    c = (L(250) - L(20)) / 12.1
    frames = np.array([[[20]], [[250]]] if first_interval else [[[20]], [[20]], [[250]]], np.uint8)
    t = np.arange(len(frames)) * 1000
    ev = run(frames, t, c, 100)
    crossings = [int(np.floor(t[-2] + k / 12.1 * 1000)) for k in range(1, 13)]
    assert _drop_and_advance(crossings, 100) == ev["t"].tolist()
    assert len(ev["t"]) == 6
    ev0 = run(frames, t, c, 0)
    assert ev0["t"].tolist() == crossings


def test_no_refractory_sum_of_events_tracks_log_intensity():
    rng = np.random.default_rng(1)
    frames = textured(rng, 40, 6, 7)
    t = np.cumsum(rng.integers(300, 3000, len(frames)))
    c = 0.18
    ev = run(frames, t, c, 0)
    lv = L(frames).reshape(len(frames), -1)
    q = ev["y"].astype(int) * 7 + ev["x"]
    sign = np.where(ev["p"] == 1, 1.0, -1.0)
    for k in range(len(frames)):
        upto = ev["t"] <= t[k]
        total = np.bincount(q[upto], weights=sign[upto], minlength=42) * c
        assert np.all(np.abs(total - (lv[k] - lv[0])) <= c + 1e-9)


@pytest.mark.parametrize("refractory_us", [0, 100, 700])
def test_kernel_matches_plain_loop_event_for_event(refractory_us):
    rng = np.random.default_rng(refractory_us)
    frames = textured(rng, 30, 9, 11)
    t = np.cumsum(rng.integers(200, 2500, len(frames)))
    expected = plain_loop(frames, t, 0.16, 0.21, refractory_us)
    assert len(expected["t"]) > 500
    for chunk in (1, 3, 29):
        got = run(frames, t, 0.16, refractory_us, c_neg=0.21, chunk=chunk)
        for k in "xytp":
            np.testing.assert_array_equal(got[k].astype(np.int64), expected[k], err_msg=f"{k}, chunk {chunk}")


def test_kernel_matches_plain_loop_with_per_pixel_thresholds():
    rng = np.random.default_rng(9)
    frames = textured(rng, 20, 7, 8)
    t = np.arange(len(frames)) * 2000
    cp = np.maximum(0.01, 0.2 + rng.normal(0, 0.03, 56))
    cn = np.maximum(0.01, 0.2 + rng.normal(0, 0.03, 56))
    expected = plain_loop(frames, t, cp, cn, 100)
    got = run(frames, t, cp, 100, c_neg=cn)
    for k in "xytp":
        np.testing.assert_array_equal(got[k].astype(np.int64), expected[k])


def test_simulate_frames_matches_plain_loop_when_later_frames_are_denser():
    """The public API's arrays are sized from the first call's events: a sequence that starts
    quiet (one flickering pixel) and then moves must outgrow them and still return every event."""
    rng = np.random.default_rng(4)
    moving = textured(rng, 16, 30, 40)
    quiet = np.repeat(moving[:1], 6, axis=0)
    quiet[1::2, 3, 5] += 25
    frames = np.concatenate([quiet, moving])
    t = np.cumsum(rng.integers(300, 2500, len(frames)))
    expected = plain_loop(frames, t, 0.18, 0.18, 100)
    got = simulate_frames(frames, t, config=ConvertConfig(threshold_range=(0.18, 0.18), refractory_us=100), seed=0)
    assert len(expected["t"]) > 3 * 4096  # several times the room sized from the flicker's few events
    for k in "xytp":
        np.testing.assert_array_equal(got[k].astype(np.int64), expected[k])


def test_output_sorted_with_dtypes_and_deterministic_by_seed():
    rng = np.random.default_rng(5)
    frames = textured(rng, 25, 16, 20)
    t = np.arange(len(frames), dtype=np.int64) * 1000
    cfg = ConvertConfig()
    a = simulate_frames(frames, t, config=cfg, seed=11)
    b = simulate_frames(frames, t, config=cfg, seed=11)
    c = simulate_frames(frames, t, config=cfg, seed=12)
    assert a["x"].dtype == np.uint16 and a["y"].dtype == np.uint16 and a["t"].dtype == np.int64 and a["p"].dtype == np.uint8
    key = a["t"] * (16 * 20) + a["y"].astype(np.int64) * 20 + a["x"]
    assert np.all(np.diff(key) >= 0)  # by t, then pixel
    assert np.all((a["t"] >= t[0]) & (a["t"] <= t[-1]))
    for k in "xytp":
        np.testing.assert_array_equal(a[k], b[k])
    assert a["c_pos"] == b["c_pos"] != c["c_pos"]


def test_drawn_threshold_covers_the_range_uniformly():
    cfg = ConvertConfig()
    cs = np.sort([draw_thresholds(np.random.default_rng(sequence_seed(0, 1, i, stage=STAGE_CONVERT)), cfg)[0] for i in range(4000)])
    assert 0.15 <= cs[0] and cs[-1] <= 0.25
    ecdf_gap = np.max(np.abs(np.arange(1, cs.size + 1) / cs.size - (cs - 0.15) / 0.10))
    assert ecdf_gap < 1.63 / np.sqrt(cs.size)  # Kolmogorov-Smirnov at the 1 % level
    sep = draw_thresholds(np.random.default_rng(1), ConvertConfig(separate_polarities=True))
    assert sep[0] != sep[1]


def test_bad_frames_give_one_clear_message():
    t = np.arange(3) * 1000
    nan = np.zeros((3, 2, 2), np.float32)
    nan[1, 0, 0] = np.nan
    with pytest.raises(FormatError, match="frame 1 contains NaN"):
        esim.check_frames(nan, t, None, "x.zarr")
    with pytest.raises(FormatError, match="outside 0..255"):
        esim.check_frames(np.full((3, 2, 2), 300.0), t, None, "x.zarr")
    with pytest.raises(FormatError, match="not strictly increasing"):
        esim.check_frames(np.zeros((3, 2, 2), np.uint8), np.array([0, 5, 5]), None, "x.zarr")
    with pytest.raises(FormatError, match="not strictly increasing"):
        esim.check_frames(np.zeros((3, 2, 2), np.uint8), t, 0, "x.zarr")


def _srgb_decode(g):
    """IEC 61966-2-1's decoding of one 8-bit value, written out with math (the independent reference)."""
    import math

    v = g / 255
    return v / 12.92 if v <= 0.04045 else math.pow((v + 0.055) / 1.055, 2.4)


def test_linear_log_table_matches_a_per_value_computation():
    import math

    lin = esim.log_lut(EPS, "linear")
    np.testing.assert_allclose(lin, [math.log(_srgb_decode(g) + EPS) for g in range(256)], rtol=0, atol=1e-14)
    np.testing.assert_array_equal(esim.log_lut(EPS), esim.log_lut(EPS, "display"))
    np.testing.assert_array_equal(esim.log_lut(EPS), np.log(np.arange(256) / 255.0 + EPS))  # the default as before
    # published points of the sRGB curve: mid gray 128 -> 0.2159, 188 -> 0.5029; the two pieces meet at 0.04045
    assert esim.srgb_to_linear(np.array([128 / 255, 188 / 255, 1.0])) == pytest.approx([0.21586, 0.50289, 1.0], abs=1e-5)
    assert esim.srgb_to_linear(np.array(0.04045)) == pytest.approx(((0.04045 + 0.055) / 1.055) ** 2.4, rel=1e-6)
    assert np.all(np.diff(lin) > 0)
    with pytest.raises(ValueError, match="intensity_encoding"):
        esim.log_lut(EPS, "gamma")


def test_a_ramp_of_linear_light_fires_at_the_crossings_computed_by_hand():
    import math

    # linear light 0.1, 0.3, 0.5, 0.7, 0.9 every 2 ms, sRGB-encoded to 8 bits by the standard's formula
    light = [0.1 + 0.2 * k for k in range(5)]
    gray = [round(255 * (1.055 * v ** (1 / 2.4) - 0.055)) for v in light]
    assert gray == [89, 149, 188, 218, 243]
    frames = np.array(gray, np.uint8).reshape(-1, 1, 1)
    t = np.arange(5, dtype=np.int64) * 2000
    c = 0.2
    levels = [math.log(_srgb_decode(g) + EPS) for g in gray]
    expect = []
    for k in range(4):
        while (level := levels[0] + (len(expect) + 1) * c) <= levels[k + 1]:  # interval k's crossings (docs/FORMAT.md)
            expect.append(int(t[k]) + math.floor((level - levels[k]) * (2000 / (levels[k + 1] - levels[k]))))
    # log(0.9 / 0.1) = 2.197: ten thresholds of 0.2 (quantisation to 8 bits does not change the count)
    assert len(expect) == 10 == math.floor((math.log(0.9 + EPS) - math.log(0.1 + EPS)) / c)
    # by hand: L(89) = log(0.0999 + eps) = -2.2936, L(149) = log(0.3006 + eps) = -1.1988, 2 ms / 1.0948 per 0.2
    assert expect[:3] == [365, 730, 1096]
    cfg = ConvertConfig(threshold_range=(c, c), refractory_us=0, intensity_encoding="linear")
    ev = simulate_frames(frames, t, config=cfg, seed=0)
    assert ev["t"].tolist() == expect and ev["p"].tolist() == [1] * 10
    display = simulate_frames(frames, t, config=ConvertConfig(threshold_range=(c, c), refractory_us=0), seed=0)
    assert len(display["t"]) == math.floor((math.log(243 / 255 + EPS) - math.log(89 / 255 + EPS)) / c) == 5  # half as many: gamma about 2.2
