"""Optional noise models: each one's statistics match its rate parameter."""

import numpy as np

from eventsim.convert.config import ConvertConfig
from eventsim.convert.noise import threshold_pattern
from eventsim.convert.sequence import simulate_frames

H, W = 32, 64
N_PIX = H * W


def static(n_frames=101, dt_us=10_000, gray=120):
    """A still scene: 1 s of identical frames, so every event is noise."""
    return np.full((n_frames, H, W), gray, np.uint8), np.arange(n_frames, dtype=np.int64) * dt_us


def test_threshold_mismatch_is_a_fixed_gaussian_pattern():
    c = threshold_pattern(np.random.default_rng(0), 0.2, 0.03, 200_000)
    assert abs(c.mean() - 0.2) < 0.001 and abs(c.std() - 0.03) < 0.001
    assert threshold_pattern(np.random.default_rng(0), 0.2, 0.0, 10).tolist() == [0.2]


def test_shot_noise_rate_and_polarity():
    frames, t = static()
    ev = simulate_frames(frames, t, config=ConvertConfig(shot_noise_rate_hz=20.0), seed=1)
    expected = 20.0 * N_PIX * 1.0
    assert abs(len(ev["t"]) - expected) < 4 * np.sqrt(expected)
    assert abs(ev["p"].mean() - 0.5) < 0.02
    hist = np.histogram(ev["t"], bins=10, range=(0, 1_000_000))[0]  # uniform in time
    assert np.all(np.abs(hist - expected / 10) < 5 * np.sqrt(expected / 10))
    assert np.all(np.diff(ev["t"]) >= 0)


def test_leak_events_fire_at_the_leak_rate():
    frames, t = static()
    ev = simulate_frames(frames, t, config=ConvertConfig(leak_rate_hz=5.0), seed=2)
    per_pixel = np.bincount(ev["y"].astype(int) * W + ev["x"], minlength=N_PIX)
    assert np.all(ev["p"] == 1)
    assert set(np.unique(per_pixel)) <= {4, 5}  # 5 Hz over 1 s, random phase: 5 (or 4 at the edge)
    assert abs(per_pixel.mean() - 5.0) < 0.05


def test_hot_pixels_fraction_and_rate():
    frames, t = static()
    ev = simulate_frames(frames, t, config=ConvertConfig(hot_pixel_fraction=0.02, hot_pixel_rate_hz=300.0), seed=3)
    per_pixel = np.bincount(ev["y"].astype(int) * W + ev["x"], minlength=N_PIX)
    hot = per_pixel > 0
    assert abs(hot.sum() - 0.02 * N_PIX) < 4 * np.sqrt(0.02 * N_PIX)
    assert abs(per_pixel[hot].mean() - 300.0) < 4 * np.sqrt(300.0 / hot.sum()) + 1


def test_noise_is_independent_of_chunking_and_deterministic():
    frames, t = static(41)
    cfg = ConvertConfig(shot_noise_rate_hz=50.0, leak_rate_hz=30.0, hot_pixel_fraction=0.01, hot_pixel_rate_hz=100.0)
    a = simulate_frames(frames, t, config=cfg, seed=4, chunk=1)
    b = simulate_frames(frames, t, config=cfg, seed=4, chunk=7)
    for k in "xytp":
        np.testing.assert_array_equal(a[k], b[k])
