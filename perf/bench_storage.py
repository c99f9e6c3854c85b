"""Storage of render.zarr and events.h5 per second of driving, and the lossless layouts render.zarr could use
(docs/FORMAT.md, "Storage").

Usage:
    .venv/bin/python perf/bench_storage.py --out /tmp/x14/layout              # renders once, then measures
    .venv/bin/python perf/bench_storage.py --out DIR --seconds 2 --repeats 5 --json DIR/storage.json

Renders town 1 (sequence 0) and town 5 (sequence 1, the test area) with today's render defaults at
512x256 into OUT/renders once (a later run reuses them), then reports:

  stored     MB per second of driving of every array as the render wrote it, and of events.h5
             (``eventsim convert``'s defaults) beside it;
  layouts    for intensity, rgb, depth and semantic, each candidate codec chain: MB per second of
             driving, CPU seconds to encode and to decode one chunk, every array checked to read
             back exactly;
  convert    for each intensity layout, render.zarr -> events.h5 through ``convert_sequence``
             (zarr decode included; the command's start-up is not, it does not depend on the
             layout), CPU and wall seconds, repeats interleaved so the machine's load falls on
             every layout alike; the events files must be byte-identical across layouts.

Every candidate reads with zarr and numcodecs alone (zarr's own codecs, or ``numcodecs.*`` ones,
which zarr warns are outside the zarr 3 specification). CPU time is the figure to compare: it
counts zarr's codec threads and is not inflated by other tenants.
"""

import argparse
import hashlib
import json
import logging
import shutil
import statistics
import time
import warnings
from pathlib import Path
from typing import Any

from eventsim.gl import configure_gl

configure_gl()

import numpy as np  # noqa: E402
import zarr  # noqa: E402
from zarr.codecs import BloscCodec, BloscShuffle, TransposeCodec, ZstdCodec  # noqa: E402
from zarr.errors import ZarrUserWarning  # noqa: E402

from eventsim.convert.config import ConvertConfig  # noqa: E402
from eventsim.convert.sequence import convert_sequence  # noqa: E402
from eventsim.formats.events_h5 import EVENTS_NAME  # noqa: E402
from eventsim.formats.manifest import sequence_key  # noqa: E402
from eventsim.formats.render_zarr import RENDER_NAME, _codecs, open_render  # noqa: E402
from eventsim.render.config import RenderConfig  # noqa: E402
from eventsim.render.sequence import render_sequence  # noqa: E402
from eventsim.seeds import STAGE_CONVERT, sequence_seed  # noqa: E402

# --- constants
SEQUENCES = ((1, 0), (5, 1))  # town 1; town 5's test area
MASTER_SEED = 0
LABEL_ARRAYS = ("rgb", "depth", "semantic")


def _blosc(clevel: int = 1, shuffle: BloscShuffle = BloscShuffle.shuffle, blocksize: int = 0) -> BloscCodec:
    return BloscCodec(cname="zstd", clevel=clevel, shuffle=shuffle, blocksize=blocksize)


def _delta(dtype: str) -> Any:
    from zarr.codecs.numcodecs import Delta

    with warnings.catch_warnings():  # "not in the zarr 3 specification": the reason it is weighed, reported in the docstring
        warnings.simplefilter("ignore", ZarrUserWarning)
        return Delta(dtype=dtype)


def _time_last(ndim: int) -> TransposeCodec:
    """Time (the first axis) last: a pixel's samples lie side by side for the codecs after it."""
    return TransposeCodec(order=(*range(1, ndim), 0))


def intensity_layouts(frames: int) -> dict[str, dict[str, Any]]:
    """Candidate chains for the gray stream (T, H, W) uint8: name -> create_array keywords."""
    t_last = _time_last(3)
    noshuffle, bit = BloscShuffle.noshuffle, BloscShuffle.bitshuffle
    return {
        "blosc-zstd1 (format 2)": {"compressors": (_blosc(),), "chunks": frames},
        "format 3": {**_codecs("intensity"), "chunks": frames},  # the writer's own choice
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


def label_layouts(name: str, labels: int) -> dict[str, dict[str, Any]]:
    """Candidate chains for a label array (N, H, W[, 3]): name -> create_array keywords."""
    bit = BloscShuffle.bitshuffle
    ndim = 4 if name == "rgb" else 3
    layouts = {
        "blosc-zstd1 (format 2)": {"compressors": (_blosc(),), "chunks": labels},
        "format 3": {**_codecs(name), "chunks": labels},  # the writer's own choice
        "blosc-zstd1 bitshuffle": {"compressors": (_blosc(shuffle=bit),), "chunks": labels},
        "zstd3": {"compressors": (ZstdCodec(level=3),), "chunks": labels},
        "zstd9": {"compressors": (ZstdCodec(level=9),), "chunks": labels},
        "zstd3, 25 labels": {"compressors": (ZstdCodec(level=3),), "chunks": 5 * labels},
    }
    if ndim == 4:  # colour planes apart: each channel's smooth regions compress on their own
        planar = TransposeCodec(order=(0, 3, 1, 2))
        layouts["planar zstd3"] = {"filters": (planar,), "compressors": (ZstdCodec(level=3),), "chunks": labels}
        layouts["planar delta zstd3"] = {"filters": (planar, _delta("u1")), "compressors": (ZstdCodec(level=3),), "chunks": labels}
    elif name == "depth":
        layouts["blosc-zstd3"] = {"compressors": (_blosc(3),), "chunks": labels}
        layouts["blosc-zstd3 bitshuffle"] = {"compressors": (_blosc(3, bit),), "chunks": labels}
        layouts["blosc-zstd3 bitshuffle, 25 labels"] = {"compressors": (_blosc(3, bit),), "chunks": 5 * labels}
    else:
        layouts["delta zstd3"] = {"filters": (_delta("u1"),), "compressors": (ZstdCodec(level=3),), "chunks": labels}
    return layouts


def stored_bytes(path: Path) -> int:
    """Bytes of an array's or group's chunks and metadata (what it takes on disk, before block rounding)."""
    return sum(p.stat().st_size for p in Path(path).rglob("*") if p.is_file())


def write_array(path: Path, data: np.ndarray, layout: dict[str, Any]) -> tuple[zarr.Array, float]:
    """``data`` as a zarr array at ``path`` with ``layout``; return it and the CPU seconds to encode."""
    keywords = {k: v for k, v in layout.items() if k != "chunks"}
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


def measure_layouts(name: str, data: np.ndarray, layouts: dict[str, dict[str, Any]], scratch: Path, seconds: float,
                    repeats: int) -> list[dict[str, Any]]:
    """Each layout of one array: MB per second of driving, encode and per-chunk decode CPU seconds; exact round trip."""
    rows = []
    for label, layout in layouts.items():
        path = scratch / name / label.replace(" ", "_").replace(",", "")
        arr, encode_cpu = write_array(path, data, layout)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ZarrUserWarning)
            back = zarr.open_array(path, mode="r")
            if not np.array_equal(back[:], data):
                raise AssertionError(f"{name} {label}: does not read back exactly")
            size = stored_bytes(path)
            rows.append({"array": name, "layout": label, "mb_s": size / seconds / 1e6, "ratio": data.nbytes / size,
                         "encode_cpu_s": encode_cpu, "decode_chunk_cpu_s": decode_seconds(back, repeats), "chunk_rows": arr.chunks[0]})
        shutil.rmtree(path)
    return rows


def render_once(out: Path, town: int, index: int, seconds: float) -> Path:
    """The sequence's render.zarr under OUT/renders, rendered with today's defaults at 512x256 unless it is there."""
    path = out / "renders" / sequence_key(town, index) / RENDER_NAME
    if not path.exists():
        config = RenderConfig(seconds=seconds).to_dict()
        render_sequence(root=str(out / "renders"), town=town, index=index, master_seed=MASTER_SEED, config=config)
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
    scratch = out / "scratch"
    frames = np.asarray(root["intensity"][:])
    layouts = intensity_layouts(root["intensity"].chunks[0])
    rows = measure_layouts("intensity", frames, layouts, scratch, seconds, args.repeats)
    for name in LABEL_ARRAYS:
        rows += measure_layouts(name, np.asarray(root[name][:]), label_layouts(name, root[name].chunks[0]), scratch, seconds, args.repeats)
    convert = [] if args.skip_convert else convert_timings(path, frames, layouts, scratch, seed, args.repeats)
    return {"sequence": sequence_key(town, index), "seconds": seconds, "stored_mb_s": stored, "layouts": rows, "convert": convert}


def print_sequence(result: dict[str, Any]) -> None:
    stored = result["stored_mb_s"]
    print(f"\n== {result['sequence']}  {result['seconds']:.1f} s of driving")
    print("stored MB/s: " + "  ".join(f"{k} {v:.3f}" for k, v in stored.items()))
    render = sum(v for k, v in stored.items() if k != "events.h5")
    print(f"render.zarr {render:.2f} MB/s, without intensity {render - stored['intensity']:.2f}, events.h5 {stored['events.h5']:.2f}")
    convert = {row["layout"]: row for row in result["convert"]}
    print(f"{'array':10s} {'layout':40s} {'MB/s':>7s} {'ratio':>6s} {'enc cpu s':>9s} {'dec ms/chunk':>12s} {'convert cpu/wall s':>19s}")
    for row in result["layouts"]:
        c = convert.get(row["layout"]) if row["array"] == "intensity" else None
        conv = f"{c['convert_cpu_s']:8.2f} /{c['convert_wall_s']:6.2f}" if c else ""
        print(f"{row['array']:10s} {row['layout']:40s} {row['mb_s']:7.2f} {row['ratio']:6.2f} {row['encode_cpu_s']:9.3f} "
              f"{1e3 * row['decode_chunk_cpu_s']:12.2f} {conv:>19s}")


def main() -> None:
    # --- flags
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="renders are kept here; scratch copies come and go")
    ap.add_argument("--seconds", type=float, default=1.0, help="seconds of driving per rendered sequence")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-convert", action="store_true", help="sizes and decode times only")
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)

    # --- measure
    results = []
    for town, index in SEQUENCES:
        results.append(measure_sequence(args.out, town, index, args))
        print_sequence(results[-1])

    # --- write
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
