"""`eventsim export --format eventscape`: the layout, a round trip through a plain reader, and what it refuses to export."""

import glob
import os

import cv2
import numpy as np
import pytest
import zarr
from click.testing import CliRunner

from eventsim.cli import main
from eventsim.formats.events_h5 import read_events
from eventsim.formats.manifest import load_manifest, record_file, save_manifest
from eventsim.tools.export import MARKER_NAME
from test_tools_common import H, W, data, flip_a_byte, make_dataset, pristine, run_cli, snapshot  # noqa: F401 (fixtures)

EXPORT = ("export", "--format", "eventscape")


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
    assert sorted(os.listdir(out)) == [MARKER_NAME, "test", "train", "val"] and not (tmp_path / "ES.partial").exists()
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
            raw = np.load(_one(seq / "events/data", f"*_{i:04d}_events.npy"))  # what the released RawEventsDataset globs
            assert raw.dtype == np.float64 and raw.shape == (len(ev["t"]), 4)
            assert np.array_equal(raw[:, 0], ev["t"] / 1e6)  # seconds of the render clock, like timestamps.txt
            assert np.array_equal(raw[:, 1:3], np.stack([ev["x"], ev["y"]], axis=1)) and np.array_equal(raw[:, 3], ev["p"].astype(float))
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
    args = ["export", "--format", "eventscape", "--split", "val", str(data), str(out)]
    assert CliRunner().invoke(main, args).exit_code == 0
    (out / "val" / "keep").write_text("mine")
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2 and "exists: pass --overwrite" in result.output
    assert (out / "val" / "keep").read_text() == "mine"
    result = CliRunner().invoke(main, [*args, "--overwrite"])  # an earlier export: replaced
    assert result.exit_code == 0, result.output
    assert sorted(os.listdir(out)) == [MARKER_NAME, "val"] and not (out / "val" / "keep").exists()


def test_export_needs_events(tmp_path):
    from test_tools_common import write_sequence

    data = tmp_path / "DATA"
    write_sequence(data, 1, 0, events=False)
    result = CliRunner().invoke(main, ["export", "--format", "eventscape", str(data), str(tmp_path / "ES")])
    assert result.exit_code == 2 and "run `eventsim convert" in result.output
    assert not (tmp_path / "ES").exists() and not (tmp_path / "ES.partial").exists()


# --- what export refuses: it verifies what it reads, and is all or nothing


def _refused(data, tmp_path, *options, words):
    """The export fails with exit status 2 and these words; nothing is left outside DATA, which is unchanged."""
    before = snapshot(data)
    code, out = run_cli(*EXPORT, *options, data, tmp_path / "ES")
    assert code == 2, out
    for word in words:
        assert word in out, out
    assert sorted(os.listdir(tmp_path)) == ["DATA"] and snapshot(data) == before
    return out


@pytest.mark.parametrize("damaged", ["town01/seq_0001/render.zarr/rgb", "town01/seq_0001/events.h5"])
def test_a_flipped_byte_does_not_pass_through(data, tmp_path, damaged):
    flip_a_byte(data / damaged)
    name = damaged.split("/")[2]
    _refused(data, tmp_path, words=["1 of 4 sequence(s) cannot be exported, nothing was written",
                                    f"{data / 'town01/seq_0001' / name}: sha256 differs from its record in dataset.json", "--overwrite"])


def test_no_verify_skips_the_checksums(data, tmp_path):
    flip_a_byte(data / "town01/seq_0001/render.zarr/intensity")  # decodes silently; the export does not read it
    assert run_cli(*EXPORT, data, tmp_path / "ES")[0] == 2
    code, out = run_cli(*EXPORT, "--no-verify", data, tmp_path / "ES")
    assert code == 0, out
    assert (tmp_path / "ES/train/Town01/sequence_1/depth/data").is_dir()


def _bad_depth(data, key, label, value):
    """Write ``value`` into one depth pixel of ``label`` and record the new digest, as a faulty render would have."""
    root = zarr.open_group(data / key / "render.zarr", mode="r+")
    d = root["depth"][label]
    d[4, 5] = value
    root["depth"][label] = d
    manifest = load_manifest(data)
    record_file(manifest, data, key, "render.zarr", {})
    save_manifest(data, manifest)


@pytest.mark.parametrize("value", [np.nan, np.inf, 0.0, -1.0])
@pytest.mark.parametrize("verify", [True, False])
def test_bad_depth_is_refused_naming_file_and_label(data, tmp_path, value, verify):
    _bad_depth(data, "town05/seq_0001", 3, value)
    options = () if verify else ("--no-verify",)
    _refused(data, tmp_path, *options, words=[f"{data / 'town05/seq_0001/render.zarr'}: depth of label 3 has 1 value(s) that are NaN, infinite or <= 0",
                                              "--overwrite"])


def test_every_broken_sequence_is_reported_and_nothing_is_written(data, tmp_path):
    flip_a_byte(data / "town01/seq_0000/events.h5")
    _bad_depth(data, "town05/seq_0000", 1, np.nan)
    (data / "town05/seq_0001/events.h5").unlink()
    out = _refused(data, tmp_path, words=["3 of 4 sequence(s) cannot be exported, nothing was written",
                                          f"{data / 'town01/seq_0000/events.h5'}: sha256 differs",
                                          f"{data / 'town05/seq_0000/render.zarr'}: depth of label 1",
                                          f"{data / 'town05/seq_0001/events.h5'}: missing; run `eventsim convert"])
    assert "town01/seq_0001" not in out


def test_a_damaged_chunk_without_verify_is_one_message_and_no_output(data, tmp_path):
    chunk = data / "town01/seq_0001/render.zarr/depth/c/0/0/0"
    chunk.write_bytes(chunk.read_bytes()[:50])
    _refused(data, tmp_path, "--no-verify", words=[f"{data / 'town01/seq_0001/render.zarr'}: depth cannot be decoded", "eventsim validate"])
