"""Synthetic datasets for the dataset-tool tests: a few tiny sequences written through the real writers,
and the helpers those tests share (running the command line, snapshots of folders, a read-only folder)."""

import os
import shutil
import subprocess
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from eventsim.cli import main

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


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """A module's own :func:`make_dataset`, never changed (tests change the copy ``data``)."""
    root = tmp_path_factory.mktemp("pristine") / "DATA"
    make_dataset(root)
    return root


@pytest.fixture
def data(pristine, tmp_path):
    """A fresh copy of ``pristine`` at ``tmp_path / "DATA"``, to damage."""
    root = tmp_path / "DATA"
    shutil.copytree(pristine, root)
    return root


def flip_a_byte(path: Path) -> None:
    """Flip one byte in the middle of file ``path``, or of the largest chunk of a zarr array folder ``path``."""
    if path.is_dir():
        path = max((p for p in path.rglob("*") if p.is_file() and p.name != "zarr.json"), key=lambda p: p.stat().st_size)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))


def run_cli(*args: object) -> tuple[int, str]:
    """``eventsim ARGS`` through the click group: (exit status, stdout and stderr); fails on a traceback or a ``PosixPath(...)``."""
    result = CliRunner().invoke(main, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output and "PosixPath" not in result.output, result.output
    return result.exit_code, result.output


def snapshot(folder: Path) -> dict[str, object]:
    """Every entry under ``folder`` (links not followed): a file's bytes, a link's target, a folder's marker."""
    out: dict[str, object] = {}
    for dirpath, dirs, files in os.walk(folder):
        for name in (*dirs, *files):
            path = Path(dirpath) / name
            rel = path.relative_to(folder).as_posix()
            out[rel] = ("link", os.readlink(path)) if path.is_symlink() else ("dir",) if path.is_dir() else path.read_bytes()
    return out


@contextmanager
def tmpfs(folder: Path, options: str):
    """A tmpfs mounted on ``folder`` for the block, e.g. a full disk (``size=256k``); skips the test unless root and mount works."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    if subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True).returncode:
        pytest.skip("mount -t tmpfs failed")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


@contextmanager
def read_only(folder: Path):
    """``folder`` (empty) made read-only for the block: a read-only tmpfs when root (who ignores permissions), else mode 0o555."""
    if os.geteuid() == 0:
        with tmpfs(folder, "ro,size=64k"):
            yield folder
        return
    folder.chmod(0o555)
    try:
        yield folder
    finally:
        folder.chmod(0o755)


def test_sequence_keys_round_trip_through_the_manifest_module():
    from eventsim.formats.manifest import parse_sequence_key, sequence_key

    assert parse_sequence_key(sequence_key(5, 12)) == (5, 12)
    assert parse_sequence_key(sequence_key(1, 0)) == (1, 0)
    for bad in ("town1/seq_0000", "town01/seq_000", "town01/seq_0000/x", "town01\\seq_0000", "town01/seq_0000\n", "town\u0661\u0662/seq_0000"):
        assert parse_sequence_key(bad) is None
