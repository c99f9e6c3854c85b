"""Fused generation (`eventsim render --events`): the events of render-then-convert, with or without the frames kept.

Three folders of the same sequences (town 1 index 0 and 1, town 5 index 1: a test-area sequence):
``plain`` rendered then converted (one worker), ``fused`` rendered with events and the frames kept
(two workers), ``lean`` rendered with events through the command line, frames not kept. The
conversion has mismatch and shot noise on, so that every random draw of the converter is compared.
"""

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import needs_gl

from eventsim.cli import main
from eventsim.convert import ConvertConfig, convert_dataset
from eventsim.errors import ConfigError, SequenceErrors
from eventsim.formats.events_h5 import EVENTS_NAME
from eventsim.formats.manifest import file_digest, load_manifest
from eventsim.formats.render_zarr import RENDER_NAME, has_frames, open_render
from eventsim.render import RenderConfig, render_dataset
from eventsim.tools.dataset import find_sequences
from eventsim.tools.export import export_eventscape
from eventsim.tools.info import dataset_info
from eventsim.tools.validate import validate_dataset
from eventsim.tools.view import make_preview

pytestmark = needs_gl

# 0.2 s at 64x32: 100 frames, 5 labels; a short fixed lead-in keeps each sequence to seconds
RENDER = RenderConfig(width=64, height=32, seconds=0.2, lead_in_s=0.5, lead_in_spread_s=0.0)
CONVERT = ConvertConfig(threshold_sigma=0.03, shot_noise_rate_hz=2.0)
CONVERT_OPTIONS = ["--threshold-sigma", "0.03", "--shot-noise-hz", "2"]
SEQUENCES = ((1, 0, 2), (5, 1, 1))  # (town, first, count)
KEYS = ("town01/seq_0000", "town01/seq_0001", "town05/seq_0001")
LEAN_KEYS = ("town01/seq_0000", "town05/seq_0001")
KEPT_ARRAYS = ("t_us", "rgb", "depth", "semantic", "label_t_us", "vehicle/t_us", "vehicle/position", "actors/pose")


def _render_all(root: Path, config: RenderConfig, **kwargs) -> None:
    for town, first, n in SEQUENCES:
        render_dataset(config, root, town=town, first=first, sequences=n, progress=False, **kwargs)


@pytest.fixture(scope="module")
def plain(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("plain")
    _render_all(root, RENDER)
    convert_dataset(root, CONVERT, progress=False)
    return root


@pytest.fixture(scope="module")
def fused(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fused")
    _render_all(root, RENDER, events=CONVERT, workers=2)
    return root


@pytest.fixture(scope="module")
def lean(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("lean")
    size = ["--resolution", "64x32", "--seconds", "0.2", "--lead-in", "0.5", "--lead-in-spread", "0"]
    for town, first in (("1", "0"), ("5", "1")):
        res = CliRunner().invoke(main, ["render", "--out", str(root), "--town", town, "--first", first, *size, "--events",
                                        *CONVERT_OPTIONS], catch_exceptions=False)
        assert res.exit_code == 0, res.output
    return root


def _events(path: Path) -> tuple[dict[str, np.ndarray], dict[str, object]]:
    with h5py.File(path, "r") as f:
        arrays = {name: f[name][()] for name in ("events/x", "events/y", "events/t", "events/p", "ms_to_idx", "t_offset")}
        return arrays, {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}


def test_fused_with_frames_writes_the_same_bytes(plain, fused):
    """Both files byte for byte those of render then convert; two workers against one."""
    for key in KEYS:
        assert file_digest(fused / key / RENDER_NAME) == file_digest(plain / key / RENDER_NAME), key
        assert (fused / key / EVENTS_NAME).read_bytes() == (plain / key / EVENTS_NAME).read_bytes(), key
    plain_seqs, fused_seqs = load_manifest(plain)["sequences"], load_manifest(fused)["sequences"]
    assert {k: s["files"] for k, s in fused_seqs.items()} == {k: s["files"] for k, s in plain_seqs.items()}
    assert load_manifest(fused)["configs"]["convert"] == load_manifest(plain)["configs"]["convert"]
    assert all(fused_seqs[k]["convert"] == plain_seqs[k]["convert"] for k in KEYS)


def test_fused_without_frames_has_the_same_events(plain, lean):
    manifest = load_manifest(lean)
    for key in LEAN_KEYS:
        root = open_render(lean / key / RENDER_NAME)
        assert not has_frames(root) and "intensity" not in root and has_frames(open_render(plain / key / RENDER_NAME))
        reference = open_render(plain / key / RENDER_NAME)
        for name in KEPT_ARRAYS:  # everything but the frames is kept, unchanged
            np.testing.assert_array_equal(root[name][:], reference[name][:], err_msg=f"{key} {name}")
        got, got_attrs = _events(lean / key / EVENTS_NAME)
        want, want_attrs = _events(plain / key / EVENTS_NAME)
        assert len(want["events/t"]) > 100  # something to compare
        for name in want:
            np.testing.assert_array_equal(got[name], want[name], err_msg=f"{key} {name}")
        # made from this render.zarr, as dataset.json records it; every other attribute as convert writes it
        assert got_attrs.pop("source_sha256") == manifest["sequences"][key]["files"][RENDER_NAME]["sha256"]
        want_attrs.pop("source_sha256")
        assert got_attrs == want_attrs
    assert root.attrs["config"]["keep_frames"] is False
    assert manifest["configs"]["convert"] == load_manifest(plain)["configs"]["convert"]  # the options as convert's


def test_convert_skips_fused_sequences(fused, lean):
    for root, keys in ((fused, KEYS), (lean, LEAN_KEYS)):
        before = {key: (root / key / EVENTS_NAME).read_bytes() for key in keys}
        summary = convert_dataset(root, CONVERT, progress=False)  # verifies both files of every sequence too
        assert summary.converted == () and set(summary.skipped) == set(keys)
        assert {key: (root / key / EVENTS_NAME).read_bytes() for key in keys} == before


def test_fused_render_skips_finished_sequences_and_redoes_stale_events(lean, tmp_path):
    root = tmp_path / "lean"
    shutil.copytree(lean, root)
    lean_config = RenderConfig(**{**RENDER.to_dict(), "keep_frames": False})
    summary = render_dataset(lean_config, root, town=1, sequences=1, events=CONVERT, progress=False)
    assert summary.skipped == ("town01/seq_0000",) and summary.rendered == ()
    other = ConvertConfig(threshold_range=(0.3, 0.4))
    summary = render_dataset(lean_config, root, town=1, sequences=1, events=other, progress=False)
    assert summary.rendered == ("town01/seq_0000",)  # its events were made otherwise: rendered again
    _, attrs = _events(root / "town01/seq_0000" / EVENTS_NAME)
    assert attrs["threshold_range_low"] == 0.3
    with pytest.raises(SequenceErrors) as info:  # town 5's events are still the first settings': it cannot be remade
        convert_dataset(root, other, progress=False)
    assert set(info.value.failures) == {"town05/seq_0001"} and info.value.summary.skipped == ("town01/seq_0000",)


def test_convert_refuses_a_frameless_sequence_it_cannot_remake(lean, tmp_path):
    root = tmp_path / "lean"
    shutil.copytree(lean, root)
    before = (root / LEAN_KEYS[0] / EVENTS_NAME).read_bytes()
    with pytest.raises(SequenceErrors) as info:
        convert_dataset(root, ConvertConfig(threshold_range=(0.3, 0.4)), progress=False)
    assert set(info.value.failures) == set(LEAN_KEYS)
    message = info.value.failures[LEAN_KEYS[0]]
    assert str(root / LEAN_KEYS[0] / RENDER_NAME) in message and "without its frames" in message
    assert "made with other settings or seed" in message and "--keep-frames" in message and "--events" in message
    assert (root / LEAN_KEYS[0] / EVENTS_NAME).read_bytes() == before  # nothing touched
    (root / LEAN_KEYS[0] / EVENTS_NAME).unlink()
    with pytest.raises(SequenceErrors) as info:
        convert_dataset(root, CONVERT, progress=False)
    assert set(info.value.failures) == {LEAN_KEYS[0]} and "events.h5 is missing" in info.value.failures[LEAN_KEYS[0]]
    problems = [str(p) for p in validate_dataset(root)]
    assert any(str(root / LEAN_KEYS[0] / EVENTS_NAME) in p and "without frames" in p for p in problems), problems


def test_dropping_frames_needs_events(tmp_path):
    with pytest.raises(ConfigError, match="--keep-frames is only optional with --events"):
        render_dataset(RenderConfig(**{**RENDER.to_dict(), "keep_frames": False}), tmp_path / "d", town=1, progress=False)
    assert not (tmp_path / "d").exists()
    res = CliRunner().invoke(main, ["render", "--out", str(tmp_path / "d"), "--town", "1", "--shot-noise-hz", "2"])
    assert res.exit_code == 2 and "--shot-noise-hz" in res.output and "--events" in res.output
    assert not (tmp_path / "d").exists()


def test_tools_read_frameless_sequences(plain, lean, tmp_path):
    assert validate_dataset(lean) == []
    info = {s["key"]: s for s in dataset_info(lean)["sequences"]}
    assert info[LEAN_KEYS[0]]["frames"] == 100 and info[LEAN_KEYS[0]]["frames_kept"] is False
    assert dataset_info(plain)["sequences"][0]["frames_kept"] is True
    summary = export_eventscape(lean, tmp_path / "export")
    assert summary["sequences"] == 2 and summary["frames"] == 10
    ref = next(r for r in find_sequences(lean) if r.key == LEAN_KEYS[0])
    assert make_preview(ref, tmp_path / "preview")["frames"] == 5
    # the export is the same with or without frames
    export_eventscape(plain, tmp_path / "plain_export", splits=("test",))
    files = {name: sorted(p.relative_to(tmp_path / name) for p in (tmp_path / name / "test").rglob("*") if p.is_file())
             for name in ("export", "plain_export")}
    assert files["export"] == files["plain_export"] and files["export"]
    for path in files["export"]:
        got, want = tmp_path / "export" / path, tmp_path / "plain_export" / path
        if path.suffix == ".npz":  # a zip archive: its entries carry the time they were written
            with np.load(got) as a, np.load(want) as b:
                assert sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files), path
        else:
            assert got.read_bytes() == want.read_bytes(), path


def test_ramnet_images_with_and_without_frames(plain, lean):
    from ramnet.datasets import StreamDataset

    for key in LEAN_KEYS:
        with_frames, without = StreamDataset(plain, key, frame_rate_hz=25), StreamDataset(lean, key, frame_rate_hz=25)
        render = open_render(plain / key / RENDER_NAME)
        frame_of_label = np.searchsorted(render["t_us"][:], render["label_t_us"][:])
        assert len(without) == len(with_frames) == 4
        for i in range(len(without)):
            a, b = with_frames[i], without[i]
            assert a["has_image"] and b["has_image"]
            # the stored 500 Hz frame at the label's time, independently of how the reader gets it
            np.testing.assert_allclose(b["image"][0].numpy() * 255, render["intensity"][int(frame_of_label[i + 1])], atol=1e-3)
            for name in ("image", "events", "depth"):
                np.testing.assert_array_equal(a[name].numpy(), b[name].numpy(), err_msg=f"{key} {i} {name}")


def test_benchmark_generates_fused():
    """The profile's render config drops the frames by default; --keep-frames keeps them."""
    from benchmark.data import expected_render_config
    from benchmark.profiles import PROFILES

    spec = PROFILES["smoke"].data
    assert expected_render_config(spec)["keep_frames"] is False
    assert expected_render_config(spec, keep_frames=True) == {**expected_render_config(spec), "keep_frames": True}
    assert json.dumps(PROFILES["smoke"].to_dict()).count("keep_frames") == 0  # a run option: no training fingerprint changes
