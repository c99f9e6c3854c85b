"""Throughput of the event simulator (docs/PERFORMANCE.md, "Event conversion").

Usage:
    .venv/bin/python perf/bench_convert.py                  # the fixed grating input
    .venv/bin/python perf/bench_convert.py --render DATA/town01/seq_0000/render.zarr
    .venv/bin/python perf/bench_convert.py --repeats 5 --json out.json

Fixed input (the one the peers were measured on, see the research report): 100 frame intervals
of 256x256 at 1 kHz, a horizontal sinusoidal grating (period 32 px) times a vertical ramp, gray
values 21-210, moving 7.3 px per frame; C = 0.2, refractory 100 us, eps 1e-3.

Four figures, each on one core (numba kernels are single-threaded):
  stream     frames in memory -> sorted events (log, crossings, refractory, sorting), the
             kernel's streaming path with events handed over per call and dropped (what peers report);
  simulate   the public ``simulate_frames``: the same, with every event returned in x, y, t, p arrays;
  convert    render.zarr -> events.h5 through convert_sequence: zarr decode, simulation,
             uint32 conversion, ms_to_idx, Blosc compression and the file write;
  cli        the ``eventsim convert DATA --overwrite`` process on a dataset folder holding that
             render.zarr: start-up (imports, numba's cached kernels), the render's sha256,
             convert, the events file's sha256 and dataset.json.
Each is run once to compile / warm the caches, then --repeats times; the median is printed, by
wall time and by CPU time (the process's own, or the child's for cli). Then the start-up of
``eventsim convert --help``.
"""

import argparse
import json
import logging
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from eventsim.convert.config import ConvertConfig
from eventsim.convert.sequence import KERNEL_FRAMES, SequenceSimulator, convert_sequence, simulate_frames
from eventsim.formats.events_h5 import EVENTS_NAME
from eventsim.formats.manifest import sequence_key
from eventsim.formats.render_zarr import RENDER_NAME, RenderWriter, open_render

# --- constants
N_FRAMES = 101  # 100 intervals
SIZE = 256
PERIOD_PX = 32
SPEED_PX = 7.3
DT_US = 1000
C = 0.2


def grating_frames() -> tuple[np.ndarray, np.ndarray]:
    """(101, 256, 256) uint8 frames and their (101,) int64 times."""
    x = np.arange(SIZE)[None, :]
    ramp = np.arange(SIZE)[:, None] / (SIZE - 1)
    frames = [np.round(21 + 189 * (0.5 + 0.5 * np.sin(2 * np.pi * (x - SPEED_PX * k) / PERIOD_PX)) * ramp) for k in range(N_FRAMES)]
    return np.array(frames).astype(np.uint8), np.arange(N_FRAMES, dtype=np.int64) * DT_US


def simulate_once(frames: np.ndarray, t_us: np.ndarray, config: ConvertConfig) -> tuple[float, float, int]:
    start, cpu = time.perf_counter(), time.process_time()
    sim = SequenceSimulator(frames[0], int(t_us[0]), config, seed=0)
    n = 0
    for s in range(1, len(frames), KERNEL_FRAMES):
        n += len(sim.step(frames[s : s + KERNEL_FRAMES], t_us[s : s + KERNEL_FRAMES])["t"])
    n += len(sim.finish()["t"])
    return time.perf_counter() - start, time.process_time() - cpu, n


def public_once(frames: np.ndarray, t_us: np.ndarray, config: ConvertConfig) -> tuple[float, float, int]:
    start, cpu = time.perf_counter(), time.process_time()
    n = len(simulate_frames(frames, t_us, config=config, seed=0)["t"])
    return time.perf_counter() - start, time.process_time() - cpu, n


def convert_once(render: Path, out: Path, config: ConvertConfig) -> tuple[float, float, int]:
    start, cpu = time.perf_counter(), time.process_time()
    n = convert_sequence(render, out, config=config, seed=0)["n_events"]
    return time.perf_counter() - start, time.process_time() - cpu, n


def cli_options(config: ConvertConfig) -> list[str]:
    """The ``eventsim convert`` options that give ``config``."""
    lo, hi = config.threshold_range
    return ["--threshold-range", str(lo), str(hi), "--refractory-us", str(config.refractory_us), "--log-eps", str(config.log_eps)]


def process_once(args: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds (user + system) of one ``eventsim`` process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "eventsim.cli", *args], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def cli_once(data: Path, events: Path, config: ConvertConfig) -> tuple[float, float, int]:
    wall, cpu = process_once(["convert", str(data), "--overwrite", "--seed", "0", *cli_options(config)])
    with h5py.File(events, "r") as f:
        n = f["events/t"].shape[0]
    return wall, cpu, n


def write_render(path: Path, frames: np.ndarray, t_us: np.ndarray) -> None:
    h, w = frames.shape[1:]
    with RenderWriter(path, height=h, width=w, n_frames=len(frames), n_labels=1, n_vehicle=1, attrs={"town": 1, "sequence": 0}) as wr:
        for f, t in zip(frames, t_us):
            wr.add_frame(int(t), f)
        wr.add_label(int(t_us[0]), np.zeros((h, w, 3), np.uint8), np.zeros((h, w), np.float32), np.zeros((h, w), np.uint8))
        wr.add_vehicle(0, {"position": np.zeros(3), "quat_wxyz": [1, 0, 0, 0], "lin_vel": np.zeros(3), "ang_vel": np.zeros(3), "speed": 0, "steer": 0, "throttle": 0, "brake": 0})


def report(name: str, times: list[float], cpu: list[float], n_events: int, n_frames: int, pixels: int) -> dict:
    """Median wall time and the figures from it; CPU time beside it (the VM's other tenants inflate wall time)."""
    t, c = statistics.median(times), statistics.median(cpu)
    row = {"stage": name, "events": n_events, "seconds": t, "cpu_seconds": c, "mev_s": n_events / t / 1e6, "frames_s": (n_frames - 1) / t, "mpix_frames_s": pixels * (n_frames - 1) / t / 1e6}
    print(
        f"{name:9s} {n_events / 1e6:7.2f} Mev  {t:7.3f} s  {row['mev_s']:6.1f} Mev/s  {row['frames_s']:7.1f} frames/s  "
        f"{row['mpix_frames_s']:6.1f} Mpix*frames/s  cpu {c:.3f} s = {n_events / c / 1e6:.1f} Mev/s  (runs {', '.join(f'{x:.3f}' for x in times)})"
    )
    return row


def main() -> None:
    # --- flags
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--render", type=Path, help="a real render.zarr instead of the grating")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)

    # --- setup
    config = ConvertConfig(threshold_range=(C, C), refractory_us=100)
    tmp = tempfile.TemporaryDirectory()
    data = Path(tmp.name) / "DATA"
    render = data / sequence_key(1, 0) / RENDER_NAME
    render.parent.mkdir(parents=True)
    if args.render:
        shutil.copytree(args.render, render)
        root = open_render(render)
        frames, t_us = np.asarray(root["intensity"][:]), np.asarray(root["t_us"][:])
        config = ConvertConfig()  # the paper's setting: C drawn from [0.15, 0.25]
    else:
        frames, t_us = grating_frames()
        write_render(render, frames, t_us)
    out = Path(tmp.name) / EVENTS_NAME
    print(f"input: {args.render or 'grating'}  {frames.shape[0]} frames of {frames.shape[2]}x{frames.shape[1]}")

    # --- the four stages, from the kernel's streaming path to the whole command
    stages = (
        ("stream", lambda: simulate_once(frames, t_us, config)),
        ("simulate", lambda: public_once(frames, t_us, config)),
        ("convert", lambda: convert_once(render, out, config)),
        ("cli", lambda: cli_once(data, render.parent / EVENTS_NAME, config)),
    )
    rows = []
    for name, run in stages:
        run()  # compile / warm the caches
        results = [run() for _ in range(args.repeats)]
        rows.append(report(name, [r[0] for r in results], [r[1] for r in results], results[0][2], len(frames), frames.shape[1] * frames.shape[2]))
    print(f"{EVENTS_NAME}: {out.stat().st_size / 1e6:.1f} MB, {out.stat().st_size / rows[-1]['events']:.2f} bytes/event")
    helps = [process_once(["convert", "--help"]) for _ in range(args.repeats)]
    startup = {"wall_s": statistics.median(h[0] for h in helps), "cpu_s": statistics.median(h[1] for h in helps)}
    print(f"eventsim convert --help: {startup['wall_s']:.3f} s  cpu {startup['cpu_s']:.3f} s")

    # --- write
    if args.json:
        args.json.write_text(json.dumps({"input": str(args.render or "grating"), "rows": rows, "convert_help": startup}, indent=1))


if __name__ == "__main__":
    main()
