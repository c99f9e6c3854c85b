"""Voxel grids (eventsim's, re-exported by ramnet) against a plain per-event loop; log-depth encoding."""

import math

import numpy as np
import pytest
import torch

import eventsim.voxel_grids
import ramnet.representations
from eventsim.voxel_grids import events_to_voxel_grid, normalize_voxel_grid, voxel_grids_by_count, voxel_grids_by_time
from ramnet.representations import DepthEncoding, decode_log_depth, encode_log_depth

H, W, B = 6, 7, 5


def loop_voxel_grid(x, y, t, p, num_bins=B, height=H, width=W, normalize=True):
    """E2VID's definition, one event at a time, in plain Python."""
    grid = [[[0.0] * width for _ in range(height)] for _ in range(num_bins)]
    if len(t):
        t0, t1 = int(t[0]), int(t[-1])
        span = (t1 - t0) or 1
        for xi, yi, ti, pi in zip(x, y, t, p):
            ts = (num_bins - 1) * (int(ti) - t0) / span
            b = math.floor(ts)
            frac = ts - b
            pol = 1.0 if pi > 0 else -1.0
            if b < num_bins:
                grid[b][int(yi)][int(xi)] += pol * (1.0 - frac)
            if b + 1 < num_bins:
                grid[b + 1][int(yi)][int(xi)] += pol * frac
    if normalize:
        values = [v for plane in grid for row in plane for v in row if v != 0]
        if values:
            mean = sum(values) / len(values)
            std = math.sqrt(sum((v - mean) ** 2 for v in values) / len(values))
            if std > 0:
                grid = [[[(v - mean) / std if v != 0 else 0.0 for v in row] for row in plane] for plane in grid]
    return np.array(grid, dtype=np.float64)


def random_events(rng, n, t_max=40_000):
    t = np.sort(rng.integers(0, t_max, n)).astype(np.int64)
    x = rng.integers(0, W, n).astype(np.uint16)
    y = rng.integers(0, H, n).astype(np.uint16)
    p = rng.integers(0, 2, n).astype(np.uint8)
    return x, y, t, p


@pytest.mark.parametrize("n", [0, 1, 2, 17, 500])
@pytest.mark.parametrize("normalize", [True, False])
def test_voxel_grid_equals_per_event_loop(n, normalize):
    rng = np.random.default_rng(n)
    x, y, t, p = random_events(rng, n)
    got = events_to_voxel_grid(x, y, t, p, height=H, width=W, normalize=normalize)
    assert got.shape == (B, H, W) and got.dtype == np.float32
    np.testing.assert_allclose(got, loop_voxel_grid(x, y, t, p, normalize=normalize), rtol=1e-5, atol=1e-5)


def test_empty_and_single_event_windows():
    empty = events_to_voxel_grid(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), height=H, width=W)
    assert empty.shape == (B, H, W) and not empty.any()
    single = events_to_voxel_grid(np.array([3]), np.array([2]), np.array([1234]), np.array([0]), height=H, width=W)
    expected = np.zeros((B, H, W), np.float32)
    expected[0, 2, 3] = -1.0  # t_last == t_0: the whole event in bin 0; std 0 -> not normalised
    np.testing.assert_array_equal(single, expected)
    # several events at one time: all in bin 0, normalised
    same_t = events_to_voxel_grid(np.array([0, 1, 1]), np.array([0, 0, 1]), np.array([5, 5, 5]), np.array([1, 1, 0]), height=H, width=W)
    assert not same_t[1:].any() and np.count_nonzero(same_t[0]) == 3


def test_normalised_non_zero_entries_have_mean_0_std_1():
    x, y, t, p = random_events(np.random.default_rng(1), 300)
    grid = events_to_voxel_grid(x, y, t, p, height=H, width=W)
    nz = grid[grid != 0]
    assert abs(nz.mean()) < 1e-5 and abs(nz.std() - 1) < 1e-5
    assert normalize_voxel_grid(grid).shape == grid.shape


def test_grids_by_time_equal_one_grid_per_window():
    rng = np.random.default_rng(2)
    x, y, t, p = random_events(rng, 400, t_max=200_000)
    t[100:120] = 80_000  # a tie on a window edge belongs to the later window
    t = np.sort(t)
    edges = np.arange(0, 200_001, 40_000)
    # an empty window in the middle
    keep = (t < 120_000) | (t >= 160_000)
    x, y, t, p = x[keep], y[keep], t[keep], p[keep]
    grids = voxel_grids_by_time(x, y, t, p, edges, height=H, width=W)
    assert grids.shape == (5, B, H, W)
    for g in range(5):
        sel = (t >= edges[g]) & (t < edges[g + 1])
        np.testing.assert_allclose(grids[g], loop_voxel_grid(x[sel], y[sel], t[sel], p[sel]), rtol=1e-5, atol=1e-5)
    assert not grids[3].any()


def test_grids_by_count_drop_the_tail():
    x, y, t, p = random_events(np.random.default_rng(3), 105)
    grids = voxel_grids_by_count(x, y, t, p, 25, height=H, width=W)
    assert grids.shape == (4, B, H, W)
    for g in range(4):
        s = slice(25 * g, 25 * (g + 1))
        np.testing.assert_allclose(grids[g], loop_voxel_grid(x[s], y[s], t[s], p[s]), rtol=1e-5, atol=1e-5)


def test_voxel_grid_does_not_mutate_input_and_rejects_bad_input():
    x, y, t, p = random_events(np.random.default_rng(4), 50)
    copies = [a.copy() for a in (x, y, t, p)]
    events_to_voxel_grid(x, y, t, p, height=H, width=W)
    for a, c in zip((x, y, t, p), copies):
        np.testing.assert_array_equal(a, c)
    with pytest.raises(ValueError, match="outside"):
        events_to_voxel_grid(np.array([W]), np.array([0]), np.array([0]), np.array([1]), height=H, width=W)
    with pytest.raises(ValueError, match="one length"):
        events_to_voxel_grid(x, y[:-1], t, p, height=H, width=W)


def test_ramnet_reexports_eventsims_voxel_grids():
    """One implementation: the models' loaders and ``eventsim export`` build the same grids."""
    for name in eventsim.voxel_grids.__all__:
        assert getattr(ramnet.representations, name) is getattr(eventsim.voxel_grids, name), name
        assert name in ramnet.representations.__all__, name


def test_log_depth_values_and_inverse():
    enc = DepthEncoding()
    assert (enc.max_depth_m, enc.alpha) == (1000.0, 5.7)
    d = np.array([0.0, enc.min_depth_m, 10.0, 1000.0, 5000.0, np.nan], np.float32)
    D = enc.encode(d)
    np.testing.assert_allclose(D[:5], [0.0, 0.0, 1 + math.log(0.01) / 5.7, 1.0, 1.0], rtol=1e-5, atol=1e-6)
    assert np.isnan(D[5])
    back = enc.decode(np.array([0.0, 0.5, 1.0], np.float32))
    np.testing.assert_allclose(back, [enc.min_depth_m, 1000 * math.exp(-2.85), 1000.0], rtol=1e-5)
    depth = np.geomspace(enc.min_depth_m, 1000, 50).astype(np.float32)
    np.testing.assert_allclose(enc.decode(enc.encode(depth)), depth, rtol=1e-4)
    # torch in, torch out, same values
    t = encode_log_depth(torch.from_numpy(depth), max_depth_m=80.0, alpha=3.7)
    assert isinstance(t, torch.Tensor)
    np.testing.assert_allclose(t.numpy(), encode_log_depth(depth, max_depth_m=80.0, alpha=3.7), rtol=1e-6)
    np.testing.assert_allclose(decode_log_depth(t, max_depth_m=80.0, alpha=3.7).numpy(), np.clip(depth, 80 * math.exp(-3.7), 80), rtol=1e-4)


def test_depth_encoding_round_trip_and_validation():
    enc = DepthEncoding(max_depth_m=80.0, alpha=3.7)
    assert DepthEncoding.from_dict(enc.to_dict()) == enc
    with pytest.raises(ValueError, match="alpha"):
        DepthEncoding(alpha=0)
    with pytest.raises(ValueError, match="unknown keys"):
        DepthEncoding.from_dict({"max_depth_m": 1.0, "beta": 2})
