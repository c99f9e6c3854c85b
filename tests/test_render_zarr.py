"""render.zarr format 4: every array reads back through open_render and plain zarr, with and without the gray
frames, exactly but for depth, which reads back rounded to 13 mantissa bits (checked against a plain
reference of that rounding and against its bound, the sky exact); files of formats 2 and 3 (written here
with those formats' codecs) still read, depth exactly; ``label_gray`` is the kept intensity at label times."""

import math
import shutil

import numpy as np
import pytest
import zarr
from conftest import needs_gl
from zarr.codecs import BloscCodec, BloscShuffle, TransposeCodec, ZstdCodec
from zarr.codecs.numcodecs import Delta

from eventsim import open_render
from eventsim.errors import FormatError
from eventsim.formats.render_zarr import (ACTORS, DEPTH_KEEPBITS, DEPTH_REL_ERROR, READABLE_FORMATS, RENDER_FORMAT, VEHICLE_FIELDS,
                                          RenderWriter, depth_rel_error, gray_of_rgb, has_frames, label_gray, render_schema)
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


def write_render(path, arrays: dict[str, np.ndarray], *, frames: bool = True, max_depth_m: float = 1000.0) -> None:
    """Through RenderWriter, in the render loop's order (every frame's time given, its image too)."""
    labels = {int(t): k for k, t in enumerate(arrays["label_t_us"])}
    with RenderWriter(path, height=H, width=W, n_frames=N_FRAMES, n_labels=len(labels), n_vehicle=N_VEHICLE,
                      attrs={"town": 1, "sequence": 0, "max_depth_m": max_depth_m}, actors=fake_table(), frames=frames) as w:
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


def rounded_reference(depth: np.ndarray, keepbits: int = DEPTH_KEEPBITS) -> np.ndarray:
    """Each value rounded to ``keepbits`` mantissa bits, to nearest with ties to even, one at a time in plain Python.

    math.frexp gives d = m 2^e with 0.5 <= m < 1; m 2^(keepbits + 1) is exact in a double, and
    Python's round() rounds half to even: the rounding the format documents, written without its codec.
    """
    out = []
    for d in np.asarray(depth, np.float32).ravel().tolist():
        if d == 0 or not math.isfinite(d):
            out.append(d)
            continue
        m, e = math.frexp(d)
        out.append(math.ldexp(round(math.ldexp(m, keepbits + 1)), e - keepbits - 1))
    return np.array(out, np.float32).reshape(np.shape(depth))


@pytest.mark.parametrize("frames", [True, False])
def test_every_array_reads_back(tmp_path, arrays, frames):
    """Through open_render and through plain zarr: the same dtypes and shapes as written, every value exact but depth's,
    which is the plain reference's rounding of it, within DEPTH_REL_ERROR, the sky exact."""
    path = tmp_path / "render.zarr"
    write_render(path, arrays, frames=frames)
    expected = {name: a for name, a in arrays.items() if frames or name != "intensity"}
    root = open_render(path)
    plain = zarr.open_group(path, mode="r")
    assert root.attrs["format"] == RENDER_FORMAT == READABLE_FORMATS[-1] == "eventsim-render/4"
    assert depth_rel_error(root) == root.attrs["depth_rel_error"] == DEPTH_REL_ERROR == 2.0**-14
    assert has_frames(root) is frames and ("intensity" in plain) is frames
    assert set(render_schema(1, 1, 1, 1, 1, 1, frames=frames)) == set(expected)
    for name, a in expected.items():
        for group in (root, plain):
            back = group[name][:]
            assert back.dtype == a.dtype and back.shape == a.shape, name
            if name == "depth":
                np.testing.assert_array_equal(back, rounded_reference(a))
                assert np.all(np.abs(back.astype(np.float64) - a) <= DEPTH_REL_ERROR * a)
                np.testing.assert_array_equal(back[a == 1000.0], 1000.0)
            else:
                np.testing.assert_array_equal(back, a, err_msg=name)


def test_depth_rounding_keeps_its_bound_and_the_sky_over_every_range(tmp_path, arrays):
    """Values from 1 mm to the far limit, exact halfway cases and values just under max_depth_m: within 2^-14 relative,
    never above max_depth_m, max_depth_m (the sky) and values with few mantissa bits exact, order kept."""
    n_labels = len(arrays["label_t_us"])
    rng = np.random.default_rng(5)
    depth = np.exp(rng.uniform(np.log(1e-3), np.log(1000.0), (n_labels, H, W))).astype(np.float32)
    quantum = np.float32(2.0 ** (9 - DEPTH_KEEPBITS))  # between 512 and 1024 m
    special = np.array([1000.0, 1000.0 - quantum / 2, 1000.0 - quantum / 2 - quantum / 8, 999.99, 999.9, 512.0 + quantum / 2,
                        512.0 + 3 * quantum / 2, 10.0, 20.0, 30.0, 80.0, 0.5, np.nextafter(np.float32(1000.0), np.float32(0))],
                       np.float32)
    depth.reshape(-1)[: len(special)] = special
    path = tmp_path / "render.zarr"
    write_render(path, {**arrays, "depth": depth})
    back = open_render(path)["depth"][:]
    np.testing.assert_array_equal(back, rounded_reference(depth))
    rel = np.abs(back.astype(np.float64) - depth) / depth
    assert rel.max() <= DEPTH_REL_ERROR and rel.max() > DEPTH_REL_ERROR / 2  # the bound holds and is nearly reached
    assert back.max() == 1000.0 and np.all(back > 0)
    b = back.reshape(-1)[: len(special)]
    assert b[0] == b[1] == 1000.0  # a tie rounds to the even neighbour, 1000 itself
    assert b[2] < 1000.0 and b[5] == 512.0 and b[6] == 512.0 + 2 * quantum  # ties to even, both ways
    np.testing.assert_array_equal(b[7:12], special[7:12])  # few mantissa bits: exact
    order = np.argsort(depth, axis=None, kind="stable")
    assert np.all(np.diff(back.reshape(-1)[order]) >= 0)  # rounding never reorders values


def test_a_max_depth_the_rounding_would_move_keeps_depth_lossless(tmp_path, arrays):
    """333.3 m has more than 13 mantissa bits: rounded, the sky would no longer read max_depth_m, so depth is stored exactly."""
    sky = np.float32(333.3)
    depth = np.minimum(arrays["depth"], sky)
    path = tmp_path / "render.zarr"
    write_render(path, {**arrays, "depth": depth}, max_depth_m=333.3)
    root = open_render(path)
    assert depth_rel_error(root) == 0.0
    np.testing.assert_array_equal(root["depth"][:], depth)
    assert (root["depth"][:] == sky).any()


def test_depth_and_rgb_chains_are_recorded_in_zarr_json(tmp_path, arrays):
    """The codecs are in each array's metadata, so any zarr-python with numcodecs reads them without eventsim."""
    path = tmp_path / "render.zarr"
    write_render(path, arrays)
    plain = zarr.open_group(path, mode="r")
    depth = [c.to_dict() for c in plain["depth"].metadata.codecs]
    rgb = [c.to_dict() for c in plain["rgb"].metadata.codecs]
    assert depth[0] == {"name": "numcodecs.bitround", "configuration": {"keepbits": DEPTH_KEEPBITS}}
    assert rgb[0]["name"] == "numcodecs.delta" and rgb[-1]["name"] == "zstd"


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


def _format3(path, arrays: dict[str, np.ndarray], *, frames: bool = True) -> None:
    """A file as format 3's writer laid it out: lossless depth (Blosc zstd 3, byte shuffle), rgb and semantic zstd 9, no delta on rgb."""
    root = zarr.open_group(path, mode="w", zarr_format=3)
    root.attrs.update({"format": "eventsim-render/3", "town": 1, "sequence": 0, "frames": frames, "max_depth_m": 1000.0})
    root.create_group("vehicle")
    root.create_group(ACTORS).attrs.update({"kinds": {"0": "car", "1": "pedestrian"}})
    blosc1 = BloscCodec(cname="zstd", clevel=1, shuffle=BloscShuffle.shuffle)
    layouts = {"intensity": {"filters": (TransposeCodec(order=(1, 2, 0)), Delta(dtype="|u1")), "compressors": (ZstdCodec(level=1),)},
               "rgb": {"compressors": (ZstdCodec(level=9),)}, "semantic": {"compressors": (ZstdCodec(level=9),)},
               "depth": {"compressors": (BloscCodec(cname="zstd", clevel=3, shuffle=BloscShuffle.shuffle),)},
               f"{ACTORS}/pose": {"filters": (TransposeCodec(order=(1, 2, 0)),),
                                  "compressors": (BloscCodec(cname="zstd", clevel=1, shuffle=BloscShuffle.bitshuffle),)}}
    for name, a in arrays.items():
        if name == "intensity" and not frames:
            continue
        rows = {"intensity": 50, f"{ACTORS}/pose": 1000}.get(name, 5 if a.ndim >= 3 else 10_000)
        chunks = (rows, *(max(1, n) for n in a.shape[1:]))
        arr = root.create_array(name, shape=a.shape, dtype=a.dtype, chunks=chunks, fill_value=0,
                                **layouts.get(name, {"compressors": (blosc1,)}))
        arr[:] = a


@pytest.mark.parametrize("frames", [True, False])
def test_format_3_files_read_as_before(tmp_path, arrays, frames):
    """Every array of a format 3 file exactly as written, depth too (that format stored it lossless); its frames attribute holds."""
    path = tmp_path / "render.zarr"
    _format3(path, arrays, frames=frames)
    root = open_render(path)
    assert root.attrs["format"] == "eventsim-render/3" and has_frames(root) is frames
    assert depth_rel_error(root) == 0.0
    for name, a in arrays.items():
        if frames or name != "intensity":
            np.testing.assert_array_equal(root[name][:], a, err_msg=name)
    np.testing.assert_array_equal(label_gray(root, np.arange(len(arrays["label_t_us"]))), arrays["intensity"][::STEP])


def test_format_4_stores_depth_in_fewer_bytes_than_format_3(tmp_path, arrays):
    """On a smooth depth field (a tilted plane) the rounded depth is smaller than format 3's lossless one (at 24x40 the
    chunk headers weigh: 0.6x; on 512x256 renders 0.07-0.13x, perf/bench_storage.py)."""
    yy, xx = np.mgrid[:H, :W]
    n_labels = len(arrays["label_t_us"])
    plane = (1.5 * H / (yy + 1.0) * (1.0 + 0.01 * xx))[None].repeat(n_labels, 0) * (1 + 0.02 * np.arange(n_labels))[:, None, None]
    smooth = {**arrays, "depth": np.minimum(plane, 1000.0).astype(np.float32)}
    write_render(tmp_path / "4.zarr", smooth)
    _format3(tmp_path / "3.zarr", smooth)
    size = {v: sum(p.stat().st_size for p in (tmp_path / f"{v}.zarr" / "depth").rglob("c/**/*") if p.is_file()) for v in (3, 4)}
    assert size[4] < 0.75 * size[3], size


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
