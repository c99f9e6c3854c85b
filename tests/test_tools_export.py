"""`eventsim export --format eventscape`: the layout, and a round trip through a plain reader."""

import glob
import os

import cv2
import numpy as np
import zarr
from click.testing import CliRunner

from eventsim.cli import main
from eventsim.formats.events_h5 import read_events
from test_tools_common import H, W, make_dataset


def _stamps(folder):
    """Plain EventScape reader: timestamps.txt is "index seconds" per line."""
    a = np.loadtxt(os.path.join(folder, "timestamps.txt"), ndmin=2)
    assert np.array_equal(a[:, 0], np.arange(len(a)))
    return np.round(a[:, 1] * 1e6).astype(np.int64)


def _one(folder, pattern):
    paths = glob.glob(os.path.join(folder, pattern))  # as RAM Net's loader globs '*_{:04d}_depth.npy'
    assert len(paths) == 1, (folder, pattern, paths)
    return paths[0]


def test_export_round_trip(tmp_path):
    data, out = tmp_path / "DATA", tmp_path / "ES"
    make_dataset(data)
    result = CliRunner().invoke(main, ["export", "--format", "eventscape", str(data), str(out)])
    assert result.exit_code == 0, result.output
    assert sorted(os.listdir(out)) == ["test", "train", "val"] and not (tmp_path / "ES.partial").exists()
    assert sorted(os.listdir(out / "train" / "Town01")) == ["sequence_0", "sequence_1"]
    assert os.listdir(out / "val" / "Town05") == ["sequence_0"] and os.listdir(out / "test" / "Town05") == ["sequence_1"]
    for split, town, k in (("train", 1, 1), ("test", 5, 1)):
        seq = out / split / f"Town{town:02d}" / f"sequence_{k}"
        src = zarr.open_group(data / f"town{town:02d}" / f"seq_{k:04d}" / "render.zarr", mode="r")
        label_t = src["label_t_us"][:]
        for folder in ("rgb/data", "depth/data", "semantic/data", "events/data", "events/voxels"):
            assert np.array_equal(_stamps(seq / folder), label_t), folder
        got_events = []
        for i in range(len(label_t)):
            rgb = cv2.imread(_one(seq / "rgb/data", f"*_{i:04d}_image.png"))[:, :, ::-1]
            assert np.array_equal(rgb, src["rgb"][i])
            depth = np.load(_one(seq / "depth/data", f"*_{i:04d}_depth.npy"))
            assert depth.dtype == np.float32 and np.array_equal(depth, src["depth"][i])
            sem = cv2.imread(_one(seq / "semantic/data", f"*_{i:04d}_gt_labelIds.png"))[:, :, 0]  # the loader's channel 0
            assert np.array_equal(sem, src["semantic"][i])
            ev = np.load(_one(seq / "events/data", f"*_{i:04d}_events.npz"))
            assert sorted(ev.files) == ["p", "t", "x", "y"]
            t0 = label_t[i - 1] if i else label_t[0]
            assert np.all((ev["t"] >= t0) & (ev["t"] < label_t[i]))
            got_events.append(ev)
            vox = np.load(_one(seq / "events/voxels", f"*_{i:04d}_voxel.npy"))
            assert vox.shape == (5, H, W) and vox.dtype == np.float32
            # bilinear in time: each event adds +-1 in total to its pixel across the bins
            per_pixel = np.zeros((H, W))
            np.add.at(per_pixel, (ev["y"].astype(int), ev["x"].astype(int)), np.where(ev["p"], 1.0, -1.0))
            assert np.allclose(vox.sum(axis=0), per_pixel, atol=1e-4)
        src_ev = read_events(data / f"town{town:02d}" / f"seq_{k:04d}" / "events.h5", None, int(label_t[-1]))
        for name in ("x", "y", "t"):
            assert np.array_equal(np.concatenate([e[name] for e in got_events]), src_ev[name]), name
        assert np.array_equal(np.concatenate([e["p"] for e in got_events]).astype(np.uint8), src_ev["p"])
        veh = np.load(seq / "vehicle_data/data/vehicle_data.npz")
        assert np.array_equal(veh["t_us"], src["vehicle/t_us"][:]) and np.array_equal(veh["quat_wxyz"], src["vehicle/quat_wxyz"][:])
        assert np.array_equal(_stamps(seq / "vehicle_data/data"), src["vehicle/t_us"][:])


def test_export_never_overwrites_unless_asked(tmp_path):
    data, out = tmp_path / "DATA", tmp_path / "ES"
    make_dataset(data)
    out.mkdir()
    (out / "keep").write_text("mine")
    args = ["export", "--format", "eventscape", "--split", "val", str(data), str(out)]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2 and "exists: pass --overwrite" in result.output
    assert (out / "keep").read_text() == "mine"
    result = CliRunner().invoke(main, [*args, "--overwrite"])
    assert result.exit_code == 0, result.output
    assert os.listdir(out) == ["val"]


def test_export_needs_events(tmp_path):
    from test_tools_common import write_sequence

    data = tmp_path / "DATA"
    write_sequence(data, 1, 0, events=False)
    result = CliRunner().invoke(main, ["export", "--format", "eventscape", str(data), str(tmp_path / "ES")])
    assert result.exit_code == 2 and "run `eventsim convert" in result.output
    assert not (tmp_path / "ES").exists() and not (tmp_path / "ES.partial").exists()
