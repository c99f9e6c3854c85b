"""Synthetic datasets for the dataset-tool tests: a few tiny sequences written through the real writers."""

from pathlib import Path

import numpy as np

from eventsim.formats.events_h5 import write_events
from eventsim.formats.manifest import load_manifest, record_file, save_manifest, sequence_key
from eventsim.formats.render_zarr import VEHICLE_FIELDS, RenderWriter
from scenes import town_split

W, H = 32, 16
RATE, LABEL_RATE, PHYSICS = 500, 25, 1000
CLASSES = {"0": "unlabeled", "1": "building", "7": "road", "10": "vehicle", "13": "sky"}


def write_sequence(root: Path, town: int, index: int, *, seconds: float = 0.2, events: bool = True) -> dict:
    """One sequence with moving gradients, deterministic from (town, index); returns its events."""
    rng = np.random.default_rng([town, index])
    n_frames = int(seconds * RATE)
    step = RATE // LABEL_RATE
    n_labels = -(-n_frames // step)
    n_vehicle = int(seconds * PHYSICS)
    key = sequence_key(town, index)
    attrs = {
        "town": town, "sequence": index, "split": town_split(town, index), "seed": int(rng.integers(1 << 31)), "master_seed": 0,
        "render_rate_hz": RATE, "label_rate_hz": LABEL_RATE, "physics_rate_hz": PHYSICS,
        "camera": {"width": W, "height": H, "fx": 16.0, "fy": 16.0, "cx": 16.0, "cy": 8.0, "hfov_deg": 90.0},
        "max_depth_m": 1000.0, "classes": CLASSES, "weather": "clear", "config": {"seconds": seconds},
    }
    xx = np.arange(W)[None, :]
    with RenderWriter(root / key / "render.zarr", height=H, width=W, n_frames=n_frames, n_labels=n_labels, n_vehicle=n_vehicle, attrs=attrs) as w:
        for k in range(n_frames):
            t = k * 1_000_000 // RATE
            gray = ((xx * 8 + k * 3 + index * 7) % 256).astype(np.uint8).repeat(H, axis=0)
            w.add_frame(t, gray)
            if k % step == 0:
                rgb = np.stack([gray, 255 - gray, gray // 2], axis=-1)
                depth = rng.uniform(2.0, 80.0, (H, W)).astype(np.float32)
                depth[:3] = 1000.0
                sem = np.full((H, W), 7, np.uint8)
                sem[:3] = 13
                sem[3:6, : W // 2] = 1
                sem[8:10, 4:9] = 10
                w.add_label(t, rgb, depth, sem)
        for m in range(n_vehicle):
            state = {name: np.full(shape, m * 0.001, dtype) for name, (dtype, shape) in VEHICLE_FIELDS.items()}
            w.add_vehicle(m * 1000, state)
    manifest = load_manifest(root)
    entry = {"town": town, "index": index, "split": town_split(town, index), "seed": attrs["seed"], "master_seed": 0}
    record_file(manifest, root, key, "render.zarr", entry)
    ev = None
    if events:
        n = 3000
        t_end = (n_frames - 1) * 1_000_000 // RATE
        ev = {
            "t": np.sort(rng.integers(0, t_end + 1, n)).astype(np.int64),
            "x": rng.integers(0, W, n).astype(np.uint16),
            "y": rng.integers(0, H, n).astype(np.uint16),
            "p": rng.integers(0, 2, n).astype(np.uint8),
        }
        write_events(root / key / "events.h5", ev, width=W, height=H,
                     attrs={"contrast_threshold_pos": 0.2, "contrast_threshold_neg": 0.2, "seed": 1, "refractory_period_us": 100})
        record_file(manifest, root, key, "events.h5", {})
    save_manifest(root, manifest)
    return ev


def make_dataset(root: Path) -> dict:
    """Town 1 sequences 0 and 1 (train), town 5 sequences 0 (val) and 1 (test); returns the events by key."""
    out = {}
    for town, index in ((1, 0), (1, 1), (5, 0), (5, 1)):
        out[sequence_key(town, index)] = write_sequence(root, town, index)
    return out


def test_sequence_keys_round_trip_through_the_manifest_module():
    from eventsim.formats.manifest import parse_sequence_key, sequence_key

    assert parse_sequence_key(sequence_key(5, 12)) == (5, 12)
    assert parse_sequence_key(sequence_key(1, 0)) == (1, 0)
    for bad in ("town1/seq_0000", "town01/seq_000", "town01/seq_0000/x", "town01\\seq_0000"):
        assert parse_sequence_key(bad) is None
