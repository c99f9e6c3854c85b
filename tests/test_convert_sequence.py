"""convert_sequence and `eventsim convert` on synthetic render.zarr folders."""

import json
import shutil

import numpy as np
import pytest
import zarr
from click.testing import CliRunner

from eventsim import read_events
from eventsim.convert.command import convert
from eventsim.convert.config import ConvertConfig
from eventsim.convert.sequence import SequenceConverter, convert_sequence, simulate_frames
from eventsim.errors import ConfigError, FormatError
from eventsim.formats.events_h5 import EventsReader, partial_path
from eventsim.formats.manifest import file_digest, sequence_key
from eventsim.formats.render_zarr import RenderWriter
from eventsim.seeds import STAGE_CONVERT, sequence_seed

H, W = 12, 20


def frames_for(seed, n):
    rng = np.random.default_rng(seed)
    tex = rng.random((H, W + 3 * n))
    return np.round(20 + 220 * np.stack([tex[:, 3 * k : 3 * k + W] for k in range(n)])).astype(np.uint8)


def make_render(path, *, town=1, index=0, n=37, rate_us=2000, seed=0):
    frames = frames_for(seed, n)
    t = 1000 + np.arange(n, dtype=np.int64) * rate_us
    with RenderWriter(path, height=H, width=W, n_frames=n, n_labels=1, n_vehicle=1, attrs={"town": town, "sequence": index}) as w:
        for k in range(n):
            w.add_frame(int(t[k]), frames[k])
        w.add_label(int(t[0]), np.zeros((H, W, 3), np.uint8), np.ones((H, W), np.float32), np.zeros((H, W), np.uint8))
        w.add_vehicle(0, {"position": np.zeros(3), "quat_wxyz": [1, 0, 0, 0], "lin_vel": np.zeros(3), "ang_vel": np.zeros(3), "speed": 0, "steer": 0, "throttle": 0, "brake": 0})
    return frames, t


def test_convert_sequence_streams_the_same_events_as_one_pass(tmp_path):
    frames, t = make_render(tmp_path / "render.zarr")
    cfg = ConvertConfig(frames_per_chunk=5)
    summary = convert_sequence(tmp_path / "render.zarr", tmp_path / "events.h5", config=cfg, seed=42)
    ev = read_events(tmp_path / "events.h5")
    ref = simulate_frames(frames, t, config=ConvertConfig(), seed=42, chunk=len(frames))
    assert summary["n_events"] == len(ev["t"]) > 1000
    for k in "xytp":
        np.testing.assert_array_equal(ev[k], ref[k])
    with EventsReader(tmp_path / "events.h5") as r:
        assert r.attrs["contrast_threshold_pos"] == ref["c_pos"] == summary["c_pos"]
        assert 0.15 <= r.attrs["contrast_threshold_pos"] <= 0.25
        assert r.attrs["refractory_period_us"] == 100 and r.attrs["seed"] == 42 and r.attrs["town"] == 1
        assert r.t_offset_us == 1000
        part = r.slice(5000, 9000)
        assert np.all((part["t"] >= 5000) & (part["t"] < 9000))


def converter(path, frames, t, config=ConvertConfig()):
    return SequenceConverter(path, frames[0], int(t[0]), config=config, seed=42, t_end_us=int(t[-1]), extra_attrs={"town": 1, "sequence": 0},
                             where="frames")


@pytest.mark.parametrize("split", [1, 3, 36])
def test_converter_fed_frames_as_they_come_writes_the_file_convert_sequence_writes(tmp_path, split):
    """The fused path's guarantee: frames handed over one (or a few) at a time give the same bytes as a render.zarr's."""
    frames, t = make_render(tmp_path / "render.zarr")
    cfg = ConvertConfig(shot_noise_rate_hz=50.0)  # noise too: its draws are per frame interval
    convert_sequence(tmp_path / "render.zarr", tmp_path / "a.h5", config=cfg, seed=42, source_sha256="abc")
    with converter(tmp_path / "b.h5", frames, t, cfg) as conv:
        for k in range(1, len(frames), split):
            conv.add(frames[k : k + split], t[k : k + split])
        assert not (tmp_path / "b.h5").exists()
        summary = conv.close("abc")
    assert (tmp_path / "a.h5").read_bytes() == (tmp_path / "b.h5").read_bytes()
    assert summary["n_frames"] == len(frames) and summary["n_events"] == len(read_events(tmp_path / "b.h5")["t"]) > 1000
    with EventsReader(tmp_path / "b.h5") as r:
        assert r.attrs["source_sha256"] == "abc" and r.attrs["sequence"] == 0


def test_converter_left_without_close_leaves_nothing(tmp_path):
    frames, t = frames_for(0, 6), 1000 + np.arange(6, dtype=np.int64) * 2000
    with converter(tmp_path / "e.h5", frames, t) as conv:
        conv.add(frames[1:4], t[1:4])
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(FormatError, match="frames: t_us is not strictly increasing"):
        with converter(tmp_path / "e.h5", frames, t) as conv:
            conv.add(frames[1:3], t[1:3])
            conv.add(frames[3:4], t[2:3])
    with pytest.raises(FormatError, match=r"frames: frames of shape \(12, 5\) after frames of shape \(12, 20\)"):
        with converter(tmp_path / "e.h5", frames, t) as conv:
            conv.add(frames[1:2, :, :5], t[1:2])
    assert list(tmp_path.iterdir()) == []


def test_convert_sequence_refuses_a_render_without_frames(tmp_path):
    path = tmp_path / "render.zarr"
    with RenderWriter(path, height=H, width=W, n_frames=3, n_labels=1, n_vehicle=1, attrs={"town": 1, "sequence": 0}, frames=False) as w:
        for k in range(3):
            w.add_frame(1000 * k, np.zeros((H, W), np.uint8))
        w.add_label(0, np.zeros((H, W, 3), np.uint8), np.ones((H, W), np.float32), np.zeros((H, W), np.uint8))
        w.add_vehicle(0, {"position": np.zeros(3), "quat_wxyz": [1, 0, 0, 0], "lin_vel": np.zeros(3), "ang_vel": np.zeros(3), "speed": 0, "steer": 0, "throttle": 0, "brake": 0})
    with pytest.raises(FormatError, match="render.zarr: its intensity frames were not kept .* --keep-frames"):
        convert_sequence(path, tmp_path / "events.h5", config=ConvertConfig(), seed=1)
    assert not (tmp_path / "events.h5").exists()


def test_noise_options_change_only_what_they_add(tmp_path):
    frames, t = make_render(tmp_path / "render.zarr", n=11)
    clean = simulate_frames(frames, t, config=ConvertConfig(), seed=3)
    noisy = simulate_frames(frames, t, config=ConvertConfig(shot_noise_rate_hz=500.0), seed=3)
    assert noisy["c_pos"] == clean["c_pos"] and len(noisy["t"]) > len(clean["t"])
    convert_sequence(tmp_path / "render.zarr", tmp_path / "events.h5", config=ConvertConfig(shot_noise_rate_hz=500.0, frames_per_chunk=3), seed=3)
    ev = read_events(tmp_path / "events.h5")
    for k in "xytp":
        np.testing.assert_array_equal(ev[k], noisy[k])


def _bad(tmp_path, damage, match):
    make_render(tmp_path / "render.zarr")
    damage(tmp_path / "render.zarr")
    with pytest.raises(FormatError, match=match):
        convert_sequence(tmp_path / "render.zarr", tmp_path / "events.h5", config=ConvertConfig(), seed=1)
    assert not (tmp_path / "events.h5").exists() and not partial_path(tmp_path / "events.h5").exists()


def test_non_increasing_t_us(tmp_path):
    def damage(p):
        arr = zarr.open_array(p / "t_us", mode="r+")
        t = arr[:]
        t[10] = t[9]
        arr[:] = t

    _bad(tmp_path, damage, "render.zarr: t_us is not strictly increasing")


def test_missing_intensity(tmp_path):
    _bad(tmp_path, lambda p: shutil.rmtree(p / "intensity"), "render.zarr: array 'intensity' is missing")


def test_float_intensity_with_nan(tmp_path):
    def damage(p):
        g = zarr.open_group(p, mode="r+")
        data = g["intensity"][:].astype(np.float32)
        data[3, 2, 2] = np.nan
        del g["intensity"]
        g.create_array("intensity", data=data)

    _bad(tmp_path, damage, "intensity has dtype float32")


def test_foreign_render(tmp_path):
    (tmp_path / "render.zarr").mkdir()
    (tmp_path / "render.zarr" / "zarr.json").write_text("{}")
    with pytest.raises(FormatError, match="render.zarr"):
        convert_sequence(tmp_path / "render.zarr", tmp_path / "events.h5", config=ConvertConfig(), seed=1)
    assert not (tmp_path / "events.h5").exists()


def test_config_validation():
    with pytest.raises(ConfigError, match="--threshold-range .* swap them"):
        ConvertConfig(threshold_range=(0.3, 0.2))
    with pytest.raises(ConfigError, match="--refractory-us"):
        ConvertConfig(refractory_us=-1)
    cfg = ConvertConfig(threshold_sigma=0.03)
    assert ConvertConfig.from_dict(cfg.to_dict()) == cfg


def test_cli_converts_records_skips_and_overwrites(tmp_path):
    data = tmp_path / "DATA"
    make_render(data / sequence_key(1, 0) / "render.zarr", town=1, index=0, seed=1)
    make_render(data / sequence_key(5, 3) / "render.zarr", town=5, index=3, seed=2)
    runner = CliRunner()
    res = runner.invoke(convert, [str(data), "--seed", "9"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    manifest = json.loads((data / "dataset.json").read_text())
    for town, index in ((1, 0), (5, 3)):
        key = sequence_key(town, index)
        path = data / key / "events.h5"
        assert manifest["sequences"][key]["files"]["events.h5"] == file_digest(path)
        with EventsReader(path) as r:
            assert r.attrs["seed"] == sequence_seed(9, town, index, stage=STAGE_CONVERT)
            assert r.attrs["source_sha256"] == file_digest(data / key / "render.zarr")["sha256"]
    assert manifest["configs"]["convert"]["master_seed"] == 9
    mtime = (data / sequence_key(1, 0) / "events.h5").stat().st_mtime_ns
    res = runner.invoke(convert, [str(data), "--seed", "9", "--dry-run"], catch_exceptions=False)
    assert res.output.strip() == ""  # everything up to date
    res = runner.invoke(convert, [str(data), "--seed", "9", "--refractory-us", "50", "--dry-run"], catch_exceptions=False)
    assert len(res.output.split()) == 2  # a changed setting makes both stale
    res = runner.invoke(convert, [str(data), "--seed", "9", "--overwrite"], catch_exceptions=False)
    assert res.exit_code == 0
    assert (data / sequence_key(1, 0) / "events.h5").stat().st_mtime_ns != mtime
    again = json.loads((data / "dataset.json").read_text())
    assert again["sequences"][sequence_key(1, 0)]["files"]["events.h5"] == manifest["sequences"][sequence_key(1, 0)]["files"]["events.h5"]  # same bytes


def test_cli_missing_folder_is_one_clear_error(tmp_path):
    from eventsim.cli import main

    res = CliRunner().invoke(main, ["convert", str(tmp_path / "nope")])
    assert res.exit_code == 2 and "nope: no such dataset folder" in res.output


def test_cli_data_that_is_a_file(tmp_path):
    from eventsim.convert import convert_dataset

    (tmp_path / "f").write_text("x")
    with pytest.raises(FormatError, match="f: a file, not a dataset folder"):
        convert_dataset(tmp_path / "f", ConvertConfig())


def test_intensity_encoding_is_recorded_and_part_of_the_up_to_date_key(tmp_path):
    data = tmp_path / "DATA"
    make_render(data / sequence_key(1, 0) / "render.zarr", town=1, index=0, seed=1)
    runner = CliRunner()
    assert runner.invoke(convert, [str(data)], catch_exceptions=False).exit_code == 0
    path = data / sequence_key(1, 0) / "events.h5"
    with EventsReader(path) as r:
        assert r.attrs["intensity_encoding"] == "display"
        # the default leaves config_json as it was before the setting existed: earlier files stay up to date
        assert "intensity_encoding" not in json.loads(r.attrs["config_json"])
        n_display = len(r)
    res = runner.invoke(convert, [str(data), "--intensity", "linear", "--dry-run"], catch_exceptions=False)
    assert res.output.split() == [str(path)]
    assert runner.invoke(convert, [str(data), "--intensity", "linear"], catch_exceptions=False).exit_code == 0
    with EventsReader(path) as r:
        assert r.attrs["intensity_encoding"] == "linear"
        assert json.loads(r.attrs["config_json"])["intensity_encoding"] == "linear"
        assert len(r) != n_display
    assert runner.invoke(convert, [str(data), "--intensity", "linear", "--dry-run"], catch_exceptions=False).output.strip() == ""
    with pytest.raises(ConfigError, match="--intensity must be one of display, linear, got 'gamma'"):
        ConvertConfig(intensity_encoding="gamma")
    res = runner.invoke(convert, [str(data), "--intensity", "gamma"])
    assert res.exit_code == 2 and "gamma" in res.output
