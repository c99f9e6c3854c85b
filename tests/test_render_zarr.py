"""render.zarr format 3: every array reads back exactly through open_render and plain zarr, with and without
the gray frames; files of format 2 (written here with that format's codecs) still read; ``label_gray`` is
the kept intensity at label times."""

import shutil

import numpy as np
import pytest
import zarr
from conftest import needs_gl
from zarr.codecs import BloscCodec, BloscShuffle, TransposeCodec

from eventsim import open_render
from eventsim.errors import FormatError
from eventsim.formats.render_zarr import (ACTORS, READABLE_FORMATS, RENDER_FORMAT, VEHICLE_FIELDS, RenderWriter,
                                          gray_of_rgb, has_frames, label_gray, render_schema)
from test_render_actors import fake_table, smooth_poses

H, W, RATE, STEP = 24, 40, 500, 20  # STEP: frames per label
N_FRAMES, N_VEHICLE = 130, 260  # an incomplete last chunk of every array


def sequence_arrays(seed: int = 0) -> dict[str, np.ndarray]:
    """Every array of a small sequence, shaped as a render's: a textured scene panning by a fraction of a pixel per frame."""
    rng = np.random.default_rng(seed)
    n_labels = -(-N_FRAMES // STEP)
    yy, xx = np.mgrid[:H, :W]
    shift = 0.3 * np.arange(N_FRAMES)[:, None, None]
    texture = 120 + 60 * np.sin((xx + shift) / 3.0) * np.cos(yy / 4.0) + rng.normal(0, 1.5, (H, W))  # fine static detail
    rgb = np.clip(np.stack([texture, 0.8 * texture, 255 - texture], -1), 0, 255).astype(np.uint8)[::STEP]
    gray = np.clip(texture, 0, 255).astype(np.uint8)
    gray[::STEP] = gray_of_rgb(rgb)  # the format's rule at label times
    depth = rng.uniform(1.0, 1000.0, (n_labels, H, W)).astype(np.float32)
    depth[:, : H // 4] = 1000.0
    arrays = {"intensity": gray, "t_us": np.arange(N_FRAMES, dtype=np.int64) * (1_000_000 // RATE), "rgb": rgb, "depth": depth,
              "semantic": rng.integers(0, 23, (n_labels, H, W)).astype(np.uint8),
              "vehicle/t_us": np.arange(N_VEHICLE, dtype=np.int64) * 1000}
    arrays["label_t_us"] = arrays["t_us"][::STEP]
    for name, (dtype, trailing) in VEHICLE_FIELDS.items():
        arrays[f"vehicle/{name}"] = rng.normal(0, 3, (N_VEHICLE, *trailing)).astype(dtype)
    table = fake_table()
    arrays |= {f"{ACTORS}/id": table.ids, f"{ACTORS}/kind": table.kind, f"{ACTORS}/semantic": table.semantic,
               f"{ACTORS}/size_m": table.size_m, f"{ACTORS}/pose": smooth_poses(N_VEHICLE, len(table.ids))}
    return arrays


def write_render(path, arrays: dict[str, np.ndarray], *, frames: bool = True) -> None:
    """Through RenderWriter, in the render loop's order (every frame's time given, its image too)."""
    labels = {int(t): k for k, t in enumerate(arrays["label_t_us"])}
    with RenderWriter(path, height=H, width=W, n_frames=N_FRAMES, n_labels=len(labels), n_vehicle=N_VEHICLE,
                      attrs={"town": 1, "sequence": 0}, actors=fake_table(), frames=frames) as w:
        for m, t in enumerate(arrays["vehicle/t_us"]):
            w.add_vehicle(int(t), {name: arrays[f"vehicle/{name}"][m] for name in VEHICLE_FIELDS})
            w.add_actors(arrays[f"{ACTORS}/pose"][m])
            if m % 2 == 0:  # 1 kHz physics, 500 Hz frames
                k = m // 2
                if int(t) in labels:
                    n = labels[int(t)]
                    w.add_label(int(t), arrays["rgb"][n], arrays["depth"][n], arrays["semantic"][n])
                w.add_frame(int(t), arrays["intensity"][k])


@pytest.fixture(scope="module")
def arrays() -> dict[str, np.ndarray]:
    return sequence_arrays()


@pytest.mark.parametrize("frames", [True, False])
def test_every_array_reads_back_exactly(tmp_path, arrays, frames):
    """Through open_render and through plain zarr: the same values, dtypes and shapes as written, whatever the codecs."""
    path = tmp_path / "render.zarr"
    write_render(path, arrays, frames=frames)
    expected = {name: a for name, a in arrays.items() if frames or name != "intensity"}
    root = open_render(path)
    plain = zarr.open_group(path, mode="r")
    assert root.attrs["format"] == RENDER_FORMAT == READABLE_FORMATS[-1] == "eventsim-render/3"
    assert has_frames(root) is frames and ("intensity" in plain) is frames
    assert set(render_schema(1, 1, 1, 1, 1, 1, frames=frames)) == set(expected)
    for name, a in expected.items():
        for group in (root, plain):
            back = group[name][:]
            assert back.dtype == a.dtype and back.shape == a.shape, name
            np.testing.assert_array_equal(back, a, err_msg=name)


def test_label_gray_is_the_gray_of_each_label_with_or_without_frames(tmp_path, arrays):
    kept, frameless = tmp_path / "kept.zarr", tmp_path / "frameless.zarr"
    write_render(kept, arrays)
    write_render(frameless, arrays, frames=False)
    labels = np.array([6, 0, 3, 3])
    expected = arrays["intensity"][labels * STEP]
    for path in (kept, frameless):
        got = label_gray(open_render(path), labels)
        assert got.dtype == np.uint8 and got.shape == (4, H, W)
        np.testing.assert_array_equal(got, expected)
    assert label_gray(open_render(kept), np.array([], np.int64)).shape == (0, H, W)


def test_gray_of_rgb_is_bt601_in_fixed_point():
    """An independent reference: OpenCV's 14-bit fixed point weights, rounded; a stack converts as its images."""
    rgb = np.random.default_rng(1).integers(0, 256, (3, 7, 9, 3)).astype(np.uint8)
    r, g, b = (rgb[..., c].astype(np.int64) for c in range(3))
    reference = ((4899 * r + 9617 * g + 1868 * b + (1 << 13)) >> 14).astype(np.uint8)
    np.testing.assert_array_equal(gray_of_rgb(rgb), reference)
    np.testing.assert_array_equal(gray_of_rgb(rgb[1]), reference[1])


def test_frameless_writer_records_the_frame_clock_only(tmp_path, arrays):
    write_render(tmp_path / "render.zarr", arrays, frames=False)
    root = open_render(tmp_path / "render.zarr")
    np.testing.assert_array_equal(root["t_us"][:], arrays["t_us"])
    assert root.attrs["frames"] is False and "intensity" not in root


def _format2(path, arrays: dict[str, np.ndarray]) -> None:
    """A file as format 2's writer laid it out: Blosc zstd-1 byte shuffle, poses time-fastest bit-shuffled, no ``frames``."""
    root = zarr.open_group(path, mode="w", zarr_format=3)
    root.attrs.update({"format": "eventsim-render/2", "town": 1, "sequence": 0})
    root.create_group("vehicle")
    root.create_group(ACTORS).attrs.update({"kinds": {"0": "car", "1": "pedestrian"}})
    blosc = BloscCodec(cname="zstd", clevel=1, shuffle=BloscShuffle.shuffle)
    for name, a in arrays.items():
        rows = {"intensity": 50, f"{ACTORS}/pose": 1000}.get(name, 5 if a.ndim >= 3 else 10_000)
        codecs = {"compressors": (blosc,)}
        if name == f"{ACTORS}/pose":
            codecs = {"filters": (TransposeCodec(order=(1, 2, 0)),),
                      "compressors": (BloscCodec(cname="zstd", clevel=1, shuffle=BloscShuffle.bitshuffle),)}
        chunks = (rows, *(max(1, n) for n in a.shape[1:]))
        arr = root.create_array(name, shape=a.shape, dtype=a.dtype, chunks=chunks, fill_value=0, **codecs)
        arr[:] = a


def test_format_2_files_read_as_before(tmp_path, arrays):
    path = tmp_path / "render.zarr"
    _format2(path, arrays)
    root = open_render(path)
    assert has_frames(root)
    for name, a in arrays.items():
        np.testing.assert_array_equal(root[name][:], a, err_msg=name)
    np.testing.assert_array_equal(label_gray(root, np.arange(len(arrays["label_t_us"]))), arrays["intensity"][::STEP])


def test_the_gray_stream_stores_in_a_fraction_of_format_2s_bytes(tmp_path, arrays):
    """Time-last deltas: frames that pan by a fraction of a pixel cost far less than each frame on its own."""
    write_render(tmp_path / "3.zarr", arrays)
    _format2(tmp_path / "2.zarr", arrays)
    size = {v: sum(p.stat().st_size for p in (tmp_path / f"{v}.zarr" / "intensity").rglob("c/**/*") if p.is_file()) for v in (2, 3)}
    assert size[3] < 0.6 * size[2], size


@pytest.mark.parametrize("change, words", [
    (lambda g: g.attrs.__delitem__("frames"), "frames attribute is None, expected true or false"),
    (lambda g: g.attrs.update({"frames": "no"}), "frames attribute is 'no', expected true or false"),
    (lambda g: g.attrs.update({"frames": False}), "has an intensity array but its frames attribute says the frames were not kept"),
])
def test_a_frames_attribute_that_disagrees_is_refused(tmp_path, arrays, change, words):
    path = tmp_path / "render.zarr"
    write_render(path, arrays)
    change(zarr.open_group(path, mode="r+"))
    with pytest.raises(FormatError, match=words):
        open_render(path)


def test_a_frameless_file_missing_its_clock_is_refused(tmp_path, arrays):
    path = tmp_path / "render.zarr"
    write_render(path, arrays, frames=False)
    zarr.open_group(path, mode="r+").attrs.update({"frames": True})
    with pytest.raises(FormatError, match="array 'intensity' is missing"):
        open_render(path)
    zarr.open_group(path, mode="r+").attrs.update({"frames": False})
    shutil.rmtree(path / "t_us")
    with pytest.raises(FormatError, match="array 't_us' is missing"):
        open_render(path)


@needs_gl
def test_label_gray_equals_the_rendered_intensity(tmp_path):
    """On a real render with frames: the gray the reader computes from rgb is the frame the render loop stored."""
    from eventsim.render.config import RenderConfig
    from eventsim.render.sequence import render_sequence

    path = render_sequence(root=str(tmp_path), town=1, index=0, master_seed=0,
                           config=RenderConfig(width=64, height=32, seconds=0.1).to_dict())
    root = open_render(path)
    step = root.attrs["render_rate_hz"] // root.attrs["label_rate_hz"]
    n_labels = root["label_t_us"].shape[0]
    np.testing.assert_array_equal(label_gray(root, np.arange(n_labels)), root["intensity"][::step])
