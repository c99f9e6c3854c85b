"""Inference timing of RAM Net and the baselines: ms per voxel-grid update and per image update.

Usage::

    .venv/bin/python perf/bench_ramnet.py                     # CPU, torch threads 1 and 2, every model
    .venv/bin/python perf/bench_ramnet.py --device cuda       # a GPU (also run automatically if one exists)
    .venv/bin/python perf/bench_ramnet.py --models ramnet --threads 1 --repeats 20 --json out.json
    .venv/bin/python perf/bench_ramnet.py --device cuda --precision fp32 bf16 --channels-last   # a GPU's fast paths

One "update" is what the network does when an input arrives *including the prediction*, as the
paper times it (Sec. V-D: 3.08 ms per voxel grid, 3.14 ms per image on a Quadro RTX 8000):

* ramnet: ``update_events`` + ``decode`` for a voxel grid; ``update_image`` + ``decode`` for a frame;
* e / i: one recurrent step on a voxel grid / a frame (each is the model's only input);
* ei: one step on a voxel grid stacked with the last frame (a new frame costs the same step);
* ei-ff: one forward pass on a 200 ms grid stacked with the frame (only at frame times).

Default size 256x512 (EventScape's full frame), batch 1, random inputs, base 32, 3 encoders,
``torch.inference_mode``, float32 NCHW unless ``--precision bf16`` (autocast) or ``--channels-last``
(:mod:`ramnet.execution`, as ``benchmark run`` uses them). It also times building one package's 5 voxel grids from 1e5 and 1e6
random events (``ramnet.voxel_grids_by_time``). Figures are the median of ``--repeats`` timed calls after ``--warmup``.
"""

import argparse
import json
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

import ramnet
from ramnet.execution import PRECISIONS, autocast, place_model
from ramnet.representations import voxel_grids_by_time


def _timed(fn: Callable[[], object], device: torch.device, warmup: int, repeats: int) -> float:
    """Median wall time of ``fn`` in ms."""
    for _ in range(warmup):
        fn()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def _steps(name: str, model: torch.nn.Module, height: int, width: int, device: torch.device,
           memory_format: torch.memory_format) -> dict[str, Callable[[], object]]:
    """The callables to time, by input kind ("voxel", "image"); inputs in ``memory_format``."""
    voxel = torch.randn(1, 5, height, width, device=device).contiguous(memory_format=memory_format)
    image = torch.rand(1, 1, height, width, device=device).contiguous(memory_format=memory_format)
    if name == "ramnet":
        state = {"s": model.update_image(image, model.update_events(voxel, None))}

        def on_voxel() -> object:
            state["s"] = model.update_events(voxel, state["s"])
            return model.decode(state["s"])

        def on_image() -> object:
            state["s"] = model.update_image(image, state["s"])
            return model.decode(state["s"])

        return {"voxel": on_voxel, "image": on_image}
    if name == "ei-ff":
        x = torch.cat([voxel, image], 1)
        return {"voxel+image": lambda: model.predict(x)}
    x = {"e": voxel, "i": image, "ei": torch.cat([voxel, image], 1)}[name]
    lstm = {"s": model.step(x, None)[1]}

    def step() -> object:
        pred, lstm["s"] = model.step(x, lstm["s"])
        return pred

    return {"e": {"voxel": step}, "i": {"image": step}, "ei": {"voxel": step, "image": step}}[name]


def _time_voxel_grids(height: int, width: int, repeats: int) -> list[dict[str, object]]:
    """ms to build one 200 ms package (5 grids of 40 ms) from N random events, NumPy, one thread."""
    rows = []
    rng = np.random.default_rng(0)
    for n in (100_000, 1_000_000):
        t = np.sort(rng.integers(0, 200_000, n))
        x = rng.integers(0, width, n).astype(np.uint16)
        y = rng.integers(0, height, n).astype(np.uint16)
        p = rng.integers(0, 2, n).astype(np.uint8)
        edges = np.arange(0, 200_001, 40_000)
        cpu = torch.device("cpu")
        ms = _timed(lambda: voxel_grids_by_time(x, y, t, p, edges, height=height, width=width), cpu, 1, repeats)
        rows.append({"device": "cpu", "threads": 1, "model": "voxel_grids_by_time", "input": f"{n} events", "ms": round(ms, 2)})
        print(f"cpu   numpy     voxel grids x5 {n:>9d} events {ms:9.2f} ms", flush=True)
    return rows


def _time_model(name: str, device: torch.device, threads: int, precision: str, args: argparse.Namespace) -> list[dict[str, object]]:
    """One row per input kind of model ``name`` (base 32) on ``device`` in ``precision``."""
    torch.manual_seed(0)
    model = place_model(ramnet.build_model(name).eval(), device, channels_last=args.channels_last)
    memory_format = torch.channels_last if args.channels_last else torch.contiguous_format
    rows = []
    with torch.inference_mode(), autocast(device, precision):
        for kind, fn in _steps(name, model, args.height, args.width, device, memory_format).items():
            ms = _timed(fn, device, args.warmup, args.repeats)
            rows.append({"device": device.type, "threads": threads, "precision": precision, "channels_last": args.channels_last,
                         "model": name, "input": kind, "ms": round(ms, 2)})
            print(f"{device.type:5s} threads={threads} {precision} {'NHWC' if args.channels_last else 'NCHW'} {name:7s} "
                  f"{kind:12s} {ms:9.2f} ms", flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models", nargs="+", default=ramnet.list_models(), choices=ramnet.list_models(), help="models to time")
    parser.add_argument("--device", nargs="+", default=None, help="devices (default: cpu, and cuda if available)")
    parser.add_argument("--threads", nargs="+", type=int, default=[1, 2], help="torch intra-op thread counts (CPU)")
    parser.add_argument("--precision", nargs="+", default=["fp32"], choices=PRECISIONS, help="fp32, or bf16 autocast")
    parser.add_argument("--channels-last", action="store_true", help="weights and inputs NHWC")
    parser.add_argument("--height", type=int, default=256)
    parser.add_argument("--width", type=int, default=512)
    parser.add_argument("--warmup", type=int, default=2, help="untimed calls first")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls; the median is reported")
    parser.add_argument("--json", default=None, help="also write the results to this file")
    args = parser.parse_args()

    rows = _time_voxel_grids(args.height, args.width, args.repeats)
    devices = args.device or (["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"])
    for device_name in devices:
        device = torch.device(device_name)
        for threads in args.threads if device.type == "cpu" else [torch.get_num_threads()]:
            torch.set_num_threads(threads)
            for precision in args.precision:
                for name in args.models:
                    rows += _time_model(name, device, threads, precision, args)
    info = {
        "torch": torch.__version__,
        "machine": platform.processor() or platform.machine(),
        "cuda_device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "size": [args.height, args.width],
        "batch": 1,
        "repeats": args.repeats,
        "results": rows,
    }
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(info, fh, indent=1)


if __name__ == "__main__":
    main()
