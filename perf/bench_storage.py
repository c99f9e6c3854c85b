"""Storage of render.zarr and events.h5 per second of driving, and the layouts each array could use
(docs/FORMAT.md, "Storage").

Usage:
    .venv/bin/python perf/bench_storage.py --out /tmp/x14/layout              # renders once, then measures
    .venv/bin/python perf/bench_storage.py --out DIR --seconds 2 --repeats 5 --json DIR/storage.json
    .venv/bin/python perf/bench_storage.py --out DIR --skip-convert           # sizes and read speeds only
    .venv/bin/python perf/bench_storage.py --out DIR --seconds 6 --formats-only --sequences 1:0 1:1 2:0 2:1 3:0 3:1 5:0 5:1
                                                       # format 3 against 4 on docs/SCALING.md's sequences, and their means

Renders town 1 (sequence 0) and town 5 (sequence 1, the test area), or the --sequences given, with
today's render defaults at 512x256 into OUT/renders once (a later run reuses them), depth kept
lossless there so that every depth chain starts from the rendered values, then reports
(--formats-only: only the formats' own layouts, no convert timings):

  stored     MB per second of driving of every array as the render wrote it, and of events.h5
             (``eventsim convert``'s defaults) beside it;
  layouts    for intensity, rgb, depth and semantic, each candidate codec chain, the formats' own
             among them ("format 3", "format 4": the writer's): MB per second of driving, CPU
             seconds to encode and to decode one chunk; every lossless chain checked to read back
             exactly, every bounded one (depth rounded to k mantissa bits) checked against its
             bound, its largest relative error printed; beside them depth as uint16 codes of log
             depth, the alternative to rounding a reader would have to decode;
  events     for events.h5, each candidate set of HDF5 filters (one per dataset: x, y, t, p) written
             from the same events: MB per second of driving, bytes per event of each dataset, CPU
             ns per event to encode, and to read through the project's reader
             (``EventsReader.slice`` of the whole file, and ``read_events`` of every 50 ms window,
             the file opened for each as a training sample does), every copy checked to read the
             same events;
  convert    for each intensity layout, render.zarr -> events.h5 through ``convert_sequence``
             (zarr decode included; the command's start-up is not, it does not depend on the
             layout), CPU and wall seconds, repeats interleaved so the machine's load falls on
             every layout alike; the events files must be byte-identical across layouts;
  summary    format 3 against format 4 on the same renders, per array, with and without frames, and
             with several sequences their mean per second of driving.

Every render.zarr candidate reads with zarr and numcodecs alone (zarr's own codecs, or ``numcodecs.*``
ones, which zarr warns are outside the zarr 3 specification); every events.h5 candidate with h5py
and hdf5plugin (gzip and the shuffle: h5py alone). CPU time is the figure to compare: it counts the
codec threads and is not inflated by other tenants.
"""

import argparse
import ctypes.util
import hashlib
import json
import logging
import os
import shutil
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

from eventsim.gl import configure_gl

configure_gl()

import h5py  # noqa: E402
import hdf5plugin  # noqa: E402
import numpy as np  # noqa: E402
import zarr  # noqa: E402
from zarr.codecs import BloscCodec, BloscShuffle, TransposeCodec, ZstdCodec  # noqa: E402
from zarr.errors import ZarrUserWarning  # noqa: E402

from eventsim.convert.config import ConvertConfig  # noqa: E402
from eventsim.convert.sequence import convert_sequence  # noqa: E402
from eventsim.formats import events_h5  # noqa: E402
from eventsim.formats.events_h5 import EVENT_FIELDS, EVENTS_NAME, EventsReader, read_events  # noqa: E402
from eventsim.formats.manifest import sequence_key  # noqa: E402
from eventsim.formats import render_zarr  # noqa: E402
from eventsim.formats.render_zarr import DEPTH_REL_ERROR, RENDER_NAME, _codecs, depth_rel_error, open_render  # noqa: E402
from eventsim.render.config import RenderConfig  # noqa: E402
from eventsim.render.sequence import render_sequence  # noqa: E402
from eventsim.seeds import STAGE_CONVERT, sequence_seed  # noqa: E402

# --- constants
SEQUENCES = ((1, 0), (5, 1))  # town 1; town 5's test area
MASTER_SEED = 0
LABEL_ARRAYS = ("rgb", "depth", "semantic")
WINDOW_US = 50_000  # the events read per training sample's grid, about


def _blosc(clevel: int = 1, shuffle: BloscShuffle = BloscShuffle.shuffle, blocksize: int = 0) -> BloscCodec:
    return BloscCodec(cname="zstd", clevel=clevel, shuffle=shuffle, blocksize=blocksize)


def _delta(dtype: str) -> Any:
    from zarr.codecs.numcodecs import Delta

    with warnings.catch_warnings():  # "not in the zarr 3 specification": the reason it is weighed, reported in the docstring
        warnings.simplefilter("ignore", ZarrUserWarning)
        return Delta(dtype=dtype)


def _numcodec(name: str, **config: Any) -> Any:
    """zarr's wrapper of a numcodecs codec (``Delta``, ``BitRound``, ``Shuffle``), its "not in the specification" warning silenced."""
    import zarr.codecs.numcodecs as wrappers

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ZarrUserWarning)
        return getattr(wrappers, name)(**config)


def _time_last(ndim: int) -> TransposeCodec:
    """Time (the first axis) last: a pixel's samples lie side by side for the codecs after it."""
    return TransposeCodec(order=(*range(1, ndim), 0))


def intensity_layouts(frames: int) -> dict[str, dict[str, Any]]:
    """Candidate chains for the gray stream (T, H, W) uint8: name -> create_array keywords."""
    t_last = _time_last(3)
    noshuffle, bit = BloscShuffle.noshuffle, BloscShuffle.bitshuffle
    return {
        "blosc-zstd1 (format 2)": {"compressors": (_blosc(),), "chunks": frames},
        "format 3 = 4": {**_codecs("intensity"), "chunks": frames},  # the writer's own choice
        "zstd3": {"compressors": (ZstdCodec(level=3),), "chunks": frames},
        "T-last blosc-zstd1 bitshuffle": {"filters": (t_last,), "compressors": (_blosc(shuffle=bit),), "chunks": frames},
        "T-last zstd3": {"filters": (t_last,), "compressors": (ZstdCodec(level=3),), "chunks": frames},
        "T-last delta blosc-zstd1": {"filters": (t_last, _delta("u1")), "compressors": (_blosc(shuffle=noshuffle),), "chunks": frames},
        "T-last delta blosc-zstd1 bitshuffle": {"filters": (t_last, _delta("u1")), "compressors": (_blosc(shuffle=bit),), "chunks": frames},
        "T-last delta blosc-zstd3": {"filters": (t_last, _delta("u1")), "compressors": (_blosc(3, noshuffle),), "chunks": frames},
        "T-last delta blosc-zstd3 bitshuffle": {"filters": (t_last, _delta("u1")), "compressors": (_blosc(3, bit),), "chunks": frames},
        "T-last delta zstd1": {"filters": (t_last, _delta("u1")), "compressors": (ZstdCodec(level=1),), "chunks": frames},
        "T-last delta zstd3": {"filters": (t_last, _delta("u1")), "compressors": (ZstdCodec(level=3),), "chunks": frames},
        "T-last delta zstd6": {"filters": (t_last, _delta("u1")), "compressors": (ZstdCodec(level=6),), "chunks": frames},
        "T-last delta zstd3, 100 frames": {"filters": (t_last, _delta("u1")), "compressors": (ZstdCodec(level=3),), "chunks": 2 * frames},
    }


# Each format's own chain for the label arrays (format 4's is the writer's: _codecs).
FORMAT_3_LABELS = {"rgb": {"compressors": (ZstdCodec(level=9),)}, "semantic": {"compressors": (ZstdCodec(level=9),)},
                   "depth": {"compressors": (_blosc(3),)}}


def label_layouts(name: str, labels: int) -> dict[str, dict[str, Any]]:
    """Candidate chains for a label array (N, H, W[, 3]): name -> create_array keywords.

    A depth chain that rounds (``bitround``) carries ``rel_error``, the bound it must keep.
    """
    bit = BloscShuffle.bitshuffle
    ndim = 4 if name == "rgb" else 3
    layouts = {
        "blosc-zstd1 (format 2)": {"compressors": (_blosc(),), "chunks": labels},
        "format 3": {**FORMAT_3_LABELS[name], "chunks": labels},
        "format 4": {**_codecs(name, 1000.0), "chunks": labels},  # the writer's own choice
        "zstd3": {"compressors": (ZstdCodec(level=3),), "chunks": labels},
    }
    if ndim == 4:
        planar = TransposeCodec(order=(0, 3, 1, 2))  # colour planes apart: each channel's smooth regions on their own
        columns = TransposeCodec(order=(0, 3, 2, 1))  # ... and column-major: a delta is PNG's "Up"
        delta = _delta("u1")
        layouts |= {
            "zstd12": {"compressors": (ZstdCodec(level=12),), "chunks": labels},
            "zstd19": {"compressors": (ZstdCodec(level=19),), "chunks": labels},
            "zstd9, 25 labels": {"compressors": (ZstdCodec(level=9),), "chunks": 5 * labels},
            "planar zstd9": {"filters": (planar,), "compressors": (ZstdCodec(level=9),), "chunks": labels},
            "planar delta zstd9 (PNG Sub)": {"filters": (planar, delta), "compressors": (ZstdCodec(level=9),), "chunks": labels},
            "planar delta zstd19": {"filters": (planar, delta), "compressors": (ZstdCodec(level=19),), "chunks": labels},
            "columns delta zstd9 (PNG Up)": {"filters": (columns, delta), "compressors": (ZstdCodec(level=9),), "chunks": labels},
            "planar delta blosc-zstd3 bitshuffle": {"filters": (planar, delta), "compressors": (_blosc(3, bit),), "chunks": labels},
            "delta zstd5": {"filters": (delta,), "compressors": (ZstdCodec(level=5),), "chunks": labels},
            "delta zstd12": {"filters": (delta,), "compressors": (ZstdCodec(level=12),), "chunks": labels},
            "delta zstd19": {"filters": (delta,), "compressors": (ZstdCodec(level=19),), "chunks": labels},
            "delta delta zstd9": {"filters": (delta, delta), "compressors": (ZstdCodec(level=9),), "chunks": labels},
            "delta zstd9, 25 labels": {"filters": (delta,), "compressors": (ZstdCodec(level=9),), "chunks": 5 * labels},
            "T-last delta zstd9": {"filters": (_time_last(4), delta), "compressors": (ZstdCodec(level=9),), "chunks": labels},
        }
    elif name == "depth":
        layouts["format 4"]["rel_error"] = DEPTH_REL_ERROR
        big_block = 4 << 20  # one Blosc block per chunk at 512x256
        layouts |= {
            "blosc-zstd3 bitshuffle": {"compressors": (_blosc(3, bit),), "chunks": labels},
            "blosc-zstd3 bitshuffle, 25 labels": {"compressors": (_blosc(3, bit),), "chunks": 5 * labels},
        }
        for keep in (11, 12, 13, 14):
            rnd = {"filters": (_numcodec("BitRound", keepbits=keep),), "rel_error": 2.0 ** -(keep + 1), "chunks": labels}
            layouts[f"bitround{keep} blosc-zstd4 shuffle 4 MiB blocks"] = {**rnd, "compressors": (_blosc(4, blocksize=big_block),)}
            if keep != 13:
                continue
            shuffle = _numcodec("Shuffle", elementsize=4)
            as_int = _numcodec("Delta", dtype="<i4")  # the rounded floats' bits as int32: the difference from the pixel before
            layouts |= {
                "bitround13 blosc-zstd3 shuffle": {**rnd, "compressors": (_blosc(3),)},
                "bitround13 blosc-zstd5 shuffle": {**rnd, "compressors": (_blosc(5),)},
                "bitround13 blosc-zstd3 bitshuffle": {**rnd, "compressors": (_blosc(3, bit),)},
                "bitround13 blosc-zstd5 shuffle 4 MiB blocks": {**rnd, "compressors": (_blosc(5, blocksize=big_block),)},
                "bitround13 shuffle zstd9": {**rnd, "compressors": (shuffle, ZstdCodec(level=9))},
                "bitround13 shuffle zstd15": {**rnd, "compressors": (shuffle, ZstdCodec(level=15))},
                "bitround13 int-delta zstd5": {**rnd, "filters": (*rnd["filters"], as_int), "compressors": (ZstdCodec(level=5),)},
                "bitround13 int-delta zstd9": {**rnd, "filters": (*rnd["filters"], as_int), "compressors": (ZstdCodec(level=9),)},
                "bitround13 int-delta shuffle zstd9": {**rnd, "filters": (*rnd["filters"], as_int), "compressors": (shuffle, ZstdCodec(level=9))},
                "bitround13 blosc-zstd4 shuffle 4 MiB blocks, 25 labels": {**rnd, "compressors": (_blosc(4, blocksize=big_block),),
                                                                           "chunks": 5 * labels},
            }
    else:
        layouts["delta zstd3"] = {"filters": (_delta("u1"),), "compressors": (ZstdCodec(level=3),), "chunks": labels}
    return layouts


def log_depth_codes(depth: np.ndarray, max_depth_m: float = 1000.0, near_m: float = 0.01) -> tuple[np.ndarray, float]:
    """The alternative weighed against bit rounding: uint16 codes of log depth over [near_m, max_depth_m), 65535 for
    max_depth_m (exact); a reader would decode them itself (plain zarr would give codes, not metres). Returns the codes and
    their largest relative error on ``depth``."""
    lo, hi = np.log(near_m), np.log(max_depth_m)
    step = (hi - lo) / 65534
    codes = np.where(depth >= max_depth_m, 65535, np.clip(np.rint((np.log(depth) - lo) / step), 0, 65534)).astype(np.uint16)
    back = np.where(codes == 65535, max_depth_m, np.exp(lo + codes * step))
    return codes, float((np.abs(back - depth) / depth).max())


def log_depth_layouts(labels: int) -> dict[str, dict[str, Any]]:
    """Chains for the uint16 log-depth codes (lossless on the codes)."""
    delta = _delta("<u2")
    return {
        "log16 blosc-zstd3 shuffle": {"compressors": (_blosc(3),), "chunks": labels},
        "log16 delta zstd5": {"filters": (delta,), "compressors": (ZstdCodec(level=5),), "chunks": labels},
        "log16 delta zstd9": {"filters": (delta,), "compressors": (ZstdCodec(level=9),), "chunks": labels},
        "log16 delta blosc-zstd4 shuffle 4 MiB blocks": {"filters": (delta,), "compressors": (_blosc(4, blocksize=4 << 20),),
                                                         "chunks": labels},
    }


def stored_bytes(path: Path) -> int:
    """Bytes of an array's or group's chunks and metadata (what it takes on disk, before block rounding)."""
    return sum(p.stat().st_size for p in Path(path).rglob("*") if p.is_file())


def write_array(path: Path, data: np.ndarray, layout: dict[str, Any]) -> tuple[zarr.Array, float]:
    """``data`` as a zarr array at ``path`` with ``layout``; return it and the CPU seconds to encode."""
    keywords = {k: v for k, v in layout.items() if k not in ("chunks", "rel_error")}
    chunks = (min(layout["chunks"], max(1, len(data))), *data.shape[1:])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ZarrUserWarning)
        arr = zarr.create_array(path, shape=data.shape, dtype=data.dtype, chunks=chunks, fill_value=0, overwrite=True, **keywords)
        cpu = time.process_time()
        arr[:] = data
        return arr, time.process_time() - cpu


def decode_seconds(arr: zarr.Array, repeats: int) -> float:
    """Median CPU seconds to read one chunk, from reading the whole array; checks nothing (the caller compares)."""
    n_chunks = -(-arr.shape[0] // arr.chunks[0])
    runs = []
    for _ in range(repeats):
        cpu = time.process_time()
        arr[:]
        runs.append((time.process_time() - cpu) / n_chunks)
    return statistics.median(runs)


def read_back_error(name: str, label: str, back: np.ndarray, data: np.ndarray, rel_error: float | None) -> float:
    """The largest relative error of ``back`` against ``data``; raise if a lossless chain differs or a bounded one breaks its bound."""
    if rel_error is None:
        if not np.array_equal(back, data):
            raise AssertionError(f"{name} {label}: does not read back exactly")
        return 0.0
    exact = data.astype(np.float64)
    err = np.abs(back.astype(np.float64) - exact)
    top = data.max()  # the sky: max_depth_m, which must read back exactly, and nothing above it
    if (err > rel_error * np.abs(exact)).any() or (back > top).any() or (back[data == top] != top).any():
        raise AssertionError(f"{name} {label}: breaks its bound {rel_error:.2e} (largest relative error {(err / exact).max():.2e}) "
                             "or moves the largest value")
    return float((err / exact).max())


def measure_layouts(name: str, data: np.ndarray, layouts: dict[str, dict[str, Any]], scratch: Path, seconds: float,
                    repeats: int) -> list[dict[str, Any]]:
    """Each layout of one array: MB per second of driving, encode and per-chunk decode CPU seconds; round trip checked."""
    rows = []
    for label, layout in layouts.items():
        path = scratch / name / label.replace(" ", "_").replace(",", "").replace("(", "").replace(")", "")
        arr, encode_cpu = write_array(path, data, layout)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ZarrUserWarning)
            back = zarr.open_array(path, mode="r")
            error = read_back_error(name, label, back[:], data, layout.get("rel_error"))
            size = stored_bytes(path)
            rows.append({"array": name, "layout": label, "mb_s": size / seconds / 1e6, "ratio": data.nbytes / size,
                         "encode_cpu_s": encode_cpu, "decode_chunk_cpu_s": decode_seconds(back, repeats), "chunk_rows": arr.chunks[0],
                         "max_rel_error": error})
        shutil.rmtree(path)
    return rows


def events_layouts() -> dict[str, dict[str, dict[str, Any]]]:
    """Candidate HDF5 filters for events.h5: name -> dataset (x, y, t, p) -> create_dataset keywords.

    DSEC's layout fixes the datasets and their dtypes (and t as µs, not differences); the filters are free.
    """
    blosc, zstd = hdf5plugin.Blosc, hdf5plugin.Zstd

    def every(**kw: Any) -> dict[str, dict[str, Any]]:
        return {name: dict(kw) for name in EVENT_FIELDS}

    def bl(level: int, shuffle: int) -> dict[str, Any]:
        return dict(blosc(cname="zstd", clevel=level, shuffle=shuffle))

    layouts = {
        "format 3 (blosc-zstd1 shuffle)": every(**bl(1, blosc.SHUFFLE)),
        "format 4 (the writer's)": {name: dict(events_h5._COMPRESSION[name]) for name in EVENT_FIELDS},
        "blosc-zstd1 bitshuffle": every(**bl(1, blosc.BITSHUFFLE)),
    }
    for level in (3, 5, 9):
        layouts[f"blosc-zstd{level} shuffle"] = every(**bl(level, blosc.SHUFFLE))
        layouts[f"blosc-zstd{level} bitshuffle"] = every(**bl(level, blosc.BITSHUFFLE))
    mixed = {name: dict(events_h5._COMPRESSION[name]) for name in EVENT_FIELDS}
    layouts["format 4 at blosc-zstd5"] = {name: {**kw, "compression_opts": (*kw["compression_opts"][:4], 5, *kw["compression_opts"][5:])}
                                          for name, kw in mixed.items()}
    layouts["format 4, t blosc-zstd9 shuffle"] = {**mixed, "t": bl(9, blosc.SHUFFLE)}
    layouts["blosc-lz4hc9 bitshuffle"] = every(**blosc(cname="lz4hc", clevel=9, shuffle=blosc.BITSHUFFLE))
    for level in (3, 9, 19):
        layouts[f"zstd{level} + shuffle"] = every(**zstd(clevel=level), shuffle=True)
    layouts["gzip6 + shuffle (h5py alone)"] = every(compression="gzip", compression_opts=6, shuffle=True)
    layouts["lzf + shuffle (h5py alone)"] = every(compression="lzf", shuffle=True)
    layouts["blosc2-zstd5 bitshuffle"] = every(**hdf5plugin.Blosc2(cname="zstd", clevel=5, filters=hdf5plugin.Blosc2.BITSHUFFLE))
    return layouts


def libzstd_stable(source: Path, label: str, scratch: Path) -> bool | None:
    """Whether layout ``label`` writes the same bytes with the system libzstd loaded first (as Mesa's GL does in a render
    worker) as with hdf5plugin's own copy; None where there is no system libzstd. Two fresh processes, without GL."""
    system = ctypes.util.find_library("zstd")
    if not system:
        return None
    files = []
    for extra in ({}, {"LD_PRELOAD": system}):
        dest = scratch / f"stable{len(files)}.h5"
        subprocess.run([sys.executable, __file__, "--copy-events", str(source), str(dest), label], check=True,
                       env={**os.environ, **extra})
        files.append(dest.read_bytes())
        dest.unlink()
    return files[0] == files[1]


def copy_events(source: Path, dest: Path, label: str) -> None:
    """``source``'s events again at ``dest`` with layout ``label`` (the --copy-events mode of libzstd_stable)."""
    with h5py.File(source, "r") as f:
        events = {name: f[f"events/{name}"][:] for name in EVENT_FIELDS}
    _copy_events(source, dest, events, events_layouts()[label])


def _copy_events(source: Path, dest: Path, events: dict[str, np.ndarray], filters: dict[str, dict[str, Any]]) -> float:
    """``source``'s events file again at ``dest`` with ``filters`` for its event datasets; the CPU seconds of writing them."""
    with h5py.File(source, "r") as f, h5py.File(dest, "w") as g:
        for key, value in f.attrs.items():
            g.attrs[key] = value
        g.create_dataset("t_offset", data=f["t_offset"][()])
        g.create_dataset("ms_to_idx", data=f["ms_to_idx"][:], chunks=f["ms_to_idx"].chunks, **events_h5._COMPRESSION["ms_to_idx"])
        group = g.create_group("events")
        cpu = time.process_time()
        for name, data in events.items():  # chunked as the writer does: a short file is one partly filled chunk
            group.create_dataset(name, data=data, maxshape=(None,), chunks=(events_h5._CHUNK_EVENTS,), **filters[name])
        g.flush()
        return time.process_time() - cpu


def measure_events(source: Path, scratch: Path, seconds: float, repeats: int,
                   layouts: dict[str, dict[str, dict[str, Any]]]) -> list[dict[str, Any]]:
    """Each events.h5 layout: size, bytes per event and dataset, encode and read CPU through EventsReader / read_events."""
    scratch.mkdir(parents=True, exist_ok=True)
    with h5py.File(source, "r") as f:
        events = {name: f[f"events/{name}"][:] for name in EVENT_FIELDS}
    n = max(1, len(events["t"]))
    with EventsReader(source) as r:
        expected = r.slice()
        t0, t1 = r.t_offset_us, r.t_range_us[1]
    windows = [(a, a + WINDOW_US) for a in range(t0, t1, WINDOW_US)]
    rows = []
    for label, filters in layouts.items():
        path = scratch / "events.h5"
        encode_cpu = min(_copy_events(source, path, events, filters) for _ in range(repeats))
        with h5py.File(path, "r") as f:
            per_event = {name: f[f"events/{name}"].id.get_storage_size() / n for name in EVENT_FIELDS}
        whole, windowed = [], []
        for _ in range(repeats):
            cpu = time.process_time()
            with EventsReader(path) as r:
                back = r.slice()
            whole.append(time.process_time() - cpu)
            cpu = time.process_time()
            parts = [read_events(path, a, b) for a, b in windows]
            windowed.append((time.process_time() - cpu) / max(1, len(windows)))
        for name in EVENT_FIELDS:
            if not np.array_equal(back[name], expected[name]) or not np.array_equal(np.concatenate([w[name] for w in parts]), expected[name]):
                raise AssertionError(f"events {label}: {name} does not read back exactly")
        rows.append({"layout": label, "mb_s": path.stat().st_size / seconds / 1e6, "bytes_per_event": per_event,
                     "encode_ns_event": 1e9 * encode_cpu / n, "read_ns_event": 1e9 * statistics.median(whole) / n,
                     "window_read_ms": 1e3 * statistics.median(windowed), "n_events": int(len(events["t"])),
                     "libzstd_stable": libzstd_stable(source, label, scratch)})
        path.unlink()
    return rows


def render_once(out: Path, town: int, index: int, seconds: float) -> Path:
    """The sequence's render.zarr under OUT/renders, rendered with today's defaults at 512x256 unless it is there.

    Its depth is written lossless (format 3's chain), so that every depth chain below starts from
    the rendered values: a format 4 writer's depth is already rounded.
    """
    path = out / "renders" / sequence_key(town, index) / RENDER_NAME
    if not path.exists():
        config = RenderConfig(seconds=seconds).to_dict()
        rounding = render_zarr._depth_codecs
        render_zarr._depth_codecs = lambda max_depth_m: (render_zarr._LOSSLESS_DEPTH, 0.0)
        try:
            render_sequence(root=str(out / "renders"), town=town, index=index, master_seed=MASTER_SEED, config=config)
        finally:
            render_zarr._depth_codecs = rounding
    if depth_rel_error(zarr.open_group(path, mode="r")) != 0.0:
        raise SystemExit(f"{path}: its depth is rounded (a format 4 render from elsewhere); render it here again")
    return path


def with_intensity(source: Path, dest: Path, frames: np.ndarray, layout: dict[str, Any]) -> None:
    """A copy of render.zarr ``source`` at ``dest`` whose intensity has ``layout`` (same arrays, other codecs)."""
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(source, dest, ignore=lambda folder, names: ["intensity"] if Path(folder) == source else [])
    write_array(dest / "intensity", frames, layout)


def convert_timings(source: Path, frames: np.ndarray, layouts: dict[str, dict[str, Any]], scratch: Path, seed: int,
                    repeats: int) -> list[dict[str, Any]]:
    """convert_sequence on a copy of the render per intensity layout; repeats interleaved; events must not differ."""
    copies = {label: scratch / f"convert_{i}" / RENDER_NAME for i, label in enumerate(layouts)}
    for label, layout in layouts.items():
        with_intensity(source, copies[label], frames, layout)
    runs: dict[str, list[tuple[float, float]]] = {label: [] for label in layouts}
    digests = {}
    config = ConvertConfig()
    for r in range(repeats + 1):  # the first round compiles and warms the page cache
        for label, render in copies.items():
            events = render.parent / EVENTS_NAME
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ZarrUserWarning)
                wall, cpu = time.perf_counter(), time.process_time()
                convert_sequence(render, events, config=config, seed=seed)
                cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
            if r:
                runs[label].append((cpu, wall))
            digests[label] = hashlib.sha256(events.read_bytes()).hexdigest()
    if len(set(digests.values())) != 1:
        raise AssertionError(f"{source}: the events differ between intensity layouts: {digests}")
    rows = [{"layout": label, "convert_cpu_s": statistics.median(c for c, _ in runs[label]),
             "convert_wall_s": statistics.median(w for _, w in runs[label])} for label in layouts]
    for render in copies.values():
        shutil.rmtree(render.parent)
    return rows


def summary(result: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Format 3 against format 4 on the same render, MB per second of driving: each label array, events.h5, the totals."""
    stored = result["stored_mb_s"]
    rows = {row["array"]: {} for row in result["layouts"]}
    for row in result["layouts"]:
        for fmt in ("3", "4"):
            if row["layout"] in (f"format {fmt}", "format 3 = 4"):
                rows[row["array"]][fmt] = row["mb_s"]
    events = {row["layout"]: row["mb_s"] for row in result["events"]}
    rows["events.h5"] = {"3": events["format 3 (blosc-zstd1 shuffle)"], "4": events["format 4 (the writer's)"]}
    other = sum(v for k, v in stored.items() if k not in ("intensity", *LABEL_ARRAYS, "events.h5"))  # clocks, vehicle, actors
    for fmt in ("3", "4"):
        labels = sum(rows[name][fmt] for name in LABEL_ARRAYS) + other
        rows.setdefault("render.zarr without frames", {})[fmt] = labels
        rows.setdefault("render.zarr with frames", {})[fmt] = labels + rows["intensity"][fmt]
        rows.setdefault("without frames, with events.h5", {})[fmt] = labels + rows["events.h5"][fmt]
    return rows


def _formats_only(layouts: dict[str, Any]) -> dict[str, Any]:
    return {label: layout for label, layout in layouts.items() if label.startswith("format")}


def measure_sequence(out: Path, town: int, index: int, args: argparse.Namespace) -> dict[str, Any]:
    """Every figure of one rendered sequence."""
    path = render_once(out, town, index, args.seconds)
    root = open_render(path)
    seconds = root["t_us"].shape[0] / root.attrs["render_rate_hz"]
    names = ("intensity", "t_us", *LABEL_ARRAYS, "label_t_us", "vehicle", "actors")
    stored = {name: stored_bytes(path / name) / seconds / 1e6 for name in names if (path / name).exists()}
    events = out / "events" / sequence_key(town, index) / EVENTS_NAME
    events.parent.mkdir(parents=True, exist_ok=True)
    seed = sequence_seed(MASTER_SEED, town, index, STAGE_CONVERT)
    convert_sequence(path, events, config=ConvertConfig(), seed=seed)
    stored["events.h5"] = events.stat().st_size / seconds / 1e6
    scratch = out / f"scratch-{os.getpid()}"  # two runs may share OUT
    pick = _formats_only if args.formats_only else (lambda layouts: layouts)
    frames = np.asarray(root["intensity"][:])
    layouts = pick(intensity_layouts(root["intensity"].chunks[0]))
    rows = measure_layouts("intensity", frames, layouts, scratch, seconds, args.repeats)
    for name in LABEL_ARRAYS:
        rows += measure_layouts(name, np.asarray(root[name][:]), pick(label_layouts(name, root[name].chunks[0])), scratch, seconds,
                                args.repeats)
    if not args.formats_only:
        depth = np.asarray(root["depth"][:])
        codes, error = log_depth_codes(depth, float(root.attrs.get("max_depth_m", 1000.0)))
        for row in measure_layouts("log16", codes, log_depth_layouts(root["depth"].chunks[0]), scratch, seconds, args.repeats):
            rows.append({**row, "array": "depth", "layout": f"{row['layout']} (reader decodes)", "max_rel_error": error})
    event_rows = measure_events(events, scratch / "events", seconds, args.repeats, pick(events_layouts()))
    skip = args.skip_convert or args.formats_only
    convert = [] if skip else convert_timings(path, frames, layouts, scratch, seed, args.repeats)
    result = {"sequence": sequence_key(town, index), "seconds": seconds, "format": root.attrs["format"], "stored_mb_s": stored,
              "layouts": rows, "events": event_rows, "convert": convert}
    result["summary"] = summary(result)
    return result


def print_sequence(result: dict[str, Any]) -> None:
    stored = result["stored_mb_s"]
    print(f"\n== {result['sequence']}  {result['seconds']:.1f} s of driving, written as {result['format']}")
    print("stored MB/s: " + "  ".join(f"{k} {v:.3f}" for k, v in stored.items()))
    render = sum(v for k, v in stored.items() if k != "events.h5")
    print(f"render.zarr {render:.2f} MB/s, without intensity {render - stored['intensity']:.2f}, events.h5 {stored['events.h5']:.2f}")
    convert = {row["layout"]: row for row in result["convert"]}
    print(f"{'array':10s} {'layout':56s} {'MB/s':>7s} {'ratio':>6s} {'enc cpu s':>9s} {'dec ms/chunk':>12s} {'max rel err':>11s} "
          f"{'convert cpu/wall s':>19s}")
    for row in result["layouts"]:
        c = convert.get(row["layout"]) if row["array"] == "intensity" else None
        conv = f"{c['convert_cpu_s']:8.2f} /{c['convert_wall_s']:6.2f}" if c else ""
        err = f"{row['max_rel_error']:.2e}" if row["max_rel_error"] else "exact"
        print(f"{row['array']:10s} {row['layout']:56s} {row['mb_s']:7.2f} {row['ratio']:6.2f} {row['encode_cpu_s']:9.3f} "
              f"{1e3 * row['decode_chunk_cpu_s']:12.2f} {err:>11s} {conv:>19s}")
    n = result["events"][0]["n_events"] if result["events"] else 0
    print(f"\nevents.h5, {n} events ({n / result['seconds'] / 1e6:.2f} Mev/s); read: whole file through EventsReader.slice, "
          f"and read_events per {WINDOW_US // 1000} ms window")
    print("(same bytes: whether the file is byte-identical when the system libzstd is loaded first, as GL does in a render worker)")
    print(f"{'layout':40s} {'MB/s':>6s} {'B/ev':>5s} {'x':>6s} {'y':>6s} {'t':>6s} {'p':>6s} {'enc ns/ev':>9s} {'read ns/ev':>10s} "
          f"{'ms/window':>9s} {'same bytes':>10s}")
    for row in result["events"]:
        b = row["bytes_per_event"]
        stable = {None: "-", True: "yes", False: "NO"}[row["libzstd_stable"]]
        print(f"{row['layout']:40s} {row['mb_s']:6.2f} {sum(b.values()):5.2f} {b['x']:6.3f} {b['y']:6.3f} {b['t']:6.3f} {b['p']:6.3f} "
              f"{row['encode_ns_event']:9.1f} {row['read_ns_event']:10.1f} {row['window_read_ms']:9.2f} {stable:>10s}")
    print("\nformat 3 -> format 4, MB per second of driving")
    for name, row in result["summary"].items():
        print(f"  {name:32s} {row['3']:7.2f} -> {row['4']:7.2f}")


def main() -> None:
    # --- flags
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, help="renders are kept here; scratch copies come and go (required)")
    ap.add_argument("--seconds", type=float, default=1.0, help="seconds of driving per rendered sequence")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-convert", action="store_true", help="sizes and decode times only")
    ap.add_argument("--formats-only", action="store_true", help="only format 3's and format 4's own layouts, no convert timings")
    ap.add_argument("--sequences", nargs="+", default=[f"{t}:{i}" for t, i in SEQUENCES], metavar="TOWN:INDEX",
                    help="the sequences to render and measure (default: 1:0 5:1)")
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--copy-events", nargs=3, metavar=("SOURCE", "DEST", "LAYOUT"), help=argparse.SUPPRESS)  # libzstd_stable's child
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    if args.copy_events:
        source, dest, label = args.copy_events
        copy_events(Path(source), Path(dest), label)
        return
    if args.out is None:
        ap.error("the following arguments are required: --out")

    # --- measure
    results = []
    for spec in args.sequences:
        town, index = (int(v) for v in spec.split(":"))
        results.append(measure_sequence(args.out, town, index, args))
        print_sequence(results[-1])
    if len(results) > 1:  # the mean per second of driving, every sequence weighted by its duration
        total = sum(r["seconds"] for r in results)
        print(f"\nformat 3 -> format 4, MB per second of driving, over {len(results)} sequences ({total:.0f} s of driving)")
        for name in results[0]["summary"]:
            mean = {f: sum(r["summary"][name][f] * r["seconds"] for r in results) / total for f in ("3", "4")}
            print(f"  {name:32s} {mean['3']:7.2f} -> {mean['4']:7.2f}")

    # --- write
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
