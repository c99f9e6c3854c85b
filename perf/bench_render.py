"""Render-stage throughput on the real towns.

Usage:
    .venv/bin/python perf/bench_render.py [--towns 1 2 3 5] [--frames 300] [--seconds 2] [--supersample 2] [--shadows]
        [--view-distance 250] [--no-end-to-end] [--json OUT]

For each town it measures, in one process and in two processes side by side (one per core):
  - the 500 Hz path: gray frames/s (lit pass + RGB read-back + gray conversion + culling),
  - label frames/s (lit pass with depth + segmentation pass + class mapping),
  - physics steps/s of the ego car and traffic,
and end to end (``render_sequence``: physics at 1 kHz, 500 Hz gray, 25 Hz labels, compression,
writing) the wall seconds per simulated second, with 1 worker and with 2 workers on 2 sequences.
Figures go to docs/PERFORMANCE.md. Timings on the CI VM vary by about +-15 %: run it twice.
"""

import argparse
import json
import multiprocessing as mp
import platform
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

# --- set-up: GL before mujoco ------------------------------------------------------------
from eventsim.gl import configure_gl

configure_gl()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import scenes  # noqa: E402
from eventsim.render.config import RenderConfig  # noqa: E402
from eventsim.render.sequence import camera_renderer, render_sequence  # noqa: E402
from eventsim.seeds import sequence_seed  # noqa: E402


def measure_town(town: int, frames: int, settings: dict) -> dict:
    """Per-pass throughput while driving through ``town`` (one process), RenderConfig(**settings)."""
    cfg = RenderConfig(**settings)
    seed = sequence_seed(0, town, 0)
    split = scenes.town_split(town, 0)
    scene = scenes.build_scene(town, seed=seed, camera=scenes.CameraConfig(width=cfg.width, height=cfg.height), split=split)
    model = scene.compile()
    data = mujoco.MjData(model)
    driver = scene.make_driver(model, data, np.random.default_rng(seed))
    driver.reset()
    out = {"town": town, "ngeom": int(model.ngeom), "settings": settings}
    with camera_renderer(model, cfg, scene.weather) as r:
        drawn, gray_s, label_s, phys_s = [], 0.0, 0.0, 0.0
        for i in range(frames):
            t0 = time.perf_counter()
            for _ in range(cfg.steps_per_frame):
                driver.step()
            t1 = time.perf_counter()
            r.gray(data)
            t2 = time.perf_counter()
            phys_s += t1 - t0
            gray_s += t2 - t1
            drawn.append(r.drawn_geoms)
            if i % 5 == 0:
                t3 = time.perf_counter()
                r.labels(data)
                label_s += time.perf_counter() - t3
        out.update(
            gray_fps=frames / gray_s,
            label_fps=(frames // 5 + (frames % 5 > 0)) / label_s,
            physics_steps_per_s=frames * cfg.steps_per_frame / phys_s,
            drawn_geoms_median=float(statistics.median(drawn)),
        )
    return out


def _pair(fn, *args) -> list:
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(2, mp_context=ctx) as pool:
        return [f.result() for f in [pool.submit(fn, *args), pool.submit(fn, *args)]]


def _end_to_end(town: int, index: int, seconds: float, root: str, settings: dict) -> float:
    cfg = RenderConfig(seconds=seconds, **settings)
    t0 = time.perf_counter()
    render_sequence(root=root, town=town, index=index, master_seed=0, config=cfg.to_dict())
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--towns", type=int, nargs="+", default=list(scenes.TOWNS))
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--supersample", type=int, default=RenderConfig.supersample)
    ap.add_argument("--shadows", action="store_true")
    ap.add_argument("--view-distance", type=float, default=RenderConfig.view_distance_m, help="0: no distance rule")
    ap.add_argument("--no-end-to-end", action="store_true", help="per-pass figures only")
    ap.add_argument("--json", type=str, default=None)
    args = ap.parse_args()
    settings = {"supersample": args.supersample, "shadows": args.shadows, "view_distance_m": args.view_distance or None}
    results = []
    for town in args.towns:
        one = measure_town(town, args.frames, settings)
        two = _pair(measure_town, town, args.frames, settings)
        e2e_1 = e2e_2 = float("nan")
        with tempfile.TemporaryDirectory() as root:
            if not args.no_end_to_end:
                e2e_1 = _end_to_end(town, 0, args.seconds, root, settings)
                ctx = mp.get_context("spawn")
                with ProcessPoolExecutor(2, mp_context=ctx) as pool:
                    t0 = time.perf_counter()
                    list(pool.map(_end_to_end, [town, town], [2, 4], [args.seconds] * 2, [root] * 2, [settings] * 2))
                    e2e_2 = time.perf_counter() - t0
        row = {
            **one,
            "gray_fps_2proc_total": sum(p["gray_fps"] for p in two),
            "label_fps_2proc_total": sum(p["label_fps"] for p in two),
            "wall_s_per_sim_s_1worker": e2e_1 / args.seconds,
            "wall_s_per_sim_s_2workers": e2e_2 / (2 * args.seconds),
        }
        results.append(row)
        print(json.dumps(row), flush=True)
    print(f"\n| town | geoms | drawn (median) | gray fps 1 proc | gray fps 2 procs | label fps 1 proc | label fps 2 procs | physics steps/s | wall s / sim s, 1 worker | 2 workers |", file=sys.stderr)
    print("|---|---|---|---|---|---|---|---|---|---|", file=sys.stderr)
    for r in results:
        print(f"| {r['town']} | {r['ngeom']} | {r['drawn_geoms_median']:.0f} | {r['gray_fps']:.0f} | {r['gray_fps_2proc_total']:.0f} | "
              f"{r['label_fps']:.0f} | {r['label_fps_2proc_total']:.0f} | {r['physics_steps_per_s']:.0f} | "
              f"{r['wall_s_per_sim_s_1worker']:.1f} | {r['wall_s_per_sim_s_2workers']:.1f} |", file=sys.stderr)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": platform.uname()._asdict(), "results": results}, fh, indent=1)


if __name__ == "__main__":
    main()
