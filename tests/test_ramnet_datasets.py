"""Datasets over a tiny synthetic dataset folder written with the project's format writers."""

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

import ramnet
from ramnet import DepthEncoding
from ramnet.datasets import SequenceDataset, StreamDataset, sequence_keys

from eventsim.formats import events_h5
from eventsim.formats.manifest import MANIFEST_FORMAT, save_manifest
from eventsim.formats.render_zarr import RenderWriter

H, W = 16, 24
RENDER_HZ, LABEL_HZ, VEHICLE_HZ = 500, 25, 1000
SECONDS = 1.24  # 31 label intervals: 6 packages at 5 Hz, 1 at 1 Hz
FRAME_DT = 1_000_000 // RENDER_HZ
LABEL_DT = 1_000_000 // LABEL_HZ


def _depth_of_label(j: int) -> float:
    return 5.0 + 3.0 * j  # encodes the label index, so a target tells which label it is


def _write_sequence(root, key: str, seed: int, *, preset: str = "clear_noon", speed=lambda t_s: 5.0) -> None:
    """A sequence of SECONDS under weather ``preset``, the ego car at ``speed(t)`` m/s (t in seconds) at 1 kHz."""
    rng = np.random.default_rng(seed)
    n_frames = int(SECONDS * RENDER_HZ) + 1
    n_labels = int(SECONDS * LABEL_HZ) + 1
    n_vehicle = int(SECONDS * VEHICLE_HZ) + 1
    attrs = {"town": 1, "sequence": 0, "seed": seed, "render_rate_hz": RENDER_HZ, "label_rate_hz": LABEL_HZ,
             "physics_rate_hz": VEHICLE_HZ, "camera": {"width": W, "height": H}, "max_depth_m": 1000.0, "weather": {"name": preset}}
    with RenderWriter(root / key / "render.zarr", height=H, width=W, n_frames=n_frames, n_labels=n_labels, n_vehicle=n_vehicle,
                      attrs=attrs) as w:
        for f in range(n_frames):
            w.add_frame(f * FRAME_DT, np.full((H, W), f % 256, np.uint8))
        for j in range(n_labels):
            depth = np.full((H, W), _depth_of_label(j), np.float32)
            depth[0, 0] = 1000.0  # sky
            # the format's rule: a label's rgb in gray is the frame at its time (f % 256 here)
            rgb = np.full((H, W, 3), (j * LABEL_DT // FRAME_DT) % 256, np.uint8)
            w.add_label(j * LABEL_DT, rgb, depth, np.zeros((H, W), np.uint8))
        state = {"position": np.zeros(3), "quat_wxyz": np.array([1.0, 0, 0, 0]), "lin_vel": np.zeros(3),
                 "ang_vel": np.zeros(3), "speed": 0.0, "steer": 0.0, "throttle": 0.0, "brake": 0.0}
        for v in range(n_vehicle):
            w.add_vehicle(v * 1_000_000 // VEHICLE_HZ, {**state, "speed": speed(v / VEHICLE_HZ)})
    # events: in label interval j (t in [L_{j-1}, L_j)) only at column j % W, so alignment is visible
    xs, ys, ts, ps = [], [], [], []
    for j in range(1, n_labels):
        n = 20
        ts.append(np.sort(rng.integers((j - 1) * LABEL_DT, j * LABEL_DT, n)))
        xs.append(np.full(n, j % W))
        ys.append(rng.integers(0, H, n))
        ps.append(rng.integers(0, 2, n))
    events = {"x": np.concatenate(xs).astype(np.uint16), "y": np.concatenate(ys).astype(np.uint16),
              "t": np.concatenate(ts).astype(np.int64), "p": np.concatenate(ps).astype(np.uint8)}
    events_h5.write_events(root / key / "events.h5", events, width=W, height=H, attrs={"seed": seed})


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("DATA")
    manifest = {"format": MANIFEST_FORMAT, "configs": {}, "sequences": {}}
    for i, (key, split) in enumerate([("town01/seq_0000", "train"), ("town01/seq_0001", "train"), ("town05/seq_0000", "test")]):
        _write_sequence(root, key, i)
        manifest["sequences"][key] = {"split": split, "files": {}}
    save_manifest(root, manifest)
    return root


def _label_index(depth_target: torch.Tensor) -> np.ndarray:
    """Recover the label index from a normalised target (pixel (1, 1) is not sky)."""
    d = DepthEncoding().decode(depth_target[..., 1, 1].numpy())
    return np.round((d - 5.0) / 3.0).astype(int)


def test_splits(data_root):
    assert sequence_keys(data_root, "train") == ["town01/seq_0000", "town01/seq_0001"]
    assert sequence_keys(data_root, "test") == ["town05/seq_0000"]
    with pytest.raises(ValueError, match="split"):
        sequence_keys(data_root, "training")


def test_training_samples_are_aligned(data_root):
    ds = SequenceDataset(data_root, "train", sequence_length=3, step=2, crop_size=None, hflip=False)
    # 31 grids -> 6 packages -> starts 0, 2 per sequence (3 packages each)
    assert len(ds) == 4
    item = ds[1]  # sequence 0, packages 2..4
    assert item["events"].shape == (3, 5, 5, H, W)
    assert item["image"].shape == (3, 1, H, W) and item["depth"].shape == (3, 1, H, W)
    frame_labels = np.array([15, 20, 25])
    np.testing.assert_array_equal(item["t_us"].numpy(), frame_labels * LABEL_DT)
    np.testing.assert_array_equal(item["grid_t_us"].numpy(), (np.arange(11, 26) * LABEL_DT).reshape(3, 5))
    # each label matches its prediction time: depth and image are those of the frame time
    np.testing.assert_array_equal(_label_index(item["depth"][:, 0]), frame_labels)
    frame_index = item["t_us"].numpy() // FRAME_DT
    np.testing.assert_allclose(item["image"][:, 0, 0, 0].numpy() * 255, frame_index % 256, atol=1e-3)
    np.testing.assert_allclose(item["prev_image"][0, 0, 0].item() * 255, (10 * LABEL_DT // FRAME_DT) % 256, atol=1e-3)
    # each grid holds the events of the 40 ms before its time: only column j % W is non-zero
    for l in range(3):
        for k in range(5):
            j = 11 + 5 * l + k
            cols = np.nonzero(item["events"][l, k].abs().sum(dim=(0, 1)).numpy())[0]
            np.testing.assert_array_equal(cols, [j % W])
    assert item["valid"].all()
    assert torch.all((item["depth"] >= 0) & (item["depth"] <= 1))
    assert ds[0]["prev_image"].abs().sum() == 0  # nothing seen before the sequence start


def test_same_crop_and_flip_for_every_package_and_modality(data_root):
    full = SequenceDataset(data_root, "train", sequence_length=2, step=2, crop_size=None, hflip=False)
    aug = SequenceDataset(data_root, "train", sequence_length=2, step=2, crop_size=(8, 16), hflip=True, seed=3)
    flips = set()
    for i in range(len(aug)):
        a, f = aug[i], full[i]
        top, left = a["crop"].tolist()
        flips.add(a["flip"])
        for name in ("events", "image", "depth", "valid", "prev_image"):
            want = f[name][..., top : top + 8, left : left + 16]
            if a["flip"]:
                want = want.flip(-1)
            torch.testing.assert_close(a[name], want, msg=name)
    assert aug[0]["events"].shape[-2:] == (8, 16)
    assert len(aug) == 6 and flips == {True, False}
    before = [aug[i]["crop"].tolist() + [aug[i]["flip"]] for i in range(len(aug))]
    assert before == [aug[i]["crop"].tolist() + [aug[i]["flip"]] for i in range(len(aug))]  # reproducible
    aug.set_epoch(1)
    assert before != [aug[i]["crop"].tolist() + [aug[i]["flip"]] for i in range(len(aug))]  # new draws per epoch


def test_window_input_for_feed_forward(data_root):
    ds = SequenceDataset(data_root, "train", sequence_length=2, crop_size=None, hflip=False, event_input="window")
    item = ds[0]
    assert item["events"].shape == (2, 1, 5, H, W)
    cols = np.nonzero(item["events"][0, 0].abs().sum(dim=(0, 1)).numpy())[0]
    np.testing.assert_array_equal(cols, np.arange(1, 6))  # 200 ms = grids 1..5


@pytest.mark.parametrize("rate, k", [(5.0, 5), (1.0, 25)])
def test_stream_in_time_order_with_labels(data_root, rate, k):
    ds = StreamDataset(data_root, "town05/seq_0000", frame_rate_hz=rate, window_events=True)
    assert len(ds) == 31
    items = list(DataLoader(ds, batch_size=1, num_workers=2))
    t = np.array([int(it["t_us"]) for it in items])
    np.testing.assert_array_equal(t, np.arange(1, 32) * LABEL_DT)
    np.testing.assert_array_equal(_label_index(torch.cat([it["depth"][:, 0] for it in items])), np.arange(1, 32))
    has = np.array([bool(it["has_image"]) for it in items])
    np.testing.assert_array_equal(np.nonzero(has)[0] + 1, np.arange(k, 32, k))
    for it in items:
        j = int(it["t_us"]) // LABEL_DT
        assert int(it["index_since_frame"]) == j % k
        if it["has_image"]:
            assert it["image"][0, 0, 0, 0].item() * 255 == pytest.approx((j * LABEL_DT // FRAME_DT) % 256, abs=1e-3)
            assert it["window_events"].abs().sum() > 0
        cols = np.nonzero(it["events"][0].abs().sum(dim=(0, 1)).numpy())[0]
        np.testing.assert_array_equal(cols, [j % W])


@pytest.mark.parametrize("name", ramnet.list_models())
def test_training_step_from_dataset(data_root, name):
    torch.manual_seed(0)
    model = ramnet.build_model(name, base_channels=4)
    ds = SequenceDataset(data_root, "train", sequence_length=2, crop_size=(16, 16), event_input=model.event_input)
    batch = next(iter(DataLoader(ds, batch_size=2, shuffle=True, num_workers=1)))
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-4)
    state = ramnet.RecurrentUNetState(None, batch["prev_image"]) if name == "ei" else None
    pred, _ = model(batch["events"], batch["image"], state)
    loss = ramnet.sequence_loss(pred, batch["depth"], batch["valid"], num_supervised_steps=model.num_supervised_steps)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    assert torch.isfinite(loss) and loss.item() > 0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_or_inf_depth_is_refused(tmp_path, bad):
    import zarr

    from eventsim.errors import FormatError

    key = "town05/seq_0000"
    _write_sequence(tmp_path, key, 0)
    save_manifest(tmp_path, {"format": MANIFEST_FORMAT, "configs": {}, "sequences": {key: {"split": "test", "files": {}}}})
    zarr.open_array(str(tmp_path / key / "render.zarr" / "depth"), mode="r+")[10, 3, 4] = bad  # a frame label (K = 5)
    stream = StreamDataset(tmp_path, key)
    assert torch.isfinite(stream[8]["depth"]).all()  # label 9: untouched
    message = r"render.zarr: depth label 10 holds NaN or Inf .*`eventsim render --overwrite`"
    with pytest.raises(FormatError, match=message):
        stream[9]  # grid 10, scored against label 10
    samples = SequenceDataset(tmp_path, "test", sequence_length=2, step=1, crop_size=None, hflip=False)
    with pytest.raises(FormatError, match=message):
        samples[0]  # frames at labels 5 and 10
